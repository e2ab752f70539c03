#!/usr/bin/env python3
"""Speed/accuracy of the surface fidelity levels on 8x11, 11x15 and 50x50 lattices.

Run: ``.venv/bin/python benchmarks/bench_net.py``.  For each lattice the kinematic
model sets the cell angles (the 8x11 airfoil's locks; the ball bench's servos with the
middle row raised; the same servo layout spread over 50x50), then each level solves the
surface cold (from the flat frame) and warm (from the equilibrium with every servo 0.5 deg
short of its target: about one 100 Hz step of the default wave).  Error: largest cell-centre distance
from the net solved at a force tolerance of 1e-11.  Targets for the converged net:
11x15 <= 5 ms warm and <= 50 ms cold, 50x50 <= 1 s.

Then the ball bench under its scene's travelling wave, streamed as the model node does: a surface
every 0.1 s (10 Hz), each solve warm from the last, over a few periods of the wave.  The node's
worker thread has 100 ms per surface.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the launcher runs the nodes; set before numpy loads

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds, print_table  # noqa: E402

from rads_model.lattice_model import LatticeModel  # noqa: E402
from rads_model.scene import Scene, load_scene, parse_scene  # noqa: E402
from rads_model.surface import NET_TOLERANCE, SurfaceModel, net_for_scene, pitch_mm  # noqa: E402
from rads_model.wave_surface import PeriodSettings, surface_period  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BALL = ROOT / "scenes" / "lattice_11x15_ball.yaml"


def large_scene(size: int) -> Scene:
    """The ball bench's nine servos spread over a size x size lattice."""
    text = BALL.read_text().replace("lattice: {rows: 11, cols: 15}", f"lattice: {{rows: {size}, cols: {size}}}")
    for old_row, new_row in ((2, size // 4), (5, size // 2), (8, 3 * size // 4)):
        for old_col, new_col in ((3, size // 4), (7, size // 2), (11, 3 * size // 4)):
            text = text.replace(f"cell: [{old_row}, {old_col}]", f"cell: [{new_row}, {new_col}]")
    return parse_scene(text, f"<ball servos on {size}x{size}>")


def cases():
    airfoil = load_scene(ROOT / "scenes" / "lattice_8x11_airfoil.yaml")
    yield "8x11 airfoil (locks)", airfoil, {}
    raised = {"row1_left": 45.0, "row1_centre": 45.0, "row1_right": 45.0}
    yield "11x15 ball bench", load_scene(BALL), raised
    yield "50x50, 9 servos", large_scene(50), raised


def main() -> int:
    rows = []
    for label, scene, servo_deg in cases():
        model = LatticeModel(scene)
        model.command({name: math.radians(angle - 0.5) for name, angle in servo_deg.items()})
        before = model.cell_angles_rad.copy()  # the servos 0.5 deg short of their targets
        model.command({name: math.radians(angle) for name, angle in servo_deg.items()})
        angles = model.cell_angles_rad
        net = net_for_scene(scene)
        pitch = pitch_mm(scene, angles)
        reference = net.solve(pitch, tolerance=1e-11).positions_mm
        print(f"{label}: {net.rows}x{net.cols} nodes, {net._cholesky.size} unknowns",
              file=sys.stderr)
        error = np.linalg.norm(SurfaceModel(scene, "geometric").centres_m(angles) * 1e3 - reference, axis=-1)
        seconds = median_seconds(lambda: SurfaceModel(scene, "geometric").centres_m(angles))
        rows.append([label, "geometric", "-", _ms(seconds), _ms(seconds), "-", "-",
                     f"{error.max():.1f} mm"])
        for fidelity, tolerance in NET_TOLERANCE.items():
            start = net.solve(pitch_mm(scene, before), tolerance=tolerance)
            cold = net.solve(pitch, tolerance=tolerance)
            warm = net.solve(pitch, previous=start, tolerance=tolerance)
            cold_s = median_seconds(lambda: net.solve(pitch, tolerance=tolerance), min_total_s=0.0, min_runs=3)
            warm_s = median_seconds(lambda: net.solve(pitch, previous=start, tolerance=tolerance),
                                    min_total_s=0.0, min_runs=3) if servo_deg else math.nan
            error = np.linalg.norm(cold.positions_mm - reference, axis=-1).max()
            rows.append([label, fidelity, f"{tolerance:g}", _ms(cold_s), _ms(warm_s) if servo_deg else "-",
                         f"{cold.iterations} / {warm.iterations if servo_deg else '-'}",
                         f"{cold.factorizations} / {warm.factorizations if servo_deg else '-'}", f"{error:.4f} mm"])
    print("Surface levels, median wall time per solve (cold: from the flat frame; warm: from the equilibrium "
          "with the servos 0.5 deg short)")
    print_table(["lattice", "level", "force tol.", "cold", "warm", "Newton iterations cold / warm",
                 "factorizations cold / warm", "max error vs tol. 1e-11"], rows)
    print()
    stream()
    return 0


def stream(periods: int = 4) -> None:
    """The ball bench's travelling wave at the node's 10 Hz surface rate, warm from solve to solve."""
    scene = load_scene(BALL)
    rows = []
    for fidelity in NET_TOLERANCE:
        surface = SurfaceModel(scene, fidelity)
        solve, seconds, iterations, factorizations = surface.net.solve, [], [], []

        def timed(*args, **kwargs):
            start = time.perf_counter()
            shape = solve(*args, **kwargs)
            seconds.append(time.perf_counter() - start)
            iterations.append(shape.iterations)
            factorizations.append(shape.factorizations)
            return shape
        surface.net.solve = timed
        phases = round(10.0 / scene.sequence.frequency_hz)
        surface_period(scene, scene.sequence, PeriodSettings(phases=phases, substeps=5, fidelity=fidelity,
                                                             max_net_periods=periods), surface_model=surface)
        ms, its = np.array(seconds[1:]) * 1e3, np.array(iterations[1:])  # the first solve is cold
        facts = np.array(factorizations[1:])
        rows.append([fidelity, str(len(ms)), _ms(np.median(ms) / 1e3), _ms(np.percentile(ms, 90) / 1e3),
                     _ms(ms.max() / 1e3), f"{np.median(its):.0f} / {its.max()}",
                     f"{np.median(facts):.0f} / {facts.max()} / {facts.sum()}"])
    sequence = scene.sequence
    print(f"11x15 ball bench under its travelling wave ({sequence.frequency_hz:g} Hz, {sequence.amplitude_deg:g} deg), "
          "a surface every 0.1 s, each warm from the last")
    print_table(["level", "solves", "median", "90th percentile", "max", "Newton iterations median / max",
                 "factorizations median / max / total"], rows)


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms" if seconds < 0.1 else f"{seconds * 1e3:.0f} ms"


if __name__ == "__main__":
    sys.exit(main())

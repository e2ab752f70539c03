#!/usr/bin/env python3
"""Time inverse design: lock crowns on the 8x11 airfoil row, servo angles on the 11x15 ball bench.

Run: ``.venv/bin/python benchmarks/bench_design.py``.  Lock design: NACA 0018/2408/4412 with
the stored row parameters.  Servo design: a reachable height map (the net's skin for known
servo angles), a groove along x (8 mm deep) and NACA 2408 (upward: the suspended bench can
only sink its skin, so the best is to stay flat).  Target: inverse design for 11x15 <= 0.5 s.
The forward solves and the net's sparse factorizations (solves and Jacobians) do not depend
on the machine's load; the wall times do.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the launcher runs the nodes; set before numpy loads

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.design import design_locks, read_target  # noqa: E402
from rads_model.lattice_model import LatticeModel  # noqa: E402
from rads_model.mechanics import load_mechanics  # noqa: E402
from rads_model.row_model import RowParameters  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402
from rads_model.servo_design import design_servos, profile_target  # noqa: E402
from rads_model.surface import net_for_scene, pitch_mm  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NACA = ROOT / "data" / "naca_profiles"


def timed(call, runs: int = 5):
    """The call's result and its median wall time over ``runs`` runs (designs are deterministic)."""
    seconds = []
    for _ in range(runs):
        started = time.perf_counter()
        result = call()
        seconds.append(time.perf_counter() - started)
    return result, statistics.median(seconds)


def main() -> int:
    rows = []
    parameters = RowParameters.from_mechanics(load_mechanics(), 11)
    for name in ("naca0018", "naca2408", "naca4412"):
        along, height = read_target(NACA / f"{name}.dat", 384.0)
        design, seconds = timed(lambda: design_locks(parameters, along, height, 384.0))
        rows.append(["8x11 airfoil, lock crowns", name, f"{design.rms_mm:.2f} mm", f"{design.max_mm:.2f} mm",
                     str(design.solves), "-", f"{seconds:.2f} s"])
    scene = load_scene(ROOT / "scenes" / "lattice_11x15_ball.yaml")
    net = net_for_scene(scene)
    model = LatticeModel(scene)
    model.command({"row1_left": math.radians(48), "row1_centre": math.radians(40), "row1_right": math.radians(20),
                   "row0_centre": math.radians(35)})
    goal = net.solve(pitch_mm(scene, model.cell_angles_rad)).heights_mm
    span = float(np.ptp(net.frame_mm[: scene.lattice.cols, 0]))
    groove_x = np.linspace(0.0, span, 30)
    targets = [("reachable height map", lambda _x, _y: goal),
               ("groove along x, 8 mm", profile_target(groove_x, -8.0 * np.sin(np.pi * groove_x / span))),
               ("naca2408 (upward)", profile_target(*read_target(NACA / "naca2408.dat", span)))]
    for label, target in targets:
        design, seconds = timed(lambda: design_servos(scene, target))
        rows.append(["11x15 ball bench, 9 servos", label, f"{design.rms_mm:.2f} mm", f"{design.max_mm:.2f} mm",
                     str(design.solves), str(design.factorizations), f"{seconds:.2f} s"])
    print("Inverse design, median wall time per design over 5 runs")
    print_table(["bench", "target", "RMS", "max", "forward solves", "net factorizations", "time"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

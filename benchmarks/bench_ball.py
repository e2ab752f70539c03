#!/usr/bin/env python3
"""Speed and accuracy of the ball on the 11x15 bench, and what modelling only what a scene needs saves.

Run: ``.venv/bin/python benchmarks/bench_ball.py`` (one BLAS thread, as the sweep's workers run).

Accuracy: four settings of the bench (order, amplitude, frequency), 10 s each, the ball from the
scene's start at rest.  Reference: the tight net (``net``), 64 phases per period, a 2.5 mm
centre-surface grid, RK4 at 0.5 ms (checked against RK4 at 0.25 ms).  Each
row changes the settings named in it; error = largest distance from the reference trajectory over
the first 2 s and over the whole 10 s (the runs are sensitive: a ball that leaves a dip a moment
earlier ends elsewhere), "regimes": runs classified as the reference's.  CPU per simulated second
is the ball integration of one ball alone (process time); the batch row divides a batch of 150.

Savings: no ball in a scene, a static scene, one period of surfaces for many frequencies, one servo.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.ball import LEFT, MODE_NAMES, STUCK, BallParameters  # noqa: E402
from rads_model.ball_model import ball_predictor  # noqa: E402
from rads_model.ball_sim import Wave, simulate_events, simulate_fixed, start_at_rest  # noqa: E402
from rads_model.ball_surface import CentreSurface, stack  # noqa: E402
from rads_model.lattice_model import LatticeModel  # noqa: E402
from rads_model.regimes import classify  # noqa: E402
from rads_model.scene import load_scene, parse_scene  # noqa: E402
from rads_model.surface import SurfaceModel  # noqa: E402
from rads_model.sweep import SweepSettings, direction_of, plan  # noqa: E402
from rads_model.wave_surface import PeriodSettings, is_rate_limited, surface_period, wave_sequence  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "scenes" / "lattice_11x15_ball.yaml"
CASES = (((0, 1, 2), 15.0, 0.2), ((0, 1, 2), 15.0, 1.0), ((0, 1, 2), 15.0, 3.0), ((0, 2, 1), 10.0, 0.5))
DURATION = 10.0
REFERENCE = PeriodSettings(phases=64, fidelity="net", spacing_m=0.0025)
SWEEP = SweepSettings()


def tables(scene, period: PeriodSettings):
    """One period of surfaces per case, stacked; (surface, periods, build seconds per period)."""
    periods, grid, started = [], None, time.process_time()
    for order, amplitude, f in CASES:
        built = surface_period(scene, wave_sequence(scene, order, amplitude, f), period, grid=grid)
        grid = built.surface.grid
        periods.append(built)
    return stack([p.surface for p in periods]), periods, (time.process_time() - started) / len(CASES)


def run(scene, surface, periods, integrator: str, step: float):
    """Every case on its table: trajectories (n, B, 2), regimes, CPU per simulated second of one ball."""
    ball = BallParameters.from_scene(scene.ball)
    start_xy = np.array(scene.ball.initial_xy_mm) * 1e-3
    rates = np.array([f for _, _, f in CASES])
    record = np.arange(0.0, DURATION + 1e-9, 0.02)
    xy, regimes, cpu = [], [], 0.0
    for i, (order, _, f) in enumerate(CASES):
        wave = Wave(rates[i:i + 1], np.zeros(1), np.array([i]))
        state = start_at_rest(ball, surface, [start_xy], 0.0, wave)
        began = time.process_time()
        if integrator == "rk4":
            trajectory = simulate_fixed(ball, surface, state, DURATION, step, wave, record_dt=0.02)
        else:
            trajectory = simulate_events(ball, surface, state, DURATION, wave, rtol=step, atol=step * 1e-3,
                                         record_dt=0.02)
        cpu += time.process_time() - began
        positions = np.array([np.interp(record, trajectory.t, trajectory.xy[:, 0, k]) for k in range(2)]).T
        left = [e[1] for e in trajectory.events if e[3] >= LEFT]
        direction = direction_of(scene, order, periods[i].centres_m.mean(axis=0))
        regimes.append(classify(trajectory.t, trajectory.xy[:, 0], direction, left[0] if left else math.nan).regime)
        xy.append(positions)
    return np.stack(xy, axis=1), regimes, cpu / (len(CASES) * DURATION)


def accuracy(scene) -> None:
    reference_surface, reference_periods, reference_build = tables(scene, REFERENCE)
    reference, reference_regimes, reference_cpu = run(scene, reference_surface, reference_periods, "rk4", 0.0005)
    print("reference regimes:", ", ".join(f"{''.join(map(str, o))} {a:g} deg {f:g} Hz: {r}"
                                          for (o, a, f), r in zip(CASES, reference_regimes)), file=sys.stderr)
    built = {REFERENCE: (reference_surface, reference_periods, reference_build)}
    rows = []
    variants = [
        ("reference check", REFERENCE, "rk4", 0.00025),
        ("sweep setting", SWEEP.period, "rk4", SWEEP.dt_s),
        ("surface net_coarse", dataclasses.replace(REFERENCE, fidelity="net_coarse"), "rk4", 0.0005),
        ("32 phases", dataclasses.replace(REFERENCE, phases=32), "rk4", 0.0005),
        ("16 phases", dataclasses.replace(REFERENCE, phases=16), "rk4", 0.0005),
        ("grid 5 mm", dataclasses.replace(REFERENCE, spacing_m=0.005), "rk4", 0.0005),
        ("grid 10 mm", dataclasses.replace(REFERENCE, spacing_m=0.010), "rk4", 0.0005),
        ("RK4 1 ms", REFERENCE, "rk4", 0.001),
        ("RK4 2 ms", REFERENCE, "rk4", 0.002),
        ("RK4 5 ms", REFERENCE, "rk4", 0.005),
        ("events rtol 1e-6", REFERENCE, "events", 1e-6),
    ]
    for label, period, integrator, step in variants:
        if period not in built:
            built[period] = tables(scene, period)
        surface, periods, build = built[period]
        xy, regimes, cpu = run(scene, surface, periods, integrator, step)
        error = np.hypot(*(xy - reference).transpose(2, 0, 1))  # (n, cases), m
        early = error[:101].max() * 1e3
        late = error.max(axis=0) * 1e3
        same = sum(a == b for a, b in zip(regimes, reference_regimes))
        method = f"RK4 {step * 1e3:g} ms" if integrator == "rk4" else f"DOP853 rtol {step:g}"
        rows.append([label, period.fidelity, str(period.phases), f"{period.spacing_m * 1e3:g} mm", method,
                     f"{early:.3f} mm", f"{np.median(late):.1f} / {late.max():.1f} mm", f"{same}/{len(CASES)}",
                     f"{cpu * 1e3:.0f} ms", f"{build:.1f} s"])
        print(f"  {label} done", file=sys.stderr, flush=True)
    rows.insert(0, ["reference", REFERENCE.fidelity, str(REFERENCE.phases), "2.5 mm", "RK4 0.5 ms", "-", "-",
                    f"{len(CASES)}/{len(CASES)}", f"{reference_cpu * 1e3:.0f} ms", f"{reference_build:.1f} s"])
    print(f"\nBall trajectories on the 11x15 bench, {len(CASES)} settings x {DURATION:g} s, against the reference")
    print_table(["setting", "surface", "phases", "grid", "integrator", "error 0-2 s (max)",
                 "error 0-10 s (median / max)", "regimes", "CPU per simulated s", "surface build per period"], rows)


def batch_speed(scene) -> None:
    """The sweep's batch: 150 balls (50 frequencies x 3 tables) in one RK4 integration."""
    surface, periods, _ = tables(scene, SWEEP.period)
    ball = BallParameters.from_scene(scene.ball)
    count = 150
    rates = np.tile(np.linspace(0.1, 5.0, 50), 3)
    wave = Wave(rates, np.zeros(count), np.arange(count) % len(CASES))
    state = start_at_rest(ball, surface, np.tile(np.array(scene.ball.initial_xy_mm) * 1e-3, (count, 1)), 0.0, wave)
    began, wall = time.process_time(), time.perf_counter()
    simulate_fixed(ball, surface, state, DURATION, SWEEP.dt_s, wave, record_dt=SWEEP.record_dt_s)
    cpu, wall = time.process_time() - began, time.perf_counter() - wall
    one = BallParameters.from_scene(scene.ball)
    single = start_at_rest(one, surface, [np.array(scene.ball.initial_xy_mm) * 1e-3], 0.0, Wave.of(1, rate=0.2))
    began = time.process_time()
    simulate_fixed(one, surface, single, 2.0, SWEEP.dt_s, Wave.of(1, rate=0.2))
    single_cpu = (time.process_time() - began) / 2.0
    rows = [["1 ball", f"{single_cpu * 1e3:.1f} ms", f"{1 / single_cpu:.0f} x"],
            [f"{count} balls in one batch", f"{cpu / (count * DURATION) * 1e3:.2f} ms",
             f"{count * DURATION / cpu:.0f} x"]]
    print(f"\nSweep setting (RK4 {SWEEP.dt_s * 1e3:g} ms, {SWEEP.period.fidelity}, {SWEEP.period.phases} phases, "
          f"{SWEEP.period.spacing_m * 1e3:g} mm grid): CPU per simulated second of one ball ({wall:.1f} s wall "
          f"for the batch)")
    print_table(["integration", "CPU per simulated s", "faster than real time"], rows)


def savings(scene) -> None:
    rows = []
    # no ball in the scene: no ball model
    airfoil = load_scene(ROOT / "scenes" / "lattice_8x11_airfoil.yaml")
    rows.append(["scene without a ball (8x11 airfoil)", "ball_predictor(scene) is None: nothing built, "
                 "nothing run per surface", str(ball_predictor(airfoil) is None)])
    # a static scene (locks only): one surface, no time stepping
    text = (ROOT / "scenes" / "lattice_8x11_airfoil.yaml").read_text()
    ball_yaml = "ball: {radius_mm: 30.0, mass_g: 8.0, initial_xy_mm: [150.0, 130.0]}\n"
    static_scene = parse_scene(text + "\n" + ball_yaml, "<airfoil with a ball>")
    centres = SurfaceModel(static_scene, "net_coarse").centres_m(LatticeModel(static_scene).cell_angles_rad)
    surface = CentreSurface.static(centres, static_scene.ball.radius_m)
    ball = BallParameters.from_scene(static_scene.ball)
    for xy in ((0.15, 0.13), (0.10, 0.05)):
        start = start_at_rest(ball, surface, [xy])
        trajectory = simulate_fixed(ball, surface, start, DURATION, 0.002)
        what = ("at rest where placed" if start.mode[0] == STUCK
                else f"rolls, then {MODE_NAMES[trajectory.final.mode[0]]}")
        rows.append([f"static scene (airfoil locks + ball at {xy[0] * 1e3:.0f}, {xy[1] * 1e3:.0f} mm)",
                     f"1 surface solve; {what}", f"{trajectory.steps} of {int(DURATION / 0.002)} steps"])
    # one period of surfaces for many frequencies
    order, amplitude = (0, 1, 2), 15.0
    frequencies = np.round(np.arange(0.1, 5.0 + 1e-9, 0.1), 10)
    limited = sum(is_rate_limited(scene, wave_sequence(scene, order, amplitude, f)) for f in frequencies)
    free = len(frequencies) - limited
    began = time.process_time()
    low = surface_period(scene, wave_sequence(scene, order, amplitude, 0.1), SWEEP.period)
    one = time.process_time() - began
    high = surface_period(scene, wave_sequence(scene, order, amplitude, 1.2), SWEEP.period, grid=low.surface.grid)
    same = float(np.abs(low.centres_m - high.centres_m).max() * 1e3)
    rows.append([f"frequency sweep, order 012, {amplitude:g} deg, {len(frequencies)} frequencies",
                 f"{free} frequencies the servos follow share 1 period ({one:.1f} s to build; 0.1 and 1.2 Hz "
                 f"periods differ by {same:.4f} mm); {limited} rate-limited ones get their own",
                 f"{1 + limited} of {len(frequencies)} periods built"])
    units = plan(scene, [order], frequencies, [amplitude], SWEEP)
    rows.append(["  the same, as sweep units", f"{len(units)} units, batches of "
                 f"{'/'.join(str(u.count) for u in units)} balls", "-"])
    # one servo moves: only its die-off region changes angle
    model = LatticeModel(scene)
    surface_model = SurfaceModel(scene, "net_coarse")
    before_angles = model.cell_angles_rad.copy()
    before = surface_model.centres_m(before_angles)[..., 2]
    model.command({"row1_centre": math.radians(32.0)})
    changed = int(np.count_nonzero(np.abs(model.cell_angles_rad - before_angles) > 1e-12))
    reach = int(np.count_nonzero(np.abs(np.subtract.outer(np.arange(11), 5))[:, None]
                                 + np.abs(np.arange(15) - 7)[None, :] <= model.operator.die_off_cells))
    after = surface_model.centres_m(model.cell_angles_rad)[..., 2]
    moved = int(np.count_nonzero(np.abs(after - before) > 1e-6))
    rows.append(["one servo 30 -> 32 deg (row1_centre)",
                 f"{changed} cell angle changed (die-off region {reach} cells: only those are updated); the net "
                 f"moved {moved} of 165 heights by > 1 um, so the surface is re-solved whole",
                 f"{changed} / {reach} cells"])
    print("\nModel only what the scene needs")
    print_table(["case", "what runs", "measured"], rows)


def main() -> int:
    scene = load_scene(BENCH)
    savings(scene)
    batch_speed(scene)
    accuracy(scene)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Speed and accuracy of the ball on the 11x15 bench, and what modelling only what a scene needs saves.

Run: ``.venv/bin/python benchmarks/bench_ball.py [--cache DIR] [--parts savings,speed,accuracy]
[--rows LABEL,...]`` (one BLAS thread, as the sweep's workers run).  ``--cache`` keeps the reference trajectories there
(``reference.npz``) for later runs.

Accuracy: four settings of the bench (order, amplitude, frequency), 10 s each, the ball from the
scene's start at rest.  Reference: the tight net (``net``), 64 phases per period, a 2.5 mm
centre-surface grid, RK4 at 0.5 ms (checked against RK4 at 0.25 ms).  Each row changes the settings
named in it; error = largest distance from the reference trajectory over the first 2 s and over the
whole 10 s (the runs are sensitive: a ball that leaves a dip a moment earlier ends elsewhere),
"regimes": runs classified as the reference's.  "surfaces" is the surface update rate: phases per
period x the wave's frequency (32 phases: 6.4 Hz at 0.2 Hz, 96 Hz at 3 Hz); the predictor row
streams surfaces at the model node's 10 Hz (``surface_rate_hz``) whatever the frequency.  CPU per
simulated second: RK4 rows integrate the four settings as one batch (as a sweep does) and divide
by the balls; event-driven rows integrate one ball at a time (as the predictor does).

Savings: no ball in a scene, a static scene, one period of surfaces for many frequencies, one servo.
"""

from __future__ import annotations

import argparse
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
from rads_model.sweep import SweepSettings, direction_of, plan, wave_of  # noqa: E402
from rads_model.wave_surface import PeriodSettings, is_rate_limited, surface_period, wave_sequence  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "scenes" / "lattice_11x15_ball.yaml"
CASES = (((0, 1, 2), 15.0, 0.2), ((0, 1, 2), 15.0, 1.0), ((0, 1, 2), 15.0, 3.0), ((0, 2, 1), 10.0, 0.5))
DURATION = 10.0
RECORD = np.arange(0.0, DURATION + 1e-9, 0.02)
REFERENCE = PeriodSettings(phases=64, fidelity="net", spacing_m=0.0025)
SWEEP = SweepSettings()
#: The model node's surface rate (Hz): the predictor gets surfaces this often, whatever the wave.
PREDICTOR_SURFACE_HZ = 10.0


def streamed(period: PeriodSettings, frequency_hz: float) -> PeriodSettings:
    """The phases per period a surface stream at ``PREDICTOR_SURFACE_HZ`` gives (at least 4)."""
    return dataclasses.replace(period, phases=max(4, round(PREDICTOR_SURFACE_HZ / frequency_hz)))


def tables(scene, period: PeriodSettings, per_case=None):
    """One cycle of surfaces per case: (the surfaces stacked, periods, CPU seconds per period built).
    ``per_case(period, f)`` gives a case its own settings."""
    periods, grid, started = [], None, time.process_time()
    for order, amplitude, f in CASES:
        settings = per_case(period, f) if per_case else period
        built = surface_period(scene, wave_sequence(scene, order, amplitude, f), settings, grid=grid)
        grid = built.surface.grid
        periods.append(built)
    return stack([p.surface for p in periods]), periods, (time.process_time() - started) / len(CASES)


def _regime(scene, order, period, t, xy, events) -> str:
    left = [e[1] for e in events if e[3] >= LEFT]
    direction = direction_of(scene, order, period.centres_m.mean(axis=0))
    return classify(t, xy, direction, left[0] if left else math.nan).regime


def run(scene, surfaces, periods, integrator: str, step: float):
    """Every case: trajectories (n, cases, 2) at RECORD, regimes, CPU per simulated second of one ball.
    RK4: the cases as one batch on the stacked tables; events: one ball at a time."""
    ball = BallParameters.from_scene(scene.ball)
    start_xy = np.array(scene.ball.initial_xy_mm) * 1e-3
    # time on each case's knots: a cycle of m periods spans [0, 1), a transient starts a period in
    rates, offsets = np.array([wave_of(p, f, 0.0) for p, (_, _, f) in zip(periods, CASES)]).T
    count = len(CASES)
    if integrator == "rk4":
        wave = Wave(rates, offsets, np.arange(count))
        state = start_at_rest(ball, surfaces, np.tile(start_xy, (count, 1)), 0.0, wave)
        began = time.process_time()
        trajectory = simulate_fixed(ball, surfaces, state, DURATION, step, wave, record_dt=0.02)
        cpu = time.process_time() - began
        runs = [(trajectory.t, trajectory.xy[:, i], [e for e in trajectory.events if e[0] == i]) for i in range(count)]
    else:
        runs, cpu = [], 0.0
        for i in range(count):
            wave = Wave(rates[i:i + 1], offsets[i:i + 1], np.array([i]))
            state = start_at_rest(ball, surfaces, [start_xy], 0.0, wave)
            began = time.process_time()
            trajectory = simulate_events(ball, surfaces, state, DURATION, wave, rtol=step, atol=step * 1e-3,
                                         record_dt=0.02)
            cpu += time.process_time() - began
            runs.append((trajectory.t, trajectory.xy[:, 0], trajectory.events))
    xy = [np.array([np.interp(RECORD, t, path[:, k]) for k in range(2)]).T for t, path, _ in runs]
    regimes = [_regime(scene, CASES[i][0], periods[i], *runs[i]) for i in range(count)]
    return np.stack(xy, axis=1), regimes, cpu / (count * DURATION)


def reference_run(scene, cache: Path | None):
    """The reference trajectories and regimes (from ``cache`` when it holds them), and their figures."""
    path = cache / "reference.npz" if cache else None
    if path and path.exists():
        saved = np.load(path, allow_pickle=False)
        return saved["xy"], [str(r) for r in saved["regimes"]], float(saved["cpu"]), float(saved["build"])
    surfaces, periods, build = tables(scene, REFERENCE)
    xy, regimes, cpu = run(scene, surfaces, periods, "rk4", 0.0005)
    if path:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(path, xy=xy, regimes=np.array(regimes), cpu=cpu, build=build)
    return xy, regimes, cpu, build


def _updates(period: PeriodSettings, per_case) -> str:
    rates = [(per_case(period, f) if per_case else period).phases * f for _, _, f in CASES]
    return "10 Hz" if per_case else f"{min(rates):g}-{max(rates):g} Hz"


def accuracy(scene, cache: Path | None, only: set[str] | None = None) -> None:
    reference, reference_regimes, reference_cpu, reference_build = reference_run(scene, cache)
    print("reference regimes:", ", ".join(f"{''.join(map(str, o))} {a:g} deg {f:g} Hz: {r}"
                                          for (o, a, f), r in zip(CASES, reference_regimes)), file=sys.stderr)
    coarse = SWEEP.period
    variants = [  # label, period settings, per-case settings, integrator, step or rtol (the settings in use first)
        ("sweep setting", coarse, None, "rk4", SWEEP.dt_s),
        ("predictor setting", coarse, streamed, "events", 1e-6),
        ("sweep at 16 phases", dataclasses.replace(coarse, phases=16), None, "rk4", SWEEP.dt_s),
        ("RK4 1 ms", REFERENCE, None, "rk4", 0.001),
        ("RK4 2 ms", REFERENCE, None, "rk4", 0.002),
        ("RK4 5 ms", REFERENCE, None, "rk4", 0.005),
        ("events rtol 1e-6", REFERENCE, None, "events", 1e-6),
        ("surface net_coarse", dataclasses.replace(REFERENCE, fidelity="net_coarse"), None, "rk4", 0.0005),
        ("32 phases", dataclasses.replace(REFERENCE, phases=32), None, "rk4", 0.0005),
        ("16 phases", dataclasses.replace(REFERENCE, phases=16), None, "rk4", 0.0005),
        ("grid 5 mm", dataclasses.replace(REFERENCE, spacing_m=0.005), None, "rk4", 0.0005),
        ("grid 10 mm", dataclasses.replace(REFERENCE, spacing_m=0.010), None, "rk4", 0.0005),
        ("reference check", REFERENCE, None, "rk4", 0.00025),
    ]
    if only:
        variants = [v for v in variants if v[0] in only]
    built = {}
    rows = [["reference", REFERENCE.fidelity, _updates(REFERENCE, None), f"{REFERENCE.spacing_m * 1e3:g} mm",
             "RK4 0.5 ms", "-", "-",
             f"{len(CASES)}/{len(CASES)}", f"{reference_cpu * 1e3:.0f} ms", f"{reference_build:.1f} s"]]
    for label, period, per_case, integrator, step in variants:
        key = (period, per_case)
        if key not in built:
            built[key] = tables(scene, period, per_case)
        surfaces, periods, build = built[key]
        xy, regimes, cpu = run(scene, surfaces, periods, integrator, step)
        error = np.hypot(*(xy - reference).transpose(2, 0, 1))  # (n, cases), m
        early = error[:101].max() * 1e3
        late = error.max(axis=0) * 1e3
        same = sum(a == b for a, b in zip(regimes, reference_regimes))
        method = f"RK4 {step * 1e3:g} ms" if integrator == "rk4" else f"DOP853 rtol {step:g}"
        rows.append([label, period.fidelity, _updates(period, per_case), f"{period.spacing_m * 1e3:g} mm", method,
                     f"{early:.3f} mm", f"{np.median(late):.1f} / {late.max():.1f} mm", f"{same}/{len(CASES)}",
                     f"{cpu * 1e3:.1f} ms", f"{build:.1f} s"])
        print("  " + " | ".join(rows[-1]), file=sys.stderr, flush=True)  # each row as it is measured
    print(f"\nBall trajectories on the 11x15 bench, {len(CASES)} settings x {DURATION:g} s, against the reference")
    print_table(["setting", "surface", "surfaces", "grid", "integrator", "error 0-2 s (max)",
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, help="folder to keep the reference trajectories in (reference.npz)")
    parser.add_argument("--rows", help="accuracy rows to measure, comma separated labels (default: all)")
    parser.add_argument("--parts", default="savings,speed,accuracy",
                        help="which tables, comma separated (default savings,speed,accuracy)")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    unknown = parts - {"savings", "speed", "accuracy"}
    if unknown:
        parser.error(f"--parts: unknown {', '.join(sorted(unknown))}")
    scene = load_scene(BENCH)
    if "savings" in parts:
        savings(scene)
    if "speed" in parts:
        batch_speed(scene)
    if "accuracy" in parts:
        accuracy(scene, args.cache, set(args.rows.split(",")) if args.rows else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())

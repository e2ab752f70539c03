#!/usr/bin/env python3
"""The ball as the model node runs it: its cost per simulated second, and how timing moves it.

Run: ``.venv/bin/python benchmarks/bench_ball_stack.py [--duration S]`` (one BLAS thread, as the
launcher runs the nodes).  The 11x15 bench's default wave (order 012, 15 deg, 0.5 Hz), the ball
from the scene's start, the schedule starting 0.5 s after the ball is placed.

1. Cost: the surfaces of the headless plant (``rads_model.plant_sim``, what the model node runs on
   its simulated time: 10 Hz, net_coarse) streamed into the node's ``BallPredictor`` again, process
   time per simulated second of the ball alone at RK4 2, 5 (the node's) and 10 ms, and its largest
   distance from the 2 ms stream.
2. Timing: the headless plant against itself with the schedule started 10 ms later, with surfaces
   at 5 Hz, and with its ball at RK4 2 ms instead of the node's 5 ms: distance after 1, 1.5, 2 and
   3 s of wave.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.ball_model import ball_predictor  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402
from rads_control.sequence import Schedule  # noqa: E402
from rads_model.plant_sim import simulate_commands  # noqa: E402

BENCH = Path(__file__).resolve().parent.parent / "scenes" / "lattice_11x15_ball.yaml"
DELAY_S = 0.5
MARKS_S = (1.0, 1.5, 2.0, 3.0)


def streamed(scene, times, centres, **options):
    """The node's ball over these surfaces: (sample times, xy (n, 2)), process seconds."""
    predictor = ball_predictor(scene, **options)
    samples_t, samples_xy = [], []
    started = time.process_time()
    for t, c in zip(times, centres):
        predictor.add_surface(float(t), c)
        predictor.advance(float(t), 0.01)
        samples_t += list(predictor.samples[0])
        samples_xy += list(predictor.samples[1][:, :2])
    return np.array(samples_t), np.array(samples_xy), time.process_time() - started


def distance_mm(reference, other, at):
    (t0, xy0), (t1, xy1) = reference, other
    return np.hypot(*[np.interp(at, t0, xy0[:, k]) - np.interp(at, t1, xy1[:, k]) for k in (0, 1)]) * 1e3


def headless(scene, duration_s: float, delay_s: float = DELAY_S, **options):
    """The plant with the scene's wave from ``delay_s`` on: (surface times, centres), (ball times, xy)."""
    schedule = Schedule(scene, scene.sequence)
    _, outputs = simulate_commands(scene, "net_coarse", duration_s, lambda t: schedule.targets(t - delay_s), **options)
    surfaces = [(o.time_s, o.surface.centres_m) for o in outputs if o.surface is not None]
    ball_t = np.concatenate([o.ball_times_s for o in outputs])
    ball_xy = np.concatenate([o.ball_centres_m[:, :2] for o in outputs])
    return (np.array([t for t, _ in surfaces]), np.stack([c for _, c in surfaces])), (ball_t, ball_xy)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=DELAY_S + max(MARKS_S), help="seconds simulated")
    args = parser.parse_args(argv)
    scene = load_scene(BENCH)
    (surface_times, centres), reference = headless(scene, args.duration)
    span = float(surface_times[-1])
    rows = []
    base = None
    for label, options in (("fixed RK4 2 ms", dict(integrator="fixed", dt=0.002)),
                           ("fixed RK4 5 ms (node)", dict(integrator="fixed", dt=0.005)),
                           ("fixed RK4 10 ms", dict(integrator="fixed", dt=0.010))):
        t, xy, cpu = streamed(scene, surface_times, centres, **options)
        if base is None:
            base = (t, xy)
        rows.append([label, f"{cpu / span:.3f}", f"{distance_mm(base, (t, xy), t).max():.3f}"])
    print(f"Cost of the node's ball, {span:.1f} s streamed at 10 Hz (load {os.getloadavg()[0]:.1f}):")
    print_table(["integration", "CPU s per simulated s", "max distance from 2 ms [mm]"], rows)

    at = DELAY_S + np.array(MARKS_S)
    variants = [("schedule 10 ms later", headless(scene, args.duration, DELAY_S + 0.01)[1]),
                ("surfaces at 5 Hz", headless(scene, args.duration, surface_rate_hz=5.0)[1]),
                ("ball at RK4 2 ms", headless(scene, args.duration, ball_dt_s=0.002)[1])]
    rows = [[label, *(f"{d:.2f}" for d in distance_mm(reference, run, at))] for label, run in variants]
    print("\nDistance from the headless plant [mm] after s of wave:")
    print_table(["variant", *(f"{m:g} s" for m in MARKS_S)], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

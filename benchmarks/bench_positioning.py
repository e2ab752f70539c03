#!/usr/bin/env python3
"""Closed-loop positioning on the headless 11x15 bench: does the ball reach successive targets, how fast.

Run: ``.venv/bin/python benchmarks/bench_positioning.py [--surface-hz 5] [--timeout 60] [--map CSV]
[--ball-start X,Y] [--targets "X,Y;X,Y" ...]`` (one BLAS thread, as the launcher runs the nodes).

Each case starts the ball at rest at the scene's start (or ``--ball-start``, mm), gives the positioner (candidates from the
scene's stored regime map, or ``--map``) two successive targets, and runs the ROS-free bench
(``rads_control.closed_loop``) until the second has been held 1 s, the timeout, or the ball
leaves.  Per case: the simulated time each target was first reached, the distance then, the
decision windows, and the wall time per simulated second.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # set before numpy loads

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads.cli_common import DEFAULT_SCENE  # noqa: E402
from rads_control.closed_loop import HeadlessBench, run_closed_loop  # noqa: E402
from rads_control.positioning import Positioner  # noqa: E402
from rads_control.regime_map import load_regime_map, map_beside  # noqa: E402
from rads_model.hold_sites import hold_sites  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402

CASES = ("285,175;250,180", "250,170;280,200", "265,215;240,185")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default=str(DEFAULT_SCENE))
    parser.add_argument("--map", help="regime map CSV (default: the scene's stored one)")
    parser.add_argument("--surface-hz", type=float, default=5.0, help="surface solves per second (default 5)")
    parser.add_argument("--timeout", type=float, default=60.0, help="simulated seconds per case (default 60)")
    parser.add_argument("--targets", nargs="+", default=list(CASES), help='cases: "X,Y;X,Y" in mm')
    parser.add_argument("--no-holds", action="store_true", help="no hold sites (the ball is stopped, not held)")
    parser.add_argument("--ball-start", metavar="X,Y", help="ball start in mm (default: the scene's)")
    args = parser.parse_args()
    scene = load_scene(args.scene)
    candidates = load_regime_map(Path(args.map) if args.map else map_beside(Path(args.scene)), scene)
    sites = [] if args.no_holds else hold_sites(scene)
    rows = []
    for case in args.targets:
        targets = [tuple(float(v) * 1e-3 for v in p.split(",")) for p in case.split(";")]
        start = tuple(float(v) * 1e-3 for v in args.ball_start.split(",")) if args.ball_start else None
        bench = HeadlessBench(scene, surface_rate_hz=args.surface_hz, ball_start_m=start)
        positioner = Positioner(candidates, sites=sites)
        began = time.perf_counter()
        trace = run_closed_loop(bench, positioner, targets, args.timeout)
        wall = time.perf_counter() - began
        reached = {i: (t, d) for i, t, d in reversed(trace.reached_at)}
        cells = []
        for i in range(len(targets)):
            cells.append(f"{reached[i][0]:.1f} s, {reached[i][1] * 1e3:.1f} mm" if i in reached else "no")
        simulated = trace.t[-1] if trace.t else 0.0
        rows.append([case, *cells, str(positioner.chosen), "yes" if bench.on_surface else "no",
                     f"{simulated:.1f}", f"{wall / max(simulated, 1e-9):.2f}"])
        print(f"[bench] {case}: {rows[-1]}", file=sys.stderr, flush=True)
    print(f"load average {os.getloadavg()[0]:.1f}; {args.surface_hz:g} Hz surfaces, net_coarse; "
          f"{len(candidates)} candidate settings; ball from {args.ball_start or 'the scene'}")
    print_table(["targets mm", "target 1 reached", "target 2 reached", "windows", "on surface", "simulated s",
                 "wall s per simulated s"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

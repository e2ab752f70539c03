#!/usr/bin/env python3
"""The regime sweep of the 11x15 bench at full size: wall time against the 5-minute target.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--workers N] [--out DIR]``.  The grid of the
brief: 6 row orders x 50 frequencies (0.1 .. 5 Hz) x 3 amplitudes (10, 15, 20 deg), 10 s each, at
the sweep setting (``SweepSettings()``), on the local cores.  Prints the time split, the regime
counts and the text map; with ``--out`` also writes regimes.csv and regimes.png there.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.regimes import REGIME_LABELS, REGIMES  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402
from rads_model.sweep import SweepSettings, plan, run_sweep  # noqa: E402
from rads_model.sweep_report import plot_map, text_map, write_csv  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
ORDERS = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
FREQUENCIES = np.round(np.arange(0.1, 5.0 + 1e-9, 0.1), 10)
AMPLITUDES = (10.0, 15.0, 20.0)
TARGET_S = 300.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--out", help="folder for regimes.csv and regimes.png")
    args = parser.parse_args()
    scene = load_scene(ROOT / "scenes" / "lattice_11x15_ball.yaml")
    settings = SweepSettings()
    units = plan(scene, ORDERS, FREQUENCIES, AMPLITUDES, settings)
    total = sum(u.count for u in units)
    load_before = os.getloadavg()
    began = time.perf_counter()

    def progress(done, count, elapsed):
        print(f"\r{done}/{count} settings, {elapsed:.0f} s", end="", file=sys.stderr, flush=True)

    results = run_sweep(units, args.workers, progress)
    wall = time.perf_counter() - began
    load_after = os.getloadavg()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)  # the worker processes, reaped with their pool
    cpu = children.ru_utime + children.ru_stime
    print(file=sys.stderr)
    limited = sum(r.rate_limited for r in results)
    counts = Counter(r.regime for r in results)
    rows = [["grid", f"{len(ORDERS)} orders x {len(FREQUENCIES)} frequencies x {len(AMPLITUDES)} amplitudes = "
                     f"{total} settings x {settings.duration_s:g} s"],
            ["setting", f"{settings.period.fidelity}, {settings.period.phases} phases, "
                        f"{settings.period.spacing_m * 1e3:g} mm grid, RK4 {settings.dt_s * 1e3:g} ms; "
                        f"{settings.starts_per_side ** 2} starts in a {settings.start_box_m * 1e3:g} mm box, "
                        f"the nominal one at {settings.dt_s * 5e2:g} ms"],
            ["units", f"{len(units)} (of {'/'.join(str(u.count) for u in units)} settings)"],
            ["rate-limited settings (own period of surfaces)", f"{limited} of {total}"],
            ["workers", str(args.workers)],
            ["wall time", f"{wall:.1f} s (target <= {TARGET_S:.0f} s: {'met' if wall <= TARGET_S else 'not met'})"],
            ["CPU of the workers", f"{cpu:.0f} s ({cpu / (os.cpu_count() or 1):.0f} s on {os.cpu_count()} idle "
                                   f"cores)"],
            ["load average (1, 5, 15 min) before / after", " / ".join(", ".join(f"{v:.2f}" for v in load)
                                                                      for load in (load_before, load_after))],
            ["simulated ball-seconds per wall second", f"{total * settings.duration_s / wall:.0f}"],
            ["regimes (majority)", ", ".join(f"{REGIME_LABELS[k]} {counts[k]}" for k in REGIMES)],
            ["robust settings", f"{sum(r.robust for r in results)} of {total}"]]
    print_table(["figure", "measured"], rows)
    print()
    print(text_map(results))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(results, out / "regimes.csv")
        plot_map(results, out / "regimes.png", f"{scene.name}: ball regimes, {settings.duration_s:g} s runs")
        print(f"\nwrote {out / 'regimes.csv'} and {out / 'regimes.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

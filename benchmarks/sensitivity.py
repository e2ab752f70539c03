#!/usr/bin/env python3
"""How firm the fitted constants are: each one moved alone, the fit's cost on every bench.

Run: ``.venv/bin/python benchmarks/sensitivity.py [--steps 0.9,0.95,1.05,1.1]`` (about two
minutes; on demand, not a test).

With ``params/mechanics_v1.yaml`` and the captures it names, each of the pitch gain, the dead
band, the weight to bending ratio, the rows' start clamp and the rows' markers' offset is scaled
by each step while the others stay as fitted.  Each bench's figure is the fit's own: the mean,
over its fitting captures, of the height RMS at the markers (a strand state: its nearest
predicted state); each lattice's flat pitch is measured as the fit measures it.  A figure that
jumps for a small step marks a branch change: the row chain's prediction is the lowest-energy
equilibrium of its starts, so a constant that reorders two equilibria swaps the shape.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.joint_fit import fitted_names, row_bench, strand_bench  # noqa: E402
from rads_model.mechanics import MechanicsParameters, load_mechanics  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BENCHES = (("data/optitrack/multiform", row_bench), ("data/optitrack/march_2024", row_bench),
           ("data/lock_strand/markerxyz_public.csv", strand_bench))
CONSTANTS = ("pitch_gain_mm_per_deg", "dead_band_deg", "gravity_per_mm", "clamp_start_deg", "marker_offset_mm")


def bench_costs(benches, mechanics: MechanicsParameters) -> list[float]:
    """Each bench's mean height RMS over its fitting captures, mm."""
    costs = []
    for bench, names in benches:
        flat = bench.flat_pitch_mm(names, mechanics) or mechanics.flat_pitch_mm
        costs.append(float(np.mean([bench.model_rms_mm(mechanics, n, flat) for n in names])))
    return costs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", default="0.9,0.95,1.05,1.1",
                        help="factors each constant is scaled by, comma-separated (default 0.9,0.95,1.05,1.1)")
    args = parser.parse_args()
    try:
        steps = [float(s) for s in args.steps.split(",")]
    except ValueError:
        parser.error(f"--steps: comma-separated numbers, got {args.steps!r}")
    if not steps or any(not np.isfinite(s) or s < 0 for s in steps):
        parser.error(f"--steps: finite factors >= 0, got {args.steps!r}")
    mechanics = load_mechanics()
    benches = []
    for path, reader in BENCHES:
        bench = reader(ROOT / path)
        names = fitted_names(mechanics, bench)
        benches.append((bench.measured(names), names))
    headers = ["constant", "factor", "value"] + [b.name for b, _ in benches] + ["cost"]
    fitted = bench_costs(benches, mechanics)
    rows = [["(fitted)", "1", "", *(f"{c:.2f}" for c in fitted), f"{np.mean(fitted):.2f}"]]
    for constant in CONSTANTS:
        for step in steps:
            value = getattr(mechanics, constant) * step
            print(f"\r{constant} x {step:g}".ljust(40), end="", file=sys.stderr, flush=True)
            costs = bench_costs(benches, dataclasses.replace(mechanics, **{constant: value}))
            rows.append([constant, f"{step:g}", f"{value:.4g}", *(f"{c:.2f}" for c in costs),
                         f"{np.mean(costs):.2f}"])
    print(file=sys.stderr)
    print("fit cost per bench (mean height RMS of its fitting captures, mm), params/mechanics_v1.yaml")
    print_table(headers, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

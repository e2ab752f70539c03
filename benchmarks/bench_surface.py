#!/usr/bin/env python3
"""Time the lattice-row equilibrium solve, cold and warm, at two tolerances.

Run: ``.venv/bin/python benchmarks/bench_surface.py``.  The product's path: the row view of
``params/mechanics_v1.yaml`` (its hinges, dead band and markers' offset) on the multiform
capture t4, held at its measured end markers, as ``rads validate`` predicts it; error is the
marker height difference against the tightest solve.  A warm solve starts from the equilibrium
of the neighbouring capture t5 (another state, as a stream of solves meets it).  The lattice
net (8x11, 11x15, 50x50) has its own benchmark, ``bench_net.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds, print_table  # noqa: E402

from rads_model.joint_fit import row_bench  # noqa: E402
from rads_model.mechanics import load_mechanics  # noqa: E402
from rads_model.row_model import predict  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NAME, NEIGHBOUR = "t4_48_45_40_40_38_22_30_40_45", "t5_48_45_42_40_38_22_25_40_45"


def main() -> int:
    mechanics = load_mechanics()
    bench = row_bench(ROOT / "data" / "optitrack" / "multiform")
    parameters = bench.view(mechanics, NAME, bench.flat_pitch_mm([], mechanics))

    def solve(name: str, **options):
        profile = bench.profiles[name]
        return predict(parameters, bench.locks[name], profile.chord_mm,
                       float(profile.height_mm[-1] - profile.height_mm[0]), **options)

    reference = solve(NAME, tolerance=1e-14)
    rows = []
    for tolerance in (1e-6, 1e-10):
        error = np.abs(solve(NAME, tolerance=tolerance).marker_y_mm - reference.marker_y_mm).max()
        neighbour = solve(NEIGHBOUR, tolerance=tolerance)
        cold_s = median_seconds(lambda: solve(NAME, tolerance=tolerance))
        warm_s = median_seconds(lambda: solve(NAME, tolerance=tolerance, previous=neighbour))
        rows.append([f"{tolerance:g}", f"{cold_s * 1e3:.1f} ms", f"{warm_s * 1e3:.1f} ms", f"{error:.3f} mm"])
    print(f"Row equilibrium ({len(reference.angles_rad)} segments, hinges {mechanics.hinges}, capture {NAME}), "
          "median wall time")
    print_table(["tolerance", "cold", "warm (from t5)", "max height error vs 1e-14"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

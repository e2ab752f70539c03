#!/usr/bin/env python3
"""Time the lattice-row equilibrium solve, cold and warm, at two tolerances.

Run: ``.venv/bin/python benchmarks/bench_surface.py``.  Uses the stored row
parameters on the multiform capture t4; error is the height difference at
the cell centres against the tightest solve.  The lattice net (8x11, 11x15,
50x50) has its own benchmark, ``bench_net.py``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds, print_table  # noqa: E402

from rads_model.captures import chord_profile, read_motive_csv  # noqa: E402
from rads_model.profile_solver import row_lengths_mm, solve_chain  # noqa: E402
from rads_model.mechanics import load_mechanics  # noqa: E402
from rads_model.row_model import RowParameters, locks_from_name  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NAME = "t4_48_45_40_40_38_22_30_40_45"


def main() -> int:
    parameters = RowParameters.from_mechanics(load_mechanics(), 11)
    profile = chord_profile(NAME, read_motive_csv(ROOT / "data" / "optitrack" / "multiform" / f"{NAME}.csv")
                            .mean_markers_mm)
    lengths = row_lengths_mm(parameters.pitches_mm(locks_from_name(NAME, parameters)))
    arguments = dict(lengths_mm=lengths, end_to_end_mm=profile.chord_mm,
                     clamp_start_rad=math.radians(parameters.clamp_start_deg),
                     gravity_per_mm=parameters.gravity_per_mm,
                     end_height_mm=float(profile.height_mm[-1] - profile.height_mm[0]))
    reference = solve_chain(**arguments, tolerance=1e-14)
    rows = []
    for tolerance in (1e-6, 1e-10):
        cold = solve_chain(**arguments, tolerance=tolerance)
        error = np.abs(cold.y_mm - reference.y_mm).max()
        cold_s = median_seconds(lambda: solve_chain(**arguments, tolerance=tolerance))
        warm_s = median_seconds(lambda: solve_chain(**arguments, tolerance=tolerance, previous=cold))
        rows.append([f"{tolerance:g}", f"{cold_s * 1e3:.1f} ms", f"{warm_s * 1e3:.1f} ms", f"{error:.3f} mm"])
    print(f"Row equilibrium ({len(lengths)} segments, capture {NAME}), median wall time")
    print_table(["tolerance", "cold", "warm", "max height error vs 1e-14"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

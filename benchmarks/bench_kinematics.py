#!/usr/bin/env python3
"""Time the kinematic backlash update and the authors' die-off sweep.

Run: ``.venv/bin/python benchmarks/bench_kinematics.py``.  Prints a table of
median times; the targets are <= 20 us per 11x15 update with 9 servos,
<= 100 ms per 1000x1000 update, >= 100x faster than the reference sweep.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds, print_table  # noqa: E402

from rads_model.dof_sweep import ChainSweep, dof_table  # noqa: E402
from rads_model.kinematics import BacklashLattice, LatticeGraph, PlayOperator  # noqa: E402

DPHI = math.asin(0.2)
LIMIT = math.radians(60)


def grid_servos(rows: int, cols: int, per_side: int) -> list[tuple[int, int]]:
    r = np.linspace(0, rows - 1, per_side + 2)[1:-1].round().astype(int)
    c = np.linspace(0, cols - 1, per_side + 2)[1:-1].round().astype(int)
    return [(int(a), int(b)) for a in r for b in c]


def time_update(rows: int, cols: int, cells: list[tuple[int, int]]) -> tuple[float, str]:
    operator = PlayOperator(LatticeGraph(rows, cols), cells, DPHI, 0.0, LIMIT)
    lattice = BacklashLattice(operator, LIMIT / 2)
    rng = np.random.default_rng(0)
    commands = [LIMIT / 2 + rng.uniform(-DPHI, DPHI, len(cells)) for _ in range(64)]
    counter = iter(range(10**9))
    seconds = median_seconds(lambda: lattice.step(commands[next(counter) % 64]))
    return seconds, "dense table" if operator.uses_dense_table else "L1 transform"


def reference_sweep(gaps, angles, sweep: ChainSweep = ChainSweep()) -> list[tuple[float, float, int]]:
    """Straightforward per-cell Python reconstruction of the authors' rule (their script is not vendored).

    Walks outward from the fixed cell, widening each cell's interval by the
    joint tolerance and clipping it to the full range, then counts the cells
    whose interval exceeds the free-range threshold.
    """
    rows = []
    for gap in gaps:
        tolerance = sweep.tolerance_deg(gap)
        for angle in angles:
            lows = [0.0] * sweep.cells
            highs = [0.0] * sweep.cells
            lows[sweep.fixed_cell] = highs[sweep.fixed_cell] = angle
            for step in (1, -1):
                i = sweep.fixed_cell + step
                low = high = angle
                while 0 <= i < sweep.cells:
                    low, high = low - tolerance, high + tolerance
                    lows[i], highs[i] = max(0.0, low), min(sweep.angle_max_deg, high)
                    i += step
            free = sum(1 for lo, hi in zip(lows, highs) if hi - lo > sweep.free_range_deg + 1e-9)
            rows.append((gap, angle, free))
    return rows


def main() -> int:
    rows = []
    cases = [("11x15, 9 servos", 11, 15, grid_servos(11, 15, 3)),
             ("100x100, 9 servos", 100, 100, grid_servos(100, 100, 3)),
             ("100x100, 400 servos", 100, 100, grid_servos(100, 100, 20)),
             ("1000x1000, 9 servos", 1000, 1000, grid_servos(1000, 1000, 3)),
             ("1000x1000, 10000 servos", 1000, 1000, grid_servos(1000, 1000, 100))]
    for label, r, c, cells in cases:
        seconds, method = time_update(r, c, cells)
        rows.append([label, method, f"{seconds * 1e6:,.1f} us"])
    print("Kinematic update (BacklashLattice.step), median wall time")
    print_table(["lattice", "envelope", "per update"], rows)

    gaps = [0.75, 1.0, 1.5, 2.0, 2.5, 3.0]
    angles = [float(a) for a in range(5, 56)]
    ours = median_seconds(lambda: dof_table(gaps, angles))
    reference = median_seconds(lambda: reference_sweep(gaps, angles))
    same = np.array_equal(dof_table(gaps, angles), np.array(reference_sweep(gaps, angles), dtype=float))
    print("\nDie-off sweep, 306 chains of 20 cells (same table: %s)" % same)
    print_table(["implementation", "per sweep", "ratio"],
                [["per-cell Python loops (reference)", f"{reference * 1e3:.2f} ms", "1.0x"],
                 ["rads_model.dof_sweep (batched envelope)", f"{ours * 1e3:.2f} ms", f"{reference / ours:.1f}x"]])
    return 0


if __name__ == "__main__":
    sys.exit(main())

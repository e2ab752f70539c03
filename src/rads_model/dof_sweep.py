"""The authors' 1D die-off ("DoF") sweep, computed with this project's envelope code.

Their script takes a 20-cell chain with one fixed cell (index 10), a full
angle range of 0-80 deg, and counts a cell as a free degree of freedom when
the range of angles it can still take exceeds 20 deg.  Its per-joint
tolerance works out to ``dphi[deg] = 1.5 * gap`` (1.5 is the chain's cell
length): every one of their 306 (gap, fixed angle) rows is reproduced with it
(see tests/data/authors_dof/).  The range a cell can take is exactly the
play operator's envelope [lower, upper] with the fixed cell pinned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import LatticeGraph, PlayOperator


@dataclass(frozen=True)
class ChainSweep:
    cells: int = 20
    fixed_cell: int = 10
    cell_length: float = 1.5
    angle_max_deg: float = 80.0
    free_range_deg: float = 20.0

    def tolerance_deg(self, gap: float) -> float:
        return self.cell_length * gap


def _operator(gap: float, sweep: ChainSweep) -> PlayOperator:
    return PlayOperator(LatticeGraph(1, sweep.cells), [(0, sweep.fixed_cell)],
                        np.radians(sweep.tolerance_deg(gap)), 0.0, np.radians(sweep.angle_max_deg))


def free_cell_counts(gap: float, fixed_angles_deg, sweep: ChainSweep = ChainSweep()) -> np.ndarray:
    """For each fixed-cell angle: cells whose reachable range exceeds ``sweep.free_range_deg``."""
    operator = _operator(gap, sweep)
    angles = np.radians(np.asarray(fixed_angles_deg, dtype=float)).reshape(-1, 1)
    lower, upper = operator.envelope(angles)
    reachable_deg = np.degrees(np.minimum(upper, operator.angle_max_rad) - np.maximum(lower, operator.angle_min_rad))
    return np.count_nonzero(reachable_deg > sweep.free_range_deg + 1e-9, axis=-1)


def dof_table(gaps, fixed_angles_deg, sweep: ChainSweep = ChainSweep()) -> np.ndarray:
    """Rows (gap, fixed angle deg, free cell count) for every gap x angle, gap-major."""
    angles = np.asarray(fixed_angles_deg, dtype=float)
    blocks = [np.column_stack([np.full(angles.shape, g), angles, free_cell_counts(g, angles, sweep)])
              for g in gaps]
    return np.concatenate(blocks).astype(float)

"""The one calibrated mechanics model: its parameters, the lattice's cell angles and pitches (ROS-free).

Every bench is the same hardware: cells whose angles come from the backlash play
operator (locks and servos pinned, every other cell pushed by its neighbours past the
neighbour tolerance), one pitch law (``flat pitch + pitch_gain x cell angle``: a free
cell's pitch), joints free within one dead band and elastic beyond, one weight to
bending ratio.  What differs between benches is a bench property, never a separate
model: its cells and rows, its flat pitch (measured on its flat capture), how its ends
are held (a clamp angle, or free to rotate), the table, how high above the cells'
neutral plane its markers sit (``marker_offset_mm``: the markers' spacing grows by the
offset times the bend where the chain arches, so it sets where a capture's markers are).

A row of markers in a lattice several rows wide is the 1 x N view of the lattice: the
locks sit in the marker row and open the cells of the neighbouring rows through the
play operator (graph distance, in 2D), and the rows are tied together across the
lattice (shear), so a column's pitch along the row is the mean of its cells' pitches
over the rows.  A strand is one row: its cells' own pitches.

The parameters live in ``params/mechanics_v1.yaml`` (written by ``rads fit-mechanics``
with the command and the data it was fitted on); the row and strand predictions
(``row_model``, ``strand_model``) and the net (``surface``) read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from .profile_solver import HINGES
from .relations import neighbour_tolerance_rad
from .schema import load_yaml, save_yaml

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PARAMETERS = PROJECT_ROOT / "params" / "mechanics_v1.yaml"
#: The authors' row benches: an 8 x 11 lattice, markers and locks on one middle row.
ROW_BENCH_ROWS = 8
#: The paper's neighbour tolerance arcsin(2b/L) at b/L = 0.1, deg.
PAPER_TOLERANCE_DEG = math.degrees(neighbour_tolerance_rad(3.5, 35.0))


@dataclass(frozen=True)
class MechanicsParameters:
    """One set of constants for every bench (angles in deg, lengths in mm)."""

    pitch_gain_mm_per_deg: float  # a free cell's pitch per degree of cell angle
    dead_band_deg: float  # free bend per cell (hinges "both": shared between its centre and its joint)
    gravity_per_mm: float  # weight to bending stiffness ratio
    clamp_start_deg: float  # the row benches' low-x end leaves the table at this angle (a bench default)
    flat_pitch_mm: float = 37.0  # flat pitch of a lattice with no flat capture
    marker_offset_mm: float = 0.0  # the captures' markers above the cells' neutral plane (a bench default)
    tolerance_deg: float = PAPER_TOLERANCE_DEG  # play operator: neighbour tolerance
    net_stretch: float = 1e4  # net bar stiffness relative to bending (not calibrated: no 2D capture)
    net_shear: float = 1e-2  # net diagonals relative to the bars (not calibrated)
    net_band_stiffness: float = 1e-4  # bend stiffness inside the dead band (not calibrated)
    net_cell_stiffness: float = 100.0  # a cell's kink at its centre (not calibrated)
    hinges: Literal["centres", "joints", "both"] = "centres"  # where rows and strands bend (profile_solver.HINGES)
    centre_share: float = 0.5  # hinges "both": a cell's share of its bend at its centre (the rest at its joint)
    version: int = 1
    fitted_on: tuple[str, ...] = ()
    note: str = "-"

    def __post_init__(self):
        for name in ("pitch_gain_mm_per_deg", "dead_band_deg", "gravity_per_mm", "flat_pitch_mm", "tolerance_deg",
                     "marker_offset_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
        if self.flat_pitch_mm <= 0 or self.tolerance_deg <= 0:
            raise ValueError("flat_pitch_mm and tolerance_deg: must be > 0")
        if self.hinges not in HINGES:
            raise ValueError(f"hinges: must be one of {', '.join(HINGES)}, got {self.hinges!r}")
        if not (math.isfinite(self.centre_share) and 0 < self.centre_share < 1):
            raise ValueError(f"centre_share: must lie in (0, 1), got {self.centre_share!r}")

    def net_parameters(self, floor_mm: Optional[float] = None):
        """The lattice net's constants (``net_solver.NetParameters``) from this set."""
        from .net_solver import NetParameters

        return NetParameters(dead_band_rad=math.radians(self.dead_band_deg), stretch=self.net_stretch,
                             shear=self.net_shear, band_stiffness=self.net_band_stiffness,
                             gravity=self.net_gravity(), floor_mm=floor_mm, cell_stiffness=self.net_cell_stiffness)

    def net_gravity(self) -> float:
        """The net's weight per node (energy per mm of height): the chain's ratio times a cell's pitch."""
        return self.gravity_per_mm * self.flat_pitch_mm

    def pitch_mm(self, cell_angles_deg, flat_pitch_mm: Optional[float] = None) -> np.ndarray:
        """The pitch law: a free cell's pitch at its angle."""
        flat = self.flat_pitch_mm if flat_pitch_mm is None else flat_pitch_mm
        return flat + self.pitch_gain_mm_per_deg * np.asarray(cell_angles_deg, dtype=float)


def load_mechanics(path: str | Path = DEFAULT_PARAMETERS) -> MechanicsParameters:
    return load_yaml(MechanicsParameters, path)


def save_mechanics(parameters: MechanicsParameters, path: str | Path, header: str) -> None:
    save_yaml(parameters, path, header)


def lattice_angles_deg(locks_deg: dict[int, float], rows: int, cols: int, lock_row: int,
                       tolerance_deg: float) -> np.ndarray:
    """(rows, cols) cell angles from the play operator, from rest (0 deg), the locks pinned in ``lock_row``.

    ``locks_deg``: column (0-based) -> lock angle.  Each free cell lies within the
    tolerance times its graph distance of every lock; where two locks demand more than
    their neighbours can give (the hardware strains the joints), the cell takes the
    middle of the two bounds.
    """
    angles = np.zeros((rows, cols))
    if not locks_deg:
        return angles
    columns = np.array(list(locks_deg), dtype=int)
    pinned = np.array(list(locks_deg.values()), dtype=float)
    row, col = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    distance = np.abs(row[..., None] - lock_row) + np.abs(col[..., None] - columns)
    lower = (pinned - distance * tolerance_deg).max(axis=-1)
    upper = (pinned + distance * tolerance_deg).min(axis=-1)
    angles = np.where(lower > upper, (lower + upper) / 2, np.clip(0.0, lower, upper))
    angles[lock_row, columns] = pinned
    return np.maximum(angles, 0.0)


def column_angles_deg(locks_deg: dict[int, float], cols: int, rows: int, tolerance_deg: float) -> np.ndarray:
    """Each column's cell angle along the marker row, averaged over the lattice's rows (deg).

    The pitch law is linear, so the mean angle gives the mean of the cells' pitches: a
    column's pitch along a row tied to its neighbouring rows.  ``rows`` 1: a strand.
    """
    return lattice_angles_deg(locks_deg, rows, cols, (rows - 1) // 2, tolerance_deg).mean(axis=0)

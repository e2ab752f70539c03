"""A lattice row's height profile: the row view of the one mechanics model, and baselines.

A row of ``cells`` cells in a lattice ``rows`` rows wide; locks set the angle of
some columns of the marker row and open their neighbours through the play operator
(``mechanics.column_angles_deg``); each column's pitch is the pitch law at its mean
angle over the rows.  The shape is the chain equilibrium of ``profile_solver.solve_cells``
(bending where the parameters' ``hinges`` say) between the row's end cells, held where
the bench holds them (the measured positions of the first and last chord markers: a
boundary condition of the bench, not a fitted value), the low-x end clamped at
``clamp_start_deg`` to the table and the other end at ``clamp_end_deg``.

``RowParameters.from_mechanics`` builds the view from ``params/mechanics_v1.yaml``
and the bench's own properties (cells, rows, flat pitch, clamps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import brentq

from .captures import CaptureNameError, Profile, locks_from_capture_name
from .mechanics import PAPER_TOLERANCE_DEG, ROW_BENCH_ROWS, MechanicsParameters, column_angles_deg
from .profile_solver import ChainShape, solve_cells


@dataclass(frozen=True)
class RowParameters:
    flat_pitch_mm: float
    pitch_gain_mm_per_deg: float
    clamp_start_deg: float
    gravity_per_mm: float
    clamp_end_deg: float = 0.0
    dead_band_deg: float = 0.0
    cells: int = 11
    lock_columns: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8, 9)
    rows: int = ROW_BENCH_ROWS  # the lattice's rows (the marker row in the middle)
    tolerance_deg: float = PAPER_TOLERANCE_DEG  # the play operator's neighbour tolerance
    fitted_on: tuple[str, ...] = ()
    marker_offset_mm: float = 0.0  # the bench's markers above the cells' neutral plane
    hinges: str = "centres"  # where the row bends (profile_solver.HINGES)
    centre_share: float = 0.5  # hinges "both": a cell's share of its bend at its centre

    @classmethod
    def from_mechanics(cls, mechanics: MechanicsParameters, cells: int = 11, flat_pitch_mm: Optional[float] = None,
                       rows: int = ROW_BENCH_ROWS, clamp_start_deg: Optional[float] = None,
                       clamp_end_deg: Optional[float] = None, lock_columns: Optional[tuple[int, ...]] = None,
                       marker_offset_mm: float = 0.0) -> "RowParameters":
        """The row bench's view: the shared constants and the bench's own (None: the defaults)."""
        return cls(flat_pitch_mm=mechanics.flat_pitch_mm if flat_pitch_mm is None else flat_pitch_mm,
                   pitch_gain_mm_per_deg=mechanics.pitch_gain_mm_per_deg,
                   clamp_start_deg=mechanics.clamp_start_deg if clamp_start_deg is None else clamp_start_deg,
                   gravity_per_mm=mechanics.gravity_per_mm, clamp_end_deg=clamp_end_deg or 0.0,
                   dead_band_deg=mechanics.dead_band_deg, cells=cells,
                   lock_columns=tuple(range(1, cells - 1)) if lock_columns is None else lock_columns, rows=rows,
                   tolerance_deg=mechanics.tolerance_deg, fitted_on=mechanics.fitted_on,
                   marker_offset_mm=marker_offset_mm, hinges=mechanics.hinges,
                   centre_share=mechanics.centre_share)

    def pitches_mm(self, locks_deg: dict[int, float]) -> np.ndarray:
        """Each column's pitch along the row (locks: column, 0-based -> deg)."""
        angles = column_angles_deg(locks_deg, self.cells, self.rows, self.tolerance_deg)
        return self.flat_pitch_mm + self.pitch_gain_mm_per_deg * angles


def locks_from_name(name: str, parameters: RowParameters) -> Optional[dict[int, float]]:
    """Lock angle per column (0-based) read fully from a capture name; {} for flat; None if unknown."""
    try:
        locks = locks_from_capture_name(name, tuple(c + 1 for c in parameters.lock_columns))
    except CaptureNameError:
        return None
    return {column - 1: angle for column, angle in locks.items()}


def predict(parameters: RowParameters, locks_deg: dict[int, float], end_to_end_mm: float,
            end_height_mm: float = 0.0, previous: Optional[ChainShape] = None, **options) -> ChainShape:
    """Row shape with its first marker at (0, 0) and its last held at (end_to_end, end_height).
    ``options``: the solver's (``profile_solver.solve_chain``: ``tolerance``, ...)."""
    return solve_cells(parameters.pitches_mm(locks_deg), end_to_end_mm, end_height_mm,
                       math.radians(parameters.clamp_start_deg), math.radians(parameters.clamp_end_deg),
                       math.radians(parameters.dead_band_deg), parameters.gravity_per_mm,
                       parameters.marker_offset_mm, parameters.hinges, parameters.centre_share, previous=previous,
                       **options)


def predict_profile(parameters: RowParameters, locks_deg: dict[int, float], profile: Profile,
                    previous: Optional[ChainShape] = None) -> tuple[np.ndarray, ChainShape]:
    """Predicted heights at the profile's markers, ends held at the measured end markers."""
    start_x, start_y = profile.along_mm[0], profile.height_mm[0]
    shape = predict(parameters, locks_deg, profile.chord_mm, profile.height_mm[-1] - start_y, previous)
    return shape.heights_at(profile.along_mm - start_x) + start_y, shape


def _arc(along: np.ndarray, height: np.ndarray) -> float:
    return float(np.hypot(np.diff(along), np.diff(height)).sum())


@dataclass
class Score:
    name: str
    rms_mm: float
    max_mm: float
    arc_pct: float

    def as_dict(self) -> dict:
        return {"name": self.name, "rms_mm": round(self.rms_mm, 3), "max_mm": round(self.max_mm, 3),
                "arc_pct": round(self.arc_pct, 3)}


def score(name: str, profile: Profile, predicted_heights: np.ndarray) -> Score:
    error = predicted_heights - profile.height_mm
    arc_measured = _arc(profile.along_mm, profile.height_mm)
    arc_predicted = _arc(profile.along_mm, predicted_heights)
    return Score(name, float(np.sqrt(np.mean(error ** 2))), float(np.abs(error).max()),
                 100.0 * (arc_predicted - arc_measured) / arc_measured)


def paper_pitch_mm(angles_deg: np.ndarray, side_mm: float = 35.0) -> np.ndarray:
    """The paper's pitch law L + 10 (alpha - 1) mm, alpha = (theta + 60) / 70."""
    return side_mm + 10.0 * ((np.asarray(angles_deg, dtype=float) + 60.0) / 70.0 - 1.0)


def circular_arc(along_mm: np.ndarray, start_mm: float, end_mm: float, arc_mm: float) -> np.ndarray:
    """Heights above the chord [start, end] of a circular arc of length ``arc_mm`` (0 if it is taut)."""
    chord = end_mm - start_mm
    if arc_mm <= chord + 1e-9:
        return np.zeros_like(along_mm, dtype=float)
    # solve sin(a)/a = chord/arc for the half angle a
    half = brentq(lambda a: math.sin(a) / a - chord / arc_mm, 1e-9, math.pi - 1e-9)
    radius = arc_mm / (2 * half)
    x = along_mm - (start_mm + end_mm) / 2
    return np.sqrt(np.maximum(radius ** 2 - x ** 2, 0.0)) - radius * math.cos(half)


def paper_baseline(profile: Profile, locks_deg: dict[int, float], cells: int, side_mm: float = 35.0) -> np.ndarray:
    """The paper's relations: its pitch law over the row, a circular arc spanning the lattice end to end."""
    theta = np.zeros(cells)
    for column, angle in locks_deg.items():
        theta[column] = angle
    return circular_arc(profile.along_mm, 0.0, profile.end_to_end_mm, float(paper_pitch_mm(theta, side_mm).sum()))


def mean_baseline(profile: Profile, fitting: Sequence[Profile]) -> np.ndarray:
    """No physics: the mean of the fitting profiles, resampled at this profile's markers."""
    return np.mean([np.interp(profile.along_mm, p.along_mm, p.height_mm) for p in fitting], axis=0)


@dataclass
class Validation:
    rows: list[dict] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        """Mean RMS and worst max per predictor, over the captures not used for fitting."""
        held_out = [r for r in self.rows if not r["in_fit"]]

        def stats(key: str) -> dict:
            values = [r[key] for r in held_out if r.get(key) is not None]
            if not values:
                return {}
            return {"mean_rms_mm": round(float(np.mean([v["rms_mm"] for v in values])), 3),
                    "worst_max_mm": round(float(np.max([v["max_mm"] for v in values])), 3)}
        return {"held_out": len(held_out), "fitted": len(self.rows) - len(held_out), "model": stats("model"),
                "paper_baseline": stats("paper"), "mean_baseline": stats("mean"), "skipped": self.skipped}


def validate(profiles: dict[str, Profile], parameters: RowParameters,
             fitting: Sequence[Profile] = (), locks_by_name: Optional[dict[str, dict[int, float]]] = None,
             side_mm: float = 35.0) -> Validation:
    """Score every profile with known locks: the model and both baselines (the mean needs ``fitting``).

    ``locks_by_name``: lock angle per column (0-based) per capture; by default read from the names.
    ``side_mm``: the cell side in the paper's pitch law.
    """
    report = Validation()
    for name, profile in profiles.items():
        locks = (locks_by_name[name] if locks_by_name is not None and name in locks_by_name
                 else locks_from_name(name, parameters))
        if locks is None:
            report.skipped.append(name)
            continue
        heights, _shape = predict_profile(parameters, locks, profile)
        row = {"name": name, "in_fit": name in parameters.fitted_on,
               "model": score(name, profile, heights).as_dict(),
               "paper": score(name, profile, paper_baseline(profile, locks, parameters.cells, side_mm)).as_dict(),
               "mean": score(name, profile, mean_baseline(profile, fitting)).as_dict() if fitting else None}
        report.rows.append(row)
    return report

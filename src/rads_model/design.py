"""Inverse design of a locked row: choose lock angles so the predicted row conforms to a target.

Targets are NACA ``.dat`` files (Selig order: trailing edge over the upper
surface to the leading edge and back; the upper surface is used, leading edge
at the clamped low-x end) scaled to the row's end-to-end length, or any
two-column polyline in mm.  The search runs through the forward solver
(``row_model.predict``, warm-started): a continuous least-squares fit of the
lock angles, rounded to the available lock crowns, then polished by
coordinate descent over neighbouring crowns, so the result is quantized to
the lock set.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from .profile_solver import ChainShape, SolverError
from .row_model import RowParameters, predict

#: The lock crowns of the authors' benches (deg).
LOCK_CROWNS_DEG = (22.0, 25.0, 30.0, 35.0, 38.0, 40.0, 42.0, 45.0, 48.0)


#: Relative step tolerance and Jacobian budget of the continuous stage.
CONTINUOUS_XTOL = 3e-3
CONTINUOUS_EVALUATIONS = 10


class TargetError(ValueError):
    """A target profile file that cannot be used."""


def read_target(path: str | Path, chord_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(along mm, height mm) of the target, from the leading edge (x = 0) to the trailing edge."""
    path = Path(path)
    rows = []
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise TargetError(f"{path}: cannot read: {error.strerror or error}") from None
    for number, line in enumerate(lines, start=1):
        parts = line.replace(",", " ").split()
        if len(parts) != 2:
            continue  # the name line of a .dat file, blank lines
        try:
            rows.append((float(parts[0]), float(parts[1])))
        except ValueError:
            if rows:
                raise TargetError(f"{path}: line {number}: not a pair of numbers: {line!r}") from None
    if len(rows) < 3:
        raise TargetError(f"{path}: fewer than 3 points")
    points = np.array(rows)
    if points[:, 0].max() <= 1.0 + 1e-9:  # a unit-chord airfoil: keep the upper surface, scale to the row
        leading = int(np.argmin(points[:, 0]))
        upper = points[:leading + 1][::-1]
        along, height = upper[:, 0] * chord_mm, upper[:, 1] * chord_mm
    else:
        order = np.argsort(points[:, 0])
        along, height = points[order, 0] - points[order[0], 0], points[order, 1]
    keep = np.concatenate([[True], np.diff(along) > 0])
    return along[keep], height[keep]


@dataclass
class Design:
    locks_deg: dict[int, float]
    shape: ChainShape
    rms_mm: float
    max_mm: float
    solves: int


def design_locks(parameters: RowParameters, target_along: np.ndarray, target_height: np.ndarray,
                 end_to_end_mm: float, crowns: Sequence[float] = LOCK_CROWNS_DEG, passes: int = 3,
                 progress: Callable[[], None] | None = None) -> Design:
    """Lock angle per lock column (from ``crowns``) minimizing the height RMS at the cell centres.

    First a continuous least-squares fit of the lock angles within the crowns' range
    (finite-difference Jacobian of warm-started forward solves), then each angle rounded to
    the nearest crown, then coordinate descent over the neighbouring crowns (``passes``
    sweeps at most).  ``progress()`` after each forward solve.
    """
    crowns = sorted(float(c) for c in crowns)
    if not crowns:
        raise ValueError("crowns: at least one lock angle is needed")
    columns = list(parameters.lock_columns)
    solves = 0
    warm: list[ChainShape | None] = [None]

    def solve(angles) -> tuple[float, ChainShape]:
        nonlocal solves
        solves += 1
        shape = predict(parameters, dict(zip(columns, angles)), end_to_end_mm, previous=warm[0])
        warm[0] = shape
        if progress is not None:
            progress()
        return shape

    def residual(angles) -> np.ndarray:
        shape = solve(angles)
        return shape.y_mm - np.interp(shape.x_mm, target_along, target_height)

    middle = np.full(len(columns), crowns[len(crowns) // 2])
    if len(crowns) > 1:
        # the crowns are degrees apart, so a tenth of a degree is precise enough before rounding
        fitted = least_squares(residual, middle, bounds=(crowns[0], crowns[-1]), diff_step=1e-3, xtol=CONTINUOUS_XTOL,
                               ftol=1e-3, max_nfev=CONTINUOUS_EVALUATIONS)
        start = fitted.x
    else:
        start = middle
    locks = [min(crowns, key=lambda c: abs(c - a)) for a in start]
    best_rms = float(np.sqrt(np.mean(residual(locks) ** 2)))
    best_shape = warm[0]
    for _ in range(passes):
        improved = False
        for i in range(len(columns)):
            k = crowns.index(locks[i])
            for neighbour in (k - 1, k + 1):
                if not 0 <= neighbour < len(crowns):
                    continue
                candidate = locks[:i] + [crowns[neighbour]] + locks[i + 1:]
                warm[0] = best_shape
                try:
                    rms = float(np.sqrt(np.mean(residual(candidate) ** 2)))
                except SolverError:
                    continue
                if rms < best_rms - 1e-9:
                    best_rms, best_shape, locks, improved = rms, warm[0], candidate, True
                    k = neighbour
        if not improved:
            break
    error = best_shape.y_mm - np.interp(best_shape.x_mm, target_along, target_height)
    return Design(dict(zip(columns, locks)), best_shape, best_rms, float(np.abs(error).max()), solves)

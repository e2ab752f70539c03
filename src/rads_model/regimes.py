"""What a ball did under a wave: motion figures and a regime, from its trajectory alone (pure functions).

Regimes (the paper's observations, plus leaving):

- ``leaves``: the ball crossed the frame's edge;
- ``static``: over the second half of the run it stayed within ``static_mm`` of one point (the
  equilibrium, reported);
- ``follows``: it drifted along the wave's travel direction by at least ``drift_mm`` and more than
  its oscillation amplitude;
- ``rolls_back``: the same against the wave's direction;
- ``back_and_forth``: it kept moving without such a drift.

The wave's direction comes from the rows' positions and firing lags (``wave_direction``); a wave
without one (standing, or no consistent lag) has neither ``follows`` nor ``rolls_back``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

REGIMES = ("follows", "back_and_forth", "static", "rolls_back", "leaves")
REGIME_LABELS = {"follows": "follows the wave", "back_and_forth": "back and forth",
                 "static": "static at an equilibrium", "rolls_back": "rolls back against the wave",
                 "leaves": "leaves the surface"}


#: A setting's regime is robust when at least this fraction of its ensemble's runs (starts around
#: the nominal one, and half the step) agrees with it.
ROBUST_AGREEMENT = 0.8


class RegimeError(ValueError):
    """A trajectory or threshold the classifier cannot use; the message says what is wrong."""


@dataclass(frozen=True)
class Thresholds:
    """Distances in metres: at rest below ``static``; a drift counts from ``drift`` on."""

    static: float = 0.003
    drift: float = 0.03

    def __post_init__(self):
        if not (math.isfinite(self.static) and self.static > 0 and math.isfinite(self.drift) and self.drift > 0):
            raise RegimeError(f"thresholds must be > 0, got static {self.static}, drift {self.drift}")


@dataclass(frozen=True)
class Motion:
    """Figures of one ball's run (metres, seconds)."""

    regime: str
    mean_velocity: tuple[float, float]  # net displacement / duration
    displacement: tuple[float, float]  # end - start
    along_wave: float  # displacement along the wave's direction (0 without one)
    amplitude: float  # half the extent of the motion about its net drift, along its main axis
    where: tuple[float, float]  # mean position over the second half (the equilibrium when static)
    left_at: float  # time the ball left the surface (nan if it did not)


def wave_direction(row_positions: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Unit vector (2,) the wave travels along, or zeros when it has no direction.

    ``row_positions`` (rows, 2): each row's centroid; ``lags`` (rows,): each row's firing lag as a
    fraction of the period.  Rows are taken in order along the line through their centroids; the
    lag step between neighbours, wrapped into (-1/2, 1/2], must have one sign: positive travels
    from the first row towards the last.
    """
    positions = np.asarray(row_positions, dtype=float)
    lags = np.asarray(lags, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 2 or len(lags) != len(positions):
        raise RegimeError(f"need (rows, 2) positions and one lag per row, got {positions.shape} and {lags.shape}")
    if len(positions) < 2:
        return np.zeros(2)
    centred = positions - positions.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ axis
    order = np.argsort(along)
    steps = np.diff(lags[order])
    steps = steps - np.ceil(steps - 0.5)  # into (-1/2, 1/2]
    if np.all(steps > 1e-9) and np.all(steps < 0.5 - 1e-9):
        return axis
    if np.all(steps < -1e-9) and np.all(steps > -0.5 + 1e-9):
        return -axis
    return np.zeros(2)


def classify(t: np.ndarray, xy: np.ndarray, direction: np.ndarray, left_at: float = math.nan,
             thresholds: Thresholds = Thresholds()) -> Motion:
    """The regime and figures of a trajectory: times t (n,), centre positions xy (n, 2) in metres,
    the wave's direction (unit or zero), the time it left the surface (nan: it did not)."""
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float)
    direction = np.asarray(direction, dtype=float)
    if t.ndim != 1 or len(t) < 2 or xy.shape != (len(t), 2):
        raise RegimeError(f"need n >= 2 times and (n, 2) positions, got {t.shape} and {xy.shape}")
    if not (np.isfinite(t).all() and np.isfinite(xy).all()):
        raise RegimeError("trajectory contains NaN or inf")
    if not (np.diff(t) > 0).all():
        raise RegimeError("times must increase")
    duration = t[-1] - t[0]
    displacement = xy[-1] - xy[0]
    along = float(displacement @ direction)
    late = t >= t[0] + duration / 2
    where = xy[late].mean(axis=0)
    spread = float(np.hypot(*(xy[late] - where).T).max())
    amplitude = _amplitude(t, xy)
    if math.isfinite(left_at):
        regime = "leaves"
    elif spread < thresholds.static:
        regime = "static"
    elif abs(along) >= thresholds.drift and abs(along) > amplitude:
        regime = "follows" if along > 0 else "rolls_back"
    else:
        regime = "back_and_forth"
    return Motion(regime, tuple(displacement / duration), tuple(displacement), along, amplitude, tuple(where),
                  float(left_at))


def _amplitude(t: np.ndarray, xy: np.ndarray) -> float:
    """Half the extent, along the main axis, of the positions about the straight line from the first
    to the last (the net drift)."""
    fraction = ((t - t[0]) / (t[-1] - t[0]))[:, None]
    residual = xy - (xy[0] + fraction * (xy[-1] - xy[0]))
    if not np.any(residual):
        return 0.0
    axis = np.linalg.svd(residual - residual.mean(axis=0), full_matrices=False)[2][0]
    along = residual @ axis
    return float((along.max() - along.min()) / 2)

"""The paper's closed-form relations for RADs cells, with units in the names.

Angles are radians unless a name ends in ``_deg``; lengths are in any one
consistent unit (the ratio is what matters) unless a name says ``_m``.
Every function accepts scalars or numpy arrays and raises ``ValueError`` on
NaN/inf or out-of-domain input instead of returning NaN.
"""

from __future__ import annotations

import math

import numpy as np

#: The paper's angle law, theta[deg] = 70 alpha - 60 (alpha: dilation factor).
PAPER_ANGLE_SLOPE_DEG = 70.0
PAPER_ANGLE_OFFSET_DEG = -60.0


def _finite(name: str, value) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return array


def _positive(name: str, value) -> np.ndarray:
    array = _finite(name, value)
    if np.any(array <= 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return array


def _non_negative(name: str, value) -> np.ndarray:
    array = _finite(name, value)
    if np.any(array < 0):
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return array


def _result(array: np.ndarray):
    return float(array) if array.ndim == 0 else array


def theta_deg_from_alpha(alpha, slope_deg: float = PAPER_ANGLE_SLOPE_DEG,
                         offset_deg: float = PAPER_ANGLE_OFFSET_DEG):
    """Cell rotation angle theta in degrees for dilation factor ``alpha`` (dimensionless)."""
    return _result(slope_deg * _finite("alpha", alpha) + offset_deg)


def alpha_from_theta_deg(theta_deg, slope_deg: float = PAPER_ANGLE_SLOPE_DEG,
                         offset_deg: float = PAPER_ANGLE_OFFSET_DEG):
    """Dilation factor alpha for a cell angle in degrees (inverse of the angle law)."""
    if slope_deg == 0 or not math.isfinite(slope_deg):
        raise ValueError(f"angle-law slope must be finite and non-zero, got {slope_deg!r}")
    return _result((_finite("theta_deg", theta_deg) - offset_deg) / slope_deg)


def normalized_backlash(backlash, side_length):
    """b/L: joint backlash over cell side length (same length unit for both)."""
    return _result(_non_negative("backlash", backlash) / _positive("side_length", side_length))


def neighbour_tolerance_rad(backlash, side_length):
    """dphi = arcsin(2b/L) in radians: how far two neighbours' angles may differ.

    Where 2b/L >= 1 the joint can no longer transmit rotation (cells
    decouple) and the tolerance is ``inf``.
    """
    ratio = 2.0 * np.asarray(normalized_backlash(backlash, side_length))
    tolerance = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.inf)
    return _result(tolerance)


def die_off_cells(angle_range_rad, tolerance_rad):
    """Die-off distance floor(range / dphi) in cells, both angles in radians.

    The number of cells over which one actuated cell can still move its
    neighbours.  ``inf`` for rigid coupling (dphi = 0), 0 for decoupled cells
    (dphi = inf).  (The authors' script divides a range in degrees by dphi in
    radians and so reports 297 cells for b/L = 0.1 where this gives 5.)
    """
    angle_range = _non_negative("angle_range_rad", angle_range_rad)
    tolerance = np.asarray(tolerance_rad, dtype=float)
    if np.any(np.isnan(tolerance)) or np.any(tolerance < 0):
        raise ValueError(f"tolerance_rad must be >= 0 and not NaN, got {tolerance_rad!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        cells = np.floor(angle_range / tolerance)
    cells = np.where(tolerance == 0, np.inf, np.where(np.isinf(tolerance), 0.0, cells))
    return _result(cells)


def bend_limit_rad(backlash, thickness):
    """phi = arctan(b/t): the free bending angle between neighbouring cells, radians."""
    return _result(np.arctan(_non_negative("backlash", backlash) / _positive("thickness", thickness)))


def max_curvature_per_m(backlash_m, thickness_m, side_length_m):
    """Maximum curvature sin(arctan(b/t)) / L in 1/m (all lengths in metres)."""
    phi = np.asarray(bend_limit_rad(backlash_m, thickness_m))
    return _result(np.sin(phi) / _positive("side_length_m", side_length_m))


def dead_zone_coupling(x, backlash):
    """The paper's ReLU coupling f(x) = max(0, x - b) + min(x + b, 0).

    Zero inside the dead band |x| <= b, linear with slope 1 outside it.
    """
    x_array = _finite("x", x)
    b = _non_negative("backlash", backlash)
    return _result(np.maximum(0.0, x_array - b) + np.minimum(x_array + b, 0.0))

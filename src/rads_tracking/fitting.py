"""Least-squares fits of a ball's outline: a circle in pixels, a cone of viewing rays in 3D.

A sphere seen through a pinhole projects to an ellipse whose centre is *not* the image of
the sphere's centre (off axis, the two differ by up to about half a pixel on this bench);
the rays through its outline form a circular cone whose axis passes exactly through the
sphere's centre.  ``fit_cone`` finds that axis from the outline's unit rays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class FitError(ValueError):
    """Too few or degenerate points for a fit."""


@dataclass(frozen=True)
class CircleFit:
    centre_px: np.ndarray   # (2,)
    radius_px: float
    rms_px: float           # rms geometric residual
    used: np.ndarray        # boolean mask of the points kept (inside outliers dropped)


def _kasa(points: np.ndarray) -> tuple[np.ndarray, float]:
    x, y = points[:, 0], points[:, 1]
    design = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    solution, *_ = np.linalg.lstsq(design, x * x + y * y, rcond=None)
    centre = solution[:2]
    radius_sq = solution[2] + centre @ centre
    if not np.isfinite(radius_sq) or radius_sq <= 0:
        raise FitError("degenerate circle (collinear points)")
    return centre, float(np.sqrt(radius_sq))


def _geometric(points: np.ndarray, centre: np.ndarray, radius: float, iterations: int = 4):
    """Gauss-Newton on the geometric distances |p - c| - r (unbiased on partial arcs)."""
    for _ in range(iterations):
        offset = points - centre
        distance = np.linalg.norm(offset, axis=1)
        distance[distance == 0] = 1e-12
        jacobian = np.column_stack([-offset / distance[:, None], -np.ones(len(points))])
        step, *_ = np.linalg.lstsq(jacobian, -(distance - radius), rcond=None)
        centre, radius = centre + step[:2], radius + step[2]
        if np.abs(step).max() < 1e-4:
            break
    return centre, float(radius)


def fit_circle(points_px: np.ndarray, inside_tolerance_px: float = 1.5) -> CircleFit:
    """Circle through (N, 2) outline points; points well inside the first fit (dents) are dropped, then refit."""
    points = np.asarray(points_px, dtype=float).reshape(-1, 2)
    if len(points) < 5:
        raise FitError(f"a circle fit needs at least 5 points, got {len(points)}")
    centre, radius = _geometric(points, *_kasa(points))
    used = np.linalg.norm(points - centre, axis=1) - radius > -inside_tolerance_px
    if used.sum() >= 5 and not used.all():
        centre, radius = _geometric(points[used], centre, radius)
    residual = np.linalg.norm(points[used] - centre, axis=1) - radius
    return CircleFit(centre, radius, float(np.sqrt(np.mean(residual ** 2))), used)


def roundness(points_px: np.ndarray, fit: CircleFit) -> tuple[float, float]:
    """(elongation, shape residual) of an outline about its circle, px.

    The radial residuals are fitted with the second harmonic (an elongated outline: a ball seen
    off axis or smeared by motion); ``elongation`` is that harmonic's amplitude, and the shape
    residual the rms of what is left (corners of a square or a hexagon, which a ball never has).
    """
    offset = np.asarray(points_px, dtype=float)[fit.used] - fit.centre_px
    angle = np.arctan2(offset[:, 1], offset[:, 0])
    residual = np.linalg.norm(offset, axis=1) - fit.radius_px
    design = np.column_stack([np.ones_like(angle), np.cos(2 * angle), np.sin(2 * angle)])
    coefficients, *_ = np.linalg.lstsq(design, residual, rcond=None)
    left = residual - design @ coefficients
    return float(np.hypot(coefficients[1], coefficients[2])), float(np.sqrt(np.mean(left ** 2)))


def fit_cone(rays: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis (unit) and half-angle [rad] of the circular cone through (N, 3) unit rays from its apex.

    Every outline ray makes the same angle with the axis: r_i . d = 1 for d = axis / cos(half angle),
    solved by least squares, then polished by Gauss-Newton on the angular residuals.
    """
    rays = np.asarray(rays, dtype=float).reshape(-1, 3)
    if len(rays) < 5:
        raise FitError(f"a cone fit needs at least 5 rays, got {len(rays)}")
    d, *_ = np.linalg.lstsq(rays, np.ones(len(rays)), rcond=None)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm < 1.0:
        raise FitError("degenerate cone (rays do not outline a ball)")
    axis, cos_half = d / norm, 1.0 / norm
    # Gauss-Newton on r_i . axis - cos_half with axis kept unit (two tangent directions)
    for _ in range(3):
        helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(axis, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        residual = rays @ axis - cos_half
        jacobian = np.column_stack([rays @ e1, rays @ e2, -np.ones(len(rays))])
        step, *_ = np.linalg.lstsq(jacobian, -residual, rcond=None)
        axis = axis + step[0] * e1 + step[1] * e2
        axis /= np.linalg.norm(axis)
        cos_half += step[2]
        if np.abs(step).max() < 1e-10:
            break
    return axis, float(np.arccos(np.clip(cos_half, -1.0, 1.0)))

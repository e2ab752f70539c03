"""Skin height under a point of the lattice, from the cell-centre positions of a surface.

The ball's centre sits ``radius`` above the skin straight under it (the convention the
renderer and the tracker share); the skin between cell centres is interpolated
linearly (a Delaunay triangulation of the centres), nearest centre outside.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator


class SurfaceHeights:
    """Height [m] of the skin at lattice-frame points from (rows, cols, 3) cell centres [m]; flat if none."""

    def __init__(self, cell_centres_m: np.ndarray | None = None, flat_height_m: float = 0.0):
        self.flat_height_m = float(flat_height_m)
        self._linear = self._nearest = None
        if cell_centres_m is not None:
            centres = np.asarray(cell_centres_m, dtype=float).reshape(-1, 3)
            if not np.all(np.isfinite(centres)):
                raise ValueError("surface cell centres must be finite")
            if np.ptp(centres[:, 2]) == 0.0:
                self.flat_height_m = float(centres[0, 2])
            elif len(centres) >= 3 and np.linalg.matrix_rank(centres[:, :2] - centres[0, :2]) == 2:
                self._linear = LinearNDInterpolator(centres[:, :2], centres[:, 2])
                self._nearest = NearestNDInterpolator(centres[:, :2], centres[:, 2])
            else:  # a single row or column of cells: nearest centre
                self._nearest = NearestNDInterpolator(centres[:, :2], centres[:, 2])

    @property
    def is_flat(self) -> bool:
        return self._nearest is None

    def height_m(self, xy_m) -> np.ndarray:
        """Skin height at (..., 2) points, metres."""
        xy = np.asarray(xy_m, dtype=float)
        if self.is_flat:
            return np.full(xy.shape[:-1], self.flat_height_m)
        points = xy.reshape(-1, 2)
        heights = self._linear(points) if self._linear is not None else np.full(len(points), np.nan)
        outside = np.isnan(heights)
        if outside.any():
            heights[outside] = self._nearest(points[outside])
        return heights.reshape(xy.shape[:-1])

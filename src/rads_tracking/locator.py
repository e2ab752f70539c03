"""From a detected outline to the ball's centre in the lattice frame, parallax corrected.

The ball's centre is ``radius`` above the skin under it, so its image is displaced from the
image of the skin point under it (outward from the camera's nadir, by radius x horizontal
distance / camera height: up to about 15 mm at the corners of the 11x15 bench).  The viewing
ray of the centre is intersected with the plane z = skin height + radius instead of the skin.

- ``pnp`` calibrations: the viewing ray of the centre is the axis of the cone of outline rays
  (distortion removed), exact under perspective.
- ``homography`` calibrations: the fitted circle's centre is mapped onto the plane z = 0 by the
  image homography, then moved along the ray from the (approximate) camera centre to the
  plane of the ball's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .calibration import Calibration
from .detector import Detection
from .fitting import FitError, fit_cone
from .surface_heights import SurfaceHeights

HEIGHT_ITERATIONS = 4


class LocationError(ValueError):
    """An outline whose viewing ray does not reach the lattice plane from above."""


@dataclass(frozen=True)
class BallFix:
    """The ball located in the lattice frame from one detection."""

    position_m: np.ndarray      # (3,) ball centre
    plane_point_m: np.ndarray   # (3,) where the same viewing ray meets the skin: the uncorrected estimate
    radius_px: float
    centre_px: np.ndarray

    @property
    def parallax_m(self) -> float:
        """Horizontal size of the parallax correction."""
        return float(np.linalg.norm(self.position_m[:2] - self.plane_point_m[:2]))


class BallLocator:
    def __init__(self, calibration: Calibration, ball_radius_m: float, surface: SurfaceHeights | None = None):
        if ball_radius_m <= 0:
            raise ValueError(f"ball radius must be > 0, got {ball_radius_m}")
        self.calibration = calibration
        self.ball_radius_m = ball_radius_m
        self.surface = surface if surface is not None else SurfaceHeights()

    def set_surface(self, surface: SurfaceHeights) -> None:
        self.surface = surface

    def _ray_at_height(self, origin: np.ndarray, direction: np.ndarray, offset_m: float) -> np.ndarray:
        """Point of the ray where its height is the skin height under it + ``offset_m``."""
        if direction[2] >= -1e-9:
            raise LocationError("the viewing ray does not go down to the lattice")
        skin = self.surface.flat_height_m
        point = origin
        for _ in range(1 if self.surface.is_flat else HEIGHT_ITERATIONS):
            t = (skin + offset_m - origin[2]) / direction[2]
            if t <= 0:
                raise LocationError("the lattice plane is behind the camera")
            point = origin + t * direction
            if not self.surface.is_flat:
                skin = float(self.surface.height_m(point[:2]))
        return point

    def locate(self, detection: Detection) -> BallFix:
        centre = self.calibration.camera.centre_m
        if self.calibration.method == "pnp":
            try:
                axis, _ = fit_cone(self.calibration.camera.rays_world(detection.outline_px))
            except FitError as error:
                raise LocationError(str(error)) from None
        else:
            on_plane = self.calibration.plane_points_m(detection.centre_px)[0]
            axis = np.array([on_plane[0], on_plane[1], 0.0]) - centre
            axis /= np.linalg.norm(axis)
        position = self._ray_at_height(centre, axis, self.ball_radius_m)
        plane_point = self._ray_at_height(centre, axis, 0.0)
        return BallFix(position, plane_point, detection.radius_px, detection.centre_px)

    def parallax_m(self, xy_m) -> np.ndarray:
        """Size of the parallax correction for a ball at lattice points (..., 2) on a flat skin, metres.

        Similar triangles: the ray through the centre, at height R, meets the skin R / (H - R) of the
        centre's horizontal distance from the camera's nadir farther out (H: camera height).
        """
        camera = self.calibration.camera.centre_m
        xy = np.asarray(xy_m, dtype=float)
        skin = self.surface.height_m(xy)
        return np.linalg.norm(xy - camera[:2], axis=-1) * self.ball_radius_m / (camera[2] - skin - self.ball_radius_m)

    def expected_radius_px(self, centre_px: np.ndarray) -> float:
        """Apparent radius of the ball whose outline is centred at ``centre_px`` (flat skin assumed)."""
        camera = self.calibration.camera
        ray = camera.rays_world(np.asarray(centre_px, dtype=float)[None])[0]
        try:
            position = self._ray_at_height(camera.centre_m, ray, self.ball_radius_m)
        except LocationError:
            return camera.focal_px * 0.05  # looking at the horizon: something small; the gate will refuse it
        distance = float(np.linalg.norm(position - camera.centre_m))
        half_angle = math.asin(min(self.ball_radius_m / distance, 0.99))
        cos_off_axis = float(ray @ camera.optical_axis)
        # the outline is an ellipse stretched by 1/cos off axis; a circle fit sees about its mean radius
        return camera.focal_px * math.tan(half_angle) / cos_off_axis ** 1.5

"""The tracker: detector + locator (calibration, parallax) + Kalman filter, one call per frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from rads_model.scene import Scene

from .calibration import Calibration
from .detector import BallDetector, Detection, DetectorConfig
from .kalman import BallFilter, FilterConfig, FilterOutput
from .locator import BallFix, BallLocator, LocationError
from .surface_heights import SurfaceHeights


class FrameSizeError(ValueError):
    """A frame whose size is not the calibrated camera's."""


@dataclass(frozen=True)
class FrameResult:
    detection: Optional[Detection]   # the ball's outline in this frame
    fix: Optional[BallFix]           # that ball in the lattice frame (the measurement)
    track: Optional[FilterOutput]    # the filtered track (None when no time was given)

    @property
    def found(self) -> bool:
        return self.fix is not None


class BallTracker:
    """Tracks the scene's ball in frames of the calibrated camera."""

    def __init__(self, scene: Scene, calibration: Calibration, detector_config: DetectorConfig | None = None,
                 filter_config: FilterConfig = FilterConfig(), surface: SurfaceHeights | None = None):
        if scene.ball is None:
            raise ValueError(f"scene {scene.name!r} has no ball section: nothing to track")
        self.scene, self.calibration = scene, calibration
        self.locator = BallLocator(calibration, scene.ball.radius_m, surface)
        config = detector_config if detector_config is not None else DetectorConfig(color_hsv=scene.ball.color_hsv)
        self.detector = BallDetector(config, self.locator.expected_radius_px)
        self.filter = BallFilter(filter_config)
        self.frames = 0
        self.found = 0

    def set_surface(self, surface: SurfaceHeights) -> None:
        self.locator.set_surface(surface)

    def check_size(self, image: np.ndarray) -> None:
        """Raise ``FrameSizeError`` unless ``image`` has the calibrated camera's size."""
        camera = self.calibration.camera
        if image.ndim < 2 or (image.shape[1], image.shape[0]) != (camera.width_px, camera.height_px):
            size = f"{image.shape[1]}x{image.shape[0]}" if image.ndim >= 2 else f"shape {image.shape}"
            raise FrameSizeError(f"frame is {size} px, the calibration is for {camera.width_px}x{camera.height_px}")

    def _prior_px(self) -> np.ndarray | None:
        if self.filter.state == "lost":
            return None
        xy = self.filter.mean[:2]
        z = float(self.locator.surface.height_m(xy)) + self.locator.ball_radius_m
        return self.calibration.camera.project(np.array([[xy[0], xy[1], z]]))[0]

    def locate(self, image: np.ndarray) -> tuple[Optional[Detection], Optional[BallFix]]:
        """Detect and locate the ball in one frame, without the filter."""
        self.check_size(image)
        detection = self.detector.detect(image, self._prior_px())
        if detection is None:
            return None, None
        try:
            return detection, self.locator.locate(detection)
        except LocationError:
            return detection, None

    def process(self, image: np.ndarray, time_s: float | None = None) -> FrameResult:
        """One frame; with ``time_s`` [s] the filter advances too."""
        detection, fix = self.locate(image)
        self.frames += 1
        self.found += fix is not None
        track = None
        if time_s is not None:
            track = self.filter.step(time_s, None if fix is None else fix.position_m[:2])
        return FrameResult(detection, fix, track)

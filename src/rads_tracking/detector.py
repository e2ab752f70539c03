"""Ball detector: the foam ball's outline in one image, or no ball (it never guesses).

Segmentation: the ball's HSV colour range (OpenCV ranges, h 0-179; a range whose low hue
exceeds its high hue wraps through red), or, for a ball of unknown colour, a background
model (``cv2.createBackgroundSubtractorMOG2``: whatever differs from the learnt empty bench).
Then an opening (specks) and a closing (highlights, noise holes), external contours, and
for each contour a circle fitted to its outline points that do not touch the image border
(so a ball cut by the frame edge is fitted on its visible arc), dents dropped (points well
inside the first fit).  A candidate is a ball only if its fit is round (small residual for
its size, and no corners: little left once an elongation is allowed for), its outline encloses
a plausible part of the circle, and its radius matches the expected radius at that place in
the image (from the calibration and the ball's radius).  With a colour range the outline is
followed past the range's low saturation and value down to weaker thresholds around each blob
(hysteresis), which puts it nearer the half-coverage edge on the dark and the bright side alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import cv2
import numpy as np

from rads_model.scene import HsvRange

from .fitting import FitError, fit_circle, roundness


@dataclass(frozen=True)
class DetectorConfig:
    color_hsv: Optional[HsvRange] = None      # None: background model
    radius_tolerance: float = 0.35            # accept radius within expected * (1 -/+ tolerance) ...
    blur_allowance_px: float = 12.0           # ... plus this much larger (a motion smear widens the fit)
    min_radius_px: float = 4.0
    max_rms_fraction: float = 0.06            # circle fit rms residual / radius
    max_shape_fraction: float = 0.03          # rms residual beyond an elongation / radius (square: 0.07) ...
    min_shape_tolerance_px: float = 0.6       # ... or this (pixel steps of a small ball)
    min_circle_fraction: float = 0.3          # contour area / fitted circle area (a ball mostly out of view fails)
    min_circularity: float = 0.6              # 4 pi area / perimeter^2 of a contour clear of the border
    opening_px: int = 3
    closing_px: int = 5
    edge_saturation_fraction: float = 0.4     # the outline follows the ball's pixels down to this share of
    edge_value_fraction: float = 0.6          # the range's low s and v (hysteresis: less bias at soft edges)
    background_history: int = 300
    background_threshold: float = 25.0        # MOG2 variance threshold

    def __post_init__(self):
        if not (0 < self.radius_tolerance < 1 and self.min_radius_px > 0 and self.max_rms_fraction > 0
                and 0 < self.min_circle_fraction <= 1 and 0 <= self.min_circularity < 1):
            raise ValueError(f"detector config out of range: {self}")


@dataclass(frozen=True)
class Detection:
    """One ball in the image: its fitted circle and the outline points used (px)."""

    centre_px: np.ndarray
    radius_px: float
    outline_px: np.ndarray     # (N, 2) points of the visible outline, clear of the image border
    clipped: bool              # the ball touches the image border
    rms_px: float
    area_px: float


def _kernel(size: int):
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if size > 1 else None


class BallDetector:
    """Finds the ball; ``expected_radius_px(centre_px) -> px`` (from the calibration) gates the size."""

    def __init__(self, config: DetectorConfig,
                 expected_radius_px: Callable[[np.ndarray], float] | None = None):
        self.config = config
        self.expected_radius_px = expected_radius_px
        self._open, self._close = _kernel(config.opening_px), _kernel(config.closing_px)
        self._background = None
        if config.color_hsv is None:
            self._background = cv2.createBackgroundSubtractorMOG2(
                history=config.background_history, varThreshold=config.background_threshold, detectShadows=True)
        else:
            low, high = config.color_hsv.low, config.color_hsv.high
            if config.color_hsv.wraps_hue:  # [low h, 179] and [0, high h]
                self._ranges = [((low[0], low[1], low[2]), (179, high[1], high[2])),
                                ((0, low[1], low[2]), (high[0], high[1], high[2]))]
            else:
                self._ranges = [(tuple(low), tuple(high))]
            self._ranges = [(np.array(a, np.uint8), np.array(b, np.uint8)) for a, b in self._ranges]
            weak = np.array([1.0, config.edge_saturation_fraction, config.edge_value_fraction])
            self._edge_ranges = [(np.floor(a * weak).astype(np.uint8), b) for a, b in self._ranges]
        self.rejected = 0   # candidates seen and refused (not round, wrong size, ...)

    @property
    def uses_background_model(self) -> bool:
        return self._background is not None

    def learn_background(self, image: np.ndarray) -> None:
        """Feed a frame of the bench (without the ball, or with the ball moving) to the background model."""
        if self._background is None:
            raise ValueError("this detector segments by colour; it has no background model")
        self._background.apply(image)

    @staticmethod
    def _in_ranges(hsv: np.ndarray, ranges) -> np.ndarray:
        mask = cv2.inRange(hsv, *ranges[0])
        for low, high in ranges[1:]:
            mask |= cv2.inRange(hsv, low, high)
        return mask

    def mask(self, image: np.ndarray, hsv: np.ndarray | None = None) -> np.ndarray:
        """Binary (0/255) ball-candidate mask before morphology."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected a BGR uint8 image, got shape {image.shape} dtype {image.dtype}")
        if self._background is not None:
            foreground = self._background.apply(image)
            return cv2.threshold(foreground, 200, 255, cv2.THRESH_BINARY)[1]  # shadows (127) are not the ball
        if hsv is None:
            hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        return self._in_ranges(hsv, self._ranges)

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        return mask

    def _soft_outline(self, hsv: np.ndarray, contour: np.ndarray, area: float) -> tuple[np.ndarray, float]:
        """The blob's outline followed down to the weaker edge thresholds, near the blob only."""
        x, y, w, h = cv2.boundingRect(contour)
        margin = int(0.3 * math.sqrt(area / math.pi)) + 3
        x0, y0 = max(x - margin, 0), max(y - margin, 0)
        x1, y1 = min(x + w + margin, hsv.shape[1]), min(y + h + margin, hsv.shape[0])
        weak = self._clean(self._in_ranges(hsv[y0:y1, x0:x1], self._edge_ranges))
        outlines, _ = cv2.findContours(weak, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0, y0))
        inside = tuple(float(v) for v in contour.reshape(-1, 2).mean(axis=0))
        for outline in outlines:
            weak_area = cv2.contourArea(outline)
            if area <= weak_area <= 2.0 * area and cv2.pointPolygonTest(outline, inside, False) >= 0:
                return outline.reshape(-1, 2), weak_area
        return contour.reshape(-1, 2), area   # the weak region runs into something else: keep the blob

    def detect(self, image: np.ndarray, prior_px: np.ndarray | None = None) -> Detection | None:
        """The ball in ``image``, or None.  With several balls-like blobs, the one nearest ``prior_px``
        (else the largest)."""
        hsv = None if self._background is not None else cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        mask = self._clean(self.mask(image, hsv))
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        min_area = math.pi * self.config.min_radius_px ** 2 * self.config.min_circle_fraction
        candidates = []
        for contour in contours:
            area = cv2.contourArea(contour)
            if area < min_area:
                continue
            points = contour.reshape(-1, 2)
            if hsv is not None:
                points, area = self._soft_outline(hsv, contour, area)
            detection = self._candidate(points, area, mask.shape)
            if detection is None:
                self.rejected += 1
            else:
                candidates.append(detection)
        if not candidates:
            return None
        if prior_px is not None:
            return min(candidates, key=lambda d: float(np.linalg.norm(d.centre_px - prior_px)))
        return max(candidates, key=lambda d: d.area_px)

    def _candidate(self, points: np.ndarray, area: float, shape) -> Detection | None:
        config = self.config
        height, width = shape
        on_border = (points[:, 0] <= 0) | (points[:, 1] <= 0) | (points[:, 0] >= width - 1) | \
                    (points[:, 1] >= height - 1)
        clipped = bool(on_border.any())
        visible = points[~on_border].astype(float)
        if len(visible) < 12:
            return None
        try:
            fit = fit_circle(visible)
        except FitError:
            return None
        radius = fit.radius_px
        if not (radius >= config.min_radius_px and fit.rms_px <= config.max_rms_fraction * radius):
            return None
        if area < config.min_circle_fraction * math.pi * radius ** 2:
            return None
        elongation, shape_rms = roundness(visible, fit)
        if (shape_rms > max(config.max_shape_fraction * radius, config.min_shape_tolerance_px)
                or elongation > 0.1 * radius + config.blur_allowance_px / 2):
            return None
        if not clipped:
            perimeter = cv2.arcLength(points.reshape(-1, 1, 2), True)
            if perimeter <= 0 or 4 * math.pi * area / perimeter ** 2 < config.min_circularity:
                return None
        if self.expected_radius_px is not None:
            expected = self.expected_radius_px(fit.centre_px)
            if not (expected * (1 - config.radius_tolerance) <= radius
                    <= expected * (1 + config.radius_tolerance) + config.blur_allowance_px / 2):
                return None
        return Detection(fit.centre_px, radius, visible[fit.used], clipped, fit.rms_px, float(area))

"""Frames to track: a list of image files, one video file, or a live camera (by index)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


class SourceError(ValueError):
    """An input that cannot be read as frames; the message names it."""


@dataclass(frozen=True)
class Frame:
    index: int
    source: str          # image file name, or video/camera name
    time_s: float        # from the video's clock, the frame rate, or the wall clock (camera)
    image: np.ndarray    # BGR uint8


class FrameSource:
    """Iterates ``Frame``s; ``count`` is the number of frames when known (images, most videos)."""

    def __init__(self, inputs: list[str], fps: float):
        if not inputs:
            raise SourceError("no input given: image files, one video file, or a camera index")
        if fps <= 0:
            raise SourceError(f"frame rate must be > 0, got {fps}")
        self.fps = fps
        self.kind, self.count = self._classify(inputs)
        self.inputs = inputs

    @staticmethod
    def _classify(inputs: list[str]) -> tuple[str, Optional[int]]:
        if len(inputs) == 1 and inputs[0].isdigit() and not Path(inputs[0]).exists():
            return "camera", None
        missing = [name for name in inputs if not Path(name).is_file()]
        if missing:
            raise SourceError(f"no such file: {', '.join(missing[:5])}" + (" ..." if len(missing) > 5 else ""))
        images = [name for name in inputs if Path(name).suffix.lower() in IMAGE_SUFFIXES]
        if len(images) == len(inputs):
            return "images", len(images)
        if len(inputs) == 1:
            return "video", None
        others = [name for name in inputs if name not in images]
        raise SourceError(f"give image files, or exactly one video file, or one camera index; "
                          f"got {len(images)} images and {', '.join(others[:3])}")

    def __iter__(self) -> Iterator[Frame]:
        if self.kind == "images":
            yield from self._images()
        else:
            yield from self._capture()

    def _images(self) -> Iterator[Frame]:
        for index, name in enumerate(self.inputs):
            image = cv2.imread(name, cv2.IMREAD_COLOR)
            if image is None:
                raise SourceError(f"{name}: not a readable image")
            yield Frame(index, Path(name).name, index / self.fps, image)

    def _capture(self) -> Iterator[Frame]:
        target = int(self.inputs[0]) if self.kind == "camera" else self.inputs[0]
        capture = cv2.VideoCapture(target)
        if not capture.isOpened():
            what = f"camera {target}" if self.kind == "camera" else f"{target}: not a readable video"
            raise SourceError(f"cannot open {what}")
        try:
            if self.kind == "video":
                count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
                self.count = count if count > 0 else None
                video_fps = capture.get(cv2.CAP_PROP_FPS)
                fps = video_fps if video_fps and video_fps > 0 else self.fps
            name = f"camera{target}" if self.kind == "camera" else Path(str(target)).name
            start = time.monotonic()
            index = 0
            while True:
                ok, image = capture.read()
                if not ok:
                    if index == 0:
                        raise SourceError(f"{self.inputs[0]}: no frames could be read")
                    return
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                stamp = time.monotonic() - start if self.kind == "camera" else index / fps
                yield Frame(index, name, stamp, image)
                index += 1
        finally:
            capture.release()

"""sensor_msgs/Image fields -> BGR numpy image, checking everything a malformed message can get wrong.

ROS-free: takes the message's fields, so the node and the tests share it.
"""

from __future__ import annotations

import cv2
import numpy as np

ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1}


class ImageFormatError(ValueError):
    """An image message that does not describe a usable picture; the message says what is wrong."""


def image_to_bgr(data, width: int, height: int, step: int, encoding: str) -> np.ndarray:
    """A BGR uint8 (height, width, 3) array (possibly read-only) of a ``bgr8``, ``rgb8`` or ``mono8`` image.

    Rows may be padded (``step`` longer than a row of pixels).
    """
    if encoding not in ENCODINGS:
        raise ImageFormatError(f"unsupported encoding {encoding!r} (supported: {', '.join(ENCODINGS)})")
    if width <= 0 or height <= 0:
        raise ImageFormatError(f"empty image {width}x{height}")
    channels = ENCODINGS[encoding]
    if step < width * channels:
        raise ImageFormatError(f"step {step} is shorter than a row of {width} {encoding} pixels ({width * channels})")
    try:
        buffer = np.frombuffer(data, np.uint8)   # bytes, array.array('B') (rclpy), memoryview
    except TypeError:
        buffer = np.asarray(data, dtype=np.uint8).ravel()
    if buffer.size != step * height:
        raise ImageFormatError(f"data holds {buffer.size} bytes, {width}x{height} {encoding} with step {step} "
                               f"needs {step * height}")
    rows = buffer.reshape(height, step)[:, :width * channels]
    if encoding == "mono8":
        return cv2.cvtColor(np.ascontiguousarray(rows), cv2.COLOR_GRAY2BGR)
    pixels = rows.reshape(height, width, 3)
    if encoding == "rgb8":
        return cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
    return np.ascontiguousarray(pixels)

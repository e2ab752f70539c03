"""Image message fields -> BGR arrays: encodings, row padding, malformed messages."""

import numpy as np
import pytest

from rads_tracking.image_codec import ImageFormatError, image_to_bgr


def test_encodings_and_row_padding():
    bgr = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    padded = np.zeros((4, 20), np.uint8)          # step 20 > 15: two bytes of padding per row
    padded[:, :15] = bgr.reshape(4, 15)
    assert np.array_equal(image_to_bgr(padded.tobytes(), 5, 4, 20, "bgr8"), bgr)
    assert np.array_equal(image_to_bgr(bgr[..., ::-1].tobytes(), 5, 4, 15, "rgb8"), bgr)
    grey = np.arange(20, dtype=np.uint8).reshape(4, 5)
    out = image_to_bgr(bytearray(grey.tobytes()), 5, 4, 5, "mono8")
    assert out.shape == (4, 5, 3) and np.array_equal(out[..., 0], grey) and np.array_equal(out[..., 2], grey)
    assert np.array_equal(image_to_bgr(list(bgr.tobytes()), 5, 4, 15, "bgr8"), bgr)


@pytest.mark.parametrize("width, height, step, encoding, size, message", [
    (5, 4, 15, "yuv422", 60, "unsupported encoding 'yuv422'"),
    (0, 4, 15, "bgr8", 60, "empty image 0x4"),
    (5, 4, 10, "bgr8", 40, "step 10 is shorter than a row of 5 bgr8 pixels (15)"),
    (5, 4, 15, "bgr8", 59, "data holds 59 bytes, 5x4 bgr8 with step 15 needs 60"),
])
def test_malformed_messages_say_what_is_wrong(width, height, step, encoding, size, message):
    with pytest.raises(ImageFormatError, match=message.replace("(", r"\(").replace(")", r"\)")):
        image_to_bgr(bytes(size), width, height, step, encoding)

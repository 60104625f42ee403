"""The one sensor_msgs/Image <-> numpy conversion: every encoding through serialisation, views,
row padding, byte order, and errors that say what is wrong."""

import sys

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import Image

from vs_graph import image_conversion as ic

pytestmark = pytest.mark.node


# --- Image <-> numpy ------------------------------------------------------------------------------

def _sample(encoding, shape=(5, 7), seed=0):
    dtype, channels = ic.ENCODINGS[encoding]
    rng = np.random.default_rng(seed)
    full = shape if channels == 1 else shape + (channels,)
    if dtype.kind == "f":
        return rng.normal(size=full).astype(dtype)
    return rng.integers(0, np.iinfo(dtype).max, size=full, endpoint=True).astype(dtype)


@pytest.mark.parametrize("encoding", sorted(ic.ENCODINGS))
def test_array_image_round_trip_through_serialisation(encoding):
    from rclpy.serialization import deserialize_message, serialize_message

    a = _sample(encoding)
    msg = ic.array_to_image(a, encoding)
    dtype, channels = ic.ENCODINGS[encoding]
    assert (msg.height, msg.width, msg.encoding) == (5, 7, encoding)
    assert msg.step == 7 * channels * dtype.itemsize and len(msg.data) == msg.step * 5
    back = ic.image_to_array(deserialize_message(serialize_message(msg), Image))
    assert back.dtype == a.dtype and back.shape == a.shape
    np.testing.assert_array_equal(back, a)


def test_mono8_is_a_read_only_view_of_the_message_buffer():
    a = _sample("mono8", (480, 640))
    msg = ic.array_to_image(a, "mono8")
    view = ic.image_to_array(msg)
    assert np.shares_memory(view, np.frombuffer(msg.data, np.uint8))
    assert not view.flags.writeable
    np.testing.assert_array_equal(view, a)


@pytest.mark.parametrize("encoding", ["mono8", "rgb8", "bgra8", "mono16", "32FC1"])
def test_row_padding_is_skipped(encoding):
    """A step longer than the row (padding bytes filled with garbage) is honoured."""
    a = _sample(encoding, (4, 3))
    dtype, channels = ic.ENCODINGS[encoding]
    row = 3 * channels * dtype.itemsize
    pad = 5
    dense = np.frombuffer(a.astype(a.dtype.newbyteorder("<")).tobytes(), np.uint8).reshape(4, row)
    padded = np.concatenate([dense, np.full((4, pad), 0xAB, np.uint8)], 1)
    msg = Image(height=4, width=3, encoding=encoding, is_bigendian=0, step=row + pad)
    msg.data = padded.tobytes()
    np.testing.assert_array_equal(ic.image_to_array(msg), a)
    # The last row's padding may be missing (a buffer of step * (height - 1) + row bytes).
    msg.data = padded.tobytes()[:-pad]
    np.testing.assert_array_equal(ic.image_to_array(msg), a)


@pytest.mark.parametrize("encoding", ["mono16", "16UC1", "rgb16", "32FC1", "64FC1"])
def test_big_endian_images_are_read_in_the_machines_order(encoding):
    a = _sample(encoding)
    msg = Image(height=5, width=7, encoding=encoding, is_bigendian=1)
    msg.step = a[0].nbytes
    msg.data = a.astype(a.dtype.newbyteorder(">")).tobytes()
    back = ic.image_to_array(msg)
    assert back.dtype == a.dtype and back.dtype.isnative
    np.testing.assert_array_equal(back, a)
    assert ic.array_to_image(a, encoding).is_bigendian == int(sys.byteorder == "big")


def test_bad_images_raise_errors_that_say_what_is_wrong():
    good = ic.array_to_image(_sample("rgb8"), "rgb8")
    cases = [
        (dict(encoding="yuv422"), "unsupported image encoding 'yuv422'"),
        (dict(step=20), "step 20 B is less than width 7 x 3 channel(s) x 1 B = 21 B"),
        (dict(height=6), "data holds 105 B"),
        (dict(width=0), "empty image"),
    ]
    for change, text in cases:
        msg = ic.array_to_image(_sample("rgb8"), "rgb8")
        for k, v in change.items():
            setattr(msg, k, v)
        with pytest.raises(ic.ImageFormatError, match=text.replace("(", r"\(").replace(")", r"\)")):
            ic.image_to_array(msg)
    with pytest.raises(ic.ImageFormatError, match=r"mono8 needs dtype uint8, got float64"):
        ic.array_to_image(np.zeros((2, 2)), "mono8")
    with pytest.raises(ic.ImageFormatError, match=r"bgr8 needs an array of shape \(height, width, 3\)"):
        ic.array_to_image(np.zeros((2, 2), np.uint8), "bgr8")
    with pytest.raises(ic.ImageFormatError, match="cannot read a '32FC1' image as grey levels"):
        ic.image_to_mono8(ic.array_to_image(np.zeros((2, 2), np.float32), "32FC1"))
    assert ic.image_to_array(good).shape == (5, 7, 3)


@pytest.mark.parametrize("encoding,code", [("bgr8", cv2.COLOR_BGR2GRAY), ("rgb8", cv2.COLOR_RGB2GRAY),
                                           ("rgba8", cv2.COLOR_RGBA2GRAY), ("bgra8", cv2.COLOR_BGRA2GRAY)])
def test_colour_images_become_opencv_grey_levels(encoding, code):
    a = _sample(encoding, (6, 9))
    np.testing.assert_array_equal(ic.image_to_mono8(ic.array_to_image(a, encoding)), cv2.cvtColor(a, code))


def test_sixteen_bit_images_keep_their_high_byte():
    a = _sample("mono16")
    np.testing.assert_array_equal(ic.image_to_mono8(ic.array_to_image(a, "mono16")), (a >> 8).astype(np.uint8))

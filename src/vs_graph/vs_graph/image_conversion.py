"""sensor_msgs/Image <-> numpy, the one place where image bytes are interpreted (there is no cv_bridge wheel).

``image_to_array`` returns an array (height, width) for one-channel encodings and (height, width, C)
for multi-channel ones, rows in image order (row 0 at the top), honouring ``step`` (row padding) and
``is_bigendian``; it is a read-only view of the message's buffer whenever no byte swap is needed.
``array_to_image`` writes a dense image (step = width * channels * itemsize) in the machine's byte
order. Encodings are those of sensor_msgs/image_encodings.hpp listed in ``ENCODINGS``; anything else,
a step too small for the width, or a buffer shorter than step * height raises ``ImageFormatError``.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np
from sensor_msgs.msg import Image

ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype(np.uint16), 1),
    "bgr8": (np.dtype(np.uint8), 3),
    "rgb8": (np.dtype(np.uint8), 3),
    "bgra8": (np.dtype(np.uint8), 4),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgr16": (np.dtype(np.uint16), 3),
    "rgb16": (np.dtype(np.uint16), 3),
    "8UC1": (np.dtype(np.uint8), 1),
    "8UC3": (np.dtype(np.uint8), 3),
    "8UC4": (np.dtype(np.uint8), 4),
    "16UC1": (np.dtype(np.uint16), 1),
    "32FC1": (np.dtype(np.float32), 1),
    "64FC1": (np.dtype(np.float64), 1),
}
"""Encoding name -> (element dtype, channels)."""

_MACHINE_BIG_ENDIAN = sys.byteorder == "big"


class ImageFormatError(ValueError):
    """An Image whose encoding, size, step or buffer cannot be read (the message says which)."""


def encoding_layout(encoding: str) -> tuple[np.dtype, int]:
    """(dtype, channels) of an encoding; ImageFormatError when it is not supported."""
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ImageFormatError(f"unsupported image encoding {encoding!r}; supported: {', '.join(ENCODINGS)}") from None


def image_to_array(msg: Image) -> np.ndarray:
    """The pixels of ``msg`` as an array (height, width) or (height, width, channels).

    8-bit encodings give a read-only view of ``msg.data`` (no copy); multi-byte encodings a copy
    in the machine's byte order.
    """
    dtype, channels = encoding_layout(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    if height == 0 or width == 0:
        raise ImageFormatError(f"empty image: {width} x {height} px")
    if step < row_bytes:
        raise ImageFormatError(f"step {step} B is less than width {width} x {channels} channel(s) x "
                               f"{dtype.itemsize} B = {row_bytes} B ({msg.encoding})")
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    needed = step * (height - 1) + row_bytes
    if buffer.size < needed:
        raise ImageFormatError(f"data holds {buffer.size} B, a {width} x {height} {msg.encoding} image "
                               f"with step {step} B needs {needed} B")
    rows = np.lib.stride_tricks.as_strided(buffer, shape=(height, row_bytes), strides=(step, 1), writeable=False)
    shape = (height, width) if channels == 1 else (height, width, channels)
    if dtype.itemsize == 1:
        return rows.reshape(shape) if channels == 1 else np.lib.stride_tricks.as_strided(
            buffer, shape=shape, strides=(step, channels, 1), writeable=False)
    wire = dtype.newbyteorder(">" if msg.is_bigendian else "<")
    return np.ascontiguousarray(rows).view(wire).astype(dtype).reshape(shape)


def array_to_image(array: np.ndarray, encoding: str, msg: Image | None = None) -> Image:
    """A dense Image of ``array`` ((height, width) or (height, width, channels)) in ``encoding``.

    The array's dtype and channel count must be the encoding's (no silent conversion). Header fields
    of ``msg`` (when given) are kept; size, encoding, step, byte order and data are set.
    """
    dtype, channels = encoding_layout(encoding)
    array = np.asarray(array)
    expected = "(height, width)" if channels == 1 else f"(height, width, {channels})"
    shape_ok = array.ndim == 2 if channels == 1 else (array.ndim == 3 and array.shape[2] == channels)
    if channels == 1 and array.ndim == 3 and array.shape[2] == 1:
        array, shape_ok = array[..., 0], True
    if not shape_ok:
        raise ImageFormatError(f"{encoding} needs an array of shape {expected}, got {array.shape}")
    if array.dtype != dtype:
        raise ImageFormatError(f"{encoding} needs dtype {dtype}, got {array.dtype}")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ImageFormatError(f"empty image array of shape {array.shape}")
    out = Image() if msg is None else msg
    out.height, out.width = int(array.shape[0]), int(array.shape[1])
    out.encoding = encoding
    out.is_bigendian = int(_MACHINE_BIG_ENDIAN)
    out.step = out.width * channels * dtype.itemsize
    out.data = np.ascontiguousarray(array).tobytes()
    return out


_TO_GREY = {"bgr8": "COLOR_BGR2GRAY", "rgb8": "COLOR_RGB2GRAY", "bgra8": "COLOR_BGRA2GRAY",
            "rgba8": "COLOR_RGBA2GRAY", "8UC3": "COLOR_BGR2GRAY", "8UC4": "COLOR_BGRA2GRAY"}
MONO8_SOURCES = ("mono8", "8UC1", "mono16", "16UC1", *_TO_GREY)
"""Encodings ``image_to_mono8`` reads."""


def image_to_mono8(msg: Image) -> np.ndarray:
    """The image as grey levels (height, width) uint8, for detectors: mono8 as is (a view), colour
    through OpenCV's luma conversion (8UC3/8UC4 taken as BGR/BGRA), 16-bit by keeping the high byte.
    ImageFormatError for any other encoding."""
    if msg.encoding not in MONO8_SOURCES:
        raise ImageFormatError(f"cannot read a {msg.encoding!r} image as grey levels; readable: {', '.join(MONO8_SOURCES)}")
    pixels = image_to_array(msg)
    if msg.encoding in ("mono8", "8UC1"):
        return pixels
    if msg.encoding in ("mono16", "16UC1"):
        return (pixels >> 8).astype(np.uint8)
    return cv2.cvtColor(np.ascontiguousarray(pixels), getattr(cv2, _TO_GREY[msg.encoding]))

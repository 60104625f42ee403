"""The per-step messages of the graph as CDR bytes, for raw publishing and raw subscriptions.

Converting a message between rclpy's Python objects and its C form costs tens of microseconds per
message and dominated a lockstep step (measured: a round trip of FeaturePoints between two processes
used 0.21 ms of CPU with message objects, 0.077 ms with raw bytes). The nodes therefore publish the
bytes built here (``Publisher.publish(bytes)``) and subscribe with ``raw=True``, decoding only what
they use; the metrics node records the received bytes as they are. Messages seen once per episode
(EpisodeInfo, goal features, camera info, results) stay rclpy objects.

CDR as rmw_fastrtps writes it (XCDR1, little endian): a 4-byte encapsulation header 00 01 00 00, then
the fields in order, each primitive aligned to its size relative to the end of the header; a string is
a uint32 length including the terminating NUL, then the bytes; a sequence a uint32 count, then the
elements. tests/test_wire.py checks every message both ways against rclpy's own serialisation.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = struct.Struct("<d")
_VEC6 = struct.Struct("<6d")
_VEC7 = struct.Struct("<7d")
_U32X2 = struct.Struct("<II")


class WireError(ValueError):
    """Bytes that are not the expected message."""


class _Writer:
    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def pack(self, st: struct.Struct, *values, align: int = 4) -> None:
        self.align(align)
        self.buf += st.pack(*values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.buf += _STAMP.pack(sec, nanosec)
        self.string(frame_id)

    def string(self, text: str) -> None:
        data = text.encode()
        self.align(4)
        self.buf += _U32.pack(len(data) + 1) + data + b"\x00"

    def u8(self, value: int) -> None:
        self.buf.append(value & 0xFF)

    def f64seq(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype="<f8").ravel()
        self.align(4)
        self.buf += _U32.pack(values.size)
        if values.size:
            self.align(8)
            self.buf += values.tobytes()

    def bytes(self) -> bytes:
        return bytes(self.buf)


class _Reader:
    __slots__ = ("data", "pos")

    def __init__(self, data: bytes):
        if len(data) < 4 or data[1] != 1:
            raise WireError("not little-endian CDR")
        self.data = data
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def unpack(self, st: struct.Struct, align: int = 4):
        self.align(align)
        values = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return values

    def header(self) -> tuple[int, str]:
        sec, nanosec = self.unpack(_STAMP)
        return sec * 1_000_000_000 + nanosec, self.string()

    def string(self) -> str:
        (n,) = self.unpack(_U32)
        text = self.data[self.pos:self.pos + n - 1].decode()
        self.pos += n
        return text

    def u8(self) -> int:
        value = self.data[self.pos]
        self.pos += 1
        return value

    def f64seq(self) -> np.ndarray:
        (n,) = self.unpack(_U32)
        if not n:
            return np.zeros(0)
        self.align(8)
        out = np.frombuffer(self.data, dtype="<f8", count=n, offset=self.pos).astype(float)
        self.pos += 8 * n
        return out


# --- FeaturePoints -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Features:
    """A decoded vs_interfaces/FeaturePoints: stamp [ns], frame, episode, iteration, u, v, depth (N,)."""

    stamp: int
    frame_id: str
    episode: int
    iteration: int
    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray


def encode_features(stamp: int, frame_id: str, episode: int, iteration: int, u, v, depth=()) -> bytes:
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_U32X2, episode, iteration)
    w.f64seq(u)
    w.f64seq(v)
    w.f64seq(depth)
    return w.bytes()


def decode_features(data: bytes) -> Features:
    r = _Reader(data)
    stamp, frame = r.header()
    episode, iteration = r.unpack(_U32X2)
    return Features(stamp, frame, episode, iteration, r.f64seq(), r.f64seq(), r.f64seq())


# --- rosgraph_msgs/Clock -------------------------------------------------------------------------------

def encode_clock(stamp: int) -> bytes:
    sec, nanosec = divmod(int(stamp), 1_000_000_000)
    return ENCAPSULATION + _STAMP.pack(sec, nanosec)


def decode_clock(data: bytes) -> int:
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


# --- geometry_msgs/PoseStamped -------------------------------------------------------------------------

def encode_pose(stamp: int, frame_id: str, position, quaternion) -> bytes:
    """position (x, y, z) [m], quaternion (x, y, z, w)."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_VEC7, *position, *quaternion, align=8)
    return w.bytes()


def decode_pose(data: bytes) -> tuple[int, str, tuple, tuple]:
    """(stamp, frame_id, position (x, y, z), quaternion (x, y, z, w))."""
    r = _Reader(data)
    stamp, frame = r.header()
    values = r.unpack(_VEC7, align=8)
    return stamp, frame, values[:3], values[3:]


# --- geometry_msgs/Twist and TwistStamped --------------------------------------------------------------

def encode_twist_stamped(stamp: int, frame_id: str, twist) -> bytes:
    """twist (vx, vy, vz, wx, wy, wz) [m/s, rad/s]."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_VEC6, *(float(c) for c in twist), align=8)
    return w.bytes()


def encode_twist(twist) -> bytes:
    return ENCAPSULATION + _VEC6.pack(*(float(c) for c in twist))


def decode_twist_stamped(data: bytes) -> tuple[int, str, np.ndarray]:
    r = _Reader(data)
    stamp, frame = r.header()
    return stamp, frame, np.array(r.unpack(_VEC6, align=8))


def stamp_of(data: bytes) -> int:
    """The header stamp [ns] of any message that starts with a std_msgs/Header."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


# --- vs_interfaces/ControllerStatus --------------------------------------------------------------------

@dataclass(frozen=True)
class Status:
    stamp: int
    frame_id: str
    code: int
    law_status: int
    method: str
    episode: int
    iteration: int
    error_px: float
    message: str


def encode_status(stamp: int, frame_id: str, code: int, law_status: int, method: str, episode: int, iteration: int,
                  error_px: float, message: str) -> bytes:
    w = _Writer()
    w.header(stamp, frame_id)
    w.u8(code)
    w.u8(law_status)
    w.string(method)
    w.pack(_U32X2, episode, iteration)
    w.pack(_F64, error_px, align=8)
    w.string(message)
    return w.bytes()


def decode_status(data: bytes) -> Status:
    r = _Reader(data)
    stamp, frame = r.header()
    code, law_status = r.u8(), r.u8()
    method = r.string()
    episode, iteration = r.unpack(_U32X2)
    (error,) = r.unpack(_F64, align=8)
    return Status(stamp, frame, code, law_status, method, episode, iteration, error, r.string())


# --- vs_interfaces/EpisodeProgress ---------------------------------------------------------------------

def encode_progress(stamp: int, episode: int, iteration: int, halt_reason: str, error_px: float) -> bytes:
    w = _Writer()
    w.header(stamp, "")
    w.pack(_U32X2, episode, iteration)
    w.string(halt_reason)
    w.pack(_F64, error_px, align=8)
    return w.bytes()


def decode_progress(data: bytes) -> tuple[int, int, int, str, float]:
    """(stamp, episode, iteration, halt_reason, error_px)."""
    r = _Reader(data)
    stamp, _ = r.header()
    episode, iteration = r.unpack(_U32X2)
    halt = r.string()
    (error,) = r.unpack(_F64, align=8)
    return stamp, episode, iteration, halt, error

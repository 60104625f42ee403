"""The per-step messages of the graph as CDR bytes (vs_graph.cdr), for raw publishing and raw subscriptions.

Converting a message between rclpy's Python objects and its C form costs tens of microseconds per
message and dominated a lockstep step (measured: a round trip of FeaturePoints between two processes
used 0.21 ms of CPU with message objects, 0.077 ms with raw bytes). The nodes therefore publish the
bytes built here (``Publisher.publish(bytes)``) and subscribe with ``raw=True``, decoding only what
they use; the metrics node records the received bytes as they are. Messages seen once per episode
(EpisodeInfo, goal features, camera info, results) stay rclpy objects.

Each message is laid out by hand here, field by field in the order of its .msg, with cdr's ``Writer``
and ``Reader``; a decoder raises ``cdr.DecodeError`` for bytes that are not the message.
tests/test_wire.py checks every message both ways against rclpy's own serialisation and against the
bag reader's columnar decoder.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vs_graph.cdr import ENCAPSULATION, HEADER_SIZE, TIME, DecodeError, Reader, Writer, bad_nanosec, check_header
from vs_graph.convert import NS_PER_S

_STAMP_END = HEADER_SIZE + TIME.size
_STAMP_LENGTH = struct.Struct("<iII")
"""A header's stamp (sec, nanosec) and the length prefix of its frame_id."""
_STRING_AT = HEADER_SIZE + _STAMP_LENGTH.size
"""Where a header's frame_id text begins."""
_U32X3 = struct.Struct("<III")
_F64_U32 = struct.Struct("<dI")
_F64 = struct.Struct("<d")
_VEC6 = struct.Struct("<6d")
_VEC7 = struct.Struct("<7d")
_U32X2 = struct.Struct("<II")
_U32 = struct.Struct("<I")


def stamp_of(data: bytes) -> int:
    """The header stamp [ns] of any message that starts with a std_msgs/Header."""
    if len(data) < _STAMP_END or data[0] != 0 or data[1] != 1:  # not cdr.LITTLE_ENDIAN (cheaper than a slice)
        check_header(data)
        raise DecodeError(f"message of {len(data)} bytes: no stamp")
    sec, nanosec = TIME.unpack_from(data, HEADER_SIZE)
    if nanosec >= NS_PER_S:
        raise bad_nanosec(nanosec)
    return sec * NS_PER_S + nanosec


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


def _header_in_one_pass(data: bytes, at: int = 0) -> tuple[int, str, int] | None:
    """The std_msgs/Header at CDR offset ``at`` (past the encapsulation) of little-endian CDR ``data``, read in
    one pass: (stamp [ns], frame id, the offset in ``data`` past the frame id's NUL); None where the bytes hold no
    whole valid one (a one-pass decoder then reads field by field with ``Reader``, which says what is wrong)."""
    start = _STRING_AT + at
    if len(data) < start or data[0] != 0 or data[1] != 1:
        return None
    sec, nanosec, n = _STAMP_LENGTH.unpack_from(data, HEADER_SIZE + at)
    end = start + n
    if nanosec >= NS_PER_S or not n or end > len(data):
        return None
    try:
        frame = data[start:end - 1].decode()
    except UnicodeDecodeError:
        return None
    return sec * NS_PER_S + nanosec, frame, end


def encode_features(stamp: int, frame_id: str, episode: int, iteration: int, u, v, depth=()) -> bytes:
    """u, v, depth: sequences of floats (any shape, flattened) [px, px, m]. Laid out as ``Writer`` would, in
    one ``struct`` call of the layout of the frame and the three lengths (a node's every message has it)."""
    u, v, depth = _floats(u), _floats(v), _floats(depth)
    return _features_struct(frame_id, len(u), len(v), len(depth)).pack(
        ENCAPSULATION, *divmod(int(stamp), NS_PER_S), _frame_bytes(frame_id), episode, iteration,
        len(u), *u, len(v), *v, len(depth), *depth)


def _floats(values) -> list:
    """A list of floats stays as it is; anything else (an array of any shape, a tuple) as its flattened
    float64 values."""
    if type(values) is list and (not values or type(values[0]) is float):
        return values
    return np.ascontiguousarray(values, dtype="<f8").ravel().tolist()


@functools.lru_cache(maxsize=64)
def _features_struct(frame_id: str, *counts: int) -> struct.Struct:
    """The FeaturePoints layout of ``frame_id`` and the sequences' ``counts``: encapsulation, stamp, frame,
    episode, iteration, then each sequence's count and (8-aligned) float64 values."""
    layout = [f"<4s{TIME.format[1:]}{len(_frame_bytes(frame_id))}sII"]
    offset = _frame_end(frame_id) + _U32X2.size
    for n in counts:
        layout.append("I")  # offset is a multiple of 4 here
        offset += 4
        if n:
            pad = -offset % 8
            layout.append(f"{pad}x{n}d")
            offset += pad + 8 * n
    return struct.Struct("".join(layout))


_PAD = [bytes(n) for n in range(8)]


@functools.lru_cache(maxsize=64)
def _frame_bytes(frame_id: str) -> bytes:
    """A header's frame_id as CDR (length, bytes, NUL) with the padding to 4 bytes after it."""
    data = frame_id.encode()
    return _U32.pack(len(data) + 1) + data + b"\x00" + _PAD[-(len(data) + 1) % 4]


def _frame_end(frame_id: str) -> int:
    """The CDR offset (past the encapsulation) after a header of ``frame_id`` and its padding to 4."""
    return TIME.size + len(_frame_bytes(frame_id))


def decode_features(data: bytes) -> Features:
    r = Reader(data)
    stamp, frame = r.header()
    episode, iteration = r.unpack(_U32X2)
    return Features(stamp, frame, episode, iteration, r.f64seq(), r.f64seq(), r.f64seq())


class FeatureFloats(NamedTuple):
    """A decoded vs_interfaces/FeaturePoints on Python floats: stamp [ns], frame, episode, iteration,
    u, v, depth tuples (N,) (a consumer on floats, the metrics node, makes no numpy call)."""

    stamp: int
    frame_id: str
    episode: int
    iteration: int
    u: tuple
    v: tuple
    depth: tuple


def decode_feature_floats(data: bytes) -> FeatureFloats:
    """``decode_features``'s values (the same bits, the same DecodeErrors) as tuples of floats."""
    # The metrics node decodes two a step: bytes that fit are read in one pass, anything else field by field
    size = len(data)
    header = _header_in_one_pass(data)
    if header is not None:
        stamp, frame, pos = header
        pos += (HEADER_SIZE - pos) % 4
        if pos + 12 <= size:
            episode, iteration, count = _U32X3.unpack_from(data, pos)
            pos += 12
            seqs = []
            while True:
                if count:
                    pos += (HEADER_SIZE - pos) % 8
                    if count > size or pos + 8 * count > size:
                        break
                    seqs.append((_F64_RUNS[count] if count < len(_F64_RUNS) else struct.Struct(f"<{count}d"))
                                .unpack_from(data, pos))
                    pos += 8 * count
                else:
                    seqs.append(())
                if len(seqs) == 3:
                    return FeatureFloats(stamp, frame, episode, iteration, *seqs)
                if pos + 4 > size:
                    break
                (count,) = _U32.unpack_from(data, pos)
                pos += 4
    r = Reader(data)
    stamp, frame = r.header()
    episode, iteration = r.unpack(_U32X2)
    return FeatureFloats(stamp, frame, episode, iteration, _f64s(r), _f64s(r), _f64s(r))


_F64_RUNS = [struct.Struct(f"<{n}d") for n in range(65)]


def _f64s(r: Reader) -> tuple:
    """A sequence<float64> as a tuple of floats."""
    (n,) = r.unpack(_U32)
    if not n:
        return ()
    if n > len(r.data):
        raise DecodeError(f"sequence of {n} float64 in a message of {len(r.data)} bytes")
    return r.unpack(_F64_RUNS[n] if n < len(_F64_RUNS) else struct.Struct(f"<{n}d"), align=8)


# --- rosgraph_msgs/Clock -------------------------------------------------------------------------------

def encode_clock(stamp: int) -> bytes:
    sec, nanosec = divmod(int(stamp), NS_PER_S)
    return ENCAPSULATION + TIME.pack(sec, nanosec)


decode_clock = stamp_of
"""The time [ns] of a Clock: its only field lies where a Header's stamp does."""


# --- geometry_msgs/PoseStamped -------------------------------------------------------------------------

def encode_pose(stamp: int, frame_id: str, position, quaternion) -> bytes:
    """position (x, y, z) [m], quaternion (x, y, z, w)."""
    return _pose_struct(frame_id).pack(ENCAPSULATION, *divmod(int(stamp), NS_PER_S), _frame_bytes(frame_id),
                                       *position, *quaternion)


@functools.lru_cache(maxsize=64)
def _pose_struct(frame_id: str) -> struct.Struct:
    """The PoseStamped layout of ``frame_id``: encapsulation, stamp, frame, padding to 8, the 7 float64."""
    return struct.Struct(f"<4s{TIME.format[1:]}{len(_frame_bytes(frame_id))}s{-_frame_end(frame_id) % 8}x7d")


def decode_pose(data: bytes) -> tuple[int, str, tuple, tuple]:
    """(stamp, frame_id, position (x, y, z), quaternion (x, y, z, w))."""
    header = _header_in_one_pass(data)  # in one pass when the bytes fit, else field by field
    if header is not None:
        stamp, frame, pos = header
        pos += (HEADER_SIZE - pos) % 8
        if pos + _VEC7.size <= len(data):
            values = _VEC7.unpack_from(data, pos)
            return stamp, frame, values[:3], values[3:]
    r = Reader(data)
    stamp, frame = r.header()
    values = r.unpack(_VEC7, align=8)
    return stamp, frame, values[:3], values[3:]


# --- geometry_msgs/Twist and TwistStamped --------------------------------------------------------------

def encode_twist_stamped(stamp: int, frame_id: str, twist) -> bytes:
    """twist (vx, vy, vz, wx, wy, wz) [m/s, rad/s]. One struct.pack (Writer's layout: the stamp, the
    frame id's length, its bytes and NUL, padding to 8, the six doubles)."""
    sec, nanosec = divmod(int(stamp), NS_PER_S)
    frame = frame_id.encode()
    size = len(frame) + 1
    return struct.pack(f"<4siII{size}s{-(12 + size) % 8}x6d", ENCAPSULATION, sec, nanosec, size, frame, *map(float, twist))


def encode_twist(twist) -> bytes:
    return ENCAPSULATION + _VEC6.pack(*(float(c) for c in twist))


def decode_twist_stamped(data: bytes) -> tuple[int, str, np.ndarray]:
    r = Reader(data)
    stamp, frame = r.header()
    return stamp, frame, np.array(r.unpack(_VEC6, align=8))


# --- vs_interfaces/ControllerStatus --------------------------------------------------------------------

class Status(NamedTuple):
    """A decoded vs_interfaces/ControllerStatus: stamp [ns], frame, code, law_status, method, episode,
    iteration, error_px [px], message (a tuple: the metrics node decodes one a step)."""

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
    """One struct.pack, in Writer's layout (offsets from the end of the encapsulation)."""
    sec, nanosec = divmod(int(stamp), NS_PER_S)
    frame, name, text = frame_id.encode(), method.encode(), message.encode()
    at_method = 14 + len(frame) + 1  # stamp 8, length 4, frame id and NUL, the two codes
    pad_method = -at_method % 4
    at_ids = at_method + pad_method + 4 + len(name) + 1
    pad_ids = -at_ids % 4
    pad_error = -(at_ids + pad_ids + 8) % 8
    return struct.pack(f"<4siII{len(frame) + 1}sBB{pad_method}xI{len(name) + 1}s{pad_ids}xII{pad_error}xdI{len(text) + 1}s",
                       ENCAPSULATION, sec, nanosec, len(frame) + 1, frame, code & 0xFF, law_status & 0xFF,
                       len(name) + 1, name, episode, iteration, error_px, len(text) + 1, text)


def decode_status(data: bytes) -> Status:
    size = len(data)
    header = _header_in_one_pass(data)  # in one pass when the bytes fit, else field by field
    if header is not None:
        stamp, frame, codes = header
        at = codes + 2 + (-(codes + 2) % 4)  # the method's length prefix
        if at + 4 <= size:
            (m,) = _U32.unpack_from(data, at)
            pos = at + 4 + m
            pos += -pos % 4  # episode, iteration
            last = pos + 8 + (HEADER_SIZE - pos - 8) % 8  # error_px, the message's length prefix
            if m and last + 12 <= size:
                error, k = _F64_U32.unpack_from(data, last)
                if k and last + 12 + k <= size:
                    try:
                        method = data[at + 4:at + 3 + m].decode()
                        message = data[last + 12:last + 11 + k].decode()
                    except UnicodeDecodeError:
                        pass
                    else:
                        episode, iteration = _U32X2.unpack_from(data, pos)
                        return Status(stamp, frame, data[codes], data[codes + 1], method, episode, iteration,
                                      error, message)
    r = Reader(data)
    stamp, frame = r.header()
    code, law_status = r.u8(), r.u8()
    method = r.string()
    episode, iteration = r.unpack(_U32X2)
    (error,) = r.unpack(_F64, align=8)
    return Status(stamp, frame, code, law_status, method, episode, iteration, error, r.string())


# --- vs_interfaces/EpisodeProgress ---------------------------------------------------------------------

_PROGRESS_HEAD = struct.Struct("<4siII4xIII")
"""EpisodeProgress up to its halt_reason's bytes: encapsulation, stamp, frame_id "" (length 1, NUL, padding),
episode, iteration, the length of halt_reason."""


def encode_progress(stamp: int, episode: int, iteration: int, halt_reason: str, error_px: float) -> bytes:
    # Laid out in one go (the metrics node sends one a step): Writer's bytes, field by field
    sec, nanosec = divmod(int(stamp), NS_PER_S)
    text = halt_reason.encode()
    end = _PROGRESS_HEAD.size + len(text) + 1
    return b"".join((_PROGRESS_HEAD.pack(ENCAPSULATION, sec, nanosec, 1, episode, iteration, len(text) + 1), text,
                     b"\x00" * (1 + (HEADER_SIZE - end) % 8), _F64.pack(error_px)))


def decode_progress(data: bytes) -> tuple[int, int, int, str, float]:
    """(stamp, episode, iteration, halt_reason, error_px)."""
    r = Reader(data)
    stamp, _ = r.header()
    episode, iteration = r.unpack(_U32X2)
    halt = r.string()
    (error,) = r.unpack(_F64, align=8)
    return stamp, episode, iteration, halt, error


# --- sensor_msgs/JointState ----------------------------------------------------------------------------

def encode_joint_state(stamp: int, frame_id: str, names, position, velocity=()) -> bytes:
    """names (n,) str; position (n,) [rad]; velocity (n,) [rad/s] or empty; effort empty."""
    w = Writer()
    w.header(stamp, frame_id)
    w.pack(_U32, len(names))
    for name in names:
        w.string(name)
    w.f64seq(position)
    w.f64seq(velocity)
    w.f64seq(())
    return w.bytes()


def decode_joint_state(data: bytes) -> tuple[int, tuple[str, ...], np.ndarray, np.ndarray]:
    """(stamp, names, position (n,) [rad], velocity (n,) or empty [rad/s]); effort is not read."""
    r = Reader(data)
    stamp, _ = r.header()
    (n,) = r.unpack(_U32)
    if n > len(data):
        raise DecodeError(f"joint name count {n} exceeds the message's {len(data)} bytes")
    names = tuple(r.string() for _ in range(n))
    return stamp, names, r.f64seq(), r.f64seq()


# --- visualization_msgs/MarkerArray --------------------------------------------------------------------

class Lines(NamedTuple):
    """One line marker of a MarkerArray: namespace ``ns`` and ``id`` (RViz replaces a marker of the same
    pair), ``kind`` LINE_STRIP (4) or LINE_LIST (5), ``width`` [m], ``rgba`` (4,) in [0, 1], ``points``
    (P, 3) [m] in the array's frame, or their bytes (float64 x, y, z per point, little endian); the pose is
    the identity."""

    ns: str
    id: int
    kind: int
    width: float
    rgba: tuple
    points: np.ndarray | bytes


LINE_STRIP, LINE_LIST = 4, 5
DELETE_ALL = 3
_I32X3 = struct.Struct("<iii")
_POSE_SCALE = struct.Struct("<10d")
_F32X4 = struct.Struct("<4f")
_DURATION = struct.Struct("<iI")
POINT_BYTES = 24
"""The bytes of a geometry_msgs/Point (three float64)."""


def encode_marker_array(stamp: int, frame_id: str, lines: list[Lines], delete_all_first: bool = False) -> bytes:
    """A MarkerArray of ``lines`` (action ADD, identity pose, lifetime 0: kept until replaced), stamped
    ``stamp`` in ``frame_id``; ``delete_all_first``: a DELETEALL marker first (a new episode clears the
    last one's markers)."""
    return b"".join(marker_array_parts(stamp, frame_id, lines, delete_all_first))


MARKER_PIECES = 7
"""A marker's pieces in ``marker_array_parts``: padding to 4, stamp, the fields up to the point count, the
count, padding to 8 (none without points), the points, the fields after them."""


def marker_array_parts(stamp: int, frame_id: str, lines: list[Lines], delete_all_first: bool = False) -> list[bytes]:
    """``encode_marker_array``'s bytes in pieces: the encapsulation, the marker count, then MARKER_PIECES per
    marker. Given which markers have points, only the stamps, the counts and the points depend on more than
    the frame and the markers' styles (a caller may keep the rest: points take multiples of 8 bytes)."""
    stamp_bytes = TIME.pack(*divmod(int(stamp), NS_PER_S))
    parts = [ENCAPSULATION, _U32.pack(len(lines) + bool(delete_all_first))]
    offset = _U32.size  # past the encapsulation, as CDR aligns
    if delete_all_first:
        offset = _marker(parts, offset, stamp_bytes, frame_id, "", 0, 0, DELETE_ALL, 0.0, (0.0, 0.0, 0.0, 0.0), b"")
    for m in lines:
        points = m.points
        if type(points) is not bytes:
            points = np.ascontiguousarray(points, dtype="<f8").reshape(-1, 3).tobytes()
        offset = _marker(parts, offset, stamp_bytes, frame_id, m.ns, m.id, m.kind, 0, m.width, m.rgba, points)
    return parts


def marker_array_stamp(data: bytes) -> int:
    """The stamp [ns] of a MarkerArray: its first marker's (every array here stamps all its markers alike)."""
    header = _header_in_one_pass(data, _U32.size)  # in one pass when the bytes fit, else field by field
    if header is not None and _U32.unpack_from(data, HEADER_SIZE)[0]:  # past the marker count
        return header[0]
    r = Reader(data)
    (n,) = r.unpack(_U32)
    if not n:
        raise DecodeError("empty MarkerArray: no stamp")
    return r.header()[0]


def _marker(parts: list, offset: int, stamp_bytes: bytes, frame_id: str, ns: str, marker_id: int, kind: int,
            action: int, width: float, rgba, points: bytes) -> int:
    """Append the bytes of one marker that starts at CDR ``offset`` (past the encapsulation) to ``parts``;
    -> the offset after it."""
    lead = -offset % 4
    offset += lead
    middle, pad, tail = _marker_parts(offset % 8, frame_id, ns, marker_id, kind, action, width, tuple(rgba),
                                      bool(points))
    parts += (_PAD[lead], stamp_bytes, middle, _U32.pack(len(points) // POINT_BYTES), pad, points, tail)
    return offset + len(stamp_bytes) + len(middle) + _U32.size + len(pad) + len(points) + len(tail)


@functools.lru_cache(maxsize=256)
def _marker_parts(phase: int, frame_id: str, ns: str, marker_id: int, kind: int, action: int, width: float, rgba: tuple,
                  has_points: bool) -> tuple[bytes, bytes, bytes]:
    """The bytes of a marker around its stamp and points, which are the same in every message: (``middle``:
    from after the stamp up to the point count; ``pad``: from the count to the points; ``tail``: after the
    points), for a marker whose stamp starts ``phase`` bytes past a multiple of 8 (CDR aligns to 8 bytes)."""
    w = Writer()
    w.buf += bytes(phase)
    w.header(0, frame_id)
    w.string(ns)
    w.pack(_I32X3, marker_id, kind, action)
    w.pack(_POSE_SCALE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, width, 0.0, 0.0, align=8)  # pose, scale
    w.pack(_F32X4, *rgba)
    w.pack(_DURATION, 0, 0)
    w.u8(0)  # frame_locked
    w.align(4)
    middle = bytes(w.buf[HEADER_SIZE + phase + TIME.size:])
    w.pack(_U32, 0)  # geometry_msgs/Point[]: its count, then the points (a multiple of 8 bytes)
    count_end = len(w.buf)
    if has_points:
        w.align(8)
    pad = bytes(w.buf[count_end:])
    tail_start = len(w.buf)
    w.pack(_U32, 0)  # colors
    w.string("")  # texture_resource
    w.header(0, "")  # texture: sensor_msgs/CompressedImage
    w.string("")
    w.pack(_U32, 0)
    w.pack(_U32, 0)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file: filename, data
    w.pack(_U32, 0)
    w.u8(0)  # mesh_use_embedded_materials
    return middle, pad, bytes(w.buf[tail_start:])

"""CDR, the one codec of the workbench: the rules, the errors, a writer and a reader of single messages
(the nodes' hot path, vs_graph.wire) and a columnar decoder of many messages (the bag reader, ``Program``).

CDR as rmw_fastrtps writes it (XCDR1, little endian): a 4-byte encapsulation header 00 01 00 00, then
the fields in order, each primitive aligned to its own size (at most 8) relative to the end of the
header; a string is a uint32 length including the terminating NUL, then the bytes; a sequence a
uint32 count, then the elements (no padding when there are none); a fixed array the elements only;
an empty message one uint8. Anything else (another byte order, XCDR2, wide strings) is ``Unsupported``;
bytes that do not fit their type (cut short, a length prefix beyond the end, not CDR) are a
``DecodeError``.

Columnar decoding. Decoding small messages one at a time in Python (rosbags' ``deserialize_cdr``,
mcap_ros2) costs microseconds per message, a few MB/s on the workbench's streams. Messages of one
topic nearly always share one byte layout (same string lengths, same sequence lengths: every
FeaturePoints of an episode has 4 points and the same frame_id), so ``Program`` works the layout out
once, on one message, and decodes every message with that layout at once by numpy views at fixed byte
offsets. A *layout* is the list of leaf fields with their byte offsets in the message, plus the value
of every length prefix (of strings and sequences) it met on the way. Two messages of the same byte
length whose length prefixes all hold the same values have the same layout, because every offset after
a prefix depends only on the prefixes before it. Messages that do not share the first message's layout
get their own, so the result is exact for any mix; an unsupported encoding falls back to a per-message
deserialiser (rosbags').

Columns are named by field path (``header.stamp.sec``, ``pose.position.x``; elements of arrays of
messages as ``name[i].field``). A scalar field gives an array (n,), an array or sequence field an
array (n, count); when the count varies between messages, an object array (n,) of per-message arrays.
Strings give object arrays of ``str``.
"""

from __future__ import annotations

import struct
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from rosbags.interfaces import Nodetype

from vs_graph.convert import NS_PER_S

ENCAPSULATION = b"\x00\x01\x00\x00"
"""The encapsulation header of every message written here: little-endian plain CDR (XCDR1), no options."""
LITTLE_ENDIAN = ENCAPSULATION[:2]
"""The representation identifier of little-endian plain CDR, the only one read here."""
HEADER_SIZE = len(ENCAPSULATION)

PRIMITIVES = {
    "bool": np.dtype("?"),
    "byte": np.dtype("u1"),
    "char": np.dtype("u1"),
    "int8": np.dtype("i1"),
    "uint8": np.dtype("u1"),
    "int16": np.dtype("<i2"),
    "uint16": np.dtype("<u2"),
    "int32": np.dtype("<i4"),
    "uint32": np.dtype("<u4"),
    "int64": np.dtype("<i8"),
    "uint64": np.dtype("<u8"),
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
}
"""ROS 2 primitive types and their little-endian numpy dtypes (char is uint8 in ROS 2)."""

TIME = struct.Struct("<iI")
"""builtin_interfaces/Time: sec, nanosec (the stamp of a std_msgs/Header, the time of a Clock)."""
_U32 = struct.Struct("<I")
_U32_DTYPE = PRIMITIVES["uint32"]
_F64_DTYPE = PRIMITIVES["float64"]


class DecodeError(ValueError):
    """Bytes that do not fit their type: too short, a length prefix beyond the end, not CDR."""


class Unsupported(DecodeError):
    """A type or an encoding this codec does not read (another byte order, XCDR2, wide strings, a type
    without definition); ``Program`` falls back to its per-message deserialiser for such bytes."""


def bad_nanosec(nanosec: int) -> DecodeError:
    """builtin_interfaces/Time counts nanosec below one second: another value is no time (its stamp would
    alias another and could not be written back: sec + 4 overflows int32)."""
    return DecodeError(f"stamp nanosec {nanosec} is not below {NS_PER_S}")


def align(pos: int, size: int) -> int:
    """Byte offset ``pos`` of a message (its body starting at HEADER_SIZE) aligned up to ``size``."""
    return pos + (HEADER_SIZE - pos) % size


def check_header(buf: bytes | memoryview) -> None:
    """DecodeError unless ``buf`` starts with the header of little-endian plain CDR (Unsupported for
    another representation)."""
    if len(buf) < HEADER_SIZE:
        raise DecodeError(f"{len(buf)} bytes, shorter than the CDR encapsulation header")
    if buf[0:2] != LITTLE_ENDIAN:
        raise Unsupported(f"CDR representation {bytes(buf[0:2]).hex()} (only little-endian XCDR1, 0001)")


# --- one message ----------------------------------------------------------------------------------

class Writer:
    """Serialises one message field by field, in the order of its definition; ``bytes()`` at the end."""

    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = (HEADER_SIZE - len(self.buf)) % n
        if pad:
            self.buf += b"\x00" * pad

    def pack(self, st: struct.Struct, *values, align: int = 4) -> None:
        """The values of ``st`` after aligning to ``align`` bytes (the size of its first primitive; ``st``
        lays out the rest, so its fields must need no padding between them)."""
        self.align(align)
        self.buf += st.pack(*values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """A std_msgs/Header (builtin_interfaces/Time, then the frame id): the first field of most messages."""
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        self.align(4)
        self.buf += TIME.pack(sec, nanosec)
        self.string(frame_id)

    def u8(self, value: int) -> None:
        self.buf.append(value & 0xFF)

    def string(self, text: str) -> None:
        data = text.encode()
        self.align(4)
        self.buf += _U32.pack(len(data) + 1) + data + b"\x00"

    def f64seq(self, values) -> None:
        """A sequence<float64> of ``values`` (any shape, flattened)."""
        values = np.ascontiguousarray(values, dtype=_F64_DTYPE).ravel()
        self.align(4)
        self.buf += _U32.pack(values.size)
        if values.size:
            self.align(8)
            self.buf += values.tobytes()

    def bytes(self) -> bytes:
        return bytes(self.buf)


class Reader:
    """Deserialises one message field by field, in the order of its definition; DecodeError when the
    bytes end before the fields do."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes):
        if len(data) < HEADER_SIZE or data[0] != 0 or data[1] != 1:  # not LITTLE_ENDIAN (cheaper than a slice)
            check_header(data)
        self.data = data
        self.pos = HEADER_SIZE

    def align(self, n: int) -> None:
        self.pos += (HEADER_SIZE - self.pos) % n

    def unpack(self, st: struct.Struct, align: int = 4) -> tuple:
        self.align(align)
        try:
            values = st.unpack_from(self.data, self.pos)
        except struct.error:
            raise self._short(st.size) from None
        self.pos += st.size
        return values

    def header(self) -> tuple[int, str]:
        """A std_msgs/Header as (stamp [ns], frame id); DecodeError for a nanosec of a second or more."""
        sec, nanosec = self.unpack(TIME)
        if nanosec >= NS_PER_S:
            raise bad_nanosec(nanosec)
        return sec * NS_PER_S + nanosec, self.string()

    def u8(self) -> int:
        if self.pos >= len(self.data):
            raise self._short(1)
        value = self.data[self.pos]
        self.pos += 1
        return value

    def string(self) -> str:
        (n,) = self.unpack(_U32)
        if n < 1 or self.pos + n > len(self.data):
            if n < 1:
                raise DecodeError(f"string length prefix 0 at byte {self.pos - 4} (it counts the terminating NUL)")
            raise self._short(n)
        try:
            text = self.data[self.pos:self.pos + n - 1].decode()
        except UnicodeDecodeError as exc:
            raise DecodeError(f"string at byte {self.pos} is not UTF-8: {exc.reason}") from None
        self.pos += n
        return text

    def f64seq(self) -> np.ndarray:
        """A sequence<float64> as a float array (n,)."""
        (n,) = self.unpack(_U32)
        if not n:
            return np.zeros(0)
        self.align(8)
        if self.pos + 8 * n > len(self.data):
            raise self._short(8 * n)
        out = np.frombuffer(self.data, dtype=_F64_DTYPE, count=n, offset=self.pos).astype(float)
        self.pos += 8 * n
        return out

    def _short(self, n: int) -> DecodeError:
        return DecodeError(f"message of {len(self.data)} bytes ends inside its fields ({n} bytes wanted at byte "
                           f"{self.pos})")


# --- many messages of one type: columns -----------------------------------------------------------

@dataclass(frozen=True)
class Leaf:
    """One leaf field of a layout: ``count`` values of ``dtype`` at byte ``offset`` of the message;
    ``kind`` is ``scalar``, ``array`` (fixed or sequence: column (n, count)) or ``string``."""

    path: str
    offset: int
    dtype: np.dtype | None
    count: int
    kind: str


@dataclass(frozen=True)
class Layout:
    """Leaves of one message and its length prefixes as (offset, value) pairs."""

    leaves: tuple[Leaf, ...]
    prefixes: tuple[tuple[int, int], ...]
    size: int


class Program:
    """The columnar decoder of one message type, from its field definitions (a rosbags ``Typesdict``).

    ``fielddefs`` maps every type name the message needs (nested ones included) to
    ``(constants, fields)`` as rosbags' ``get_types_from_msg`` returns them; ``deserialize`` is the
    per-message fallback (bytes -> message object), e.g. a rosbags ``Typestore.deserialize_cdr``
    bound to the type.
    """

    def __init__(self, msgtype: str, fielddefs: dict, deserialize=None):
        self.msgtype = msgtype
        self.fielddefs = fielddefs
        self.deserialize = deserialize
        if msgtype not in fielddefs:
            raise Unsupported(f"no definition of {msgtype}")
        self._check(msgtype, set())

    def _check(self, name: str, seen: set) -> None:
        """Every nested type is defined (KeyError otherwise would surface mid-decoding)."""
        if name in seen:
            return
        seen.add(name)
        if name not in self.fielddefs:
            raise Unsupported(f"no definition of {name}")
        for _, (kind, arg) in self.fielddefs[name][1]:
            for sub in _named_types(kind, arg):
                self._check(sub, seen)

    # --- layouts ----------------------------------------------------------------------------------

    def layout(self, buf: bytes | memoryview) -> Layout:
        """The layout of one serialised message (with its 4-byte encapsulation header)."""
        try:
            check_header(buf)
        except DecodeError as exc:
            raise type(exc)(f"{self.msgtype}: {exc}") from None
        leaves: list[Leaf] = []
        prefixes: list[tuple[int, int]] = []
        end = self._walk(self.msgtype, memoryview(buf), HEADER_SIZE, "", leaves, prefixes)
        if end > len(buf):
            raise DecodeError(f"{self.msgtype}: message of {len(buf)} bytes ends inside its fields")
        return Layout(tuple(leaves), tuple(prefixes), end)

    def _walk(self, name: str, buf: memoryview, pos: int, path: str, leaves: list, prefixes: list) -> int:
        fields = self.fielddefs[name][1]
        if not fields:  # an empty ROS 2 message carries one uint8
            return pos + 1
        for fname, (kind, arg) in fields:
            p = f"{path}.{fname}" if path else fname
            if kind == Nodetype.BASE:
                pos = self._base(arg[0], buf, pos, p, leaves, prefixes, "scalar", 1)
            elif kind == Nodetype.NAME:
                pos = self._walk(arg, buf, pos, p, leaves, prefixes)
            elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                (sub_kind, sub_arg), count = arg
                if kind == Nodetype.SEQUENCE:
                    pos = align(pos, 4)
                    count = _u32(buf, pos)
                    prefixes.append((pos, count))
                    pos += 4
                if sub_kind == Nodetype.BASE and sub_arg[0] in PRIMITIVES:
                    pos = self._base(sub_arg[0], buf, pos, p, leaves, prefixes, "array", count)
                elif sub_kind == Nodetype.BASE:  # strings
                    for i in range(count):
                        pos = self._base(sub_arg[0], buf, pos, f"{p}[{i}]", leaves, prefixes, "scalar", 1)
                elif sub_kind == Nodetype.NAME:
                    for i in range(count):
                        pos = self._walk(sub_arg, buf, pos, f"{p}[{i}]", leaves, prefixes)
                else:
                    raise Unsupported(f"{name}.{fname}: nested arrays")
            else:
                raise Unsupported(f"{name}.{fname}: node type {kind}")
        return pos

    @staticmethod
    def _base(typ: str, buf: memoryview, pos: int, path: str, leaves: list, prefixes: list, kind: str, count: int) -> int:
        if typ == "string":
            pos = align(pos, 4)
            n = _u32(buf, pos)
            if n < 1:
                raise DecodeError(f"{path}: string length prefix 0 (it counts the terminating NUL)")
            prefixes.append((pos, n))
            leaves.append(Leaf(path, pos + 4, None, n - 1, "string"))
            return pos + 4 + n
        dtype = PRIMITIVES.get(typ)
        if dtype is None:
            raise Unsupported(f"{path}: type {typ}")
        if count == 0:  # an empty sequence: no padding after its count
            leaves.append(Leaf(path, pos, dtype, 0, kind))
            return pos
        pos = align(pos, dtype.itemsize)
        leaves.append(Leaf(path, pos, dtype, count, kind))
        return pos + dtype.itemsize * count

    # --- decoding ---------------------------------------------------------------------------------

    def decode(self, data: bytes | memoryview, starts: np.ndarray, lengths: np.ndarray,
               fields: Collection[str] | None = None) -> dict[str, np.ndarray]:
        """Columns of the messages at ``data[starts[i]:starts[i] + lengths[i]]`` (in that order).

        ``fields``: the paths to decode (a path also selects the fields under it: ``header.stamp``
        gives ``header.stamp.sec`` and ``header.stamp.nanosec``); None or a set holding "*": all."""
        if fields is not None and "*" in fields:
            fields = None
        keep = _selector(fields)
        starts = np.asarray(starts, dtype=np.int64)
        lengths = np.asarray(lengths, dtype=np.int64)
        n = starts.size
        if n == 0:
            return {}
        raw = np.frombuffer(data, dtype=np.uint8)
        parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        sizes, inverse = np.unique(lengths, return_inverse=True)
        for g, size in enumerate(sizes):
            rows = np.flatnonzero(inverse == g)
            self._decode_group(raw, data, starts, int(size), rows, parts, keep)
        return _merge(parts, n)

    def _decode_group(self, raw: np.ndarray, data, starts: np.ndarray, size: int, rows: np.ndarray, parts: list,
                      keep) -> None:
        """Decode ``rows`` (messages of ``size`` bytes), peeling off one layout at a time."""
        while rows.size:
            first = int(starts[rows[0]])
            try:
                layout = self.layout(memoryview(data)[first:first + size])
            except Unsupported:
                cols = self._fallback(data, starts[rows], size)
                parts.append((rows, {p: c for p, c in cols.items() if keep(p)}))
                return
            block = _rows_view(raw, starts[rows], size)
            same = np.all(block[:, 0:2] == block[0, 0:2], axis=1)
            for offset, value in layout.prefixes:
                same &= block[:, offset:offset + 4].view(_U32_DTYPE)[:, 0] == value
            if not same.all():
                block = block[same]
            parts.append((rows[same], _columns(block, layout, keep)))
            rows = rows[~same]

    def _fallback(self, data, starts: np.ndarray, size: int) -> dict[str, np.ndarray]:
        """Per-message decoding with ``self.deserialize``, flattened to the same column paths."""
        if self.deserialize is None:
            raise Unsupported(f"{self.msgtype}: no per-message decoder for this encoding")
        rows = []
        for s in starts:
            s = int(s)
            try:
                msg = self.deserialize(bytes(memoryview(data)[s:s + size]))
            except Exception as exc:  # rosbags raises several types for malformed data
                raise DecodeError(f"{self.msgtype}: {exc}") from None
            flat: dict = {}
            self._flatten(self.msgtype, msg, "", flat)
            rows.append(flat)
        out = {}
        for path in rows[0]:
            values = [r.get(path) for r in rows]
            out[path] = _stack(values)
        return out

    def _flatten(self, name: str, msg, path: str, out: dict) -> None:
        for fname, (kind, arg) in self.fielddefs[name][1]:
            p = f"{path}.{fname}" if path else fname
            value = getattr(msg, fname)
            if kind == Nodetype.BASE:
                out[p] = value
            elif kind == Nodetype.NAME:
                self._flatten(arg, value, p, out)
            else:
                (sub_kind, sub_arg), _ = arg
                if sub_kind == Nodetype.BASE and sub_arg[0] in PRIMITIVES:
                    out[p] = np.asarray(value, dtype=PRIMITIVES[sub_arg[0]].newbyteorder("="))
                elif sub_kind == Nodetype.BASE:
                    for i, item in enumerate(value):
                        out[f"{p}[{i}]"] = item
                else:
                    for i, item in enumerate(value):
                        self._flatten(sub_arg, item, f"{p}[{i}]", out)


def _named_types(kind, arg) -> list[str]:
    if kind == Nodetype.NAME:
        return [arg]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        (sub_kind, sub_arg), _ = arg
        return [sub_arg] if sub_kind == Nodetype.NAME else []
    return []


def _u32(buf: memoryview, pos: int) -> int:
    if pos + 4 > len(buf):
        raise DecodeError(f"length prefix at byte {pos} beyond the message end ({len(buf)} bytes)")
    return int.from_bytes(buf[pos:pos + 4], "little")


def _selector(fields: Collection[str] | None):
    """path -> bool: whether ``path`` is one of ``fields`` or lies under one of them."""
    if fields is None:
        return lambda path: True
    wanted = frozenset(fields)

    def keep(path: str) -> bool:
        if path in wanted:
            return True
        for i, c in enumerate(path):
            if c in ".[" and path[:i] in wanted:
                return True
        return False

    return keep


def _columns(block: np.ndarray, layout: Layout, keep) -> dict[str, np.ndarray]:
    """The leaves of ``layout`` that ``keep`` selects, read from ``block`` (n, size) uint8, one message a row."""
    out = {}
    n = block.shape[0]
    for leaf in layout.leaves:
        if not keep(leaf.path):
            continue
        if leaf.kind == "string":
            if leaf.count == 0:
                col = np.full(n, "", dtype=object)
            else:  # few distinct values in practice (frame ids, labels): decode each once
                raw = np.ascontiguousarray(block[:, leaf.offset:leaf.offset + leaf.count]).view(f"S{leaf.count}")[:, 0]
                distinct, inverse = np.unique(raw, return_inverse=True)
                text = np.array([v.decode("utf-8", "replace") for v in distinct.tolist()], dtype=object)
                col = text[inverse.ravel()]
            out[leaf.path] = col
            continue
        nbytes = leaf.dtype.itemsize * leaf.count
        values = np.ascontiguousarray(block[:, leaf.offset:leaf.offset + nbytes]).view(leaf.dtype)
        values = values.astype(leaf.dtype.newbyteorder("="), copy=False)
        out[leaf.path] = values[:, 0] if leaf.kind == "scalar" else values.reshape(n, leaf.count)
    return out


def _rows_view(raw: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """The messages of ``size`` bytes at ``starts`` as rows (n, size) of ``raw``: a strided view when
    they are evenly spaced (a writer repeating the same records every step), else a gathered copy."""
    n = starts.size
    if size == 0:
        return np.zeros((n, 0), dtype=np.uint8)
    if n > 1:
        step = int(starts[1] - starts[0])
        if step >= size and np.all(np.diff(starts) == step):
            return np.lib.stride_tricks.as_strided(raw[int(starts[0]):], shape=(n, size), strides=(step, 1),
                                                   writeable=False)
    elif n == 1:
        return raw[int(starts[0]):int(starts[0]) + size][None]
    return raw[starts[:, None] + np.arange(size)]


def _stack(values: list) -> np.ndarray:
    """Per-message values as one column: stacked when they share a shape, else an object array."""
    if all(isinstance(v, np.ndarray) for v in values):
        if len({v.shape for v in values}) == 1:
            return np.stack(values)
    elif all(isinstance(v, (bool, int, float, np.number)) for v in values):
        return np.asarray(values)
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


def _merge(parts: list[tuple[np.ndarray, dict[str, np.ndarray]]], n: int) -> dict[str, np.ndarray]:
    """Columns of the groups ``parts`` (row indices, columns) as columns of all n rows in order."""
    if len(parts) == 1 and parts[0][0].size == n and np.array_equal(parts[0][0], np.arange(n)):
        return parts[0][1]
    paths: list[str] = []
    for _, cols in parts:
        paths.extend(p for p in cols if p not in paths)
    out = {}
    for path in paths:
        pieces = [(rows, cols.get(path)) for rows, cols in parts]
        shapes = {None if c is None else (c.dtype.kind == "O", c.shape[1:]) for _, c in pieces}
        if len(shapes) == 1 and None not in shapes:
            first = pieces[0][1]
            col = np.empty((n,) + first.shape[1:], dtype=np.result_type(*[c for _, c in pieces]))
            for rows, c in pieces:
                col[rows] = c
        else:
            col = np.empty(n, dtype=object)
            for rows, c in pieces:
                for r, i in enumerate(rows):
                    col[i] = None if c is None else c[r]
        out[path] = col
    return out

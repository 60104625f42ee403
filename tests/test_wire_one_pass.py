"""The metrics node's decoders in vs_graph.wire read bytes that fit in one pass: on valid messages and on
the same messages cut short, with bytes overwritten or length prefixes changed, each gives what the
field-by-field reading with ``cdr.Reader`` gives (the oracle below): the same values, or a DecodeError
with the same text."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from vs_graph import cdr, wire

pytestmark = pytest.mark.unit

_U32, _U32X2, _F64, _VEC7 = struct.Struct("<I"), struct.Struct("<II"), struct.Struct("<d"), struct.Struct("<7d")


def _f64s(r: cdr.Reader) -> tuple:
    (n,) = r.unpack(_U32)
    if not n:
        return ()
    if n > len(r.data):
        raise cdr.DecodeError(f"sequence of {n} float64 in a message of {len(r.data)} bytes")
    return r.unpack(struct.Struct(f"<{n}d"), align=8)


def feature_floats(data):
    r = cdr.Reader(data)
    stamp, frame = r.header()
    episode, iteration = r.unpack(_U32X2)
    return wire.FeatureFloats(stamp, frame, episode, iteration, _f64s(r), _f64s(r), _f64s(r))


def status(data):
    r = cdr.Reader(data)
    stamp, frame = r.header()
    code, law_status = r.u8(), r.u8()
    method = r.string()
    episode, iteration = r.unpack(_U32X2)
    (error,) = r.unpack(_F64, align=8)
    return wire.Status(stamp, frame, code, law_status, method, episode, iteration, error, r.string())


def pose(data):
    r = cdr.Reader(data)
    stamp, frame = r.header()
    values = r.unpack(_VEC7, align=8)
    return stamp, frame, values[:3], values[3:]


def marker_stamp(data):
    r = cdr.Reader(data)
    (n,) = r.unpack(_U32)
    if not n:
        raise cdr.DecodeError("empty MarkerArray: no stamp")
    return r.header()[0]


FRAMES = ["", "a", "abc", "abcd", "camera_optical_frame", "straße"]


def messages(rng):
    """(decoder, oracle, valid bytes) of every kind, frames and lengths varied."""
    out = []
    for frame in FRAMES:
        stamp = int(rng.integers(0, 2**40))
        for n, depth in ((0, False), (1, True), (4, True), (4, False), (70, True)):
            u, v = rng.normal(size=n) * 300, rng.normal(size=n) * 300
            z = rng.uniform(0.1, 3, size=n) if depth else ()
            out.append((wire.decode_feature_floats, feature_floats,
                        wire.encode_features(stamp, frame, int(rng.integers(0, 2**32)), n, u, v, z)))
        for method, text in (("", ""), ("ibvs", "stale input: 0.2 s"), ("2.5d", "ü" * 5)):
            out.append((wire.decode_status, status,
                        wire.encode_status(stamp, frame, int(rng.integers(0, 256)), 3, method, 7, 99, rng.normal(), text)))
        out.append((wire.decode_pose, pose, wire.encode_pose(stamp, frame, rng.normal(size=3), rng.normal(size=4))))
        lines = [wire.Lines("path", 0, wire.LINE_STRIP, 0.01, (1.0, 0.0, 0.0, 1.0), rng.normal(size=(3, 3)))]
        out.append((wire.marker_array_stamp, marker_stamp, wire.encode_marker_array(stamp, frame, lines)))
    return out


def outcome(decode, data):
    """("value", the value with its floats as their bytes: bit for bit, NaN payloads and -0.0 included), or
    the DecodeError's type and text."""
    try:
        return "value", _bits(decode(data))
    except cdr.DecodeError as exc:
        return type(exc), str(exc)


def _bits(value):
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, tuple):
        if value and all(type(v) is float for v in value):
            return struct.pack(f"<{len(value)}d", *value)
        return type(value), tuple(_bits(v) for v in value)
    return value


def test_valid_messages_decode_to_the_oracles_values():
    for decode, oracle, data in messages(np.random.default_rng(0)):
        got = outcome(decode, data)
        assert got[0] == "value" and got == outcome(oracle, data), (decode.__name__, data)


def test_cut_short_overwritten_or_with_other_length_prefixes_as_the_oracle():
    rng = np.random.default_rng(1)
    checked = errors = 0
    for decode, oracle, data in messages(rng):
        cuts = range(len(data)) if len(data) < 200 else sorted(set(rng.integers(0, len(data), 40)) | {len(data) - 1})
        variants = [data[:n] for n in cuts]
        for _ in range(60):
            raw = bytearray(data)
            for at in rng.integers(0, len(raw), size=rng.integers(1, 4)):
                raw[at] = int(rng.integers(0, 256))
            variants.append(bytes(raw))
        for at in range(cdr.HEADER_SIZE, len(data) - 3, 4):  # the aligned words that may be length prefixes
            if _U32.unpack_from(data, at)[0] > len(data):
                continue
            for value in (0, 1, 2, 3, 5, 8, len(data), 2**32 - 1):
                variants.append(data[:at] + _U32.pack(value) + data[at + 4:])
        for raw in variants:
            want = outcome(oracle, raw)
            assert outcome(decode, raw) == want, (decode.__name__, raw, want)
            checked += 1
            errors += want[0] != "value"
    assert 0 < errors < checked  # both outcomes were exercised

"""vs_graph.cdr, the one codec: its rules against rosbags' serialiser, the nodes' per-message codec
(vs_graph.wire) and the bag reader's columnar decoder agreeing on every message the graph sends, and
bytes that are not the message (cut short, garbage, another byte order) raising DecodeError.
rclpy's own serialisation as the oracle of every wire message: test_wire.py (node tier)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from vs_graph import cdr, wire
from vs_graph.typestore import project_typestore

pytestmark = pytest.mark.unit

U = np.array([-0.0, 120.5, -3e5, 7.25])
V = np.array([1.0, -2.0, 1e-300, 640.0])
DEPTH = np.array([1.4, 1.5, 0.9, 2.0])
XI = (0.25, -1e-300, 3.0, -0.5, 0.0, 1.0)
POSITION, QUATERNION = (0.1, -2.5, 3e-17), (0.0, 0.7071067811865476, 0.0, 0.7071067811865475)
STAMP = 1_031_250_007


def _stamp(frame: str) -> dict:
    return {"header.stamp.sec": STAMP // 10**9, "header.stamp.nanosec": STAMP % 10**9, "header.frame_id": frame}


# (type, bytes written by wire, the columns every message decodes to, wire's decoder or None)
MESSAGES = {
    "features": ("vs_interfaces/msg/FeaturePoints", wire.encode_features(STAMP, "camera_optical_frame", 4_000_000_000,
                                                                         17, U, V, DEPTH),
                 {**_stamp("camera_optical_frame"), "episode": 4_000_000_000, "iteration": 17, "u": U, "v": V,
                  "depth": DEPTH}, wire.decode_features),
    "features_no_depth": ("vs_interfaces/msg/FeaturePoints", wire.encode_features(STAMP, "c", 1, 2, U[:3], V[:3]),
                          {**_stamp("c"), "episode": 1, "iteration": 2, "u": U[:3], "v": V[:3], "depth": np.zeros(0)},
                          wire.decode_features),
    "features_empty": ("vs_interfaces/msg/FeaturePoints", wire.encode_features(STAMP, "", 0, 0, [], []),
                       {**_stamp(""), "episode": 0, "iteration": 0, "u": np.zeros(0), "v": np.zeros(0),
                        "depth": np.zeros(0)}, wire.decode_features),
    "clock": ("rosgraph_msgs/msg/Clock", wire.encode_clock(STAMP),
              {"clock.sec": STAMP // 10**9, "clock.nanosec": STAMP % 10**9}, wire.decode_clock),
    "pose": ("geometry_msgs/msg/PoseStamped", wire.encode_pose(STAMP, "goal", POSITION, QUATERNION),
             {**_stamp("goal"), **{f"pose.position.{a}": c for a, c in zip("xyz", POSITION)},
              **{f"pose.orientation.{a}": c for a, c in zip("xyzw", QUATERNION)}}, wire.decode_pose),
    "twist_stamped": ("geometry_msgs/msg/TwistStamped", wire.encode_twist_stamped(STAMP, "abc", XI),
                      {**_stamp("abc"), **{f"twist.{p}.{a}": XI[3 * i + j] for i, p in enumerate(("linear", "angular"))
                                           for j, a in enumerate("xyz")}}, wire.decode_twist_stamped),
    "twist": ("geometry_msgs/msg/Twist", wire.encode_twist(XI),
              {f"{p}.{a}": XI[3 * i + j] for i, p in enumerate(("linear", "angular")) for j, a in enumerate("xyz")},
              None),
    "status": ("vs_interfaces/msg/ControllerStatus",
               wire.encode_status(STAMP, "camera_optical_frame", 30, 3, "2.5d", 12, 345, 1.5e-3, "no valid decomposition"),
               {**_stamp("camera_optical_frame"), "code": 30, "law_status": 3, "method": "2.5d", "episode": 12,
                "iteration": 345, "error_px": 1.5e-3, "message": "no valid decomposition"}, wire.decode_status),
    "progress": ("vs_interfaces/msg/EpisodeProgress", wire.encode_progress(STAMP, 3, 299, "no_valid_decomposition", 0.75),
                 {**_stamp(""), "episode": 3, "iteration": 299, "halt_reason": "no_valid_decomposition",
                  "error_px": 0.75}, wire.decode_progress),
}
DECODERS = {name: m for name, m in MESSAGES.items() if m[3] is not None}


def test_writer_and_reader_follow_rosbags_on_alignment_strings_and_empty_sequences():
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("uint8 a\nfloat64[] b\nstring c\nuint8 d\nfloat64 e\nuint32 f", "test_msgs/msg/Mixed"))
    Mixed = store.types["test_msgs/msg/Mixed"]
    f64, u32 = struct.Struct("<d"), struct.Struct("<I")
    for b in ([], [1.0], [0.5, -2.0, 3.0]):
        for c in ("", "a", "abc", "abcd", "straße"):
            w = cdr.Writer()
            w.u8(1)
            w.f64seq(b)
            w.string(c)
            w.u8(7)
            w.pack(f64, 2.5, align=8)
            w.pack(u32, 9)
            expected = bytes(store.serialize_cdr(Mixed(a=1, b=np.array(b, float), c=c, d=7, e=2.5, f=9), Mixed.__msgtype__))
            assert w.bytes() == expected, (b, c)
            r = cdr.Reader(expected)
            got = (r.u8(), r.f64seq().tolist(), r.string(), r.u8(), r.unpack(f64, align=8)[0], r.unpack(u32)[0])
            assert got == (1, b, c, 7, 2.5, 9) and r.pos == len(expected)


@pytest.mark.parametrize("name", MESSAGES)
def test_the_columnar_decoder_reads_what_wire_writes(name):
    """Both halves of the codec agree: wire's bytes, three in a row, decode in columns to the values written."""
    msgtype, data, expected, _ = MESSAGES[name]
    program = cdr.Program(msgtype, project_typestore().fielddefs)
    cols = program.decode(data * 3, np.arange(3) * len(data), np.full(3, len(data)))
    assert set(cols) == set(expected)
    for field, value in expected.items():
        for i in range(3):
            if isinstance(value, np.ndarray):
                assert np.asarray(cols[field][i]).tobytes() == value.tobytes(), (field, i)  # bit for bit, -0.0 too
            else:
                assert cols[field][i] == value, (field, i)


@pytest.mark.parametrize("name", DECODERS)
def test_bytes_cut_short_are_a_decode_error(name):
    msgtype, data, _, decode = MESSAGES[name]
    program = cdr.Program(msgtype, project_typestore().fielddefs)
    decode(data)
    for n in range(len(data)):
        with pytest.raises(cdr.DecodeError):
            decode(data[:n])
        with pytest.raises(cdr.DecodeError):
            program.layout(data[:n])
    for n in range(12):
        with pytest.raises(cdr.DecodeError):
            wire.stamp_of(data[:n])


@pytest.mark.parametrize("name", DECODERS)
def test_garbage_decodes_or_is_a_decode_error_never_another_exception(name):
    """Random bytes overwritten in a valid message: whatever a decoder makes of them, it raises no
    other exception than DecodeError (a node catches that one)."""
    _, data, _, decode = MESSAGES[name]
    rng = np.random.default_rng(len(data))
    errors = 0
    for _ in range(400):
        raw = bytearray(data)
        at = rng.integers(cdr.HEADER_SIZE, len(raw), size=rng.integers(1, 4))
        for i in at:
            raw[i] = int(rng.integers(0, 256))
        try:
            decode(bytes(raw))
        except cdr.DecodeError:
            errors += 1
    assert errors > 0 or name == "clock"  # any 8 bytes are a Clock


@pytest.mark.parametrize("name", DECODERS)
def test_another_byte_order_or_no_cdr_header_is_refused(name):
    msgtype, data, _, decode = MESSAGES[name]
    program = cdr.Program(msgtype, project_typestore().fielddefs)
    for head in (b"\x00\x00", b"\x00\x03", b"\x01\x00", b"\xff\xff"):
        with pytest.raises(cdr.Unsupported, match="representation"):
            decode(head + data[2:])
        with pytest.raises(cdr.Unsupported):
            program.layout(head + data[2:])
        with pytest.raises(cdr.Unsupported, match="no per-message decoder"):
            program.decode(head + data[2:], [0], [len(data)])


def test_bad_length_prefixes_and_text_are_decode_errors():
    good = wire.encode_status(5, "camera_optical_frame", 0, 0, "pcsh", 1, 2, 0.5, "")
    at = cdr.HEADER_SIZE + 8  # the frame_id's length prefix, after the stamp
    for prefix, what in ((0, "terminating NUL"), (0xFFFFFFFF, "ends inside"), (len(good), "ends inside")):
        with pytest.raises(cdr.DecodeError, match=what):
            wire.decode_status(good[:at] + struct.pack("<I", prefix) + good[at + 4:])
    with pytest.raises(cdr.DecodeError, match="UTF-8"):
        wire.decode_status(good.replace(b"camera", b"cam\xe9ra"))  # latin-1
    features = wire.encode_features(5, "", 0, 0, U, V)
    at = cdr.HEADER_SIZE + 24  # u's count: after the stamp, the frame_id "" (5 bytes, padded to 8), episode, iteration
    assert struct.unpack_from("<I", features, at) == (4,)
    with pytest.raises(cdr.DecodeError, match="ends inside"):
        wire.decode_features(features[:at] + struct.pack("<I", 10**9) + features[at + 4:])
    assert math.isnan(wire.decode_status(wire.encode_status(0, "", 0, 0, "", 0, 0, math.nan, "")).error_px)


@pytest.mark.parametrize("name", DECODERS)
def test_a_stamp_with_a_nanosec_of_a_second_or_more_is_a_decode_error(name):
    """builtin_interfaces/Time keeps nanosec below 1e9. sec = 2**31 - 1 with nanosec = 1e9 decoded to a stamp
    that no Time can hold: the controller node answering it (stale, stamped with it) raised struct.error
    out of its callback and died."""
    _, data, _, decode = MESSAGES[name]
    for nanosec in (10**9, 2**32 - 1):
        bad = data[:8] + struct.pack("<I", nanosec) + data[12:]
        with pytest.raises(cdr.DecodeError, match=f"nanosec {nanosec} is not below"):
            decode(bad)
        with pytest.raises(cdr.DecodeError, match="nanosec"):
            wire.stamp_of(bad)
    top = data[:4] + struct.pack("<iI", 2**31 - 1, 10**9 - 1) + data[12:]
    assert wire.stamp_of(top) == (2**31 - 1) * 10**9 + 10**9 - 1
    assert wire.stamp_of(wire.encode_clock(wire.stamp_of(top))) == wire.stamp_of(top)  # and it can be written back

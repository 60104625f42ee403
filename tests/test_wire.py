"""vs_graph.wire: every per-step message, both ways, against rclpy's own CDR serialisation."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from vs_interfaces.msg import ControllerStatus, EpisodeProgress, FeaturePoints

from vs_graph import cdr, wire
from vs_graph.convert import stamp_ns, to_stamp

pytestmark = pytest.mark.node

FRAMES = ["", "a", "abc", "abcd", "camera_optical_frame", "x" * 13]
STAMPS = [0, 1, 1_031_250_000, 2**31 * 1_000_000_000 - 1]


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("n, with_depth", [(0, False), (1, True), (4, True), (4, False), (7, True), (100, True)])
def test_feature_points(frame, n, with_depth):
    rng = np.random.default_rng(n + len(frame))
    u, v = rng.normal(size=n) * 300, rng.normal(size=n) * 300
    depth = rng.uniform(0.1, 3, size=n) if with_depth else np.zeros(0)
    if n:
        u[0] = -0.0
    for stamp in STAMPS:
        msg = FeaturePoints(episode=4_000_000_000, iteration=17, u=u.tolist(), v=v.tolist(), depth=depth.tolist())
        msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame
        data = wire.encode_features(stamp, frame, 4_000_000_000, 17, u, v, depth)
        assert deserialize_message(data, FeaturePoints) == msg
        got = wire.decode_features(serialize_message(msg))
        assert (got.stamp, got.frame_id, got.episode, got.iteration) == (stamp, frame, 4_000_000_000, 17)
        for a, b in ((got.u, u), (got.v, v), (got.depth, depth)):
            assert a.tobytes() == np.asarray(b, float).tobytes()  # bit for bit, -0.0 included
        floats = wire.decode_feature_floats(serialize_message(msg))
        assert floats[:4] == (stamp, frame, 4_000_000_000, 17)
        for a, b in ((floats.u, u), (floats.v, v), (floats.depth, depth)):
            assert type(a) is tuple and np.array(a, float).tobytes() == np.asarray(b, float).tobytes()


def test_non_finite_values_travel():
    data = wire.encode_features(5, "c", 0, 0, [math.nan, math.inf], [-math.inf, 1.0], [])
    msg = deserialize_message(data, FeaturePoints)
    assert math.isnan(msg.u[0]) and msg.u[1] == math.inf and msg.v[0] == -math.inf


@pytest.mark.parametrize("stamp", STAMPS)
def test_clock(stamp):
    assert deserialize_message(wire.encode_clock(stamp), Clock).clock == to_stamp(stamp)
    assert wire.decode_clock(serialize_message(Clock(clock=to_stamp(stamp)))) == stamp


@pytest.mark.parametrize("frame", FRAMES)
def test_pose(frame):
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = to_stamp(123_456_789_012), frame
    p, q = (0.1, -2.5, 3e-17), (0.0, 0.7071067811865476, 0.0, 0.7071067811865475)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q
    assert deserialize_message(wire.encode_pose(123_456_789_012, frame, p, q), PoseStamped) == msg
    assert wire.decode_pose(serialize_message(msg)) == (123_456_789_012, frame, p, q)


@pytest.mark.parametrize("frame", FRAMES)
def test_twists(frame):
    xi = (0.25, -1e-300, 3.0, -0.5, 0.0, 1.0)
    msg = TwistStamped()
    msg.header.stamp, msg.header.frame_id = to_stamp(99), frame
    t = msg.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = xi
    data = wire.encode_twist_stamped(99, frame, xi)
    assert deserialize_message(data, TwistStamped) == msg
    stamp, got_frame, got = wire.decode_twist_stamped(serialize_message(msg))
    assert (stamp, got_frame, tuple(got)) == (99, frame, xi)
    assert wire.stamp_of(data) == 99
    assert deserialize_message(wire.encode_twist(xi), Twist) == msg.twist


@pytest.mark.parametrize("method, text", [("ibvs", ""), ("2.5d", "features older than 0.25 s"), ("pcsh", "x" * 5)])
def test_controller_status(method, text):
    msg = ControllerStatus(code=ControllerStatus.LAW_FAILURE, law_status=3, method=method, episode=12, iteration=345,
                           error_px=1.5e-3, message=text)
    msg.header.stamp, msg.header.frame_id = to_stamp(7_000_000_001), "camera_optical_frame"
    data = wire.encode_status(7_000_000_001, "camera_optical_frame", 30, 3, method, 12, 345, 1.5e-3, text)
    assert deserialize_message(data, ControllerStatus) == msg
    got = wire.decode_status(serialize_message(msg))
    assert got == wire.Status(7_000_000_001, "camera_optical_frame", 30, 3, method, 12, 345, 1.5e-3, text)
    nan = wire.decode_status(wire.encode_status(0, "", 0, 0, "", 0, 0, math.nan, ""))
    assert math.isnan(nan.error_px)


@pytest.mark.parametrize("halt", ["running", "success", "no_valid_decomposition"] + ["x" * n for n in range(9)])
def test_episode_progress(halt):
    msg = EpisodeProgress(episode=3, iteration=299, halt_reason=halt, error_px=0.75)
    msg.header.stamp = to_stamp(42)
    assert deserialize_message(wire.encode_progress(42, 3, 299, halt, 0.75), EpisodeProgress) == msg
    assert wire.decode_progress(serialize_message(msg)) == (42, 3, 299, halt, 0.75)
    assert stamp_ns(msg.header.stamp) == 42


def test_not_cdr_is_refused():
    with pytest.raises(cdr.Unsupported):
        wire.decode_features(b"\x00\x00\x00\x00" + bytes(40))


def test_both_feature_decoders_refuse_what_is_cut_short_or_counts_beyond_its_bytes():
    data = wire.encode_features(5, "camera", 1, 9, [1.0, 2.0], [3.0, 4.0], [1.5, 2.5])
    for end in range(len(data)):
        for decode in (wire.decode_features, wire.decode_feature_floats):
            with pytest.raises(cdr.DecodeError):
                decode(data[:end])
    at = data.index(bytes([2, 0, 0, 0]), 24)  # the count of u
    bad = data[:at] + (1 << 31).to_bytes(4, "little") + data[at + 4:]
    for decode in (wire.decode_features, wire.decode_feature_floats):
        with pytest.raises(cdr.DecodeError):
            decode(bad)


@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg"])
def test_twist_and_status_at_every_padding_are_writers_bytes_and_rclpys_message(frame):
    """The controller's two encoders (one struct.pack each) lay out every alignment phase as cdr.Writer does
    field by field (rclpy leaves its padding bytes unset, so its bytes are compared as messages)."""
    xi = (0.25, -1e-300, 3.0, -0.5, -0.0, 1.0)
    twist = TwistStamped()
    twist.header.stamp, twist.header.frame_id = to_stamp(7_000_000_001), frame
    t = twist.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = xi
    w = cdr.Writer()
    w.header(7_000_000_001, frame)
    w.pack(struct.Struct("<6d"), *xi, align=8)
    data = wire.encode_twist_stamped(7_000_000_001, frame, np.array(xi))
    assert data == w.bytes() and deserialize_message(data, TwistStamped) == twist
    for method, text in [("", ""), ("k", "é"), ("kd", "ab"), ("2.5d", "abc"), ("pcsh_", "x" * 9), ("switched", "s")]:
        msg = ControllerStatus(code=ControllerStatus.OK, law_status=2, method=method, episode=2**32 - 1, iteration=3,
                               error_px=-2.5e-7, message=text)
        msg.header.stamp, msg.header.frame_id = to_stamp(5), frame
        w = cdr.Writer()
        w.header(5, frame)
        w.u8(ControllerStatus.OK)
        w.u8(2)
        w.string(method)
        w.pack(struct.Struct("<II"), 2**32 - 1, 3)
        w.pack(struct.Struct("<d"), -2.5e-7, align=8)
        w.string(text)
        data = wire.encode_status(5, frame, ControllerStatus.OK, 2, method, 2**32 - 1, 3, -2.5e-7, text)
        assert data == w.bytes() and deserialize_message(data, ControllerStatus) == msg, (method, text)

"""The scene markers as the simulator encodes them: the scene encoder's frustum is frustum_points' and its
bytes decode to rclpy's MarkerArray of the scene, and marker arrays built from cached marker
bytes (wire._marker_parts) decode to rclpy's messages at every alignment.
"""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from vs_core.geometry import make_pose, so3_exp
from vs_core.scene import Scene
from vs_graph import wire
from vs_sim import scene_markers as sm
from vs_sim.scene_markers import CameraPath, SceneEncoder, frustum_points

pytestmark = pytest.mark.node


def test_scene_encoder_gives_frustum_points_and_the_scenes_marker_array():
    rng = np.random.default_rng(8)
    scene = Scene(focal_px=800.0, target_size_m=0.2, goal_depth_m=2.0)
    encoder, path = SceneEncoder(scene, "world"), CameraPath()
    for k in range(40):
        T = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
        path.add(T[:3, 3])
        assert np.array_equal(encoder.frustum(T), frustum_points(scene, T))
        arm = rng.normal(size=(7, 3)) if k % 2 else None
        data = encoder.encode(k * 1000, T, path, arm, first=k == 0)
        msg = deserialize_message(data, MarkerArray)
        lines = [wire.Lines("target", 0, wire.LINE_STRIP, sm.LINE_WIDTH_M, sm.TARGET_RGBA, sm.target_outline(scene)),
                 wire.Lines("frustum", 0, wire.LINE_LIST, sm.LINE_WIDTH_M, sm.FRUSTUM_RGBA, frustum_points(scene, T)),
                 wire.Lines("path", 0, wire.LINE_STRIP, sm.LINE_WIDTH_M, sm.PATH_RGBA, path.points())]
        if arm is not None:
            lines.append(wire.Lines("arm", 0, wire.LINE_STRIP, sm.ARM_WIDTH_M, sm.ARM_RGBA, arm))
        expected = [_rclpy_marker(k * 1000, "world", line) for line in lines]
        if k == 0:
            clear = Marker(action=wire.DELETE_ALL)
            clear.header = expected[0].header
            expected.insert(0, clear)
        assert msg == MarkerArray(markers=expected)
        assert [m.ns for m in msg.markers] == ["", "target", "frustum", "path"][k != 0:] + ["arm"] * (arm is not None)
        frustum = next(m for m in msg.markers if m.ns == "frustum")
        assert np.array_equal([[p.x, p.y, p.z] for p in frustum.points], frustum_points(scene, T))


def _rclpy_marker(stamp: int, frame: str, line: wire.Lines) -> Marker:
    m = Marker(ns=line.ns, id=line.id, type=line.kind, action=0)
    m.header.stamp, m.header.frame_id = Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame
    m.pose.orientation.w = 1.0
    m.scale.x = line.width
    m.color.r, m.color.g, m.color.b, m.color.a = (float(np.float32(c)) for c in line.rgba)  # as a Marker stores them
    m.points = [Point(x=x, y=y, z=z) for x, y, z in np.asarray(line.points, float).reshape(-1, 3).tolist()]
    return m


@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "world"])
def test_marker_arrays_from_cached_bytes_are_rclpys_messages_at_every_alignment(frame):
    rng = np.random.default_rng(len(frame))
    rgba = (0.25, 0.5, 0.75, 1.0)  # float32-exact, as a Marker's colour stores them
    stamp = 1_234_567_890_123
    for names in (("", "a"), ("ab", "abc"), ("abcd", "")):
        for counts in ((0, 1), (3, 0), (2, 5), (0, 0)):
            lines = [wire.Lines(ns, i, wire.LINE_STRIP + i % 2, 0.01 * (i + 1), rgba, rng.normal(size=(n, 3)))
                     for i, (ns, n) in enumerate(zip(names, counts))]
            for first in (False, True):
                msg = MarkerArray(markers=[_rclpy_marker(stamp, frame, line) for line in lines])
                if first:
                    clear = Marker(action=wire.DELETE_ALL)
                    clear.header.stamp, clear.header.frame_id = msg.markers[0].header.stamp, frame
                    msg.markers.insert(0, clear)
                data = wire.encode_marker_array(stamp, frame, lines, delete_all_first=first)
                assert deserialize_message(data, MarkerArray) == msg  # rclpy's own bytes pad with garbage
                assert len(data) == len(serialize_message(msg))

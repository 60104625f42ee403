"""The simulator's per-step shortcuts give what the general code gives: se3_exp and engine.measure of one
camera are their row of a batch bit for bit, the preallocated camera path keeps the centres the thinning
rule keeps, the scene encoder's frustum and bytes are frustum_points' and encode_scene's, and marker
arrays built from cached marker bytes are rclpy's messages at every alignment.
"""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from vs_core import engine
from vs_core.geometry import make_pose, se3_exp, so3_exp
from vs_core.scene import Scene
from vs_graph import wire
from vs_sim.scene_markers import MAX_PATH_POINTS, CameraPath, SceneEncoder, encode_scene, frustum_points

pytestmark = pytest.mark.unit


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


def test_se3_exp_of_one_twist_is_its_row_of_a_batch_bit_for_bit():
    rng = np.random.default_rng(5)
    scale = rng.choice([0.0, 1e-9, 1e-7, 1e-6, 1e-4, 0.1, 1.0, 3.0], size=(400, 1))
    xi = rng.normal(size=(400, 6)) * scale
    xi[0] = 0.0
    xi[1, 3:] = (1e-6, 0.0, 0.0)  # the small-angle threshold itself
    xi[2, 3:] = (np.pi, 0.0, 0.0)
    xi[3] = -0.0
    batch = se3_exp(xi)
    for i in range(len(xi)):
        assert _same(se3_exp(xi[i:i + 1])[0], batch[i]), i


@pytest.mark.parametrize("scene", [Scene(), Scene(sensor_width_px=640, sensor_height_px=480)], ids=["plane", "sensor"])
def test_measure_of_one_camera_is_its_row_of_a_batch_bit_for_bit(scene):
    rng = np.random.default_rng(6)
    T = make_pose(so3_exp(rng.normal(size=(200, 3)) * 0.4), rng.normal(size=(200, 3)) * 0.3 + (0.0, 0.0, -1.4))
    T[0] = make_pose(np.eye(3), np.array([0.0, 0.0, 0.0]))  # the target's plane through the camera: z = 0
    noise = rng.normal(size=(200, 4, 2)) * 3.0
    noise[1, 0] = np.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        batch = engine.measure(scene, T, noise)
        for i in range(len(T)):
            one = engine.measure(scene, T[i:i + 1], noise[i:i + 1])
            for got, want in ((one.f_true, batch.f_true), (one.f_measured, batch.f_measured), (one.z_true, batch.z_true)):
                assert _same(got, want[i:i + 1]), i


def test_camera_path_keeps_what_the_thinning_rule_keeps():
    """Reference: a list of every stride-th centre, halved (every other one) when over MAX_PATH_POINTS,
    the latest always last."""
    rng = np.random.default_rng(7)
    path, kept, stride = CameraPath(), [], 1
    assert path.points().shape == (0, 3)
    for count in range(5 * MAX_PATH_POINTS + 3):
        centre = rng.normal(size=3)
        path.add(centre)
        latest_kept = count % stride == 0
        if latest_kept:
            kept.append(centre)
            if len(kept) > MAX_PATH_POINTS:
                kept, stride = kept[::2], stride * 2
                latest_kept = kept[-1] is centre
        want = np.array(kept if latest_kept else [*kept, centre])
        got = path.points()
        assert np.array_equal(got, want), count
        assert len(got) <= MAX_PATH_POINTS + 1
    assert stride > 1


def test_scene_encoder_gives_frustum_points_and_encode_scenes_bytes():
    rng = np.random.default_rng(8)
    scene = Scene(focal_px=800.0, target_size_m=0.2, goal_depth_m=2.0)
    encoder, path = SceneEncoder(scene, "world"), CameraPath()
    for k in range(40):
        T = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
        path.add(T[:3, 3])
        assert np.array_equal(encoder.frustum(T), frustum_points(scene, T))
        arm = rng.normal(size=(7, 3)) if k % 2 else None
        data = encoder.encode(k * 1000, T, path, arm, first=k == 0)
        assert data == encode_scene(k * 1000, "world", scene, T, path, arm, first=k == 0)
        msg = deserialize_message(data, MarkerArray)
        assert [m.ns for m in msg.markers] == ["", "target", "frustum", "path"][k != 0:] + ["arm"] * (arm is not None)
        frustum = next(m for m in msg.markers if m.ns == "frustum")
        assert np.array_equal([[p.x, p.y, p.z] for p in frustum.points], frustum_points(scene, T))


def _rclpy_marker(stamp: int, frame: str, line: wire.Lines) -> Marker:
    m = Marker(ns=line.ns, id=line.id, type=line.kind, action=0)
    m.header.stamp, m.header.frame_id = Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame
    m.pose.orientation.w = 1.0
    m.scale.x = line.width
    m.color.r, m.color.g, m.color.b, m.color.a = line.rgba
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

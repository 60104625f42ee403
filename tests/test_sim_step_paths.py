"""The simulator's per-step shortcuts give what the general code gives: se3_exp, the free camera's move and
engine.measure of one camera are their row of a batch bit for bit, the quaternion on floats is the
matrix's, the encoders' lists of floats give their arrays' bytes, and the preallocated camera path keeps
the centres the thinning rule keeps. The scene encoder and the marker bytes:
tests/test_scene_marker_bytes.py (rclpy).
"""
from __future__ import annotations

import numpy as np
import pytest
from vs_core import engine
from vs_core.geometry import axis_rotation, make_pose, se3_exp, so3_exp
from vs_core.platforms import Free, PlatformState
from vs_core.scene import Scene
from vs_graph import wire
from vs_graph.convert import matrix_from_quaternion, quaternion_from_matrix
from vs_sim import scene_markers as sm
from vs_sim.scene_markers import MAX_PATH_POINTS, CameraPath, SceneEncoder, frustum_points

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


@pytest.mark.parametrize("dt", [1.0, 1.0 / 30.0, 0.1])
def test_free_move_of_one_camera_is_its_row_of_a_batch_bit_for_bit(dt):
    rng = np.random.default_rng(9)
    T = make_pose(so3_exp(rng.normal(size=(300, 3))), rng.normal(size=(300, 3)))
    twist = rng.normal(size=(300, 6)) * rng.choice([0.0, 1e-8, 1e-3, 0.1, 2.0], size=(300, 1))
    twist[1] = -0.0
    batch = Free().move(PlatformState(T), twist, dt)[0].T_wc
    for i in range(len(T)):
        one = Free().move(PlatformState(T[i:i + 1]), twist[i:i + 1], dt)[0].T_wc
        assert _same(one, batch[i:i + 1]), i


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


def _quaternion_by_indexing(R: np.ndarray) -> tuple:
    """Shepperd's method as quaternion_from_matrix wrote it on numpy scalars (the reference)."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4.0)
    else:
        i = int(np.argmax([R[0, 0], R[1, 1], R[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        v = [0.0, 0.0, 0.0]
        v[i], v[j], v[k] = s / 4.0, (R[j, i] + R[i, j]) / s, (R[k, i] + R[i, k]) / s
        q = (v[0], v[1], v[2], (R[k, j] - R[j, k]) / s)
    n = np.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[3] < 0.0 else 1.0
    return tuple(float(sign * c / n) for c in q)


def test_quaternion_on_floats_is_the_matrixs_from_an_array_or_a_poses_rows():
    rng = np.random.default_rng(10)
    Rs = list(so3_exp(rng.normal(size=(300, 3)) * rng.choice([1e-7, 0.5, 3.0], size=(300, 1))))
    Rs += [np.eye(3)] + [axis_rotation(axis, np.pi) for axis in "xyz"]  # trace -1: each diagonal the largest
    for R in Rs:
        q = quaternion_from_matrix(R)
        T = make_pose(R, rng.normal(size=3))
        assert quaternion_from_matrix(T.tolist()) == quaternion_from_matrix(T[:3, :3].tolist()) == q
        assert q == _quaternion_by_indexing(R)
        assert q[3] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-15
        assert np.allclose(matrix_from_quaternion(*q), R, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize("frame", ["", "a", "abc", "abcd", "camera"])
@pytest.mark.parametrize("n", [0, 1, 4, 7])
def test_encoders_give_a_list_of_floats_the_bytes_of_its_array(frame, n):
    """Lists take the struct route, anything else numpy's; tests/test_wire.py holds the bytes to rclpy."""
    rng = np.random.default_rng(n)
    u, v, depth = rng.normal(size=n) * 300, rng.normal(size=n) * 300, rng.uniform(0.1, 3.0, size=n)
    if n:
        u[0], v[-1] = -0.0, np.nan
    arrays = wire.encode_features(1_031_250_000, frame, 7, 3, u, v, depth)
    assert wire.encode_features(1_031_250_000, frame, 7, 3, u.tolist(), v.tolist(), depth.tolist()) == arrays
    assert wire.encode_features(1_031_250_000, frame, 7, 3, tuple(u), v.reshape(-1, 1).tolist(), depth) == arrays
    assert wire.encode_features(1_031_250_000, frame, 7, 3, u.tolist(), v.tolist()) == \
        wire.encode_features(1_031_250_000, frame, 7, 3, u, v, np.zeros(0))
    decoded = wire.decode_features(arrays)
    for got, want in ((decoded.u, u), (decoded.v, v), (decoded.depth, depth)):
        assert got.tobytes() == want.tobytes()
    p, q = rng.normal(size=3), quaternion_from_matrix(so3_exp(rng.normal(size=3)))
    assert wire.decode_pose(wire.encode_pose(1_031_250_000, frame, p.tolist(), q)) == \
        (1_031_250_000, frame, tuple(p.tolist()), q)


@pytest.mark.parametrize("frame", ["", "ab", "world"])
def test_scene_encoder_gives_the_bytes_of_encode_marker_array_at_every_step(frame):
    """The kept pieces of a step's array, with stamps, frustum, path and arm replaced, are the array
    encode_marker_array lays out (over the path's thinning, with and without the arm, an empty path)."""
    rng = np.random.default_rng(len(frame))
    scene = Scene(focal_px=800.0, target_size_m=0.2, goal_depth_m=2.0)
    encoder, path = SceneEncoder(scene, frame), CameraPath()
    for k in range(2 * MAX_PATH_POINTS + 40):
        T = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
        if k != 1:  # once with an empty path
            path.add(T[:3, 3])
        arm = rng.normal(size=(int(rng.integers(1, 9)), 3)) if k % 3 else None
        lines = [wire.Lines("target", 0, wire.LINE_STRIP, sm.LINE_WIDTH_M, sm.TARGET_RGBA, sm.target_outline(scene)),
                 wire.Lines("frustum", 0, wire.LINE_LIST, sm.LINE_WIDTH_M, sm.FRUSTUM_RGBA, frustum_points(scene, T)),
                 wire.Lines("path", 0, wire.LINE_STRIP, sm.LINE_WIDTH_M, sm.PATH_RGBA, path.points())]
        if arm is not None:
            lines.append(wire.Lines("arm", 0, wire.LINE_STRIP, sm.ARM_WIDTH_M, sm.ARM_RGBA, arm))
        stamp = int(rng.integers(0, 2**31 * 10**9))
        want = wire.encode_marker_array(stamp, frame, lines, delete_all_first=k == 0)
        assert encoder.encode(stamp, T, path, arm, first=k == 0) == want, k
        assert encoder.encode(stamp, T.tolist(), path, arm, first=k == 0) == want, k
        assert b"".join(wire.marker_array_parts(stamp, frame, lines, k == 0)) == want

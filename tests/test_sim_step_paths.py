"""The simulator's per-step shortcuts give what the general code gives: se3_exp and engine.measure of one
camera are their row of a batch bit for bit, and the preallocated camera path keeps the centres the
thinning rule keeps. The scene encoder and the marker bytes: tests/test_scene_marker_bytes.py (rclpy).
"""
from __future__ import annotations

import numpy as np
import pytest
from vs_core import engine
from vs_core.geometry import make_pose, se3_exp, so3_exp
from vs_core.scene import Scene
from vs_sim.scene_markers import MAX_PATH_POINTS, CameraPath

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

"""Geometry and camera model: exponential maps, projection, interaction matrix."""

import numpy as np
import pytest

from vs_core.camera import FOCAL_PX, interaction_matrix, project
from vs_core.geometry import (
    invert_pose, make_pose, rotation_angle, se3_exp, so3_exp, so3_log, transform_points,
)
from vs_core.scene import Scene, camera_points

pytestmark = pytest.mark.unit


def random_rotations(rng, n, max_angle=np.pi):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis * rng.uniform(0, max_angle, size=(n, 1))


def test_so3_exp_is_a_rotation_and_log_inverts_it():
    rng = np.random.default_rng(1)
    w = np.concatenate([random_rotations(rng, 500, np.pi - 1e-9), [[0, 0, 0], [1e-9, 0, 0], [0, 0, np.pi - 1e-7]]])
    R = so3_exp(w)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-9)
    np.testing.assert_allclose(rotation_angle(R), np.linalg.norm(w, axis=-1), atol=1e-9)


def test_so3_log_at_exactly_pi():
    R = so3_exp(np.array([0.0, 0.0, np.pi]))
    w = so3_log(R)
    np.testing.assert_allclose(np.abs(w), [0, 0, np.pi], atol=1e-12)
    np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)


def test_constant_twist_for_k_steps_equals_one_exponential_of_k_twists():
    rng = np.random.default_rng(2)
    xi = rng.normal(scale=0.05, size=(100, 6))
    T0 = make_pose(so3_exp(random_rotations(rng, 100)), rng.normal(size=(100, 3)))
    for k in (1, 7, 30):
        T = T0.copy()
        for _ in range(k):
            T = T @ se3_exp(xi)
        np.testing.assert_allclose(T, T0 @ se3_exp(k * xi), atol=1e-10)


def test_se3_exp_of_body_twist_matches_its_derivative():
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(50, 6))
    h = 1e-6
    # d/dt exp(t xi) at t = 0 is the twist matrix: translation v, rotation part [w]x.
    deriv = (se3_exp(h * xi) - se3_exp(-h * xi)) / (2 * h)
    np.testing.assert_allclose(deriv[:, :3, 3], xi[:, :3], atol=1e-8)
    np.testing.assert_allclose(deriv[:, :3, :3] @ np.ones(3), np.cross(xi[:, 3:], np.ones(3)), atol=1e-8)


def test_invert_pose_round_trip():
    rng = np.random.default_rng(4)
    T = make_pose(so3_exp(random_rotations(rng, 20)), rng.normal(size=(20, 3)))
    np.testing.assert_allclose(T @ invert_pose(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_scene_goal_features_are_the_square_at_1p4_m():
    s = Scene()
    h = 780 * 0.05 / 1.4
    np.testing.assert_allclose(s.goal_features, [[-h, -h], [h, -h], [h, h], [-h, h]])


def test_interaction_matrix_matches_finite_differences_of_the_projection():
    """f_dot = L (v, w) for random poses and points, by central differences of the motion."""
    rng = np.random.default_rng(5)
    n = 200
    X_c = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0.3, 5, n)], -1)[:, None, :]
    f = project(X_c, FOCAL_PX)
    L = interaction_matrix(f, X_c[..., 2], FOCAL_PX)
    h = 1e-6
    for dof in range(6):
        xi = np.zeros(6)
        xi[dof] = h
        # The camera moves by exp(xi): points in the new camera frame are exp(xi)^-1 X.
        plus = project(transform_points(invert_pose(se3_exp(xi)), X_c), FOCAL_PX)
        minus = project(transform_points(invert_pose(se3_exp(-xi)), X_c), FOCAL_PX)
        numeric = ((plus - minus) / (2 * h)).reshape(n, 2)
        np.testing.assert_allclose(L[:, :, dof], numeric, rtol=1e-5, atol=1e-4)


def test_interaction_matrix_of_one_episode_is_its_row_of_a_batch_bit_for_bit():
    """Batch one takes the Python-float path (a zero depth falls back to the array path's inf)."""
    rng = np.random.default_rng(2)
    f = rng.normal(size=(30, 5, 2)) * 100.0
    f[1, 2] = 0.0
    f[2, 0, 1] = -0.0
    z = rng.uniform(0.3, 3.0, size=(30, 5))
    z[3, 1], z[4, 0], z[5, 2] = 0.0, np.nan, -1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        L = interaction_matrix(f, z)
        for i in range(len(f)):
            for one in (interaction_matrix(f[i:i + 1], z[i:i + 1])[0], interaction_matrix(f[i], z[i])):
                assert one.shape == L[i].shape and np.array_equal(one, L[i], equal_nan=True)
                assert np.array_equal(np.signbit(one), np.signbit(L[i]))
    assert np.isinf(L[3]).any()


def test_interaction_matrix_rows_follow_the_point_order():
    f = np.array([[10.0, 20.0], [-30.0, 5.0]])
    L = interaction_matrix(f, np.array([1.0, 2.0]))
    single = interaction_matrix(f[1:], np.array([2.0]))
    np.testing.assert_array_equal(L[2:4], single)


@pytest.mark.parametrize("bad", [np.zeros((4, 3)), np.zeros(2)])
def test_interaction_matrix_rejects_bad_shapes(bad):
    with pytest.raises(ValueError, match="shape"):
        interaction_matrix(bad, np.ones(4))


def test_camera_points_sees_the_target_in_front_at_goal():
    s = Scene()
    X = camera_points(np.eye(4), s.target_points)
    np.testing.assert_allclose(X[:, 2], 1.4)

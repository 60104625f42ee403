"""Start configurations of the four tasks and the per-episode noise streams."""

import numpy as np
import pytest

from vs_core.camera import project
from vs_core.geometry import rotation_angle
from vs_core.noise import episode_seed, standard_normal
from vs_core.scene import Scene, camera_points
from vs_core.tasks import TASKS, start_pose

pytestmark = pytest.mark.unit

SCENE = Scene()


def features(T):
    return project(camera_points(T, SCENE.target_points))


def test_t1_rotates_the_image_about_the_principal_point():
    f = features(start_pose("t1", np.array([90.0])))[0]
    # A camera turned +90 deg about z sees every corner turned by -90 deg.
    f_star = SCENE.goal_features
    np.testing.assert_allclose(f, np.stack([f_star[:, 1], -f_star[:, 0]], -1), atol=1e-9)


def test_t2_sign_negative_retreats():
    T = start_pose("t2", np.array([-1.0, 1.0]))
    depth = camera_points(T, SCENE.target_points)[..., 2]
    np.testing.assert_allclose(depth[:, 0], [2.4, 0.4])


def test_t3_rotates_about_the_camera_y_axis_in_place():
    T = start_pose("t3", np.array([80.0]))
    np.testing.assert_allclose(T[0, :3, 3], 0.0)
    np.testing.assert_allclose(np.degrees(rotation_angle(T[0, :3, :3])), 80.0)
    radius = np.linalg.norm(features(T)[0], axis=-1)
    # Corners at 80 -/+ 2.05 deg off the axis: 780 tan(77.95 deg) .. 780 tan(82.05 deg), beyond 3000 px.
    assert 3600 < radius.min() < 3700 and 5500 < radius.max() < 5600


def test_t4_keeps_the_target_centre_on_the_optical_axis_at_the_goal_distance():
    T = start_pose("t4", np.array([40.0]))
    centre = camera_points(T, np.array([[0.0, 0.0, 1.4]]))[0, 0]
    np.testing.assert_allclose(centre, [0, 0, 1.4], atol=1e-12)
    f = features(start_pose("t4", np.array([10.0])))[0]
    assert np.linalg.norm(f - SCENE.goal_features, axis=-1).mean() < 0.5  # docs/spec.md: halts at iteration 0


@pytest.mark.parametrize("task,value", [("t1", 20.0), ("t2", 1.5), ("t3", 90.0), ("t4", np.nan)])
def test_values_outside_a_task_range_are_refused(task, value):
    with pytest.raises(ValueError, match=f"task {task} value"):
        start_pose(task, np.array([value]))


def test_default_grids():
    assert list(TASKS["t1"].default_values()) == list(range(30, 211, 10))
    assert len(TASKS["t2"].default_values()) == 20 and 0.0 not in TASKS["t2"].default_values()
    assert list(TASKS["t3"].default_values()) == list(range(10, 81, 5))


def test_episode_seed_depends_on_every_field():
    base = dict(base_seed=0, method="ibvs", task="t1", value=90.0, noise_px=0.4, depth_mode="true", trial=0)
    seeds = {episode_seed(**base)}
    for k, v in [("base_seed", 1), ("method", "pcsh"), ("task", "t3"), ("value", 90.5), ("noise_px", 0.2),
                 ("depth_mode", "goal"), ("trial", 1)]:
        seeds.add(episode_seed(**{**base, k: v}))
    assert len(seeds) == 8


def test_noise_of_an_episode_does_not_depend_on_its_batch():
    seeds = np.array([episode_seed(0, "ibvs", "t1", 90, 0.4, "true", t) for t in range(64)], dtype=np.uint64)
    all_at_once = standard_normal(seeds, 3, (4, 2))
    for i in (0, 17, 63):
        np.testing.assert_array_equal(standard_normal(seeds[i:i + 1], 3, (4, 2))[0], all_at_once[i])
    reordered = standard_normal(seeds[::-1], 3, (4, 2))
    np.testing.assert_array_equal(reordered[::-1], all_at_once)
    assert not np.array_equal(standard_normal(seeds, 4, (4, 2)), all_at_once)


def test_noise_is_standard_normal():
    seeds = np.array([episode_seed(0, "ibvs", "t1", 90, 0.4, "true", t) for t in range(500)], dtype=np.uint64)
    z = np.stack([standard_normal(seeds, k, (4, 2)) for k in range(50)]).reshape(-1, 8)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    corr = np.corrcoef(z.T)
    assert np.max(np.abs(corr - np.eye(8))) < 5.0 / np.sqrt(len(z))  # 5 standard errors
    # Tails as a normal's: P(|z| > 3) = 0.0027.
    assert 0.0020 < np.mean(np.abs(z) > 3) < 0.0035

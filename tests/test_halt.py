"""Halt criteria on crafted trajectories (docs/spec.md "Halt criteria"), and the metrics."""

import numpy as np
import pytest

from vs_core.geometry import axis_rotation, make_pose
from vs_core.halt import Halt, HaltCriteria, Tracker, halt_from_label, observe

pytestmark = pytest.mark.unit

F_STAR = np.array([[-27.857, -27.857], [27.857, -27.857], [27.857, 27.857], [-27.857, 27.857]])
CRITERIA = HaltCriteria()


def replay(errors_px, *, poses=None, depths=None, scale=None, criteria=CRITERIA):
    """Feed a crafted trajectory (one episode) measurement by measurement; return the halt
    reason and the iteration at which it happened (None if it never halts)."""
    n = len(errors_px)
    poses = np.broadcast_to(np.eye(4), (n, 4, 4)) if poses is None else poses
    depths = np.full((n, 4), 1.4) if depths is None else depths
    scale = np.ones(n) if scale is None else scale
    # Shift every point along u by the wanted mean error; scale the image for the FoV checks.
    features = [F_STAR * s + [e, 0.0] for e, s in zip(errors_px, scale)]
    tracker = Tracker.start(criteria, features[0][None])
    for k in range(n):
        f = features[k][None]
        tracker = observe(tracker, criteria, f, f, F_STAR[None], depths[k][None], poses[k][None])
        if tracker.halt[0] != Halt.RUNNING:
            return Halt(int(tracker.halt[0])), int(tracker.iteration[0]), tracker
    return None, None, tracker


def decreasing(n, start=50.0, rate=0.9):
    return start * rate ** np.arange(n)


def test_success_below_1px():
    reason, k, _ = replay(decreasing(100))
    assert reason == Halt.SUCCESS and decreasing(100)[k] < 1.0 <= decreasing(100)[k - 1]


def test_success_at_iteration_0_when_the_start_is_already_there():
    reason, k, _ = replay([0.4, 0.3])
    assert (reason, k) == (Halt.SUCCESS, 0)


def test_steady_after_six_measurements_within_0p1px():
    # Measurements 10..19 sit at 10 px (+/- 0.01 px): the first all-plateau window is 10..15.
    errors = np.concatenate([decreasing(10), 10.0 + 0.01 * (np.arange(10) % 2)])
    reason, k, _ = replay(errors)
    assert (reason, k) == (Halt.STEADY, 15)


def test_steady_does_not_trigger_on_slow_but_real_progress():
    # 0.025 px per iteration: six measurements span 0.125 px > 0.1 px.
    errors = 20.0 - 0.025 * np.arange(200)
    reason, _, _ = replay(errors, criteria=HaltCriteria(max_iterations=199))
    assert reason == Halt.MAX_ITERATIONS


def test_max_iterations():
    reason, k, _ = replay(20.0 - 0.05 * np.arange(60), criteria=HaltCriteria(max_iterations=40))
    assert (reason, k) == (Halt.MAX_ITERATIONS, 40)


def test_retreat_beyond_10m_from_the_goal():
    n = 30
    poses = np.array([make_pose(np.eye(3), [0, 0, -0.5 * k]) for k in range(n)])
    reason, k, tr = replay(np.full(n, 30.0) + np.arange(n), poses=poses)
    assert (reason, k) == (Halt.DIVERGED_RETREAT, 21)
    assert tr.max_camera_excursion_m[0] == pytest.approx(10.5)


def test_depth_through_the_target_plane():
    n = 10
    depths = np.full((n, 4), 1.4)
    depths[6, 2] = -0.01
    reason, k, _ = replay(np.full(n, 30.0) + np.arange(n), depths=depths)
    assert (reason, k) == (Halt.DIVERGED_DEPTH, 6)


def test_fov_beyond_3000px():
    n = 40
    scale = 1.0 + 4.0 * np.arange(n)  # corner radius ~39.4 px * scale
    reason, k, tr = replay(np.full(n, 30.0) + np.arange(n), scale=scale)
    radius = np.hypot(*F_STAR[0]) * scale
    assert reason == Halt.DIVERGED_FOV and radius[k] > 3000 >= radius[k - 1] - 1
    assert tr.max_feature_excursion_px[0] > 3000


def test_fov_limit_is_the_start_radius_when_it_starts_beyond_3000px():
    n = 20
    scale = 120.0 - 0.1 * np.arange(n)  # ~4700 px at the start, like t3 at 80 degrees, shrinking
    scale[15] = 125.0
    reason, k, _ = replay(np.full(n, 30.0) + np.arange(n), scale=scale)
    assert (reason, k) == (Halt.DIVERGED_FOV, 15)


def test_divergence_checks_start_at_iteration_1_and_come_before_success():
    depths = np.full((3, 4), 1.4)
    depths[0, 0] = -1.0
    depths[1, 0] = -1.0
    reason, k, _ = replay([30.0, 0.5, 0.5], depths=depths)
    assert (reason, k) == (Halt.DIVERGED_DEPTH, 1)


def test_no_criterion_on_a_healthy_trajectory():
    reason, _, tr = replay(decreasing(30, start=60.0, rate=0.97))
    assert reason is None
    assert tr.halt[0] == Halt.RUNNING


def test_metrics_are_maxima_including_the_start():
    n = 5
    poses = np.array([make_pose(axis_rotation("z", np.radians(40 - 10 * k)), [0.0, 0.0, 0.1 * (4 - k)]) for k in range(n)])
    _, _, tr = replay(np.full(n, 30.0) + np.arange(n), poses=poses)
    assert tr.max_camera_rotation_deg[0] == pytest.approx(40.0)
    assert tr.max_camera_excursion_m[0] == pytest.approx(0.4)
    assert tr.final_error_px[0] == pytest.approx(34.0)


def test_halt_labels_round_trip():
    for h in Halt:
        assert halt_from_label(h.label) is h
    with pytest.raises(ValueError, match="unknown halt reason"):
        halt_from_label("exploded")


@pytest.mark.parametrize("field,value", [("success_px", 0.0), ("max_iterations", 2.5), ("fov_px", np.nan)])
def test_criteria_validation(field, value):
    with pytest.raises(ValueError, match=field):
        HaltCriteria(**{field: value})


def test_observe_reduces_short_axes_as_numpy_does_nan_included():
    """observe's column-chain max, min and any (faster than numpy's on a short last axis) give
    np.max's, np.min's and np.any's values, NaN where any is NaN, for batches and for one episode."""
    from vs_core.halt import _over_last_axis

    rng = np.random.default_rng(0)
    a = rng.uniform(0, 5, size=(200, 6))
    a[::7, 2] = np.nan
    a[::11] = np.nan
    a[3] = 0.0
    for ufunc, reference in ((np.maximum, np.max), (np.minimum, np.min)):
        for x in (a, a[5], a.reshape(20, 10, 6)):
            np.testing.assert_array_equal(_over_last_axis(ufunc, x), reference(x, axis=-1))
    flags = rng.uniform(size=(200, 4)) > 0.8
    np.testing.assert_array_equal(_over_last_axis(np.logical_or, flags), np.any(flags, axis=-1))

"""Every law on goals of many points (issue 11: a step's cost linear in N): PC&SH's segment is the
pairwise definition's without comparing all pairs, and found once per goal; a step allocates memory
linear in N (no N x N intermediate); and the laws are the same for a permuted or duplicated point set,
their property, so the many-point paths compute what the four-point ones do."""

import tracemalloc

import numpy as np
import pytest

from vs_core import control, gains, tasks
from vs_core.camera import project
from vs_core.scene import Scene, camera_points

pytestmark = pytest.mark.unit

SCENE = Scene()


def pairwise_longest_segment(f):
    """docs/spec.md's definition, literally: every pair in order, the first within 1e-9 of the longest."""
    pairs = [(i, j) for i in range(len(f)) for j in range(i + 1, len(f))]
    lengths = np.array([np.linalg.norm(f[j] - f[i]) for i, j in pairs])
    return pairs[int(np.argmax(lengths >= lengths.max() * (1.0 - 1e-9)))]


def point_sets(rng):
    """Point sets (N, 2) that stress ties: random, grids with repeated points, regular polygons,
    collinear, all coincident, near-ties 1e-11 apart, resampled duplicates."""
    for n in (2, 3, 4, 7, 31):
        yield rng.normal(size=(n, 2)) * 100
        yield rng.integers(-3, 4, size=(n, 2)).astype(float) * 10
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        yield np.column_stack([np.cos(a), np.sin(a)]) * 50
        yield np.column_stack([np.linspace(-1, 1, n), np.zeros(n)]) * 30
        yield np.full((n, 2), 3.0)
        yield rng.integers(-2, 3, size=(n, 2)) * (1 + rng.normal(size=(n, 2)) * 1e-11)
        yield rng.normal(size=(n, 2))[rng.integers(0, n, size=n)]


def test_longest_segment_is_the_pairwise_definitions_on_ties_duplicates_and_degenerate_sets():
    rng = np.random.default_rng(0)
    for _ in range(8):
        for f in point_sets(rng):
            assert control.longest_segment(f) == pairwise_longest_segment(f), f
    assert control.longest_segment(SCENE.goal_features) == (0, 2)
    with pytest.raises(ValueError, match="at least 2 points"):
        control.longest_segment(np.zeros((1, 2)))


def many_points(n, rng):
    """A goal of n points on the target plane (the four corners first) and a camera at the t4 30 deg
    start: (goal, f (1, n, 2) [px], z (1, n) [m])."""
    h = SCENE.target_size_m / 2
    X_w = np.concatenate([SCENE.target_points, np.column_stack([rng.uniform(-h, h, size=(n - 4, 2)),
                                                               np.full(n - 4, SCENE.goal_depth_m)])])
    goal = control.Goal(project(X_w[None], SCENE.focal_px)[0], X_w[:, 2], SCENE.focal_px)
    X_c = camera_points(tasks.start_pose("t4", np.array([30.0]), SCENE), X_w)
    return goal, project(X_c, SCENE.focal_px), X_c[..., 2]


def twist(method, goal, f, z):
    law = control.make_law(method, goal, gains.load_gains(method))
    out = law(f, z, law.initial_state(f.shape[:1]))
    assert (out.status == control.LawStatus.OK).all()
    return out.twist[0]


@pytest.mark.parametrize("method", list(control.LAWS))
def test_a_permuted_or_duplicated_point_set_gives_the_same_twist(method):
    """Every point repeated, or the points reordered: point 0 stays first (2.5D's reference point) and
    the rest shuffled; for PC&SH, whose sigma is the area of the points' polygon, the polygon kept
    (the order reversed from point 0)."""
    rng = np.random.default_rng(1)
    goal, f, z = many_points(60, rng)
    ref = twist(method, goal, f, z)
    order = np.concatenate([[0], 1 + (rng.permutation(59) if method != "pcsh" else np.arange(59)[::-1])])
    twice = np.concatenate([np.arange(60), np.arange(60)])
    for index in (order, twice):
        other = control.Goal(goal.features[index], goal.depths[index], goal.focal_px)
        np.testing.assert_allclose(twist(method, other, f[:, index], z[:, index]), ref, rtol=1e-7, atol=1e-12)


def peak_bytes(fn):
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("method", list(control.LAWS))
def test_a_step_allocates_memory_linear_in_the_number_of_points(method):
    """A controller node's step (batch of one) at N and 4 N points: at most a little over 4 times the
    memory, less than one N x N array of floats (the defect this guards: PC&SH's segment compared all
    N^2 pairs at every step, 1.55 s at 1,000 points)."""
    peaks = {}
    for n in (200, 800):
        goal, f, z = many_points(n, np.random.default_rng(n))
        law = control.make_law(method, goal, gains.load_gains(method))
        state = law.initial_state((1,))
        law(f, z, state)  # the goal's one-off work (PC&SH's segment) happens here
        peaks[n] = peak_bytes(lambda: law(f, z, state))
    assert peaks[800] < 5.0 * peaks[200], peaks
    assert peaks[800] < 800 * 800 * 8, peaks  # less than one N x N array of floats

"""Classic IBVS through the batch engine: convergence, the optical-axis retreat, batching."""

import numpy as np
import pytest

from bits import identical
from vs_core import control, engine, gains, tasks
from vs_core.geometry import axis_rotation, make_pose
from vs_core.halt import Halt, HaltCriteria
from vs_core.linalg import lstsq
from vs_core.noise import episode_seed
from vs_core.scene import Scene

pytestmark = pytest.mark.unit

SCENE = Scene()
GOAL = engine.scene_goal(SCENE)
IBVS = control.IBVS(GOAL, gains.load_gains("ibvs"))


def run_task(task, values, noise=0.0, depth="true", seeds=0, law=IBVS, **kw):
    starts = tasks.start_pose(task, np.asarray(values, dtype=float))
    return engine.run(law, starts, seeds, noise, depth, SCENE, **kw)


def small_displacements():
    poses = []
    for axis, t in zip("xyz", np.eye(3) * 0.05):
        poses.append(make_pose(np.eye(3), t))
        poses.append(make_pose(np.eye(3), -t))
    for axis in "xyz":
        for sign in (1, -1):
            poses.append(make_pose(axis_rotation(axis, sign * np.radians(5)), np.zeros(3)))
    return np.array(poses)


def test_ibvs_reduces_its_own_error_to_first_order():
    """The sign of the law: one small step lowers ||f - f*|| (a test that fails for +L^+)."""
    starts = small_displacements()
    out = engine.run(IBVS, starts, 0, 0.0, "true", SCENE, record=True).trajectory
    err = np.linalg.norm(out.features_true - GOAL.features, axis=-1).mean(-1)
    assert np.all(err[1] < err[0])


def test_ibvs_converges_below_1px_on_small_displacements_in_every_dof():
    r = engine.run(IBVS, small_displacements(), 0, 0.0, "true", SCENE)
    assert np.all(r.halt == Halt.SUCCESS), [Halt(h).label for h in r.halt]
    assert np.all(r.final_error_true_px < 1.0)


def test_rotation_about_the_optical_axis_makes_ibvs_retreat_more_with_the_angle():
    r = run_task("t1", [30, 90, 150, 170])
    retreat = r.max_camera_excursion_m
    assert np.all(np.diff(retreat) > 0), retreat
    assert retreat[0] < 0.1 and retreat[-1] > 1.0
    # The camera moves back along its optical axis, not sideways (pure retreat).
    traj = run_task("t1", [90], record=True).trajectory
    t = traj.poses[:, 0, :3, 3]
    t = t[np.isfinite(t[:, 0])]
    assert np.max(np.abs(t[:, :2])) < 1e-9 and np.min(t[:, 2]) < -0.1


def test_ibvs_fails_at_180_degrees_with_true_depth():
    r = run_task("t1", [180])
    assert r.halt[0] != Halt.SUCCESS
    assert r.final_error_true_px[0] > 10.0


def test_a_rank_deficient_jacobian_moves_along_what_it_spans():
    """Four points at one pixel: L has rank 2. The law is the pseudo-inverse's, not a failure (the defect
    this guards: such a matrix halted the episode as singular_jacobian)."""
    goal = control.Goal(np.zeros((4, 2)) + [[0, 0], [1e-12, 0], [0, 1e-12], [0, 0]], np.ones(4))
    law = control.IBVS(goal, np.full(6, 0.5))
    f, z = np.full((1, 4, 2), 5.0), np.ones((1, 4))
    out = law(f, z)
    L = control.interaction(goal, f, z, "current")[0]
    assert np.linalg.matrix_rank(L) == 2
    assert out.status[0] == control.LawStatus.OK
    np.testing.assert_allclose(out.twist[0], -0.5 * np.linalg.pinv(L) @ control.point_error(f, goal.features)[0],
                               rtol=1e-12, atol=1e-15)


def test_ibvs_with_the_mean_matrix_converges_on_t1_90_where_that_matrix_is_rank_deficient():
    """At 90 deg the mean of L at f and at f* has rank 4 (a peer with numpy's pinv converges there);
    the law turns the camera about its optical axis and never translates it."""
    law = control.IBVS(GOAL, gains.load_gains("ibvs"), "mean")
    start = tasks.start_pose("t1", np.array([90.0]))
    f = engine.measure(SCENE, start, np.zeros((1, 4, 2))).f_true
    s = np.linalg.svd(control.interaction(GOAL, f, np.full((1, 4), 1.4), "mean")[0], compute_uv=False)
    assert s[4] / s[0] < 1e-15
    r = engine.run(law, start, 0, 0.0, "true", SCENE)
    assert r.halt[0] == Halt.SUCCESS and r.iterations[0] < 50
    assert r.max_camera_excursion_m[0] < 1e-9


def test_law_failure_halts_with_its_own_reason_never_nan():
    """A depth that is not finite: L is not finite, the law reports a singular Jacobian, twist 0."""
    law = control.IBVS(GOAL, gains.load_gains("ibvs"))
    f = GOAL.features[None] + 3.0
    out = law(f, np.array([[1.4, np.nan, 1.4, 1.4]]))
    assert out.status[0] == control.LawStatus.SINGULAR_JACOBIAN
    assert np.all(out.twist == 0)


def test_lstsq_equals_the_pseudo_inverse_and_flags_non_finite_input():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(300, 8, 6))
    b = rng.normal(size=(300, 8))
    x, ok = lstsq(A, b)
    np.testing.assert_allclose(x, np.einsum("bij,bj->bi", np.linalg.pinv(A), b), atol=1e-9)
    assert ok.all()
    A[5, :, 2] = A[5, :, 0]
    A[6] = np.nan
    x, ok = lstsq(A, b)
    assert ok[5] and not ok[6] and ok[[0, 4, 7]].all()
    np.testing.assert_allclose(x[5], np.linalg.pinv(A[5]) @ b[5], atol=1e-9)
    assert np.all(np.isfinite(x)) and np.all(x[6] == 0)


@pytest.mark.parametrize("k", [None, 2])
def test_lstsq_on_one_episode_is_its_row_of_a_batch_bit_for_bit(k):
    """A node's call (batch (1,) or ()) takes the Python-float path; it must be the vector path's result."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(40, 8, 6)) * rng.choice([1e-3, 1.0, 1e3], size=(40, 1, 1))
    A[3, :, 4] = A[3, :, 1]  # rank deficient: the SVD path
    A[4, 0, 0] = np.nan
    A[5] = 0.0
    b = rng.normal(size=(40, 8) if k is None else (40, k, 8))
    b[6] = np.inf
    with np.errstate(invalid="ignore"):  # inf - inf in the normal equations of the inf and NaN cases
        x, ok = lstsq(A, b)
    assert ok[3] and not ok[4:7].any() and ok[[0, 1, 2, 7]].all()  # rank deficient is solved
    for i in range(len(A)):
        x1, ok1 = lstsq(A[i:i + 1], b[i:i + 1])
        x0, ok0 = lstsq(A[i], b[i])
        assert identical(x1[0], x[i]) and identical(x0, x[i]) and ok1.shape == (1,) and ok0.shape == ()
        assert ok1[0] == ok0 == ok[i]
    if k is None:
        x1, ok1 = lstsq(A[:1], b[0])  # A's and b's batch shapes broadcast to one episode
        assert identical(x1[0], x[0]) and ok1[0]


def episode_batch(n_trials=4):
    """A mixed batch: several tasks, noise levels and trials, as one engine call."""
    specs = [(t, v, n, k) for t, v in (("t1", 90), ("t2", -0.5), ("t3", 30), ("t4", 40))
             for n in (0.0, 0.5) for k in range(n_trials)]
    starts = np.concatenate([tasks.start_pose(t, np.array([v])) for t, v, _, _ in specs])
    seeds = np.array([episode_seed(7, "ibvs", t, v, n, "true", k) for t, v, n, k in specs], dtype=np.uint64)
    noise = np.array([n for _, _, n, _ in specs])
    return starts, seeds, noise


DEPTHS = ("true", "goal", "initial")


@pytest.mark.parametrize("depth", DEPTHS)
def test_batch_of_many_equals_batch_of_one_bit_for_bit(depth):
    starts, seeds, noise = episode_batch()
    criteria = HaltCriteria(max_iterations=120)  # a batch of one runs on Python floats: the noisy 300 are slow
    many = engine.run(IBVS, starts, seeds, noise, depth, SCENE, criteria)
    # Alone: one episode of every task, two of them noisy (task j at noise level (j + d) % 2 in the d-th depth mode,
    # so each task runs alone noise-free and noisy over the depth modes; rows: task, noise level, trial), and one
    # episode of every halt reason of the batch.
    d = DEPTHS.index(depth)
    alone = [8 * j + 4 * ((j + d) % 2) + 1 for j in range(4)]
    alone += [int(np.flatnonzero(many.halt == h)[0]) for h in np.unique(many.halt) if h not in many.halt[alone]]
    for i in alone:
        one = engine.run(IBVS, starts[i:i + 1], seeds[i:i + 1], noise[i:i + 1], depth, SCENE, criteria)
        for name in (*engine.METRICS, "halt"):
            assert np.array_equal(getattr(one, name)[0], getattr(many, name)[i]), (i, name)


def test_same_seed_same_result_different_seed_differs():
    starts, seeds, noise = episode_batch()
    criteria = HaltCriteria(max_iterations=120)  # the noisy episodes differ long before
    a = engine.run(IBVS, starts, seeds, noise, "true", SCENE, criteria)
    b = engine.run(IBVS, starts, seeds, noise, "true", SCENE, criteria)
    c = engine.run(IBVS, starts, seeds + np.uint64(1), noise, "true", SCENE, criteria)
    noisy = noise > 0
    for name in engine.METRICS:
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.final_error_px[noisy], c.final_error_px[noisy])
    np.testing.assert_array_equal(a.final_error_px[~noisy], c.final_error_px[~noisy])


def test_depth_modes_differ_where_depth_changes():
    """On t2 the depth changes along the way, so the three estimates give three trajectories."""
    its = [run_task("t2", [-0.8], depth=d).iterations[0] for d in ("true", "goal", "initial")]
    assert len(set(its)) > 1
    assert all(run_task("t2", [-0.8], depth=d).halt[0] == Halt.SUCCESS for d in ("true", "goal", "initial"))


def test_engine_rejects_bad_input():
    with pytest.raises(ValueError, match="start_poses"):
        engine.run(IBVS, np.eye(4), 0, 0.0, "true")
    with pytest.raises(ValueError, match="depth mode"):
        engine.run(IBVS, np.eye(4)[None], 0, 0.0, "exact")
    with pytest.raises(ValueError, match="noise_px"):
        engine.run(IBVS, np.eye(4)[None], 0, -1.0, "true")

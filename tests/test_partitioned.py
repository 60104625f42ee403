"""The partitioned laws (2.5D, KD, PC&SH) beside IBVS: convergence, the properties the paper
reports, batching, failure reasons, and what PC&SH's current-Jacobian law does on t1."""

import functools

import numpy as np
import pytest

from vs_core import control, engine, gains, tasks
from vs_core.geometry import axis_rotation, make_pose
from vs_core.halt import Halt, HaltCriteria
from vs_core.noise import episode_seed
from vs_core.scene import Scene

pytestmark = pytest.mark.unit

SCENE = Scene()
GOAL = engine.scene_goal(SCENE)
METHODS = ("ibvs", "2.5d", "kd", "pcsh")


FIRST_STEPS = HaltCriteria(max_iterations=8)
"""For a test that reads only the first steps of an episode: they are the same whenever it halts after them."""


@functools.cache
def committed_gains(method):
    """gains.load_gains(method), read once (the file is parsed by PyYAML's Python parser)."""
    return gains.load_gains(method)


def law(method, interaction="current", scene=SCENE):
    return control.make_law(method, engine.scene_goal(scene), committed_gains(method).copy(), interaction)


def run(method, task, values, noise=0.0, depth="true", interaction="current", scene=SCENE, **kw):
    starts = tasks.start_pose(task, np.asarray(values, dtype=float), scene)
    return engine.run(law(method, interaction, scene), starts, 0, noise, depth, scene, **kw)


def test_every_method_is_registered_and_calibrated():
    assert set(METHODS) <= set(control.LAWS)  # beyond the paper's four: tests/test_pbvs.py
    for m in control.LAWS:
        assert gains.load_gains(m).shape == (6,)


@pytest.mark.parametrize("method", METHODS)
def test_each_law_reduces_its_error_in_every_single_dof(method):
    """The sign of each law: from the calibration displacements, the first steps lower the error."""
    starts = np.array([gains.displacement(dof) for dof in gains.DOFS])
    tr = engine.run(law(method), starts, 0, 0.0, "true", SCENE, FIRST_STEPS, record=True).trajectory
    err = np.linalg.norm(tr.features_true - GOAL.features, axis=-1).mean(-1)
    assert np.all(err[1] < err[0]) and np.all(err[3] < err[1])


def test_pcsh_per_dof_gains_break_the_tx_wy_cancellation_on_a_mixed_displacement():
    """A small mixed start (4 deg about z, 2 cm sideways, 10 cm back): with the calibrated gains
    (Tx 0.13 vs wy 0.17) PC&SH's L_xy^+ splits the residual into large, nearly cancelling Tx and
    wy whose cancellation the unequal gains undo; the error grows about fivefold before the law
    recovers. With equal gains on (Tx, Ty, wx, wy) it decreases from the first step."""
    start = make_pose(axis_rotation("z", np.radians(4)), [0.02, 0.02, -0.1])[None]

    def errors(g):  # the first 6 measurements: the episode stops after them
        tr = engine.run(control.PCSH(GOAL, g), start, 0, 0.0, "true", SCENE, FIRST_STEPS, record=True).trajectory
        return np.linalg.norm(tr.features_true[:6, 0] - GOAL.features, axis=-1).mean(-1)

    calibrated = gains.load_gains("pcsh")
    assert errors(calibrated).max() > 4 * errors(calibrated)[0]
    equal_xy = calibrated.copy()
    equal_xy[control.PCSH_XY] = calibrated[0]
    assert np.all(np.diff(errors(equal_xy)) < 0)


CONVERGENCE = [("t1", 30), ("t2", -0.5), ("t2", 0.5), ("t3", 10), ("t4", 40)]


@pytest.mark.parametrize("method", METHODS)
def test_convergence_below_1px_noise_free_true_depth(method):
    cases = CONVERGENCE + ([("t1", 90)] if method != "pcsh" else [])
    starts = np.concatenate([tasks.start_pose(task, np.array([value]), SCENE) for task, value in cases])
    r = engine.run(law(method), starts, 0, 0.0, "true", SCENE)  # one batch: a row is its episode alone (below)
    for i, (task, value) in enumerate(cases):
        if (method, task, value) == ("kd", "t4", 40):
            continue  # documented below
        assert r.halt[i] == Halt.SUCCESS and r.final_error_true_px[i] < 1.0, (task, value, r.row(i))


def test_kd_on_t4_at_40_deg_is_halted_by_the_steady_criterion_while_still_moving():
    """KD's image error plateaus near 1.5 px for six measurements while the camera is still
    0.2 m from its goal and moving: the paper's steady criterion (< 0.1 px over five iterations)
    halts it. Without that criterion the same law converges. The law is not tuned for this."""
    r = run("kd", "t4", [40], record=True)
    assert r.halt[0] == Halt.STEADY and 1.0 < r.final_error_true_px[0] < 2.0
    last = r.iterations[0]
    tr = r.trajectory
    assert np.linalg.norm(tr.poses[last, 0, :3, 3]) > 0.1
    assert np.linalg.norm(tr.twists[last - 1, 0, :3]) > 0.01
    no_steady = run("kd", "t4", [40], criteria=HaltCriteria(steady_px=1e-12))
    assert no_steady.halt[0] == Halt.SUCCESS


def test_2p5d_and_kd_keep_the_camera_near_its_goal_on_t1_while_ibvs_retreats():
    values = np.arange(30, 171, 20)
    for method in ("2.5d", "kd"):
        r = run(method, "t1", values)
        assert np.all(r.max_camera_excursion_m < 0.1), (method, r.max_camera_excursion_m)
    ibvs = run("ibvs", "t1", values).max_camera_excursion_m
    assert np.all(np.diff(ibvs) > 0), ibvs


def test_2p5d_succeeds_at_180_deg_where_ibvs_fails():
    assert run("2.5d", "t1", [180]).halt[0] == Halt.SUCCESS
    assert run("ibvs", "t1", [180]).halt[0] != Halt.SUCCESS


PCSH_T1 = np.array([90.0, 110.0, 130.0, 150.0, 170.0])


def test_pcsh_current_jacobian_drifts_sideways_on_t1_from_round_off():
    """PC&SH with the current interaction matrix on t1: the camera leaves the optical axis.
    The lateral offset after 4 iterations scales with an injected asymmetry (a tilt of eps rad
    about x): it grows by about 1e8 over 4 iterations, so round-off alone (eps = 0) starts it.
    The Tx/wy (and Ty/wx) columns of L_xy are nearly parallel for a target of 56 px radius at
    780 px focal length (condition number ~1.7e3), and the residual that the z partition leaves
    (the chord of a finite rotation against the tangent of wz) is large, so the current L_xy^+
    turns tiny asymmetries into large, opposite Tx and wy. This is the law, not a defect."""
    lateral = []
    for eps in (1e-14, 1e-12, 1e-10):
        start = tasks.start_pose("t1", np.array([90.0])) @ make_pose(axis_rotation("x", eps), np.zeros(3))
        tr = engine.run(law("pcsh"), start, 0, 0.0, "true", SCENE, FIRST_STEPS, record=True).trajectory
        lateral.append(np.linalg.norm(tr.poses[4, 0, :2, 3]))
    lateral = np.array(lateral)
    assert np.all(lateral / [1e-14, 1e-12, 1e-10] > 1e6)
    np.testing.assert_allclose(lateral[1] / lateral[0], 100, rtol=0.5)
    r = run("pcsh", "t1", PCSH_T1)
    assert np.all(r.max_camera_excursion_m > 0.3), r.max_camera_excursion_m


def test_pcsh_goal_interaction_keeps_the_camera_still_on_t1():
    """With L_xy at the goal (constant) the same partition has no such feedback: negligible camera
    motion and success on 90..170 degrees, as the paper reports for PC&SH."""
    r = run("pcsh", "t1", PCSH_T1, interaction="goal")
    assert np.all(r.halt == Halt.SUCCESS)
    assert np.all(r.max_camera_excursion_m < 1e-3)


def test_pcsh_mean_interaction_is_rank_deficient_at_90_deg_and_still_converges():
    """The mean of L_xy at f and at f* loses rank when the image is turned by 90 degrees; its
    pseudo-inverse moves the camera along what it spans (this halted as singular_jacobian at k = 0)."""
    start = tasks.start_pose("t1", np.array([90.0]))
    f = engine.measure(SCENE, start, np.zeros((1, 4, 2))).f_true
    L_xy = control.interaction(GOAL, f, np.full((1, 4), 1.4), "mean")[0][:, control.PCSH_XY]
    s = np.linalg.svd(L_xy, compute_uv=False)
    assert s[-1] / s[0] < 1e-15
    r = run("pcsh", "t1", [90.0], interaction="mean")
    assert r.halt[0] == Halt.SUCCESS


def test_pcsh_drift_vanishes_with_a_larger_target_in_the_image():
    """Four times the target size (better conditioned L_xy): the current law stays on the axis."""
    big = Scene(target_size_m=0.4)
    r = run("pcsh", "t1", PCSH_T1, scene=big)
    assert np.all(r.halt == Halt.SUCCESS)
    assert np.all(r.max_camera_excursion_m < 0.01)


def test_segment_angle_wraps_across_180_deg():
    f = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    for theta_star, theta, expected in [(np.radians(179), np.radians(-179), np.radians(-358 + 360)),
                                        (np.radians(-179), np.radians(179), np.radians(358 - 360)),
                                        (0.0, np.pi, np.pi), (np.pi, 0.0, np.pi)]:
        def at(angle):
            g = f.copy()
            g[1] = [np.cos(angle), np.sin(angle)]
            return g
        d = control.wrap_angle(control.segment_angle(at(theta), 0, 1) - control.segment_angle(at(theta_star), 0, 1))
        assert d == pytest.approx(expected if abs(expected) != np.pi else np.pi, abs=1e-12)
        assert -np.pi < d <= np.pi
    assert control.wrap_angle(np.array([-np.pi, 3 * np.pi, -3 * np.pi + 1e-9]))[:2].tolist() == [np.pi, np.pi]


def test_pcsh_segment_is_the_lowest_indexed_diagonal():
    assert control.longest_segment(GOAL.features) == (0, 2)


def test_pcsh_turns_the_right_way_beyond_180_deg():
    """t1 at 210 deg is -150 deg: the shorter way round is the other direction."""
    wz = [run("pcsh", "t1", [v], interaction="goal", criteria=FIRST_STEPS, record=True).trajectory.twists[0, 0, 5]
          for v in (150.0, 210.0)]
    assert wz[0] < 0 < wz[1]  # turned +150 deg: turn back negatively; turned -150 deg: positively
    np.testing.assert_allclose(wz[0], -wz[1], rtol=1e-12)


BIT_FOR_BIT_ITERATIONS = 120
"""Steps compared in the batch-of-one tests: the noisy episodes that would run to 300 halt there (a
batch of one runs on Python floats, so the whole 300 would take most of the unit tier's budget)."""


def noisy_batch(method):
    specs = [(t, v, n, k) for t, v in (("t1", 60), ("t2", 0.5), ("t3", 20), ("t4", 30))
             for n in (0.0, 0.6) for k in range(3)]
    starts = np.concatenate([tasks.start_pose(t, np.array([v])) for t, v, _, _ in specs])
    seeds = np.array([episode_seed(1, method, t, v, n, "true", k) for t, v, n, k in specs], dtype=np.uint64)
    return starts, seeds, np.array([n for *_, n, _ in specs])


INTERACTIONS = ("current", "goal")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("interaction", INTERACTIONS)
def test_batch_equals_single_episode_bit_for_bit_with_noise(method, interaction):
    starts, seeds, noise = noisy_batch(method)
    lw = law(method, interaction)
    criteria = HaltCriteria(max_iterations=BIT_FOR_BIT_ITERATIONS)
    many = engine.run(lw, starts, seeds, noise, "initial", SCENE, criteria)
    # Alone: one episode of every task, two of them noisy (task j at noise level (j + c) % 2 with the c-th matrix, so
    # each task runs alone noise-free and noisy with each law; rows: task, noise level, trial), and one episode of
    # every halt reason of the batch.
    c = INTERACTIONS.index(interaction)
    alone = [6 * j + 3 * ((j + c) % 2) + j % 3 for j in range(4)]
    alone += [int(np.flatnonzero(many.halt == h)[0]) for h in np.unique(many.halt) if h not in many.halt[alone]]
    for i in alone:
        one = engine.run(lw, starts[i:i + 1], seeds[i:i + 1], noise[i:i + 1], "initial", SCENE, criteria)
        for name in (*engine.METRICS, "halt"):
            assert np.array_equal(getattr(one, name)[0], getattr(many, name)[i]), (i, name)


@pytest.mark.parametrize("method", ["2.5d", "kd"])
def test_homography_failure_halts_with_its_own_reason(method):
    """Collinear measured features: no homography, the law says so, the twist is zero."""
    lw = law(method)
    f = np.array([[[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]]])
    out = lw(f, np.full((1, 4), 1.4), lw.initial_state((1,)))
    assert out.status[0] == control.LawStatus.HOMOGRAPHY_FAILED
    assert np.all(out.twist == 0)


@pytest.mark.parametrize("method", ["2.5d", "kd"])
def test_a_mirrored_image_has_no_valid_decomposition(method):
    """The goal image mirrored left-right is an exact homography (diag(-1, 1, 1)), but a reflection:
    det H < 0, the two cameras would be on opposite sides of the plane, so no (R, t/d, n) passes
    the visibility test. The law halts with its own reason and a zero twist."""
    lw = law(method)
    f = (GOAL.features * [-1.0, 1.0])[None]
    out = lw(f, np.full((1, 4), 1.4), lw.initial_state((1,)))
    assert out.status[0] == control.LawStatus.NO_VALID_DECOMPOSITION
    assert np.all(out.twist == 0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("depth", ["goal", "initial"])
def test_depth_modes_run_every_method(method, depth):
    r = run(method, "t2", [-0.5, 0.5], depth=depth)
    assert np.all(r.halt == Halt.SUCCESS), [Halt(h).label for h in r.halt]

"""The controller's decision without ROS (vs_controllers.servo.Servo): the twist is the core law's times
the rate; readiness, stale, malformed, success halt, law failure and saturation give the status codes of
vs_interfaces/ControllerStatus; the law state resets per episode; a resent message is answered from the
cache without stepping the law; the rules between parameters are refused with their names.

Oracles: vs_core's laws on a batch of one, vs_core.halt.mean_point_error, the camera conversion of
vs_graph.convert.Intrinsics.
"""
from __future__ import annotations

import copy
import functools
import math
from importlib import resources

import numpy as np
import pytest
import yaml
from vs_interfaces.msg import ControllerStatus

from vs_controllers.parameters import SIMULATOR_PARAMETERS
from vs_controllers.servo import ANSWERS_KEPT, WAITING_TEXT, Servo
from vs_core import control, engine, gains, tasks
from vs_core.camera import project
from vs_core.halt import mean_point_error
from vs_core.scene import Scene, camera_points, depth_estimate
from vs_graph.convert import Intrinsics
from vs_graph.wire import Features

pytestmark = pytest.mark.unit

SCENE = Scene()
SIM_CAMERA = Intrinsics(SCENE.focal_px, SCENE.focal_px)
RATE_HZ = 32.0
T0_NS = 5_000_000_000
UNLIMITED = {"max_linear_speed": math.inf, "max_angular_speed": math.inf}


@functools.cache
def _file_defaults() -> dict:
    """The defaults of vs_controllers/parameters.yaml, read once (PyYAML's parser took most of this file's time)."""
    raw = yaml.safe_load(resources.files("vs_controllers").joinpath("parameters.yaml").read_text())
    return {name: entry["default"] for name, entry in raw.items()}


def parameters(real_robot=False, **overrides) -> dict:
    """The defaults of vs_controllers/parameters.yaml (read as a node would get them), then the simulator's
    settings (SIMULATOR_PARAMETERS) unless ``real_robot``, then ``overrides``."""
    values = copy.deepcopy(_file_defaults())
    if not real_robot:
        values.update(SIMULATOR_PARAMETERS)
    values.update(control_rate_hz=RATE_HZ, **overrides)
    return values


def ready_servo(method="ibvs", camera=SIM_CAMERA, **overrides) -> Servo:
    servo = Servo(method, parameters(**overrides))
    assert servo.set_intrinsics(camera) is None
    x, y = camera.from_core(SCENE.goal_features)
    assert servo.set_goal(x, y, SCENE.goal_depths) is None
    return servo


def start_features(task="t1", value=30.0):
    """Noise-free core features (4, 2) and depths (4,) at a task's start pose."""
    X_c = camera_points(tasks.start_pose(task, np.array([value]), SCENE), SCENE.target_points)
    return project(X_c, SCENE.focal_px)[0], X_c[0, :, 2]


def features(f, z=(), *, camera=SIM_CAMERA, episode=0, iteration=0, stamp=T0_NS) -> Features:
    x, y = camera.from_core(f)
    return Features(stamp, "camera_optical_frame", episode, iteration, x, y, np.asarray(z, dtype=float))


def core_twist(method, f, z, state=None):
    """(twist (6,) [m/s, rad/s], state) of the method's law with the committed gains, times the rate."""
    law = control.make_law(method, engine.scene_goal(SCENE), gains.load_gains(method))
    out = law(f[None], z[None], law.initial_state((1,)) if state is None else state)
    return out.twist[0] * RATE_HZ, out.state


GOOD_F, GOOD_Z = start_features()


@pytest.mark.parametrize("method", sorted(control.LAWS))
def test_twist_is_the_core_law_times_the_rate(method):
    servo = ready_servo(method, **UNLIMITED)
    f, z = start_features("t1", 30.0)
    d = servo.decide(features(f, z), T0_NS)
    expected, _ = core_twist(method, f, z)
    assert d.code == ControllerStatus.OK and d.message == "" and d.law_status == 0 and not d.resent
    np.testing.assert_array_equal(d.twist, expected)
    assert np.linalg.norm(d.twist) > 0
    assert d.error_px == float(mean_point_error(f[None], SCENE.goal_features)[0])


def test_the_law_state_carries_over_the_steps_of_an_episode():
    servo = ready_servo("kd", depth_mode="goal", **UNLIMITED)
    f0, _ = start_features("t2", -0.5)
    f1, _ = start_features("t2", -0.4)
    z = np.full(4, SCENE.goal_depth_m)
    first, state = core_twist("kd", f0, z)
    second, _ = core_twist("kd", f1, z, state)
    np.testing.assert_array_equal(servo.decide(features(f0), T0_NS).twist, first)
    np.testing.assert_array_equal(servo.decide(features(f1, iteration=1, stamp=T0_NS + 1), T0_NS + 1).twist, second)


@pytest.mark.parametrize("mode", ["goal", "initial"])
def test_depth_modes_use_the_core_depth_estimate_and_reset_with_the_episode(mode):
    servo = ready_servo("ibvs", depth_mode=mode, **UNLIMITED)
    f0, z0 = start_features("t2", -0.5)
    f1, z1 = start_features("t2", -0.4)
    servo.decide(features(f0, z0), T0_NS)
    d = servo.decide(features(f1, z1, iteration=1, stamp=T0_NS + 1), T0_NS + 1)
    z_used = depth_estimate(mode, z1[None], z0[None], SCENE.goal_depth_m)[0]
    np.testing.assert_array_equal(d.twist, core_twist("ibvs", f1, z_used)[0])
    # A new episode starts afresh: its first message is its own initial depth.
    d = servo.decide(features(f1, z1, episode=1), T0_NS + 2)
    z_used = depth_estimate(mode, z1[None], z1[None], SCENE.goal_depth_m)[0]
    np.testing.assert_array_equal(d.twist, core_twist("ibvs", f1, z_used)[0])


def test_anisotropic_off_centre_intrinsics_give_the_square_pixel_twist():
    camera = Intrinsics(fx=780.0, fy=700.0, cx=320.5, cy=241.25)
    servo = ready_servo("pcsh", camera=camera, **UNLIMITED)
    f, z = start_features("t4", 40.0)
    d = servo.decide(features(f, z, camera=camera), T0_NS)
    assert d.code == ControllerStatus.OK
    np.testing.assert_allclose(d.twist, core_twist("pcsh", f, z)[0], rtol=1e-9, atol=1e-12)


# --- readiness ------------------------------------------------------------------------------------

def test_waiting_for_the_goal_then_the_camera_info_then_ready():
    servo = Servo("pcsh", parameters())
    assert servo.readiness == ControllerStatus.WAITING_FOR_GOAL
    d = servo.decide(features(GOOD_F, GOOD_Z), T0_NS)
    assert (d.code, d.message) == (ControllerStatus.WAITING_FOR_GOAL, "no goal features yet")
    assert np.array_equal(d.twist, np.zeros(6))
    x, y = SIM_CAMERA.from_core(SCENE.goal_features)
    assert servo.set_goal(x, y, SCENE.goal_depths) is None
    assert servo.readiness == ControllerStatus.WAITING_FOR_CAMERA_INFO
    assert servo.decide(features(GOOD_F, GOOD_Z, iteration=1), T0_NS).code == ControllerStatus.WAITING_FOR_CAMERA_INFO
    assert servo.set_intrinsics(SIM_CAMERA) is None
    assert servo.readiness == ControllerStatus.WAITING_FOR_FEATURES
    assert servo.decide(features(GOOD_F, GOOD_Z, iteration=2), T0_NS).code == ControllerStatus.OK
    assert set(WAITING_TEXT) == {ControllerStatus.WAITING_FOR_GOAL, ControllerStatus.WAITING_FOR_CAMERA_INFO,
                                 ControllerStatus.WAITING_FOR_FEATURES, ControllerStatus.DISENGAGED}


def test_a_goal_from_the_parameters_waits_only_for_the_camera_info():
    x, y = SIM_CAMERA.from_core(SCENE.goal_features)
    servo = Servo("ibvs", parameters(goal_u=list(x), goal_v=list(y), goal_depth=list(SCENE.goal_depths)))
    assert servo.readiness == ControllerStatus.WAITING_FOR_CAMERA_INFO
    servo.set_intrinsics(SIM_CAMERA)
    assert servo.decide(features(GOOD_F, GOOD_Z), T0_NS).code == ControllerStatus.OK


def test_an_unusable_goal_is_refused_with_the_reason():
    servo = Servo("ibvs", parameters())
    servo.set_intrinsics(SIM_CAMERA)
    problem = servo.set_goal([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0], ())
    assert problem == "4 u, 3 v, 0 depth values"
    assert servo.readiness == ControllerStatus.WAITING_FOR_GOAL and servo.goal_points is None  # none in force
    assert servo.set_goal([1.0, np.nan, 3.0], [1.0, 2.0, 3.0], ()) == "NaN or inf in the points"
    assert servo.set_goal([1.0, 2.0], [1.0, 2.0], ()) == "a goal needs at least 3 points, got 2"
    assert servo.decide(features(GOOD_F, GOOD_Z), T0_NS).code == ControllerStatus.WAITING_FOR_GOAL


# --- bad input ------------------------------------------------------------------------------------

GX, GY = SIM_CAMERA.from_core(GOOD_F)
MALFORMED = {
    "three points": (GX[:3], GY[:3], GOOD_Z[:3]),
    "u and v lengths differ": (GX, GY[:3], GOOD_Z),
    "depth length differs": (GX, GY, GOOD_Z[:2]),
    "nan in u": (np.r_[np.nan, GX[1:]], GY, GOOD_Z),
    "inf in v": (GX, np.r_[GY[:3], np.inf], GOOD_Z),
    "point behind the camera": (GX, GY, np.r_[GOOD_Z[:3], -0.2]),
    "no depth in mode true": (GX, GY, np.zeros(0)),
}


def test_malformed_input_gives_zero_twist_and_leaves_the_law_state_alone():
    servo = ready_servo("kd", **UNLIMITED)
    for i, (case, (x, y, depth)) in enumerate(MALFORMED.items()):
        d = servo.decide(Features(T0_NS, "", 0, i, x, y, depth), T0_NS)
        assert d.code == ControllerStatus.MALFORMED_INPUT and d.message, case
        assert np.array_equal(d.twist, np.zeros(6)), case
    d = servo.decide(features(GOOD_F, GOOD_Z, iteration=99), T0_NS)
    assert d.code == ControllerStatus.OK
    np.testing.assert_array_equal(d.twist, core_twist("kd", GOOD_F, GOOD_Z)[0])  # the law's first step


def test_features_older_than_the_timeout_are_stale():
    servo = ready_servo("ibvs", command_timeout_s=0.25)
    d = servo.decide(features(GOOD_F, GOOD_Z, stamp=T0_NS), T0_NS + 250_000_001)
    assert d.code == ControllerStatus.STALE_INPUT and np.array_equal(d.twist, np.zeros(6))
    assert d.message == "features 0.250 s old (command_timeout_s 0.25)"
    d = servo.decide(features(GOOD_F, GOOD_Z, iteration=1, stamp=T0_NS), T0_NS + 250_000_000)  # exactly the timeout
    assert d.code == ControllerStatus.OK


def test_features_stamped_ahead_of_the_clock_are_stale_and_other_clocks_are_named():
    """A stamp in the future is no fresher than an old one: both beyond command_timeout_s are refused; a
    stream an hour away is on another clock (sim time against wall time), and the message says so."""
    servo = ready_servo("ibvs", command_timeout_s=0.25)
    d = servo.decide(features(GOOD_F, GOOD_Z, stamp=T0_NS + 250_000_001), T0_NS)
    assert d.code == ControllerStatus.STALE_INPUT and np.array_equal(d.twist, np.zeros(6))
    assert d.message == "features stamped 0.250 s ahead of this node's clock (command_timeout_s 0.25)"
    hour = 3600 * 1_000_000_000
    for stamp, now in ((T0_NS + hour, T0_NS), (T0_NS, T0_NS + hour)):
        d = servo.decide(features(GOOD_F, GOOD_Z, iteration=1, stamp=stamp), now)
        assert d.code == ControllerStatus.STALE_INPUT and "different clocks (use_sim_time" in d.message
    d = servo.decide(features(GOOD_F, GOOD_Z, iteration=2, stamp=T0_NS + 31_250_000), T0_NS)  # one period ahead
    assert d.code == ControllerStatus.OK  # lockstep: the measurement may come before its /clock
    d = servo.decide(features(GOOD_F, GOOD_Z, iteration=3, stamp=T0_NS), 0)
    assert d.code == ControllerStatus.OK  # sim time before the first /clock: nothing to judge the stamp by


def test_law_failure_gives_zero_twist_and_the_law_status():
    servo = ready_servo("pcsh")
    x = np.full(4, 10.0)
    d = servo.decide(Features(T0_NS, "", 0, 0, x, x, np.ones(4)), T0_NS)  # four identical points: no area
    assert d.code == ControllerStatus.LAW_FAILURE and d.law_status == control.LawStatus.SINGULAR_JACOBIAN
    assert d.message == "singular_jacobian" and np.array_equal(d.twist, np.zeros(6))


# --- output ---------------------------------------------------------------------------------------

def test_velocity_limits_scale_the_twist_as_a_whole():
    servo = ready_servo("ibvs", max_linear_speed=0.01, max_angular_speed=0.02)
    f, z = start_features("t3", 30.0)
    d = servo.decide(features(f, z), T0_NS)
    free = core_twist("ibvs", f, z)[0]
    assert np.linalg.norm(free[:3]) > 0.01 or np.linalg.norm(free[3:]) > 0.02
    assert np.linalg.norm(d.twist[:3]) <= 0.01 * (1 + 1e-12) and np.linalg.norm(d.twist[3:]) <= 0.02 * (1 + 1e-12)
    assert d.twist @ free / (np.linalg.norm(d.twist) * np.linalg.norm(free)) == pytest.approx(1.0, abs=1e-12)
    assert d.code == ControllerStatus.OK and d.message.startswith("saturated (scale ")


def test_success_halts_for_the_rest_of_the_episode():
    servo = ready_servo("ibvs")
    near = SCENE.goal_features + 0.3  # mean error 0.42 px < success_px 1 px
    d = servo.decide(features(near, SCENE.goal_depths, episode=3, iteration=10), T0_NS)
    assert d.code == ControllerStatus.HALTED_SUCCESS and np.array_equal(d.twist, np.zeros(6))
    assert d.error_px == pytest.approx(0.3 * math.sqrt(2))
    d = servo.decide(features(GOOD_F, GOOD_Z, episode=3, iteration=11), T0_NS)
    assert d.code == ControllerStatus.HALTED_SUCCESS
    d = servo.decide(features(GOOD_F, GOOD_Z, episode=4, iteration=0), T0_NS)
    assert d.code == ControllerStatus.OK and np.linalg.norm(d.twist) > 0


def test_success_px_zero_never_halts():
    servo = ready_servo("ibvs", success_px=0.0)
    d = servo.decide(features(SCENE.goal_features + 0.3, SCENE.goal_depths), T0_NS)
    assert d.code == ControllerStatus.OK


# --- resent measurements ----------------------------------------------------------------------------

def test_a_resent_measurement_gets_its_first_answer_without_stepping_the_law():
    servo = ready_servo("kd", depth_mode="goal")
    fresh = ready_servo("kd", depth_mode="goal")
    shifted = GOOD_F + 3.0
    sequence = [features(g, iteration=k, stamp=T0_NS + k) for k, g in enumerate((GOOD_F, shifted, GOOD_F))]
    answers = [servo.decide(m, m.stamp) for m in sequence]
    for m, first in zip(sequence[:2], answers):
        again = servo.decide(m, m.stamp + 1)
        assert again.resent and np.array_equal(again.twist, first.twist) and again.code == first.code
    for m in sequence:
        fresh.decide(m, m.stamp)
    last = features(shifted, iteration=3, stamp=T0_NS + 3)
    np.testing.assert_array_equal(servo.decide(last, last.stamp).twist, fresh.decide(last, last.stamp).twist)


def test_a_resent_measurement_after_the_timeout_is_stale_not_answered_from_the_cache():
    """A repeat of an old message (a stuck driver, a late resend) got its first, moving answer back at any
    time, and in the node re-armed the watchdog: an old command kept alive for ever."""
    servo = ready_servo("ibvs")
    first = features(GOOD_F, GOOD_Z, stamp=T0_NS)
    moving = servo.decide(first, T0_NS)
    assert moving.code == ControllerStatus.OK and np.any(moving.twist)
    timeout_ns = int(parameters()["command_timeout_s"] * 1e9)
    assert servo.decide(first, T0_NS + timeout_ns).code == ControllerStatus.OK  # still fresh: from the cache
    late = servo.decide(first, T0_NS + timeout_ns + 1)
    assert late.resent and late.code == ControllerStatus.STALE_INPUT and not np.any(late.twist)
    assert "s old" in late.message


def test_the_cache_keeps_the_last_answers_only():
    servo = ready_servo("ibvs", depth_mode="goal")
    messages = [features(GOOD_F + 0.01 * k, iteration=k, stamp=T0_NS + k) for k in range(ANSWERS_KEPT + 1)]
    for m in messages:
        servo.decide(m, m.stamp)
    assert servo.decide(messages[1], messages[1].stamp).resent
    assert not servo.decide(messages[0], messages[0].stamp).resent  # dropped: decided again


# --- parameters -------------------------------------------------------------------------------------

@pytest.mark.parametrize("method, overrides, words", [
    ("ibvs", {"command_timeout_s": 1 / RATE_HZ}, "parameter 'command_timeout_s'"),
    ("ibvs", {"goal_u": [1.0, 2.0, 3.0], "goal_v": [1.0, 2.0]}, "'goal_u', 'goal_v'"),
    ("ibvs", {"goal_u": [1.0, 2.0], "goal_v": [1.0, 2.0]}, "at least 3 points"),
    ("ibvs", {"gains_file": "/nonexistent/gains.yaml"}, "parameter 'gains_file'"),
    ("estimated", {}, "unknown method 'estimated'"),
])
def test_rules_between_parameters_are_refused_with_their_names(method, overrides, words):
    with pytest.raises(ValueError, match=words):
        Servo(method, parameters(**overrides))


def test_explicit_gains_replace_the_calibrated_ones():
    g = [0.1, 0.1, 0.2, 0.1, 0.1, 0.3]
    servo = ready_servo("pcsh", gains=g, gains_file="", **UNLIMITED)
    law = control.make_law("pcsh", engine.scene_goal(SCENE), np.array(g))
    out = law(GOOD_F[None], GOOD_Z[None], law.initial_state((1,)))
    np.testing.assert_array_equal(servo.decide(features(GOOD_F, GOOD_Z), T0_NS).twist, out.twist[0] * RATE_HZ)


def test_a_gains_file_replaces_the_gains_and_empty_gains_are_the_calibrated_ones(tmp_path):
    """The node's default gains are one value on all six; the reproduction passes the calibrated table as
    gains_file, which wins over gains; gains set empty also mean the committed calibration."""
    node_default = Servo("kd", parameters(real_robot=True))
    np.testing.assert_array_equal(node_default.gains, np.full(6, 0.1))
    assert Servo("kd", parameters()).gains.tolist() == gains.load_gains("kd").tolist()
    assert Servo("kd", parameters(real_robot=True, gains=[])).gains.tolist() == gains.load_gains("kd").tolist()
    table = tmp_path / "gains.yaml"
    table.write_text(yaml.safe_dump({"kd": dict(zip(gains.DOFS, [0.2, 0.2, 0.3, 0.4, 0.4, 0.5]))}))
    servo = Servo("kd", parameters(real_robot=True, gains_file=str(table), gains=[0.1] * 6))
    assert servo.gains.tolist() == [0.2, 0.2, 0.3, 0.4, 0.4, 0.5]


# --- a real robot: regulation, engagement, smooth start, the goal taught, bounds, stop stamps ----------

def real_servo(method="ibvs", **overrides) -> Servo:
    """A servo with the node's own defaults (a real robot's: mode regulate, acceleration limits), ready."""
    servo = Servo(method, parameters(real_robot=True, **overrides))
    servo.set_intrinsics(SIM_CAMERA)
    servo.set_goal(*SIM_CAMERA.from_core(SCENE.goal_features), SCENE.goal_depths)
    return servo


def shifted(px: float, k: int) -> Features:
    """The goal with every point px [px] to the right: mean error px; measurement k, stamped T0 + k ns."""
    return features(SCENE.goal_features + [px, 0.0], SCENE.goal_depths, iteration=k, stamp=T0_NS + k)


def test_regulation_holds_at_success_and_resumes_above_resume_px_without_chatter():
    """A real detector publishes episode 0 forever: after a success the node must servo again when the
    target moves away, and between success_px and resume_px it keeps doing what it did."""
    servo = real_servo(success_px=1.0, resume_px=3.0, max_linear_accel=np.inf, max_angular_accel=np.inf)
    codes = [servo.decide(shifted(px, k), T0_NS + k).code for k, px in enumerate([2.0, 0.5, 2.0, 2.9, 20.0, 2.0, 0.9, 2.9])]
    OK, HOLD = ControllerStatus.OK, ControllerStatus.HALTED_SUCCESS
    assert codes == [OK, HOLD, HOLD, HOLD, OK, OK, HOLD, HOLD]
    held = servo.decide(shifted(2.0, 20), T0_NS + 20)
    assert held.code == HOLD and np.array_equal(held.twist, np.zeros(6)) and "resume_px 3" in held.message


def test_episode_mode_still_halts_until_the_episode_changes():
    servo = ready_servo("ibvs", success_px=1.0, resume_px=3.0)
    assert servo.decide(shifted(0.5, 0), T0_NS).code == ControllerStatus.HALTED_SUCCESS
    assert servo.decide(shifted(20.0, 1), T0_NS).code == ControllerStatus.HALTED_SUCCESS
    moved = features(SCENE.goal_features + [20.0, 0.0], SCENE.goal_depths, episode=1, stamp=T0_NS + 2)
    assert servo.decide(moved, T0_NS).code == ControllerStatus.OK


def test_resume_px_below_success_px_is_refused():
    with pytest.raises(ValueError, match="parameter 'resume_px'.*success_px"):
        Servo("ibvs", parameters(real_robot=True, success_px=2.0, resume_px=1.0))


def test_the_command_starts_and_resumes_from_rest_within_the_acceleration_limits():
    """No step when servoing starts or resumes: each step changes the command by at most max_*_accel /
    rate (the change scaled as a whole); a stop is immediate; without limits the first command is the law's."""
    lin, ang = 0.2, 1.0
    servo = real_servo(max_linear_accel=lin, max_angular_accel=ang, **UNLIMITED)
    free = real_servo(max_linear_accel=np.inf, max_angular_accel=np.inf, **UNLIMITED).decide(shifted(20.0, 0), T0_NS).twist
    previous, answers = np.zeros(6), []
    for k in range(40):
        d = servo.decide(shifted(20.0, k), T0_NS + k)
        change = d.twist - previous
        assert np.linalg.norm(change[:3]) <= lin / RATE_HZ * (1 + 1e-12)
        assert np.linalg.norm(change[3:]) <= ang / RATE_HZ * (1 + 1e-12)
        previous = d.twist
        answers.append(d)
    first = answers[0].twist
    assert first @ free / (np.linalg.norm(first) * np.linalg.norm(free)) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(first[:3]) == pytest.approx(lin / RATE_HZ) and "acceleration limited" in answers[0].message
    np.testing.assert_allclose(answers[-1].twist, free, rtol=1e-12, atol=1e-15)  # ramped up to the law's command
    assert answers[-1].message == ""
    assert servo.decide(shifted(0.5, 100), T0_NS + 100).code == ControllerStatus.HALTED_SUCCESS  # stops at once
    resumed = servo.decide(shifted(20.0, 101), T0_NS + 101)
    assert resumed.code == ControllerStatus.OK and np.linalg.norm(resumed.twist[:3]) <= lin / RATE_HZ * (1 + 1e-12)
    servo.stopped()  # the node's watchdog sent a zero twist: ramp again from rest
    again = servo.decide(shifted(20.0, 102), T0_NS + 102)
    np.testing.assert_allclose(again.twist, resumed.twist, rtol=1e-12)


def test_disengaged_answers_without_motion_with_the_error_and_engaging_starts_afresh():
    servo = real_servo("kd", depth_mode="goal")
    servo.engage(False)
    d = servo.decide(shifted(20.0, 0), T0_NS)
    assert d.code == ControllerStatus.DISENGAGED and np.array_equal(d.twist, np.zeros(6))
    assert d.error_px == pytest.approx(20.0) and "~/enable" in d.message
    stale = servo.decide(shifted(20.0, 1), T0_NS + 10**9)
    assert stale.code == ControllerStatus.DISENGAGED and "s old" in stale.message  # what would stop it, said
    servo.engage(True)
    fresh = real_servo("kd", depth_mode="goal")
    np.testing.assert_array_equal(servo.decide(shifted(20.0, 2), T0_NS + 2).twist, fresh.decide(shifted(20.0, 2), T0_NS + 2).twist)


def test_capture_goal_takes_the_latest_fresh_valid_features():
    servo = Servo("ibvs", parameters(real_robot=True))
    assert servo.capture_goal(None, T0_NS) == "no features received yet"
    taught = features(GOOD_F, GOOD_Z)
    assert "s old" in servo.capture_goal(taught, T0_NS + 10**9)
    assert "NaN" in servo.capture_goal(Features(T0_NS, "", 0, 0, np.r_[np.nan, GX[1:]], GY, GOOD_Z), T0_NS)
    assert servo.goal_points is None and servo.readiness == ControllerStatus.WAITING_FOR_GOAL
    assert servo.capture_goal(taught, T0_NS) is None
    np.testing.assert_array_equal(servo.goal_points[0], taught.u)
    np.testing.assert_array_equal(servo.goal_points[2], GOOD_Z)
    servo.set_intrinsics(SIM_CAMERA)
    d = servo.decide(features(GOOD_F, GOOD_Z, iteration=1), T0_NS)
    assert d.code == ControllerStatus.HALTED_SUCCESS and d.error_px == 0.0  # at the taught goal
    no_depth = Features(T0_NS, "", 0, 2, GX + 5.0, GY, np.zeros(0))
    assert servo.capture_goal(no_depth, T0_NS) is None and servo.goal_points[2].size == 0  # goal_depth_m then


def test_max_points_refuses_goals_and_features_before_any_law_runs(monkeypatch):
    """A 10,000-point goal (parameter, topic, capture) or feature message is refused at once with a
    reason that names max_points; no law is built or stepped."""
    import vs_controllers.servo as servo_module

    many = np.linspace(-200.0, 200.0, 10_000)
    with pytest.raises(ValueError, match=r"parameter 'goal_u': 10000 points, more than max_points \(64\)"):
        Servo("pcsh", parameters(real_robot=True, goal_u=list(many), goal_v=list(many)))
    servo = real_servo("pcsh")

    def no_law(*args, **kwargs):
        raise AssertionError("a law was built")

    monkeypatch.setattr(servo_module, "make_law", no_law)
    assert servo.set_goal(many, many) == "10000 goal points, more than max_points (64)"
    assert servo.readiness == ControllerStatus.WAITING_FOR_GOAL and servo.goal_points is None
    assert servo.capture_goal(Features(T0_NS, "", 0, 0, many, many, np.zeros(0)), T0_NS) == "10000 points, more than max_points (64)"
    monkeypatch.undo()
    servo = real_servo("pcsh")
    d = servo.decide(Features(T0_NS, "", 0, 0, many, many, np.ones(many.size)), T0_NS)
    assert d.code == ControllerStatus.MALFORMED_INPUT and d.message == "10000 points, more than max_points (64)"


def test_every_zero_twist_is_stamped_with_the_node_clock_and_never_before_its_measurement():
    """A consumer that drops old commands must not drop a stop: stale features get a zero twist stamped
    now, not with their stamp; a law failure on a measurement one period ahead of the clock (lockstep,
    before its /clock) is stamped with the measurement; a twist with the features' stamp."""
    servo = ready_servo("pcsh", command_timeout_s=0.25)  # pcsh: four identical points are a law failure
    now = T0_NS + 3600 * 10**9
    stale = servo.decide(features(GOOD_F, GOOD_Z, stamp=T0_NS), now)
    assert stale.code == ControllerStatus.STALE_INPUT and stale.stamp_ns == now
    assert "different clocks" in stale.message
    ok = servo.decide(features(GOOD_F, GOOD_Z, iteration=1, stamp=now - 10**6), now)
    assert ok.code == ControllerStatus.OK and ok.stamp_ns == now - 10**6
    x = np.full(4, 10.0)
    late = servo.decide(Features(now - 10**6, "", 0, 2, x, x, np.ones(4)), now)
    assert late.code == ControllerStatus.LAW_FAILURE and late.stamp_ns == now
    ahead = servo.decide(Features(now + 31_250_000, "", 0, 3, x, x, np.ones(4)), now)
    assert ahead.code == ControllerStatus.LAW_FAILURE and ahead.stamp_ns == now + 31_250_000
    bad = servo.decide(features(GOOD_F, iteration=4, stamp=now - 10**6), now)  # no depth in mode true
    assert bad.code == ControllerStatus.MALFORMED_INPUT and bad.stamp_ns == now


def test_camera_info_with_every_frame_does_not_restart_the_law():
    """A camera driver sends camera_info with every frame: the same intrinsics again keep the law's state."""
    servo = ready_servo("kd", depth_mode="goal")
    fresh = ready_servo("kd", depth_mode="goal")
    for k, g in enumerate((GOOD_F, GOOD_F + 3.0, GOOD_F)):
        assert servo.set_intrinsics(Intrinsics(SCENE.focal_px, SCENE.focal_px)) is None
        a = servo.decide(features(g, iteration=k, stamp=T0_NS + k), T0_NS + k)
        np.testing.assert_array_equal(a.twist, fresh.decide(features(g, iteration=k, stamp=T0_NS + k), T0_NS + k).twist)

"""The controller's decision without ROS (vs_controllers.servo.Servo): the twist is the core law's times
the rate; readiness, stale, malformed, success halt, law failure and saturation give the status codes of
vs_interfaces/ControllerStatus; the law state resets per episode; a resent message is answered from the
cache without stepping the law; the rules between parameters are refused with their names.

Oracles: vs_core's laws on a batch of one, vs_core.halt.mean_point_error, the camera conversion of
vs_graph.convert.Intrinsics.
"""
from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest
import yaml
from vs_interfaces.msg import ControllerStatus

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


def parameters(**overrides) -> dict:
    """The defaults of vs_controllers/parameters.yaml (read as a node would get them), then ``overrides``."""
    raw = yaml.safe_load(resources.files("vs_controllers").joinpath("parameters.yaml").read_text())
    values = {name: entry["default"] for name, entry in raw.items()}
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
                                 ControllerStatus.WAITING_FOR_FEATURES}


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
    assert servo.readiness == ControllerStatus.WAITING_FOR_GOAL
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
    servo = ready_servo("pcsh", gains=g, **UNLIMITED)
    law = control.make_law("pcsh", engine.scene_goal(SCENE), np.array(g))
    out = law(GOOD_F[None], GOOD_Z[None], law.initial_state((1,)))
    np.testing.assert_array_equal(servo.decide(features(GOOD_F, GOOD_Z), T0_NS).twist, out.twist[0] * RATE_HZ)

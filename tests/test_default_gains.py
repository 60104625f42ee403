"""The controller nodes' default gains (parameters.yaml ``gains``: one value on all six DOFs) reduce a
small lateral, depth or roll offset monotonically with each of the four methods, as a real-robot user
runs them: through ``vs_controllers.servo.Servo`` with every default of parameters.yaml (mode regulate,
velocity and acceleration limits), the camera moved by each twist over one control period.

The paper's calibrated per-DOF gains (vs_core/data/gains.yaml) stay what the reproduction runs (the
graph engine passes them as gains_file); with them PC&SH swings the wrong way on a depth offset when
it uses the goal depth, which is why they are not the nodes' default.
"""
from __future__ import annotations

import numpy as np
import pytest
from vs_interfaces.msg import ControllerStatus

from vs_controllers.parameters import SIMULATOR_PARAMETERS, parameter_values
from vs_controllers.servo import Servo
from vs_core import engine
from vs_core.camera import project
from vs_core.geometry import axis_rotation, make_pose
from vs_core.halt import mean_point_error
from vs_core.scene import Scene, camera_points
from vs_graph.convert import Intrinsics, period_ns
from vs_graph.wire import Features

pytestmark = pytest.mark.unit

RATE_HZ = 30.0
STEPS = 400
PAPER = (Scene(), Intrinsics(780.0, 780.0))
"""The paper's camera and target (780 px, a 0.1 m square at 1.4 m)."""
WEBCAM = (Scene(focal_px=600.0, target_size_m=0.1, goal_depth_m=0.6), Intrinsics(600.0, 600.0, 319.5, 239.5))
"""A 640 x 480 camera (the issue's camera_info) and a 0.1 m marker at 0.6 m."""


def offset(kind: str, scene: Scene) -> np.ndarray:
    """Start pose T_wc (4, 4): the target 20 px right or down of its goal, 10 % nearer or farther, or
    rolled 10 deg either way."""
    px = 20.0 * scene.goal_depth_m / scene.focal_px  # [m] that moves the target 20 px
    return {"right": make_pose(np.eye(3), [-px, 0.0, 0.0]), "down": make_pose(np.eye(3), [0.0, -px, 0.0]),
            "nearer": make_pose(np.eye(3), [0.0, 0.0, 0.1 * scene.goal_depth_m]),
            "farther": make_pose(np.eye(3), [0.0, 0.0, -0.1 * scene.goal_depth_m]),
            "roll+": make_pose(axis_rotation("z", np.radians(10.0)), np.zeros(3)),
            "roll-": make_pose(axis_rotation("z", np.radians(-10.0)), np.zeros(3))}[kind]


def servo_episode(method: str, setting, start: np.ndarray, **overrides):
    """Errors [px] of every measurement until the servo holds at success (or STEPS), and the twists."""
    scene, camera = setting
    servo = Servo(method, parameter_values({"control_rate_hz": RATE_HZ, **overrides}))
    servo.set_intrinsics(camera)
    servo.set_goal(*camera.from_core(scene.goal_features), scene.goal_depths)
    T, dt_ns, errors, twists = start[None], period_ns(RATE_HZ), [], []
    for k in range(STEPS):
        X_c = camera_points(T, scene.target_points)[0]
        f = project(X_c, scene.focal_px)
        errors.append(float(mean_point_error(f, scene.goal_features)))
        stamp = 10**9 + k * dt_ns
        d = servo.decide(Features(stamp, "", 0, k, *camera.from_core(f), X_c[:, 2]), stamp)
        if d.code == ControllerStatus.HALTED_SUCCESS:
            break
        assert d.code == ControllerStatus.OK, d.message
        twists.append(d.twist)
        T = engine.move(T, d.twist[None], 1.0 / RATE_HZ)
    return np.array(errors), np.array(twists), d.code


@pytest.mark.parametrize("setting, kinds", [(PAPER, ("right", "farther", "roll+")),
                                            (WEBCAM, ("right", "down", "nearer", "farther", "roll+", "roll-"))],
                         ids=["paper", "webcam"])
@pytest.mark.parametrize("method", ["ibvs", "2.5d", "kd", "pcsh"])
def test_default_gains_reduce_small_offsets_monotonically(method, setting, kinds):
    for kind in kinds:
        errors, twists, code = servo_episode(method, setting, offset(kind, setting[0]))
        assert code == ControllerStatus.HALTED_SUCCESS, (kind, errors[-3:])
        assert np.all(np.diff(errors) < 0), (kind, errors)
        if kind == "right":  # the camera follows the target: right (+x), no pan away from it
            assert twists[0][0] > 0 and np.all(twists[:, 4] >= -1e-9), twists[:3]


def test_the_calibrated_gains_swing_pcsh_the_wrong_way_on_a_depth_offset():
    """What the defaults avoid: the per-DOF gains' PC&SH, with the goal depth, first moves the target
    far out of place (the error grows more than fivefold) before it converges."""
    errors, _, code = servo_episode("pcsh", PAPER, offset("farther", PAPER[0]), gains_file=SIMULATOR_PARAMETERS["gains_file"],
                                    depth_mode="goal")
    assert code == ControllerStatus.HALTED_SUCCESS and errors.max() > 5 * errors[0]
    errors, _, _ = servo_episode("pcsh", PAPER, offset("farther", PAPER[0]), depth_mode="goal")
    assert np.all(np.diff(errors) < 0)

"""The controller's decision on one feature message, without ROS: moveit_servo's ``Servo`` beside its
``ServoNode``. The controller node (subscriptions, QoS, timers, publishing) and ``vs-bag replay`` both
call ``Servo.decide``; this module never imports rclpy.

In this order (docs/node-graph.md "Controllers"): no goal or no intrinsics -> WAITING_*; features
stamped more than ``command_timeout_s`` before or after the node's clock -> STALE_INPUT (the message says
when the two clocks are far apart); malformed -> MALFORMED_INPUT; mean error below
``success_px`` -> HALTED_SUCCESS for the rest of the episode; law failure -> LAW_FAILURE; otherwise OK
with the law's per-iteration twist times ``control_rate_hz`` in m/s and rad/s, scaled down as a whole
to ``max_linear_speed`` / ``max_angular_speed``. Every code but OK comes with a zero twist. The law
state resets when ``episode`` changes; a message with the (episode, iteration, stamp) of one of the
last ``ANSWERS_KEPT`` is answered again from a cache, without stepping the law, unless it is stale by
then (a repeated old message never moves the camera again).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np
from vs_interfaces.msg import ControllerStatus

from vs_core import gains as core_gains
from vs_core.control import LAWS, Goal, LawStatus, make_law
from vs_core.halt import mean_point_error
from vs_core.scene import depth_estimate
from vs_graph.convert import Intrinsics
from vs_graph.wire import Features

from vs_controllers.safety import check_points, saturate

ZERO = np.zeros(6)
ZERO.setflags(write=False)
ANSWERS_KEPT = 16
"""Answers kept for resent measurements (a lockstep sim resends the few its metrics node may have missed)."""
CLOCKS_APART_NS = 60 * 1_000_000_000
"""Features stamped this far from the node's clock are on another clock (sim time against wall time)."""
WAITING_TEXT = {
    ControllerStatus.WAITING_FOR_GOAL: "no goal features yet",
    ControllerStatus.WAITING_FOR_CAMERA_INFO: "no camera_info yet",
    ControllerStatus.WAITING_FOR_FEATURES: "ready: waiting for features",
}
_UNSET = object()  # the law state before the first step of an episode


@dataclass(frozen=True)
class Decision:
    """The answer to one feature message."""

    twist: np.ndarray
    """(6,) [m/s, rad/s]: linear then angular velocity of the camera in its optical frame."""
    code: int
    """vs_interfaces/ControllerStatus code; every code but OK comes with a zero twist."""
    law_status: int = 0
    """vs_core.control.LawStatus of the step; 0 when the law did not run."""
    error_px: float = math.nan
    """Mean measured point error [px] (vs_core.halt.mean_point_error); NaN when not computed."""
    message: str = ""
    """Why, for every code but OK (and "saturated (scale s)" for a saturated OK)."""
    resent: bool = False
    """The message was answered before: this is that answer again."""


class Servo:
    """The controller of ``method`` (a key of vs_core.control.LAWS) for one stream of feature messages.

    ``params`` holds the values of vs_controllers/parameters.yaml by name (the node's declared ones),
    each already within its rule; this checks the rules between parameters (ValueError naming them).
    Read: control_rate_hz, gains, gains_file, interaction, depth_mode, goal_depth_m, goal_u, goal_v,
    goal_depth, max_linear_speed, max_angular_speed, command_timeout_s, success_px.
    """

    def __init__(self, method: str, params: Mapping[str, Any]):
        if method not in LAWS:
            raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LAWS)}")
        self.method = method
        self.params = p = dict(params)
        if p["gains"]:
            self.gains = np.array(p["gains"], dtype=float)
        else:
            try:
                self.gains = core_gains.load_gains(method, p["gains_file"] or None)
            except (OSError, ValueError) as exc:
                raise ValueError(f"parameter 'gains_file': {exc}") from None
        if len(p["goal_u"]) != len(p["goal_v"]) or len(p["goal_depth"]) not in (0, len(p["goal_u"])):
            raise ValueError("parameters 'goal_u', 'goal_v' (and 'goal_depth' when given) must have the same length")
        if 0 < len(p["goal_u"]) < 3:
            raise ValueError(f"parameter 'goal_u': a goal needs at least 3 points, got {len(p['goal_u'])}")
        self.rate_hz = float(p["control_rate_hz"])
        if p["command_timeout_s"] <= 1.0 / self.rate_hz:
            raise ValueError(f"parameter 'command_timeout_s' = {p['command_timeout_s']!r} s is invalid: must be longer "
                             f"than one control period (1 / control_rate_hz = {1.0 / self.rate_hz:g} s), or every "
                             "measurement would be stale")
        self.timeout_ns = int(p["command_timeout_s"] * 1e9)
        """command_timeout_s [ns]."""

        self._goal_points: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._intrinsics: Intrinsics | None = None
        self._goal: Goal | None = None
        self._law = None
        self._episode: int | None = None
        self._state = _UNSET
        self._z_initial: np.ndarray | None = None
        self._halted = False
        self._answers: collections.OrderedDict = collections.OrderedDict()
        """(episode, iteration, stamp) -> Decision of the last ANSWERS_KEPT new messages."""
        self.readiness = ControllerStatus.WAITING_FOR_GOAL
        """WAITING_FOR_GOAL, WAITING_FOR_CAMERA_INFO or (both usable) WAITING_FOR_FEATURES."""
        if p["goal_u"]:
            self.set_goal(p["goal_u"], p["goal_v"], p["goal_depth"])

    # --- inputs -----------------------------------------------------------------------------------

    def set_goal(self, x, y, depth=()) -> str | None:
        """The goal features: image coordinates x, y (N,) [px] of the camera that the intrinsics
        describe, depth (N,) [m] or empty for goal_depth_m. Why the goal cannot be used, or None."""
        self._goal_points = tuple(np.asarray(a, dtype=float) for a in (x, y, depth))
        return self._rebuild()

    def set_intrinsics(self, intrinsics: Intrinsics) -> str | None:
        """The camera's intrinsics. Why the goal cannot be used with them, or None."""
        self._intrinsics = intrinsics
        return self._rebuild()

    def _rebuild(self) -> str | None:
        """(Re)build the law when the goal or the intrinsics change; update the readiness."""
        self._law = None
        self._state = _UNSET
        problem = None
        if self._goal_points is not None and self._intrinsics is not None:
            x, y, depth = self._goal_points
            if x.size != y.size or depth.size not in (0, x.size):
                problem = f"{x.size} u, {y.size} v, {depth.size} depth values"
            else:
                if depth.size == 0:
                    depth = np.full(x.size, self.params["goal_depth_m"])
                try:
                    goal = Goal(self._intrinsics.to_core(x, y), depth, self._intrinsics.focal_px)
                    self._law = make_law(self.method, goal, self.gains, self.params["interaction"])
                    self._goal = goal
                except ValueError as exc:
                    problem = str(exc)
        if self._goal_points is None or (self._law is None and self._intrinsics is not None):
            self.readiness = ControllerStatus.WAITING_FOR_GOAL
        elif self._intrinsics is None:
            self.readiness = ControllerStatus.WAITING_FOR_CAMERA_INFO
        else:
            self.readiness = ControllerStatus.WAITING_FOR_FEATURES
        return problem

    # --- the decision -----------------------------------------------------------------------------

    def decide(self, features: Features, now_ns: int) -> Decision:
        """The answer to one feature message (image coordinates), received at ``now_ns`` [ns] of the
        clock its stamp is on."""
        key = (features.episode, features.iteration, features.stamp)
        answer = self._answers.get(key)
        if answer is not None:  # a resent measurement: never step the law twice, never move on an old one
            stale = self._stale(features, now_ns)
            return replace(answer if stale is None else stale, resent=True)
        if features.episode != self._episode:
            self._episode = features.episode
            self._state = _UNSET
            self._z_initial = None
            self._halted = False
        answer = self._answers[key] = self._step(features, now_ns)
        if len(self._answers) > ANSWERS_KEPT:
            self._answers.popitem(last=False)
        return answer

    def _stale(self, msg: Features, now_ns: int) -> Decision | None:
        """STALE_INPUT for features stamped more than command_timeout_s before or after ``now_ns``."""
        age_ns = now_ns - msg.stamp
        ahead = now_ns > 0 and -age_ns > self.timeout_ns  # a clock at 0 is sim time before its first /clock
        if not (age_ns > self.timeout_ns or ahead):
            return None
        when = f"{age_ns / 1e9:.3f} s old" if age_ns > 0 else f"stamped {-age_ns / 1e9:.3f} s ahead of this node's clock"
        text = f"features {when} (command_timeout_s {self.params['command_timeout_s']:g})"
        if abs(age_ns) > CLOCKS_APART_NS:
            text += ": the features and this node are on different clocks (use_sim_time on one side only?)"
        return Decision(ZERO, ControllerStatus.STALE_INPUT, message=text)

    def _step(self, msg: Features, now_ns: int) -> Decision:
        if self._law is None:
            return Decision(ZERO, self.readiness, message=WAITING_TEXT[self.readiness])
        stale = self._stale(msg, now_ns)
        if stale is not None:
            return stale
        p = self.params
        mode = p["depth_mode"]
        x, y, depth = msg.u, msg.v, msg.depth
        need_depth = mode == "true" or (mode == "initial" and self._z_initial is None)
        problem = check_points(x, y, depth, self._goal.n_points, need_depth)
        if problem is not None:
            return Decision(ZERO, ControllerStatus.MALFORMED_INPUT, message=problem)
        if self._state is _UNSET:
            self._state = self._law.initial_state((1,))
        f = self._intrinsics.to_core(x, y)[None]
        if mode == "initial" and self._z_initial is None:
            self._z_initial = depth.copy()
        z_true = depth[None] if depth.size else np.ones((1, x.size))
        z = depth_estimate(mode, z_true, self._z_initial, p["goal_depth_m"])
        error = float(mean_point_error(f, self._goal.features)[0])
        if self._halted or (p["success_px"] > 0 and error < p["success_px"]):
            self._halted = True
            return Decision(ZERO, ControllerStatus.HALTED_SUCCESS, 0, error, f"error {error:.3f} px < success_px")
        out = self._law(f, z, self._state)
        law_status = int(out.status[0])
        if law_status != LawStatus.OK:
            return Decision(ZERO, ControllerStatus.LAW_FAILURE, law_status, error, LawStatus(law_status).name.lower())
        twist = out.twist[0] * self.rate_hz
        if not np.all(np.isfinite(twist)):
            return Decision(ZERO, ControllerStatus.LAW_FAILURE, 0, error, "the law gave a non-finite twist")
        self._state = out.state
        twist, scale = saturate(twist, p["max_linear_speed"], p["max_angular_speed"])
        return Decision(twist, ControllerStatus.OK, 0, error, "" if scale == 1.0 else f"saturated (scale {scale:.3g})")

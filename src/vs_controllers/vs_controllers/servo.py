"""The controller's decision on one feature message, without ROS: moveit_servo's ``Servo`` beside its
``ServoNode``. The controller node (subscriptions, QoS, timers, publishing) and ``vs-bag replay`` both
call ``Servo.decide``; this module never imports rclpy.

In this order (docs/node-graph.md "Controllers"): no goal or no intrinsics -> WAITING_*; features
stamped more than ``command_timeout_s`` before or after the node's clock -> STALE_INPUT (the message says
when the two clocks are far apart); more than ``max_points`` points or malformed -> MALFORMED_INPUT;
disengaged -> DISENGAGED (no motion); mean error below ``success_px`` -> HALTED_SUCCESS (mode
``episode``: for the rest of the episode; mode ``regulate``: until the error rises above ``resume_px``);
law failure -> LAW_FAILURE; otherwise OK with the law's per-iteration twist times ``control_rate_hz`` in
m/s and rad/s, scaled down as a whole to ``max_linear_speed`` / ``max_angular_speed``, its change from
the previous command scaled down as a whole to ``max_*_accel / control_rate_hz``. Every code but OK
comes with a zero twist (a stop: immediate, whatever the acceleration limits), stamped with the node's
clock, or with the features' stamp when that is later and the features are not stale (lockstep: a
measurement arrives before its /clock); an OK twist carries the features' stamp. A run (law state,
initial depth, hold, previous command) starts afresh when ``episode`` changes and when the servo is
engaged or disengaged; a message with the (episode, iteration, stamp) of one of the last
``ANSWERS_KEPT`` is answered again from a cache, without stepping the law, unless it is stale by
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
from vs_core.adaptive import AdaptiveGain, with_schedule
from vs_core.control import LAWS, Goal, LawStatus, make_law
from vs_core.depth_filter import DepthFilter
from vs_core.scene import ESTIMATED, depth_estimate
from vs_graph.convert import Intrinsics
from vs_graph.wire import Features

from vs_controllers.parameters import controller_method, law_options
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
    ControllerStatus.DISENGAGED: "disengaged: no motion until ~/enable (std_srvs/SetBool) engages",
}
_UNSET = object()  # the law state before the first step of a run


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
    """Why, for every code but OK (and "saturated (scale s)" or "acceleration limited (scale s)" for an OK)."""
    resent: bool = False
    """The message was answered before: this is that answer again."""
    stamp_ns: int = 0
    """Stamp of the twist [ns]: the features' for OK, else the node's clock (see the module's text)."""


class Servo:
    """The controller of ``method`` (a key of vs_core.control.LAWS) for one stream of feature messages.

    ``params`` holds the values of vs_controllers/parameters.yaml by name (the node's declared ones),
    each already within its rule; this checks the rules between parameters (ValueError naming them).
    Read: control_rate_hz, gains, gains_file, gain_schedule, adaptive_gain_at_zero, adaptive_gain_at_infinity,
    adaptive_slope_at_zero, interaction, decomposition, depth_mode, goal_depth_m, goal_u, goal_v,
    goal_depth, max_linear_speed, max_angular_speed, max_linear_accel, max_angular_accel,
    command_timeout_s, success_px, resume_px, mode, max_points, pbvs_frame, pose_source (a PBVS method's
    variant: ``controller_method``) and switched's switch_* (``law_options``). Engaged from the start (``engage``
    switches; the node starts it as its start_enabled says).
    """

    def __init__(self, method: str, params: Mapping[str, Any]):
        if method not in LAWS:
            raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LAWS)}")
        self.params = p = dict(params)
        self.method = method = controller_method(method, p)
        """The law run: ``method``, or the PBVS variant that pbvs_frame and pose_source choose."""
        self._law_options = law_options(method, p)
        self.schedule: AdaptiveGain | None = None
        """The adaptive gain (docs/spec.md "Adaptive gain"), None for constant gains."""
        if p["gains_file"] or not p["gains"]:
            try:
                self.gains = core_gains.load_gains(method, p["gains_file"] or None)
                self.schedule = core_gains.load_schedule(method, p["gains_file"] or None)
            except (OSError, ValueError) as exc:
                raise ValueError(f"parameter 'gains_file': {exc}") from None
        else:
            self.gains = np.array(p["gains"], dtype=float)
        if p["gain_schedule"] == "adaptive":
            try:
                self.schedule = AdaptiveGain(p["adaptive_gain_at_zero"], p["adaptive_gain_at_infinity"],
                                             p["adaptive_slope_at_zero"])
            except ValueError as exc:
                raise ValueError(f"parameters 'adaptive_gain_at_zero', 'adaptive_gain_at_infinity', "
                                 f"'adaptive_slope_at_zero': {exc}") from None
        if self.schedule is not None:
            self.gains = np.full(6, self.schedule.at_zero)
        self.max_points = int(p["max_points"])
        if len(p["goal_u"]) != len(p["goal_v"]) or len(p["goal_depth"]) not in (0, len(p["goal_u"])):
            raise ValueError("parameters 'goal_u', 'goal_v' (and 'goal_depth' when given) must have the same length")
        if 0 < len(p["goal_u"]) < 3:
            raise ValueError(f"parameter 'goal_u': a goal needs at least 3 points, got {len(p['goal_u'])}")
        if len(p["goal_u"]) > self.max_points:
            raise ValueError(f"parameter 'goal_u': {len(p['goal_u'])} points, more than max_points ({self.max_points})")
        self.rate_hz = float(p["control_rate_hz"])
        if p["command_timeout_s"] <= 1.0 / self.rate_hz:
            raise ValueError(f"parameter 'command_timeout_s' = {p['command_timeout_s']!r} s is invalid: must be longer "
                             f"than one control period (1 / control_rate_hz = {1.0 / self.rate_hz:g} s), or every "
                             "measurement would be stale")
        if p["mode"] == "regulate" and p["success_px"] > 0 and p["resume_px"] < p["success_px"]:
            raise ValueError(f"parameter 'resume_px' = {p['resume_px']!r} px is invalid: must be >= success_px "
                             f"({p['success_px']!r} px), or the node would resume where it holds")
        self.timeout_ns = int(p["command_timeout_s"] * 1e9)
        """command_timeout_s [ns]."""
        self.regulate = p["mode"] == "regulate"
        self._accel_step = (p["max_linear_accel"] / self.rate_hz, p["max_angular_accel"] / self.rate_hz)
        """Largest change of the linear [m/s] and angular [rad/s] command in one control step."""

        self._goal_points: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._intrinsics: Intrinsics | None = None
        self._goal: Goal | None = None
        self._law = None
        self._episode: int | None = None
        self.engaged = True
        """False: every answer is DISENGAGED (the node publishes no twist)."""
        self._new_run()
        self._answers: collections.OrderedDict = collections.OrderedDict()
        """(episode, iteration, stamp) -> Decision of the last ANSWERS_KEPT new messages."""
        self.readiness = ControllerStatus.WAITING_FOR_GOAL
        """WAITING_FOR_GOAL, WAITING_FOR_CAMERA_INFO or (both usable) WAITING_FOR_FEATURES."""
        if p["goal_u"]:
            self.set_goal(p["goal_u"], p["goal_v"], p["goal_depth"])

    def _new_run(self) -> None:
        self._state = _UNSET
        self._z_initial: np.ndarray | None = None
        self._depth_filter: DepthFilter | None = None
        """Depth mode estimated: the filter of this run (docs/spec.md "Estimated depth"), from its first step."""
        self._filter_observed = False
        self._holding = False
        self._last_twist = ZERO

    # --- inputs -----------------------------------------------------------------------------------

    @property
    def goal_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The goal in force: image x, y (N,) [px] and depth (N,) [m] or (0,), or None."""
        return self._goal_points

    def set_goal(self, x, y, depth=()) -> str | None:
        """The goal features: image coordinates x, y (N,) [px] of the camera that the intrinsics
        describe, depth (N,) [m] or empty for goal_depth_m. Why the goal cannot be used, or None; a goal
        refused for itself (more than max_points or fewer than 3 points, lengths that differ, NaN or inf,
        a depth <= 0) leaves none in force. The same goal again changes nothing."""
        x, y, depth = (np.asarray(a, dtype=float).ravel() for a in (x, y, depth))
        problem = self._goal_problem(x, y, depth)
        if problem is not None:
            self._goal_points = None
            self._rebuild()
            return problem
        if self._goal_points is not None and all(np.array_equal(a, b) for a, b in zip((x, y, depth), self._goal_points)):
            return None
        self._goal_points = (x, y, depth)
        return self._rebuild()

    def _goal_problem(self, x: np.ndarray, y: np.ndarray, depth: np.ndarray) -> str | None:
        if max(x.size, y.size) > self.max_points:
            return f"{max(x.size, y.size)} goal points, more than max_points ({self.max_points})"
        if x.size != y.size or depth.size not in (0, x.size):
            return f"{x.size} u, {y.size} v, {depth.size} depth values"
        if x.size < 3:
            return f"a goal needs at least 3 points, got {x.size}"
        return check_points(x, y, depth, x.size, need_depth=False)

    def set_intrinsics(self, intrinsics: Intrinsics) -> str | None:
        """The camera's intrinsics. Why the goal cannot be used with them, or None. The same intrinsics
        again (a camera sends camera_info with every frame) change nothing."""
        if intrinsics == self._intrinsics:
            return None
        self._intrinsics = intrinsics
        return self._rebuild()

    def capture_goal(self, features: Features | None, now_ns: int) -> str | None:
        """Take ``features`` (the latest message received, at ``now_ns`` [ns] of its clock) as the goal,
        with its depths when it has them. Why not (none yet, stale, too many points, malformed, an
        unusable goal), or None."""
        if features is None:
            return "no features received yet"
        problem = (self._stale(features.stamp, now_ns) or self._too_many(features.u.size)
                   or check_points(features.u, features.v, features.depth, features.u.size, need_depth=False))
        if problem is not None:
            return problem
        return self.set_goal(features.u, features.v, features.depth)

    def engage(self, engaged: bool) -> None:
        """Engage (servo) or disengage (DISENGAGED answers, no motion); either starts a fresh run."""
        self.engaged = bool(engaged)
        self._new_run()
        self._answers.clear()

    def stopped(self) -> None:
        """A zero twist went out without a decision (the node's watchdog, an undecodable message): the
        next command starts from rest, within the acceleration limits. The depth estimator keeps the twist
        that answered the last features (docs/spec.md "Estimated depth": in lockstep the simulator moves by
        that answer; the node's watchdog also fires once when its first /clock arrives)."""
        self._last_twist = ZERO

    def _rebuild(self) -> str | None:
        """(Re)build the law when the goal or the intrinsics change; update the readiness."""
        self._law = None
        self._state = _UNSET
        self._depth_filter = None
        self._holding = False
        problem = None
        if self._goal_points is not None and self._intrinsics is not None:
            x, y, depth = self._goal_points
            if depth.size == 0:
                depth = np.full(x.size, self.params["goal_depth_m"])
            try:
                goal = Goal(self._intrinsics.to_core(x, y), depth, self._intrinsics.focal_px)
                self._law = with_schedule(lambda g: make_law(self.method, goal, g, self.params["interaction"],
                                                             self.params["decomposition"], **self._law_options),
                                          self.schedule, self.gains)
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
            stale = self._stale_stop(features, now_ns)
            return replace(answer if stale is None else stale, resent=True)
        if features.episode != self._episode:
            self._episode = features.episode
            self._new_run()
        self._filter_observed = False
        answer = self._answers[key] = self._step(features, now_ns)
        self._last_twist = answer.twist
        if self._filter_observed:  # the motion the estimator pairs with these features: the twist sent
            self._depth_filter = self._depth_filter.commanded(answer.twist[None] / self.rate_hz)
        if len(self._answers) > ANSWERS_KEPT:
            self._answers.popitem(last=False)
        return answer

    def _stale(self, stamp: int, now_ns: int) -> str | None:
        """Why features stamped ``stamp`` [ns] are stale at ``now_ns``, or None."""
        age_ns = now_ns - stamp
        ahead = now_ns > 0 and -age_ns > self.timeout_ns  # a clock at 0 is sim time before its first /clock
        if not (age_ns > self.timeout_ns or ahead):
            return None
        when = f"{age_ns / 1e9:.3f} s old" if age_ns > 0 else f"stamped {-age_ns / 1e9:.3f} s ahead of this node's clock"
        text = f"features {when} (command_timeout_s {self.params['command_timeout_s']:g})"
        if abs(age_ns) > CLOCKS_APART_NS:
            text += ": the features and this node are on different clocks (use_sim_time on one side only?)"
        return text

    def _stale_stop(self, msg: Features, now_ns: int) -> Decision | None:
        """The zero-twist answer to features stale at ``now_ns``, or None."""
        problem = self._stale(msg.stamp, now_ns)
        if problem is None:
            return None
        code = ControllerStatus.DISENGAGED if not self.engaged else ControllerStatus.STALE_INPUT
        return Decision(ZERO, code, message=self._disengaged(problem), stamp_ns=now_ns)

    def _too_many(self, n_points: int) -> str | None:
        return f"{n_points} points, more than max_points ({self.max_points})" if n_points > self.max_points else None

    def _step(self, msg: Features, now_ns: int) -> Decision:
        if self._law is None:
            return Decision(ZERO, self.readiness, message=WAITING_TEXT[self.readiness], stamp_ns=now_ns)
        p = self.params
        stale = self._stale_stop(msg, now_ns)
        if stale is not None:
            return stale
        stop_ns = max(now_ns, msg.stamp)
        mode = p["depth_mode"]
        x, y, depth = msg.u, msg.v, msg.depth
        need_depth = mode == "true" or (mode == "initial" and self._z_initial is None)
        problem = self._too_many(max(x.size, y.size)) or check_points(x, y, depth, self._goal.n_points, need_depth)
        if problem is not None:
            code = ControllerStatus.DISENGAGED if not self.engaged else ControllerStatus.MALFORMED_INPUT
            return Decision(ZERO, code, message=self._disengaged(problem), stamp_ns=now_ns)
        f = self._intrinsics.to_core(x, y)[None]
        error = self._mean_error(f[0])
        if not self.engaged:
            return Decision(ZERO, ControllerStatus.DISENGAGED, 0, error, self._disengaged(f"error {error:.3f} px"), stamp_ns=now_ns)
        if self._state is _UNSET:
            self._state = self._law.initial_state((1,))
        if mode == "initial" and self._z_initial is None:
            self._z_initial = depth.copy()
        if mode == ESTIMATED:
            if self._depth_filter is None:
                self._depth_filter = DepthFilter.start((1,), self._goal.n_points, p["goal_depth_m"])
            self._depth_filter = self._depth_filter.observe(f, self._goal.focal_px)
            self._filter_observed = True
        if self._at_goal(error):
            text = f"error {error:.3f} px < success_px"
            if self.regulate:
                text = f"holding: error {error:.3f} px <= resume_px {p['resume_px']:g} after success_px {p['success_px']:g}"
            return Decision(ZERO, ControllerStatus.HALTED_SUCCESS, 0, error, text, stamp_ns=stop_ns)
        z_true = depth[None] if depth.size else np.ones((1, x.size))
        z = (self._depth_filter.depths if mode == ESTIMATED
             else depth_estimate(mode, z_true, self._z_initial, p["goal_depth_m"]))
        out = self._law(f, z, self._state)
        law_status = int(out.status[0])
        if law_status != LawStatus.OK:
            return Decision(ZERO, ControllerStatus.LAW_FAILURE, law_status, error, LawStatus(law_status).name.lower(),
                            stamp_ns=stop_ns)
        twist = out.twist[0] * self.rate_hz
        if not all(map(math.isfinite, twist.tolist())):
            return Decision(ZERO, ControllerStatus.LAW_FAILURE, 0, error, "the law gave a non-finite twist", stamp_ns=stop_ns)
        self._state = out.state
        twist, scale = saturate(twist, p["max_linear_speed"], p["max_angular_speed"])
        notes = [] if scale == 1.0 else [f"saturated (scale {scale:.3g})"]
        if self._accel_step != (math.inf, math.inf):  # else no change is limited
            change, accel_scale = saturate(twist - self._last_twist, *self._accel_step)
            if accel_scale < 1.0:
                twist = self._last_twist + change
                notes.append(f"acceleration limited (scale {accel_scale:.3g})")
        return Decision(twist, ControllerStatus.OK, 0, error, "; ".join(notes) if notes else "", stamp_ns=msg.stamp)

    def _mean_error(self, f: np.ndarray) -> float:
        """vs_core.halt.mean_point_error of core features f (N, 2) [px] from the goal's, its value bit for bit:
        the same roundings on Python floats, then numpy's own sum of the N norms."""
        d = (f - self._goal.features).tolist()
        return float(np.add.reduce([math.sqrt(u * u + v * v) for u, v in d])) / len(d)

    def _at_goal(self, error: float) -> bool:
        """Whether to stop at the goal: below success_px, then (episode) for the rest of the episode or
        (regulate) until the error rises above resume_px."""
        p = self.params
        if self._holding:
            if self.regulate and error > p["resume_px"]:
                self._holding = False
            return self._holding
        self._holding = p["success_px"] > 0 and error < p["success_px"]
        return self._holding

    def _disengaged(self, text: str) -> str:
        return text if self.engaged else f"{WAITING_TEXT[ControllerStatus.DISENGAGED]} ({text})"

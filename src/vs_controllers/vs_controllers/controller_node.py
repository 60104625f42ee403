"""One controller node for every law of vs_core.control: features in, camera twist out.

Each feature message is converted to core coordinates with the camera's intrinsics, checked, and
passed to ``vs_core.control.make_law(method, ...)`` as a batch of one; the per-iteration twist times
``control_rate_hz`` is published in m/s and rad/s in the camera optical frame (moveit_servo's
``speed_units``), stamped with the features' stamp. Every outcome but OK publishes a zero twist and
says why on ``~/status`` (vs_interfaces/ControllerStatus). The node keeps running whatever it gets.

Executables: ibvs_node, vs25d_node, kd_node, pcsh_node (``main_<method>``).
"""

from __future__ import annotations

import collections
import struct
import time

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from vs_interfaces.msg import ControllerStatus, FeaturePoints

from vs_core import gains as core_gains
from vs_core.control import LAWS, Goal, LawStatus, make_law
from vs_core.halt import mean_point_error
from vs_core.scene import depth_estimate
from vs_graph import contract, wire
from vs_graph.convert import Intrinsics, point_arrays
from vs_graph.params import ParameterError, declare, load_spec
from vs_graph.runtime import run_node

from vs_controllers.safety import check_points, saturate

SPECS = load_spec("vs_controllers", "parameters.yaml")
NODE_NAMES = {"ibvs": "ibvs_node", "2.5d": "vs25d_node", "kd": "kd_node", "pcsh": "pcsh_node"}
ZERO = np.zeros(6)
_UNSET = object()  # the law state before the first step of an episode
WATCHDOG_MAX_PERIOD_S = 0.1
LATENCY_SAMPLES = 100_000
ANSWERS_KEPT = 16
"""Answers kept for resent measurements (a lockstep sim resends the few its metrics node may have missed)."""


def node_name(method: str) -> str:
    """Default node (and executable) name of a method's controller."""
    return NODE_NAMES.get(method, "".join(c for c in method if c.isalnum()) + "_node")


class ControllerNode(Node):
    """The controller of ``method`` (a key of vs_core.control.LAWS). Parameters: parameters.yaml."""

    def __init__(self, method: str, name: str | None = None, **node_kwargs):
        super().__init__(name or node_name(method), **node_kwargs)
        if method not in LAWS:
            raise ParameterError(f"unknown method {method!r}; allowed: {', '.join(LAWS)}")
        self.method = method
        self.cfg = cfg = declare(self, SPECS)
        if cfg["gains"]:
            self.gains = np.array(cfg["gains"], dtype=float)
        else:
            try:
                self.gains = core_gains.load_gains(method, cfg["gains_file"] or None)
            except (OSError, ValueError) as exc:
                raise ParameterError(f"parameter 'gains_file': {exc}") from None
        if len(cfg["goal_u"]) != len(cfg["goal_v"]) or len(cfg["goal_depth"]) not in (0, len(cfg["goal_u"])):
            raise ParameterError("parameters 'goal_u', 'goal_v' (and 'goal_depth' when given) must have the same length")
        if 0 < len(cfg["goal_u"]) < 3:
            raise ParameterError(f"parameter 'goal_u': a goal needs at least 3 points, got {len(cfg['goal_u'])}")
        self.rate_hz = cfg["control_rate_hz"]
        if cfg["command_timeout_s"] <= 1.0 / self.rate_hz:
            raise ParameterError(f"parameter 'command_timeout_s' = {cfg['command_timeout_s']!r} s is invalid: must be longer "
                                 f"than one control period (1 / control_rate_hz = {1.0 / self.rate_hz:g} s), or every "
                                 "measurement would be stale")
        self._timeout_ns = int(cfg["command_timeout_s"] * 1e9)

        self._goal_msg: FeaturePoints | None = None
        self._intrinsics: Intrinsics | None = None
        self._law = None
        self._goal: Goal | None = None
        if cfg["goal_u"]:
            self._goal_msg = FeaturePoints(u=list(cfg["goal_u"]), v=list(cfg["goal_v"]), depth=list(cfg["goal_depth"]))

        self._episode: int | None = None
        self._state = _UNSET
        self._z_initial: np.ndarray | None = None
        self._halted = False
        self._answers: collections.OrderedDict = collections.OrderedDict()
        """(episode, iteration, stamp) -> (twist, status) bytes of the last ANSWERS_KEPT measurements."""
        self._last_receive_ns: int | None = None
        self._last_ids = (0, 0)
        self._stale_reported = False
        self._waiting_code: int | None = None
        self._next_log = 0.0
        self.log_lines = 0
        """Rejected-input log lines written (rate-limited by log_throttle_s)."""
        self.latencies: collections.deque = collections.deque(maxlen=LATENCY_SAMPLES)
        """Seconds from a feature message's callback to its twist published, for the last messages."""

        msg_type = TwistStamped if cfg["twist_stamped"] else Twist
        self._twist_pub = self.create_publisher(msg_type, contract.CMD_TWIST, contract.COMMANDS)
        self._status_pub = self.create_publisher(ControllerStatus, contract.STATUS, contract.STATUS_QOS)
        self.create_subscription(FeaturePoints, contract.FEATURES, self._on_features, contract.INPUT_QOS[cfg["input_qos"]],
                                 raw=True)
        if not cfg["goal_u"]:
            self.create_subscription(FeaturePoints, contract.GOAL_FEATURES, self._on_goal, contract.LATCHED)
        self.create_subscription(CameraInfo, contract.CAMERA_INFO, self._on_camera_info, contract.LATCHED)
        self.create_timer(min(cfg["command_timeout_s"] / 2.0, WATCHDOG_MAX_PERIOD_S), self._watchdog)
        self._update_law()
        self.get_logger().info(f"up: {method} at {self.rate_hz:g} Hz, depth {cfg['depth_mode']}, "
                               f"interaction {cfg['interaction']}, gains {np.round(self.gains, 6).tolist()}")

    # --- inputs -----------------------------------------------------------------------------------

    def _on_goal(self, msg: FeaturePoints) -> None:
        self._goal_msg = msg
        self._update_law()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self._intrinsics = Intrinsics.from_msg(msg)
        except ValueError as exc:
            self._log_rejected(f"camera_info ignored: {exc}")
            return
        self._update_law()

    def _update_law(self) -> None:
        """(Re)build the law when the goal or the intrinsics change; publish the waiting state."""
        self._law = None
        self._state = _UNSET
        if self._goal_msg is not None and self._intrinsics is not None:
            x, y, depth = point_arrays(self._goal_msg)
            if x.size != y.size or depth.size not in (0, x.size):
                self._log_rejected(f"goal ignored: {x.size} u, {y.size} v, {depth.size} depth values")
            else:
                if depth.size == 0:
                    depth = np.full(x.size, self.cfg["goal_depth_m"])
                try:
                    self._goal = Goal(self._intrinsics.to_core(x, y), depth, self._intrinsics.focal_px)
                    self._law = make_law(self.method, self._goal, self.gains, self.cfg["interaction"])
                except ValueError as exc:
                    self._log_rejected(f"goal ignored: {exc}")
        code = (ControllerStatus.WAITING_FOR_GOAL if self._goal_msg is None or (self._law is None and self._intrinsics is not None)
                else ControllerStatus.WAITING_FOR_CAMERA_INFO if self._intrinsics is None
                else ControllerStatus.WAITING_FOR_FEATURES)
        if code != self._waiting_code:
            self._waiting_code = code
            self._publish_status(code, self.get_clock().now().nanoseconds, *self._last_ids, message=_WAITING[code])

    def _on_features(self, data: bytes) -> None:
        received = time.perf_counter()
        now_ns = self.get_clock().now().nanoseconds
        self._last_receive_ns = now_ns
        self._stale_reported = False
        try:
            msg = wire.decode_features(data)
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            self._log_rejected(f"undecodable features message ignored: {exc}")
            return
        stamp = msg.stamp
        key = (msg.episode, msg.iteration, stamp)
        answer = self._answers.get(key)
        if answer is not None:  # a resent measurement: answer it again, never step the law twice
            for pub, out in zip((self._twist_pub, self._status_pub), answer):
                pub.publish(out)
            return
        if msg.episode != self._episode:
            self._reset(msg.episode)
        self._last_ids = (msg.episode, msg.iteration)
        self._answers[key] = self._publish(stamp, msg.episode, msg.iteration, *self._step(msg, stamp, now_ns),
                                           received=received)
        if len(self._answers) > ANSWERS_KEPT:
            self._answers.popitem(last=False)

    def _reset(self, episode: int) -> None:
        self._episode = episode
        self._state = _UNSET
        self._z_initial = None
        self._halted = False

    # --- the control step -------------------------------------------------------------------------

    def _step(self, msg: wire.Features, stamp: int, now_ns: int):
        """(twist (6,) [m/s, rad/s], code, law_status, error_px, message) for one feature message."""
        nan = float("nan")
        if self._law is None:
            code = self._waiting_code
            return ZERO, code, 0, nan, _WAITING[code]
        if now_ns - stamp > self._timeout_ns:
            text = f"features {(now_ns - stamp) / 1e9:.3f} s old (command_timeout_s {self.cfg['command_timeout_s']:g})"
            self._log_rejected(text)
            return ZERO, ControllerStatus.STALE_INPUT, 0, nan, text
        mode = self.cfg["depth_mode"]
        x, y, depth = msg.u, msg.v, msg.depth
        need_depth = mode == "true" or (mode == "initial" and self._z_initial is None)
        problem = check_points(x, y, depth, self._goal.n_points, need_depth)
        if problem is not None:
            self._log_rejected(f"features rejected (episode {msg.episode}, iteration {msg.iteration}): {problem}")
            return ZERO, ControllerStatus.MALFORMED_INPUT, 0, nan, problem
        if self._state is _UNSET:
            self._state = self._law.initial_state((1,))
        f = self._intrinsics.to_core(x, y)[None]
        if mode == "initial" and self._z_initial is None:
            self._z_initial = depth.copy()
        z_true = depth[None] if depth.size else np.ones((1, x.size))
        z = depth_estimate(mode, z_true, self._z_initial, self.cfg["goal_depth_m"])
        error = float(mean_point_error(f, self._goal.features)[0])
        if self._halted or (self.cfg["success_px"] > 0 and error < self.cfg["success_px"]):
            self._halted = True
            return ZERO, ControllerStatus.HALTED_SUCCESS, 0, error, f"error {error:.3f} px < success_px"
        out = self._law(f, z, self._state)
        law_status = int(out.status[0])
        if law_status != LawStatus.OK:
            return ZERO, ControllerStatus.LAW_FAILURE, law_status, error, LawStatus(law_status).name.lower()
        twist = out.twist[0] * self.rate_hz
        if not np.all(np.isfinite(twist)):
            return ZERO, ControllerStatus.LAW_FAILURE, 0, error, "the law gave a non-finite twist"
        self._state = out.state
        twist, scale = saturate(twist, self.cfg["max_linear_speed"], self.cfg["max_angular_speed"])
        return twist, ControllerStatus.OK, 0, error, "" if scale == 1.0 else f"saturated (scale {scale:.3g})"

    # --- outputs ----------------------------------------------------------------------------------

    def _publish(self, stamp: int, episode: int, iteration: int, twist, code, law_status, error, message,
                 received: float | None = None) -> tuple[bytes, bytes]:
        """Publish the twist, then the status; return both messages' bytes (for a resend)."""
        if self.cfg["twist_stamped"]:
            out = wire.encode_twist_stamped(stamp, self.cfg["output_frame"], twist)
        else:
            out = wire.encode_twist(twist)
        self._twist_pub.publish(out)
        if received is not None:
            self.latencies.append(time.perf_counter() - received)
        return out, self._publish_status(code, stamp, episode, iteration, law_status, error, message)

    def _publish_status(self, code, stamp, episode, iteration, law_status=0, error=float("nan"), message="") -> bytes:
        data = wire.encode_status(max(stamp, 0), self.cfg["output_frame"], int(code), int(law_status), self.method,
                                  int(episode), int(iteration), float(error), message)
        self._status_pub.publish(data)
        return data

    def _watchdog(self) -> None:
        """No feature message for command_timeout_s: one zero twist and STALE_INPUT, then keep waiting."""
        if self._last_receive_ns is None or self._stale_reported:
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns - self._last_receive_ns > self._timeout_ns:
            self._stale_reported = True
            text = f"no features for {(now_ns - self._last_receive_ns) / 1e9:.3f} s"
            self._log_rejected(text)
            self._publish(now_ns, *self._last_ids, ZERO, ControllerStatus.STALE_INPUT, 0, float("nan"), text)

    def _log_rejected(self, text: str) -> None:
        now = time.monotonic()
        if now >= self._next_log:
            self._next_log = now + self.cfg["log_throttle_s"]
            self.log_lines += 1
            self.get_logger().warning(text)


_WAITING = {
    ControllerStatus.WAITING_FOR_GOAL: "no goal features yet",
    ControllerStatus.WAITING_FOR_CAMERA_INFO: "no camera_info yet",
    ControllerStatus.WAITING_FOR_FEATURES: "ready: waiting for features",
}


def main(method: str, args: list[str] | None = None) -> int:
    return run_node(lambda context: ControllerNode(method, context=context), args, node_name(method))


def main_ibvs(args=None) -> int:
    return main("ibvs", args)


def main_vs25d(args=None) -> int:
    return main("2.5d", args)


def main_kd(args=None) -> int:
    return main("kd", args)


def main_pcsh(args=None) -> int:
    return main("pcsh", args)

"""One controller node for every law of vs_core.control: features in, camera twist out.

A thin adapter over ``vs_controllers.servo.Servo``, which decides on each feature message (see there):
this node decodes the messages, keeps the goal and the camera's intrinsics up to date, publishes the
twist in m/s and rad/s in the camera optical frame (moveit_servo's ``speed_units``), stamped with the
features' stamp, then the status on ``~/status`` (vs_interfaces/ControllerStatus), and runs the
watchdog: no valid feature message for ``command_timeout_s``, whatever else came -> one zero twist and
STALE_INPUT; an undecodable message -> a zero twist and MALFORMED_INPUT at once. The node
keeps running whatever it gets.

Executables: ibvs_node, vs25d_node, kd_node, pcsh_node (``main_<method>``).
"""

from __future__ import annotations

import collections
import time

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from vs_interfaces.msg import ControllerStatus, FeaturePoints

from vs_graph import cdr, contract, wire
from vs_graph.convert import Intrinsics, point_arrays
from vs_graph.params import ParameterError, declare
from vs_graph.runtime import run_node

from vs_controllers.parameters import SPECS
from vs_controllers.servo import WAITING_TEXT, ZERO, Decision, Servo

NODE_NAMES = {"ibvs": "ibvs_node", "2.5d": "vs25d_node", "kd": "kd_node", "pcsh": "pcsh_node"}
WATCHDOG_MAX_PERIOD_S = 0.1
VALID_INPUT = (ControllerStatus.OK, ControllerStatus.HALTED_SUCCESS, ControllerStatus.LAW_FAILURE)
"""Outcomes of a message that decoded and passed every check (a law failure is the law's, not the input's)."""
LATENCY_SAMPLES = 100_000


def node_name(method: str) -> str:
    """Default node (and executable) name of a method's controller."""
    return NODE_NAMES.get(method, "".join(c for c in method if c.isalnum()) + "_node")


class ControllerNode(Node):
    """The controller of ``method`` (a key of vs_core.control.LAWS). Parameters: parameters.yaml."""

    def __init__(self, method: str, name: str | None = None, **node_kwargs):
        super().__init__(name or node_name(method), **node_kwargs)
        self.method = method
        self.cfg = cfg = declare(self, SPECS)
        try:
            self.servo = Servo(method, cfg)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None

        self._last_valid_ns: int | None = None
        """Node-clock time of the last feature message that decoded and passed every check."""
        self._last_ids = (0, 0)
        self._stale_reported = False
        self._published_readiness: int | None = None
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
        self._publish_readiness()
        self.get_logger().info(f"up: {method} at {self.servo.rate_hz:g} Hz, depth {cfg['depth_mode']}, "
                               f"interaction {cfg['interaction']}, gains {np.round(self.servo.gains, 6).tolist()}")

    # --- inputs -----------------------------------------------------------------------------------

    def _on_goal(self, msg: FeaturePoints) -> None:
        self._goal_changed(self.servo.set_goal(*point_arrays(msg)))

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            intrinsics = Intrinsics.from_msg(msg)
        except ValueError as exc:
            self._log_rejected(f"camera_info ignored: {exc}")
            return
        self._goal_changed(self.servo.set_intrinsics(intrinsics))

    def _goal_changed(self, problem: str | None) -> None:
        if problem is not None:
            self._log_rejected(f"goal ignored: {problem}")
        self._publish_readiness()

    def _on_features(self, data: bytes) -> None:
        """Every message is answered (a twist, then a status); only one that decodes and passes every
        check re-arms the watchdog, so garbage or stale input at any rate never keeps a command alive."""
        received = time.perf_counter()
        now_ns = self.get_clock().now().nanoseconds
        try:
            msg = wire.decode_features(data)
        except cdr.DecodeError as exc:
            text = f"undecodable features message: {exc}"
            self._log_rejected(text)
            self._publish(now_ns, *self._last_ids, Decision(ZERO, ControllerStatus.MALFORMED_INPUT, message=text))
            return
        decision = self.servo.decide(msg, now_ns)
        if decision.code in VALID_INPUT:
            self._last_valid_ns = now_ns
            self._stale_reported = False
        if not decision.resent:
            self._last_ids = (msg.episode, msg.iteration)
            if decision.code == ControllerStatus.STALE_INPUT:
                self._log_rejected(decision.message)
            elif decision.code == ControllerStatus.MALFORMED_INPUT:
                self._log_rejected(f"features rejected (episode {msg.episode}, iteration {msg.iteration}): "
                                   f"{decision.message}")
        self._publish(msg.stamp, msg.episode, msg.iteration, decision, None if decision.resent else received)

    # --- outputs ----------------------------------------------------------------------------------

    def _publish(self, stamp: int, episode: int, iteration: int, decision: Decision, received: float | None = None):
        """Publish the twist, then the status; ``received``: the message's perf_counter time, for the latency."""
        if self.cfg["twist_stamped"]:
            self._twist_pub.publish(wire.encode_twist_stamped(stamp, self.cfg["output_frame"], decision.twist))
        else:
            self._twist_pub.publish(wire.encode_twist(decision.twist))
        if received is not None:
            self.latencies.append(time.perf_counter() - received)
        self._publish_status(decision.code, stamp, episode, iteration, decision.law_status, decision.error_px,
                             decision.message)

    def _publish_status(self, code, stamp, episode, iteration, law_status=0, error=float("nan"), message="") -> None:
        self._status_pub.publish(wire.encode_status(max(stamp, 0), self.cfg["output_frame"], int(code), int(law_status),
                                                    self.method, int(episode), int(iteration), float(error), message))

    def _publish_readiness(self) -> None:
        """The waiting state, whenever it changes."""
        code = self.servo.readiness
        if code != self._published_readiness:
            self._published_readiness = code
            self._publish_status(code, self.get_clock().now().nanoseconds, *self._last_ids, message=WAITING_TEXT[code])

    def _watchdog(self) -> None:
        """No valid feature message for command_timeout_s (whatever else came): one zero twist and
        STALE_INPUT, then keep waiting."""
        if self._last_valid_ns is None or self._stale_reported:
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns - self._last_valid_ns > self.servo.timeout_ns:
            self._stale_reported = True
            text = f"no valid features for {(now_ns - self._last_valid_ns) / 1e9:.3f} s"
            self._log_rejected(text)
            self._publish(now_ns, *self._last_ids, Decision(ZERO, ControllerStatus.STALE_INPUT, message=text))

    def _log_rejected(self, text: str) -> None:
        now = time.monotonic()
        if now >= self._next_log:
            self._next_log = now + self.cfg["log_throttle_s"]
            self.log_lines += 1
            self.get_logger().warning(text)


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

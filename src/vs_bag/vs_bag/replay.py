"""Replay of a recorded feature stream through a real controller node, in process.

For each episode of a bag, a fresh controller node of ``vs_controllers`` (the class the graph runs)
is created in a private rclpy Context, in a namespace of its own, with simulated time on a private
clock topic, so nothing leaks to or from a graph running on the same ROS domain. A feeder node
publishes the recorded goal and camera info (latched), then for each recorded measurement the clock
(set to the measurement's stamp, as in lockstep) and the features themselves; the executor is
stepped with ``spin_once`` until the node's twist for that stamp arrives. The replayed twists are
compared with the recorded ``cmd_twist`` step by step: the largest deviation (max over components)
and the first step whose deviation exceeds the tolerance.

Parameters of the node: its defaults (vs_controllers/parameters.yaml), then what the bag says of the
episode (``depth_mode``, ``control_rate_hz`` and ``success_px`` from EpisodeInfo; the rate otherwise
from the features' stamps), then for a simulator episode in lockstep the settings the graph engine
starts its controllers with (``LOCKSTEP_PARAMS``: no saturation; ``goal_depth_m`` from the recorded
goal), then the caller's overrides (``--param name=value``). What a bag does not record (the interaction matrix, a gains file other
than the committed one) is the node's default unless overridden.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from vs_bag.read import Bag
from vs_bag.steps import EpisodeContext, EpisodeEnd, EpisodeStream

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

LOCKSTEP_PARAMS = {"max_linear_speed": math.inf, "max_angular_speed": math.inf}
"""Controller parameters of the graph engine (vs_orchestrator.graph) that differ from the node's
defaults and that a bag does not record: simulator episodes run unsaturated, like the batch engine."""
ANSWER_TIMEOUT_S = 10.0
"""Wall time the node may take to answer one measurement before the replay gives up."""
SPIN_STEP_S = 0.5


class ReplayError(RuntimeError):
    """The node could not be started or stopped answering (the message says which)."""


def parse_params(items: list[str]) -> dict:
    """``name=value`` strings -> {name: value}, typed by the controller's parameter specification."""
    from vs_controllers.controller_node import SPECS

    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--param {item!r}: expected name=value")
        spec = SPECS.get(name)
        if spec is None:
            raise ValueError(f"--param {name}: not a controller parameter; allowed: {', '.join(SPECS)}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        try:
            if spec.type == "double":
                value = float(value)
            elif spec.type == "int":
                value = int(value)
            elif spec.type == "bool":
                if not isinstance(value, bool):
                    raise ValueError
            elif spec.type == "string":
                value = text
            elif spec.type == "double_array":
                value = [float(v) for v in (value if isinstance(value, list) else [value])]
            elif spec.type == "string_array":
                value = [str(v) for v in (value if isinstance(value, list) else [value])]
        except (TypeError, ValueError):
            raise ValueError(f"--param {name}={text}: expected a {spec.type} ({spec.rule_text()})") from None
        out[name] = value
    return out


@dataclass
class Comparison:
    """Replayed against recorded twists of one episode."""

    ctx: EpisodeContext
    method: str
    parameters: dict
    steps: int = 0
    compared: int = 0  # steps with a recorded twist
    max_deviation: float = 0.0  # max over steps and components [m/s or rad/s]
    max_deviation_iteration: int | None = None
    first_differing_iteration: int | None = None
    status_differences: int = 0
    first_status_difference: str | None = None
    problems: list[str] = field(default_factory=list)

    def differs(self, tolerance: float) -> bool:
        return self.max_deviation > tolerance or bool(self.problems)


class _Harness:
    """A controller node and a feeder in one private Context (one episode)."""

    def __init__(self, method: str, parameters: dict, serial: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from geometry_msgs.msg import Twist, TwistStamped
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo
        from vs_interfaces.msg import ControllerStatus, FeaturePoints

        from vs_controllers.controller_node import ControllerNode
        from vs_graph import contract
        from vs_graph.params import ParameterError

        self.contract = contract
        self.FeaturePoints, self.CameraInfo, self.Clock = FeaturePoints, CameraInfo, Clock
        self.context = Context()
        rclpy.init(context=self.context, args=["--ros-args", "--log-level", "warn"])
        self.namespace = f"/vs_bag_replay_{os.getpid()}_{serial}"
        clock_topic = f"{self.namespace}/clock"
        overrides = [Parameter("use_sim_time", value=True)]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        self.node = None
        try:
            self.node = ControllerNode(method, context=self.context, namespace=self.namespace,
                                       parameter_overrides=overrides,
                                       cli_args=["--ros-args", "-r", f"{contract.CLOCK}:={clock_topic}"],
                                       start_parameter_services=False, enable_rosout=False)
        except ParameterError as exc:
            self.close()
            raise ValueError(str(exc)) from None
        self.stamped = bool(self.node.cfg["twist_stamped"])
        self.feeder = Node("vs_bag_replay_feeder", context=self.context, namespace=self.namespace,
                           start_parameter_services=False, enable_rosout=False)
        f = self.feeder
        self.pub_goal = f.create_publisher(FeaturePoints, contract.GOAL_FEATURES, contract.LATCHED)
        self.pub_info = f.create_publisher(CameraInfo, contract.CAMERA_INFO, contract.LATCHED)
        self.pub_features = f.create_publisher(FeaturePoints, contract.FEATURES, contract.STREAM)
        self.pub_clock = f.create_publisher(Clock, clock_topic, contract.STREAM)
        self.twists: list = []
        self.statuses: list = []
        self.sub_twist = f.create_subscription(TwistStamped if self.stamped else Twist, contract.CMD_TWIST,
                                               self.twists.append, contract.COMMANDS)
        status_topic = f"{self.namespace}/{self.node.get_name()}/status"
        f.create_subscription(ControllerStatus, status_topic, self.statuses.append, contract.STATUS_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(f)

    def spin_until(self, done, what: str) -> None:
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while not done():
            if time.monotonic() > deadline:
                raise ReplayError(f"the controller node did not answer {what} within {ANSWER_TIMEOUT_S:g} s")
            self.executor.spin_once(timeout_sec=SPIN_STEP_S)

    def start(self, ctx: EpisodeContext, first_stamp_ns: int) -> None:
        from vs_graph.convert import fill_points, to_stamp

        goal = fill_points(self.FeaturePoints(), ctx.goal_xy[:, 0], ctx.goal_xy[:, 1],
                           ctx.goal_depth if ctx.goal_depth is not None and ctx.goal_depth.size else None)
        goal.episode = ctx.episode
        self.pub_goal.publish(goal)
        self.pub_info.publish(ctx.intrinsics.to_msg(self.contract.CAMERA_FRAME))
        self.pub_clock.publish(self.Clock(clock=to_stamp(first_stamp_ns)))
        ready = 12  # ControllerStatus.WAITING_FOR_FEATURES

        def connected() -> bool:  # volatile streams deliver only once both ends have matched
            return (self.pub_features.get_subscription_count() >= 1 and self.pub_clock.get_subscription_count() >= 1
                    and self.sub_twist.get_publisher_count() >= 1 and any(s.code == ready for s in self.statuses))

        self.spin_until(connected, "the goal and camera_info")
        self.statuses.clear()

    def step(self, episode: int, iteration: int, stamp_ns: int, x, y, depth):
        """Publish one measurement; the node's (twist (6,), status code) for it."""
        from vs_graph.convert import fill_points, stamp_ns as to_ns, to_stamp, twist_array

        self.pub_clock.publish(self.Clock(clock=to_stamp(stamp_ns)))
        msg = fill_points(self.FeaturePoints(), x, y, depth)
        msg.header.stamp = to_stamp(stamp_ns)
        msg.header.frame_id = self.contract.CAMERA_FRAME
        msg.episode, msg.iteration = int(episode), int(iteration)
        self.pub_features.publish(msg)
        if self.stamped:
            found = lambda: any(to_ns(t.header.stamp) == stamp_ns for t in self.twists)  # noqa: E731
        else:
            found = lambda: bool(self.twists)  # noqa: E731
        status_found = lambda: any(s.iteration == iteration and s.episode == episode and to_ns(s.header.stamp) == stamp_ns
                                   for s in self.statuses)  # noqa: E731
        self.spin_until(lambda: found() and status_found(), f"iteration {iteration}")
        if self.stamped:
            twist = next(t for t in self.twists if to_ns(t.header.stamp) == stamp_ns).twist
        else:
            twist = self.twists[-1]
        status = next(s for s in reversed(self.statuses) if s.iteration == iteration and to_ns(s.header.stamp) == stamp_ns)
        self.twists.clear()
        self.statuses.clear()
        return twist_array(twist), int(status.code)

    def close(self) -> None:
        import rclpy

        if getattr(self, "executor", None) is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for n in (getattr(self, "feeder", None), self.node):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _rate_from_stamps(stamps: np.ndarray) -> float | None:
    d = np.diff(np.asarray(stamps, dtype=np.int64))
    d = d[d > 0]
    return float(1e9 / np.median(d)) if d.size else None


def replay_bag(bag: Bag, method: str | None, overrides: dict, tolerance: float) -> tuple[list[Comparison], EpisodeStream]:
    """Replay every episode of ``bag`` through the ``method`` controller (None: the recorded one);
    the comparisons and the stream that read the bag."""
    from vs_core.control import LAWS
    from vs_bag.tools import require_messages

    stream = EpisodeStream(bag)
    out: dict[int, Comparison] = {}
    harness: dict[int, _Harness] = {}
    serial = 0
    try:
        for event in stream:
            if isinstance(event, EpisodeEnd):
                ctx = event.ctx
                h = harness.pop(ctx.episode, None)
                if h is not None:
                    h.close()
                if ctx.episode not in out:
                    out[ctx.episode] = Comparison(ctx, method or ctx.method or "?", {}, problems=["no measurement"])
                continue
            ctx, c = event.ctx, event.columns
            comp = out.get(ctx.episode)
            if comp is None:
                m = method or ctx.method
                params = {}
                if ctx.info:
                    params["depth_mode"] = ctx.info.get("depth_mode") or "true"
                    if ctx.info.get("rate_hz"):
                        params["control_rate_hz"] = float(ctx.info["rate_hz"])
                    if ctx.info.get("success_px"):  # the controller halts where the metrics node does
                        params["success_px"] = float(ctx.info["success_px"])
                    if ctx.info.get("lockstep"):
                        params.update(LOCKSTEP_PARAMS)
                        depth = ctx.goal_depth
                        if depth is not None and depth.size and np.all(depth == depth[0]) and depth[0] > 0:
                            params["goal_depth_m"] = float(depth[0])  # the scene's, for depth mode "goal"
                if "control_rate_hz" not in params and "control_rate_hz" not in overrides:
                    rate = _rate_from_stamps(c["stamp_ns"])
                    if rate is not None:
                        params["control_rate_hz"] = rate
                params.update(overrides)
                comp = out[ctx.episode] = Comparison(ctx, m or "?", params)
                if m not in LAWS:
                    comp.problems.append("no controller: the bag does not say which method ran; use --controller")
                elif ctx.goal_xy is None or ctx.intrinsics is None:
                    comp.problems.append("no goal_features or camera_info recorded: the controller cannot run")
                else:
                    serial += 1
                    h = _Harness(m, params, serial)
                    harness[ctx.episode] = h
                    try:
                        h.start(ctx, int(c["stamp_ns"][0]))
                    except ReplayError as exc:
                        comp.problems.append(str(exc))
                        h.close()
                        harness.pop(ctx.episode)
            h = harness.get(ctx.episode)
            if h is None:
                continue
            try:
                _replay_steps(h, comp, c, tolerance)
            except ReplayError as exc:
                comp.problems.append(str(exc))
                h.close()
                harness.pop(ctx.episode)
    finally:
        for h in harness.values():
            h.close()
    require_messages(stream)
    return [out[e] for e in sorted(out)], stream


def _replay_steps(h: _Harness, comp: Comparison, c: dict, tolerance: float) -> None:
    has_depth = ~np.all(np.isnan(c["depth"]), axis=1)
    for i in range(c["iteration"].size):
        depth = c["depth"][i] if has_depth[i] else None
        twist, code = h.step(comp.ctx.episode, int(c["iteration"][i]), int(c["stamp_ns"][i]), c["x"][i], c["y"][i], depth)
        comp.steps += 1
        k = int(c["iteration"][i])
        recorded = c["twist"][i]
        if np.all(np.isfinite(recorded)):
            comp.compared += 1
            dev = float(np.max(np.abs(twist - recorded)))
            if not math.isfinite(dev):
                dev = math.inf
            if dev > comp.max_deviation:
                comp.max_deviation, comp.max_deviation_iteration = dev, k
            if dev > tolerance and comp.first_differing_iteration is None:
                comp.first_differing_iteration = k
        rec_code = int(c["status_code"][i])
        if rec_code >= 0 and rec_code != code:
            comp.status_differences += 1
            if comp.first_status_difference is None:
                comp.first_status_difference = f"iteration {k}: status {code}, recorded {rec_code}"


def format_comparison(comp: Comparison, tolerance: float) -> str:
    head = f"  {comp.ctx.label()}: {comp.method} controller"
    if comp.problems and not comp.steps:
        return head + ": not replayed: " + "; ".join(comp.problems)
    line = (f"{head}, {comp.steps} steps replayed, {comp.compared} compared: max twist deviation "
            f"{comp.max_deviation:.3g}" + (f" (iteration {comp.max_deviation_iteration})" if comp.max_deviation_iteration
                                           is not None and comp.max_deviation > 0 else ""))
    if comp.first_differing_iteration is not None:
        line += f", first step beyond {tolerance:g}: iteration {comp.first_differing_iteration}"
    else:
        line += f", every step within {tolerance:g}"
    if comp.status_differences:
        line += f"; {comp.status_differences} status code(s) differ (first: {comp.first_status_difference})"
    for p in comp.problems:
        line += f"\n    problem: {p}"
    return line

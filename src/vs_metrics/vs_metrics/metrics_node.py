"""The metrics node: halt criteria and metrics of each episode, its result, and its bag.

It joins the streams of one measurement: the simulator's features_true k (by (episode, iteration)),
then by its stamp the camera_pose and the measured features (a camera pipeline keeps the image's
stamp, and numbers frames as they come, so only the stamp says which measurement a detection is of).
It does not subscribe to /clock: in lockstep the simulator's /clock of measurement k is its stamp by
contract (docs/node-graph.md "Lockstep"), so the node writes that Clock to the bag itself, one delivery
per step fewer. It applies vs_core's halt criteria to it (``EpisodeMetrics``, the batch engine's
code), publishes its verdict on ``episode_progress`` (the simulator stops at a halt verdict; in
lockstep it also waits for it), then takes the controller's twist and status for that measurement: a
law failure halts there, and so does, in lockstep, a STALE_INPUT answer (the controller is on another
clock). At a halt it publishes the EpisodeResult and closes the episode's bag.

Measured features that do not come for a measurement are given up on, at a fixed rate, once features
of a later stamp came or after ``match_timeout_s``: the measurement is judged on its true state alone
and counted (``missed_measurements``); measured features whose stamp is no measurement's are counted
(``unmatched_features``); both with a warning, never paired with another measurement. The
simulator's notice on ``episode_stopped`` (its stop_episode) ends the episode as ``stopped`` once
every measurement it published is judged (or after ``match_timeout_s``); a new episode ends a
running one the same way.

With ``record`` on, a ``bag_dir`` it cannot create or write in is refused at start-up, and an episode
whose bag cannot be opened or written (a path of that name that is no bag, a full disk) ends the node:
one line naming the parameter, the episode and the problem, exit code 2 (``vs_graph.runtime.run_node``;
the graph engine reports the node's death and its log). The bag is flushed every
``vs_metrics.bag.MEASUREMENTS_PER_CHUNK`` measurements, so a node killed mid-episode leaves a bag that
reads up to then.

The bag holds, in stamp order: the episode's EpisodeInfo, goal_features and camera_info (stamped with
measurement 0), then for every measurement k = 0..K its /clock, features, features_true, camera_pose
and episode_progress, and the controller's cmd_twist and status of k for k < K (and of K when the law
failed at K), then the EpisodeResult. Messages of measurement K + 1 that a law failure let through are
not part of the episode. The per-step streams are subscribed raw (vs_graph.wire): the bag gets the
bytes as they came (the /clock: ``wire.encode_clock`` of the stamp, the simulator's own bytes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray
from vs_interfaces.msg import ControllerStatus, EpisodeInfo, EpisodeProgress, EpisodeResult, FeaturePoints
from vs_interfaces.srv import AbortEpisode

from vs_core.arm import Arm
from vs_core.halt import Halt
from vs_core.platforms import ARM_METRICS, ArmPlatform
from vs_graph import cdr, contract, wire
from vs_graph.convert import Intrinsics, episode_sensor, halt_criteria, point_arrays, stamp_ns, to_stamp
from vs_graph.params import ParameterError, declare, load_spec
from vs_graph.paths import directory_problem
from vs_graph.runtime import run_node
from vs_graph.typestore import project_typestore

from vs_metrics.bag import EpisodeBag, bag_name, ros_type_name
from vs_metrics.episode import EpisodeMetrics, pose_rows

SPECS = load_spec("vs_metrics", "parameters.yaml")
ABORT_REASONS = {h.label: h for h in (Halt.NODE_DIED, Halt.NO_FEATURES)}
SIMULATOR_HALTS = {h.label: h for h in (Halt.STOPPED, Halt.JOINT_LIMIT, Halt.SINGULARITY)}
"""The halt reasons of the simulator's episode_stopped notices (the arm's only at a fixed rate)."""
"""The halt reasons abort_episode takes (vs_interfaces/AbortEpisode)."""
NAN = float("nan")
MAX_BUFFERED = 4096
"""Messages kept per stream while waiting for the rest of their measurement (or for their episode)."""
PATIENCE_CHECK_S = 0.05
"""Period of the check whether a measurement waited ``match_timeout_s`` (wall time)."""
TYPES = {"episode": EpisodeInfo, "goal": FeaturePoints, "camera_info": CameraInfo, "features": FeaturePoints,
         "features_true": FeaturePoints, "pose": PoseStamped, "twist": TwistStamped, "status": ControllerStatus,
         "clock": Clock, "progress": EpisodeProgress, "result": EpisodeResult, "markers": MarkerArray,
         "joints": JointState, "robot": String}
STAMP_OF = {"markers": wire.marker_array_stamp}
"""How the stamp of a stream's message is read (the rest start with a std_msgs/Header)."""
TOPIC_KINDS = {"markers": "scene_markers", "joints": "joint_states"}
TYPE_NAMES = {kind: ros_type_name(t) for kind, t in TYPES.items()}


@dataclass
class Record:
    """The episode being measured."""

    info: EpisodeInfo
    metrics: EpisodeMetrics | None = None
    bag: EpisodeBag | None = None
    stamp: int = 0
    awaiting_control: bool = False
    measurement: list = field(default_factory=list)
    done: bool = False
    stop_after: int | None = None
    """The last measurement the simulator published before it stopped the episode (episode_stopped)."""
    stop_halt: Halt = Halt.STOPPED
    """The reason of that stop (SIMULATOR_HALTS)."""
    waiting_since: float | None = None
    """Monotonic time since which the episode waits at the same point (None: not waiting)."""
    paired: set = field(default_factory=set)
    """Stamps of the measurements observed with their measured features (a resent copy is no news)."""
    missed: int = 0
    unmatched: int = 0

    def __post_init__(self) -> None:
        # what the join reads at every message, read from the message once
        i = self.info
        self.episode, self.lockstep, self.on_arm = i.episode, i.lockstep, i.platform == "arm"
        self.stamp0 = stamp_ns(i.header.stamp)
        self.extra = _with_measurement(i)
        """The streams that come with every measurement beyond features, features_true and camera_pose."""


class MetricsNode(Node):
    """Parameters: parameters.yaml. Service abort_episode ends the running episode (node_died,
    no_features); the simulator's episode_stopped ends it as stopped."""

    def __init__(self, name: str = "metrics_node", **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.cfg = cfg = declare(self, SPECS)
        self.undecodable = 0
        """Messages ignored because they did not decode."""
        self.bag_dir = Path(cfg["bag_dir"])
        if cfg["record"] and (problem := directory_problem(cfg["bag_dir"])):
            raise ParameterError(f"parameter 'bag_dir' = {cfg['bag_dir']!r}: {problem}")
        if cfg["record"]:
            project_typestore()  # built now (about 0.5 s), not while the first episode's measurement 0 waits
        self.results: list[EpisodeResult] = []
        """Every EpisodeResult this node published, in order."""
        self._record: Record | None = None
        self._finished: set[int] = set()
        self._goal: FeaturePoints | None = None
        self._camera: Intrinsics | None = None
        self._arm: Arm | None = None
        """The robot of the simulator's robot_description (the arm platform)."""
        self._latched: dict[str, bytes] = {}
        self._stops: dict[int, tuple[int, Halt]] = {}
        """episode -> its last measurement and the reason, of episode_stopped notices that came before their EpisodeInfo."""
        # features_true: (episode, iteration) -> (wire.FeatureFloats, bytes); the rest: stamp -> (decoded, bytes)
        self._points: dict[str, dict] = {"features_true": {}}
        self._stamped: dict[str, dict] = {"features": {}, "pose": {}, "twist": {}, "status": {}, "markers": {},
                                          "joints": {}}

        self._result_pub = self.create_publisher(EpisodeResult, contract.EPISODE_RESULT, contract.RESULTS)
        self._progress_pub = self.create_publisher(EpisodeProgress, contract.EPISODE_PROGRESS, contract.STREAM)
        subs = {
            "episode": self.create_subscription(EpisodeInfo, contract.EPISODE, self._on_episode, contract.LATCHED),
            "goal": self.create_subscription(FeaturePoints, contract.GOAL_FEATURES, self._on_goal, contract.LATCHED),
            "camera_info": self.create_subscription(CameraInfo, contract.CAMERA_INFO, self._on_camera_info,
                                                    contract.LATCHED),
            "robot": self.create_subscription(String, contract.ROBOT_DESCRIPTION, self._on_robot, contract.LATCHED),
        }
        raw = {
            "features": (FeaturePoints, contract.FEATURES, self._on_measured, contract.STREAM),
            "features_true": (FeaturePoints, contract.FEATURES_TRUE, lambda d: self._on_points("features_true", d),
                              contract.STREAM),
            "pose": (PoseStamped, contract.CAMERA_POSE, lambda d: self._on_stamped("pose", d), contract.STREAM),
            "twist": (TwistStamped, contract.CMD_TWIST, lambda d: self._on_stamped("twist", d), contract.COMMANDS),
            "status": (ControllerStatus, cfg["status_topic"], lambda d: self._on_stamped("status", d), contract.STATUS_QOS),
            "markers": (MarkerArray, contract.SCENE_MARKERS, lambda d: self._on_stamped("markers", d), contract.STREAM),
            "joints": (JointState, contract.JOINT_STATES, lambda d: self._on_stamped("joints", d), contract.STREAM),
        }
        for kind, (msg_type, topic, callback, qos) in raw.items():
            events = SubscriptionEventCallbacks(incompatible_qos=lambda info, kind=kind: self._on_incompatible(kind, info))
            subs[kind] = self.create_subscription(msg_type, topic, callback, qos, raw=True, event_callbacks=events)
        self._topic = {kind: sub.topic_name for kind, sub in subs.items()}
        self._topic["clock"] = self.resolve_topic_name(contract.CLOCK)
        self._topic["progress"] = self._progress_pub.topic_name
        self._topic["result"] = self._result_pub.topic_name
        self.create_subscription(EpisodeProgress, contract.EPISODE_STOPPED, self._on_stopped, contract.STREAM)
        self.create_service(AbortEpisode, contract.ABORT_EPISODE, self._on_abort)
        self.create_timer(PATIENCE_CHECK_S, self._advance)
        self.get_logger().info(f"up: bags {'in ' + str(self.bag_dir.resolve()) if cfg['record'] else 'off'}")

    @property
    def ready(self) -> bool:
        """goal_features and camera_info are in: an episode begins (and opens its bag) on its EpisodeInfo."""
        return self._goal is not None and self._camera is not None

    # --- inputs -----------------------------------------------------------------------------------

    def _on_incompatible(self, kind: str, info) -> None:
        self.get_logger().error(f"{self._topic[kind]}: a publisher with incompatible QoS is not matched, last policy "
                                f"{info.last_policy_kind.name}", throttle_duration_sec=5.0)

    def _on_episode(self, msg: EpisodeInfo) -> None:
        if msg.episode in self._finished or (self._record is not None and self._record.info.episode == msg.episode):
            return
        old = self._record
        if old is not None and not old.done:
            self.get_logger().warning(f"episode {old.info.episode} ended as stopped by the start of episode "
                                      f"{msg.episode}; {self._pending(old)}")
            self._end(old, Halt.STOPPED)
        stamp0 = stamp_ns(msg.header.stamp)
        for table in self._stamped.values():
            for stamp in [s for s in table if s < stamp0]:
                del table[stamp]
        for table in self._points.values():
            for key in [k for k in table if k[0] != msg.episode]:
                del table[key]
        stop_after, stop_halt = self._stops.pop(msg.episode, (None, Halt.STOPPED))
        self._record = Record(info=msg, stop_after=stop_after, stop_halt=stop_halt)
        self._advance()

    def _on_stopped(self, msg: EpisodeProgress) -> None:
        """The simulator stopped episode ``msg.episode`` after publishing measurement ``msg.iteration``."""
        rec = self._record
        if msg.episode in self._finished:
            return
        halt = SIMULATOR_HALTS.get(msg.halt_reason, Halt.STOPPED)
        if rec is None or rec.info.episode != msg.episode:
            self._stops[msg.episode] = (msg.iteration, halt)
            while len(self._stops) > MAX_BUFFERED:
                del self._stops[min(self._stops)]
            return
        rec.stop_after, rec.stop_halt = msg.iteration, halt
        self._advance()

    def _on_goal(self, msg: FeaturePoints) -> None:
        self._goal = msg
        self._latched["goal"] = serialize_message(msg)
        self._advance()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self._camera = Intrinsics.from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"camera_info ignored: {exc}")
            return
        self._latched["camera_info"] = serialize_message(msg)
        self._advance()

    def _on_robot(self, msg: String) -> None:
        try:
            self._arm = Arm.from_urdf(msg.data)
        except ValueError as exc:
            self.get_logger().error(f"robot_description ignored: {exc}")
            return
        self._latched["robot"] = serialize_message(msg)
        self._advance()

    def _on_points(self, kind: str, data: bytes) -> None:
        try:
            msg = wire.decode_feature_floats(data)
        except cdr.DecodeError as exc:
            self._undecodable(kind, exc)
            return
        table = self._points[kind]
        key = (msg.episode, msg.iteration)
        if key not in table:  # a resent measurement: the first copy counts
            table[key] = (msg, data)
            _bound(table)
            self._advance()

    def _on_measured(self, data: bytes) -> None:
        """Measured features, kept by stamp until the measurement of that stamp is judged. A copy of one
        already paired (a resend) is dropped; one older than the last measurement judged matches none."""
        try:
            msg = wire.decode_feature_floats(data)
        except cdr.DecodeError as exc:
            self._undecodable("features", exc)
            return
        rec, table = self._record, self._stamped["features"]
        if msg.stamp in table or (rec is not None and (msg.stamp in rec.paired or msg.stamp < rec.stamp0)):
            return  # a copy, or of an earlier episode
        if rec is not None and not rec.done and rec.metrics is not None and rec.metrics.iteration >= 0 \
                and msg.stamp < rec.stamp:
            self._unmatched(rec, 1, f"features stamped {msg.stamp} ns (iteration {msg.iteration}) came after "
                                    f"measurement {rec.metrics.iteration} was judged")
            return
        table[msg.stamp] = (msg, data)
        _bound(table)
        self._advance()

    def _on_stamped(self, kind: str, data: bytes) -> None:
        table = self._stamped[kind]
        try:
            stamp = STAMP_OF.get(kind, wire.stamp_of)(data)
            if stamp in table:
                return  # a resent answer: the first counts
            status = wire.decode_status(data) if kind == "status" else None
        except cdr.DecodeError as exc:
            self._undecodable(kind, exc)
            return
        table[stamp] = (status, data)
        _bound(table)
        self._advance()

    def _undecodable(self, kind: str, exc: cdr.DecodeError) -> None:
        """A message that is not what its topic carries: counted and logged, never part of an episode."""
        self.undecodable += 1
        self.get_logger().error(f"{self._topic[kind]}: undecodable message ignored: {exc}", throttle_duration_sec=5.0)

    # --- the episode --------------------------------------------------------------------------------

    def _advance(self) -> None:
        """Observe every measurement whose messages are all here (or given up on), in order, until the halt."""
        rec = self._record
        if rec is None or rec.done or not self.ready or (rec.on_arm and self._arm is None):
            return
        if rec.metrics is None:
            self._begin(rec)
        while not rec.done:
            if rec.stop_after is not None and rec.metrics.iteration >= rec.stop_after:
                self._end(rec, rec.stop_halt)
                return
            if rec.awaiting_control:
                status = self._stamped["status"].get(rec.stamp)
                twist = self._stamped["twist"].get(rec.stamp)
                # A STALE_INPUT stop carries the controller's clock, not this stamp: its status suffices.
                stale = status is not None and status[0].code == ControllerStatus.STALE_INPUT
                if status is None or (twist is None and not stale):
                    # At a fixed rate a controller may miss a measurement (best-effort input): once the
                    # next one is here, go on without this one's answer. In lockstep it always comes.
                    if rec.lockstep or self._measurement(rec, rec.metrics.iteration + 1) is None:
                        self._wait(rec)
                        return
                halt = Halt.RUNNING
                if status:
                    halt = rec.metrics.control(status[0].code, status[0].law_status)
                    if status[0].code == ControllerStatus.STALE_INPUT:
                        self.get_logger().warning(f"episode {rec.info.episode}: the controller answered measurement "
                                                  f"{rec.metrics.iteration} with STALE_INPUT (a zero twist): "
                                                  f"{status[0].message}", throttle_duration_sec=1.0)
                if halt == Halt.RUNNING and twist is not None and rec.on_arm:
                    halt = rec.metrics.arm_step(wire.decode_twist_stamped(twist[1])[2], 1.0 / rec.info.rate_hz)
                self._commit(rec, "twist", "status")
                rec.awaiting_control, rec.waiting_since = False, None
                if halt != Halt.RUNNING:
                    self._write(rec, "progress", rec.stamp, self._publish_progress(rec, halt))
                    self._finish(rec)
                    return
            k = rec.metrics.iteration + 1
            parts = self._measurement(rec, k)
            if parts is None:
                self._wait(rec)
                return
            true, pose, clock, meas = parts
            stamp = true[0].stamp
            older = [s for s in self._stamped["features"] if s < stamp]
            if older:
                self._unmatched(rec, len(older), f"{len(older)} measured feature message(s) stamped between measurements "
                                                 f"{k - 1} and {k} match no measurement (first at {older[0]} ns)")
                for s_ in older:
                    del self._stamped["features"][s_]
            f_true = self._core_points(true[0])
            if meas is None:
                rec.missed += 1
                self.get_logger().warning(f"episode {rec.info.episode}: no measured features stamped {stamp} ns came "
                                          f"for measurement {k}: judged on its true state alone",
                                          throttle_duration_sec=1.0)
                f_measured = [(NAN, NAN)] * len(f_true)
            else:
                f_measured = self._core_points(meas[0])
                rec.paired.add(stamp)
                del self._stamped["features"][stamp]
            T = pose_rows(*wire.decode_pose(pose[1])[2:])
            q = None
            if rec.on_arm:
                q = wire.decode_joint_state(self._stamped["joints"][stamp][1])[2]
            halt = rec.metrics.observe(f_measured, f_true, true[0].depth, T, q)
            rec.stamp, rec.waiting_since = stamp, None
            del self._points["features_true"][(rec.episode, k)]
            del self._stamped["pose"][stamp]
            rec.measurement = ([] if meas is None else [("features", meas[1])]) + [("features_true", true[1]),
                                                                                   ("pose", pose[1])]
            if clock is not None:
                rec.measurement.insert(0, ("clock", clock))
            rec.measurement += [(kind, self._stamped[kind].pop(stamp)[1]) for kind in rec.extra]
            rec.measurement.append(("progress", self._publish_progress(rec, halt)))
            if halt != Halt.RUNNING:
                self._commit(rec)
                self._finish(rec)
                return
            rec.awaiting_control = True

    def _core_points(self, msg: wire.FeatureFloats) -> list:
        """Core features [(u, v), ...] [px] of a FeaturePoints (``Intrinsics.to_core``'s values, as floats:
        EpisodeMetrics runs on floats)."""
        if self._camera.is_core and len(msg.u) == len(msg.v):
            return list(zip(msg.u, msg.v))
        return self._camera.to_core(msg.u, msg.v).tolist()

    def _measurement(self, rec: Record, k: int):
        """Measurement k's (features_true, camera_pose, /clock bytes in lockstep or None, measured features
        or None when given up on), or None while any of them may still come. Measured features are given up on at a
        fixed rate (or once the simulator stopped) when features of a later stamp came, or after
        match_timeout_s of waiting; in lockstep the simulator waits for them, and so does this node."""
        true = self._points["features_true"].get((rec.episode, k))
        if true is None:
            return None
        stamp = true[0].stamp
        pose = self._stamped["pose"].get(stamp)
        if pose is None:
            return None
        for kind in rec.extra:
            if stamp not in self._stamped[kind]:
                return None
        meas = self._stamped["features"].get(stamp)
        if meas is None:
            if rec.lockstep and rec.stop_after is None:
                return None
            if not (any(s > stamp for s in self._stamped["features"]) or self._impatient(rec)):
                return None
        return true, pose, wire.encode_clock(stamp) if rec.lockstep else None, meas

    def _wait(self, rec: Record) -> None:
        """The episode cannot go on yet: note since when (the patience of match_timeout_s), and end a
        stopped episode that waited that long for the rest of its measurements."""
        if rec.waiting_since is None:
            rec.waiting_since = time.monotonic()
        elif rec.stop_after is not None and self._impatient(rec):
            self.get_logger().warning(f"episode {rec.info.episode} stopped after measurement {rec.stop_after}, ended at "
                                      f"{rec.metrics.iteration}: {self._pending(rec)} after {self.cfg['match_timeout_s']:g} s")
            self._end(rec, rec.stop_halt)

    def _impatient(self, rec: Record) -> bool:
        return rec.waiting_since is not None and time.monotonic() - rec.waiting_since > self.cfg["match_timeout_s"]

    def _unmatched(self, rec: Record, count: int, text: str) -> None:
        rec.unmatched += count
        self.get_logger().warning(f"episode {rec.info.episode}: {text}; never paired", throttle_duration_sec=1.0)

    def _begin(self, rec: Record) -> None:
        """Start measuring ``rec`` and open its bag. Before goal_features and camera_info (an abort came
        first) nothing can be observed: no goal, and the bag has what is in."""
        f_star = np.zeros((0, 2))
        if self.ready:
            x, y, _ = point_arrays(self._goal)
            f_star = self._camera.to_core(x, y)
        platform = ArmPlatform(self._arm, rec.info.rate_hz) if rec.info.platform == "arm" and self._arm else None
        rec.metrics = EpisodeMetrics(halt_criteria(rec.info), f_star, rec.info.lockstep, episode_sensor(rec.info),
                                     platform, rec.info.start_unreachable)
        if self.cfg["record"]:
            i = rec.info
            path = self.bag_dir / bag_name(i.method, i.task, i.value, i.noise_px, i.depth_mode, i.trial)
            try:
                rec.bag = EpisodeBag(path)
            except OSError as exc:
                self._cannot_record(rec, exc)
            stamp0 = stamp_ns(i.header.stamp)
            self._write(rec, "episode", stamp0, serialize_message(i))
            for kind in ("goal", "camera_info") + (("robot",) if rec.info.platform == "arm" else ()):
                if kind in self._latched:
                    self._write(rec, kind, stamp0, self._latched[kind])
            self._record_io(rec, rec.bag.flush)

    def _publish_progress(self, rec: Record, halt: Halt) -> bytes:
        data = wire.encode_progress(rec.stamp, rec.episode, max(rec.metrics.iteration, 0),
                                    "running" if halt == Halt.RUNNING else halt.label, rec.metrics.error_px)
        self._progress_pub.publish(data)
        return data

    def _commit(self, rec: Record, *control: str) -> None:
        """Write measurement k's messages (and the control answering it) to the bag."""
        messages, rec.measurement = rec.measurement, []
        for kind in control:
            entry = self._stamped[kind].pop(rec.stamp, None)
            if entry is not None:
                messages.append((kind, entry[1]))
        if rec.bag is not None:
            topic = self._topic
            self._record_io(rec, rec.bag.write_measurement, rec.stamp,
                            [(topic[kind], TYPE_NAMES[kind], data) for kind, data in messages])

    def _write(self, rec: Record, kind: str, stamp: int, data: bytes) -> None:
        if rec.bag is not None:
            self._record_io(rec, rec.bag.write, self._topic[kind], TYPE_NAMES[kind], stamp, data)

    def _record_io(self, rec: Record, operation, *args) -> None:
        try:
            operation(*args)
        except OSError as exc:
            self._cannot_record(rec, exc)

    def _cannot_record(self, rec: Record, exc: OSError) -> None:
        """Recording was asked for and cannot happen: the node ends (exit 2, one line naming the bag;
        what the bag holds so far stays as a bag cut short)."""
        rec.bag = None
        raise ParameterError(f"parameter 'bag_dir' = {str(self.bag_dir)!r}: cannot record episode {rec.info.episode}: "
                             f"{exc.strerror or exc}" + (f": {exc.filename}" if exc.filename else "")) from None

    def _finish(self, rec: Record) -> None:
        i = rec.info
        row = rec.metrics.row()
        result = EpisodeResult(episode=i.episode, method=i.method, task=i.task, value=i.value, noise_px=i.noise_px,
                               depth_mode=i.depth_mode, trial=i.trial, seed=i.base_seed, iterations=int(row["iterations"]),
                               final_error_px=row["final_error_px"], final_error_true_px=row["final_error_true_px"],
                               max_feature_excursion_px=row["max_feature_excursion_px"],
                               max_camera_excursion_m=row["max_camera_excursion_m"],
                               max_camera_rotation_deg=row["max_camera_rotation_deg"], halt_reason=row["halt_reason"],
                               missed_measurements=rec.missed, unmatched_features=rec.unmatched,
                               stale_answers=rec.metrics.stale_answers, **{name: row[name] for name in ARM_METRICS})
        if rec.missed or rec.unmatched or rec.metrics.stale_answers:
            self.get_logger().warning(f"episode {i.episode} ({row['halt_reason']} at {result.iterations}): "
                                      f"{rec.missed} measurement(s) without measured features, {rec.unmatched} "
                                      f"measured feature message(s) of no measurement, {rec.metrics.stale_answers} "
                                      "STALE_INPUT answer(s) of the controller")
        result.header.stamp = to_stamp(rec.stamp if rec.metrics.state is not None else stamp_ns(i.header.stamp))
        rec.done = True
        self._finished.add(i.episode)
        self._write(rec, "result", stamp_ns(result.header.stamp), serialize_message(result))
        self._close_bag(rec)
        self.results.append(result)
        self._result_pub.publish(result)

    def _close_bag(self, rec: Record) -> None:
        if rec.bag is not None:
            self._record_io(rec, rec.bag.close)

    def _pending(self, rec: Record) -> str:
        """What the episode waits for (for the log of an aborted episode)."""
        if not self.ready:
            return "no goal_features or camera_info yet"
        k = rec.metrics.iteration
        if rec.awaiting_control:
            missing = [kind for kind in ("twist", "status") if rec.stamp not in self._stamped[kind]]
            return f"measurement {k} observed, waiting for its " + " and ".join(missing)
        true = self._points["features_true"].get((rec.info.episode, k + 1))
        have = {"features_true": true is not None}
        if true is not None:
            stamp = true[0].stamp
            have.update(features=stamp in self._stamped["features"], camera_pose=stamp in self._stamped["pose"],
                        **{TOPIC_KINDS[kind]: stamp in self._stamped[kind] for kind in _with_measurement(rec.info)})
        return f"waiting for measurement {k + 1}: missing " + ", ".join(kind for kind, ok in have.items() if not ok)

    def _on_abort(self, request: AbortEpisode.Request, response: AbortEpisode.Response):
        reason = ABORT_REASONS.get(request.reason or AbortEpisode.Request.NODE_DIED)
        rec = self._record
        if reason is None:
            response.success = False
            response.message = f"unknown reason {request.reason!r}; allowed: {', '.join(ABORT_REASONS)}"
            return response
        if rec is None or rec.done:
            response.success, response.message = False, "no episode is running"
            return response
        self.get_logger().warning(f"episode {rec.info.episode} aborted as {reason.label}; {self._pending(rec)}")
        self._end(rec, reason)
        response.success, response.message = True, f"episode {rec.info.episode} ended: {reason.label}"
        return response

    def _end(self, rec: Record, reason: Halt) -> None:
        """End ``rec`` for a reason outside the criteria (EXTERNAL_HALTS) with what was judged so far:
        result published, bag closed."""
        if rec.metrics is None:  # no goal or camera_info yet: its bag opens now
            self._begin(rec)
        if rec.measurement:
            self._commit(rec)
        rec.metrics.end(reason)
        self._finish(rec)

    def close(self) -> None:
        """Close the bag of an unfinished episode (shutdown): readable, without a result."""
        rec = self._record
        if rec is not None and not rec.done and rec.bag is not None:
            try:
                rec.bag.close()
            except OSError as exc:
                self.get_logger().error(f"episode {rec.info.episode}: its bag {rec.bag.path} did not close: {exc}")


def _with_measurement(info: EpisodeInfo) -> tuple[str, ...]:
    """The streams the simulator of ``info`` publishes with every measurement beyond its features and pose."""
    return ("markers",) * info.scene_markers + ("joints",) * (info.platform == "arm")


def _bound(table: dict) -> None:
    while len(table) > MAX_BUFFERED:
        del table[min(table)]


def main(args: list[str] | None = None) -> int:
    return run_node(lambda context: MetricsNode(context=context), args, "metrics_node")

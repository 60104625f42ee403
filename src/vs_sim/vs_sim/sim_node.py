"""The simulated camera on the arm: integrates the commanded twist, publishes what the camera sees.

Everything is the batch engine's step (vs_core.engine) on a batch of one: the start pose from
``tasks.start_pose``, measurement k from ``engine.measure_floats`` (``engine.measure`` of one camera, on
Python floats) with ``engine.measurement_noise`` of the StartEpisode seed's stream, the motion from
``engine.move``. So a lockstep episode is the batch engine's episode. Topics, QoS and the lockstep
protocol: docs/node-graph.md.
"""

from __future__ import annotations

import collections
import math
import time
from importlib import resources
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray
from std_srvs.srv import Trigger
from vs_interfaces.msg import EpisodeInfo, EpisodeProgress, FeaturePoints
from vs_interfaces.srv import StartEpisode

from vs_core import arm as arm_kinematics
from vs_core.engine import measure_floats, measurement_noise
from vs_core.platforms import ArmPlatform, Free, PlatformState, camera_link_urdf, make_platform, mount_transform
from vs_core.noise import check_noise_px
from vs_core.halt import Halt
from vs_core.scene import DEPTH_MODES, Scene
from vs_core.tasks import get_task, start_pose
from vs_graph import cdr, contract, wire
from vs_graph.convert import Intrinsics, fill_points, halt_criteria, period_ns, quaternion_from_matrix, to_stamp
from vs_graph.params import ParameterError, declare, load_spec
from vs_graph.runtime import run_node

from vs_sim.scene_markers import CameraPath, SceneEncoder

SPECS = load_spec("vs_sim", "parameters.yaml")
RUNNING = "running"
MAX_TIMINGS = 100_000
NOISE_CHUNK = 256
"""Measurements whose noise is drawn in one call (the call's overhead dominates: 256 draws cost about twice
what 64 do)."""


@dataclass
class Episode:
    """The running episode: its info, the camera (``state``: pose T_wc (1, 4, 4), on the arm its joints), the
    current measurement k."""

    info: EpisodeInfo
    state: PlatformState
    seeds: np.ndarray
    noise_px: np.ndarray
    stamp0: int
    k: int = 0
    stamp: int = 0
    twist: np.ndarray | None = None
    verdict: int = -1
    """The last measurement the metrics node said `running` of."""
    recent: collections.deque = field(default_factory=collections.deque)
    """(k, messages) of the last published measurements the metrics node may still need, oldest first."""
    published_at: float = 0.0
    twist_at: float = 0.0
    progress_at: float = 0.0
    noise: tuple = (0, [])
    """(k0, K lists of N pairs [px]): the pixel noise of measurements k0 .. k0 + K - 1."""
    timings: list = field(default_factory=list)
    """Per lockstep step (s): measurement published -> its twist, -> its progress, both -> next published."""
    running: bool = True
    stop_reason: str = ""
    path: CameraPath = field(default_factory=CameraPath)
    """The camera centres drawn on scene_markers."""


class SimNode(Node):
    """Simulated camera and target. Parameters: parameters.yaml; services start_episode, stop_episode."""

    def __init__(self, name: str = "sim_node", **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.cfg = cfg = declare(self, SPECS)
        try:
            self.scene = Scene(cfg["focal_px"], cfg["target_size_m"], cfg["goal_depth_m"],
                               cfg["sensor_width_px"] or None, cfg["sensor_height_px"] or None)
        except ValueError as exc:  # a camera no one has (vs_core.scene's bounds)
            raise ParameterError(f"parameters focal_px, target_size_m, goal_depth_m, sensor_width_px, "
                                 f"sensor_height_px: {exc}") from None
        self.rate_hz = cfg["rate_hz"]
        self.dt = 1.0 / self.rate_hz
        self.dt_ns = period_ns(self.rate_hz)
        self.lockstep = cfg["lockstep"]
        self.metrics_lag = cfg["metrics_lag"] if cfg["wait_for_metrics"] else None
        self.camera = Intrinsics(self.scene.focal_px, self.scene.focal_px)
        self.episode: Episode | None = None
        self._scene_encoder = SceneEncoder(self.scene, cfg["world_frame"])
        self.platform, self.robot_problem = self._make_platform(cfg["platform"], cfg["robot_description"],
                                                                cfg["camera_mount"])
        self.undecodable = 0
        """Messages ignored because they did not decode."""
        self._started_request: StartEpisode.Request | None = None
        """The request of the last episode started (a repeat of it is a client's retry)."""
        self.resends = 0
        """Measurements republished because their twist or progress did not come in time."""
        self._clock_ns = int(round(cfg["clock_start_s"] * 1e9))
        self._latest_twist: tuple[float, np.ndarray] | None = None

        self._episode_pub = self.create_publisher(EpisodeInfo, contract.EPISODE, contract.LATCHED)
        self._features_pub = self.create_publisher(FeaturePoints, contract.FEATURES, contract.STREAM)
        self._true_pub = self.create_publisher(FeaturePoints, contract.FEATURES_TRUE, contract.STREAM)
        self._pose_pub = self.create_publisher(PoseStamped, contract.CAMERA_POSE, contract.STREAM)
        self._markers_pub = self.create_publisher(MarkerArray, contract.SCENE_MARKERS, contract.SCENE)
        self._joints_pub = None
        if isinstance(self.platform, ArmPlatform):
            self._joints_pub = self.create_publisher(JointState, contract.JOINT_STATES, contract.STREAM)
            description_pub = self.create_publisher(String, contract.ROBOT_DESCRIPTION, contract.LATCHED)
            description_pub.publish(String(data=self.robot_text))
        self._stopped_pub = self.create_publisher(EpisodeProgress, contract.EPISODE_STOPPED, contract.STREAM)
        goal_pub = self.create_publisher(FeaturePoints, contract.GOAL_FEATURES, contract.LATCHED)
        info_pub = self.create_publisher(CameraInfo, contract.CAMERA_INFO, contract.LATCHED)
        self._clock_pub = self.create_publisher(Clock, contract.CLOCK, contract.STREAM) if self.lockstep else None
        self._twist_sub = self.create_subscription(TwistStamped, contract.CMD_TWIST, self._on_twist, contract.COMMANDS,
                                                   raw=True)
        self.create_subscription(EpisodeProgress, contract.EPISODE_PROGRESS, self._on_progress, contract.STREAM, raw=True)
        self.create_service(StartEpisode, contract.START_EPISODE, self._on_start)
        self.create_service(Trigger, contract.STOP_EPISODE, self._on_stop)

        goal = FeaturePoints()
        goal.header.frame_id = cfg["camera_frame"]
        x, y = self.camera.from_core(self.scene.goal_features)
        goal_pub.publish(fill_points(goal, x, y, self.scene.goal_depths))
        info_pub.publish(self.camera.to_msg(cfg["camera_frame"]))
        if self.lockstep:
            self._clock_pub.publish(Clock(clock=to_stamp(self._clock_ns)))
            self.create_timer(cfg["resend_period_s"] / 2.0, self._resend_if_stuck)
        else:
            self.create_timer(self.dt, self._tick)
        self.get_logger().info(f"up: {'lockstep' if self.lockstep else 'fixed rate'} at {self.rate_hz:g} Hz")

    def _make_platform(self, kind: str, description: str, mount: tuple[float, ...]):
        """(platform, problem): the free camera, or the arm of ``robot_description`` (empty: the UR5e) at
        rate_hz with the camera at ``camera_mount`` (x, y, z [m], roll, pitch, yaw [rad]); a robot the
        simulator cannot use is the free camera and its one-line problem, with which every start_episode is
        refused (the node stays up to say so). ``robot_text`` is what robot_description publishes: the URDF,
        with the camera as a link of its own when the mount is not the identity."""
        self.robot_text = ""
        if kind == "free":
            return Free(), ""
        text = description or resources.files("vs_core").joinpath("data", arm_kinematics.UR5E_URDF).read_text()
        self.robot_text = text
        mounted = any(mount)
        names = "parameters 'robot_description', 'camera_mount'" if mounted else "parameter 'robot_description'"
        try:
            platform = make_platform("arm", description or None, self.rate_hz,
                                     camera_mount=mount_transform(mount[:3], mount[3:]) if mounted else None)
            if mounted:
                self.robot_text = camera_link_urdf(text, mount[:3], mount[3:], self.cfg["camera_frame"])
        except ValueError as exc:
            problem = f"{names}: the simulator cannot use this robot: {exc}"
            self.get_logger().error(problem)
            return Free(), problem
        return platform, ""

    # --- services ---------------------------------------------------------------------------------

    def _on_start(self, request: StartEpisode.Request, response: StartEpisode.Response):
        if self._started_request is not None and request == self._started_request:
            # A client's retry (its response was lost: a service's reply can go out before the
            # client's response reader matched): answer again, never run the episode twice.
            response.accepted, response.message = True, f"episode {request.episode} already started"
            return response
        try:
            if self.robot_problem:
                raise ValueError(self.robot_problem)
            value = float(get_task(request.task).check(np.array(request.value)))
            check_noise_px(request.noise_px)
            if request.depth_mode not in DEPTH_MODES:
                raise ValueError(f"depth_mode {request.depth_mode!r} is not one of {', '.join(DEPTH_MODES)}")
            if request.max_iterations < 1:
                raise ValueError("max_iterations must be > 0")
            criteria = halt_criteria(request)
        except ValueError as exc:
            response.accepted, response.message = False, str(exc)
            return response
        if self.episode is not None and self.episode.running:
            self._stop(f"preempted by episode {request.episode}", notify=True)
        stamp0 = self._clock_ns + self.dt_ns if self.lockstep else self.get_clock().now().nanoseconds
        info = EpisodeInfo(episode=request.episode, method=request.method, task=request.task, value=value,
                           noise_px=float(request.noise_px), depth_mode=request.depth_mode, trial=request.trial,
                           base_seed=request.base_seed, seed=request.seed, max_iterations=criteria.max_iterations,
                           success_px=criteria.success_px, steady_iterations=criteria.steady_iterations,
                           steady_px=criteria.steady_px, retreat_m=criteria.retreat_m, fov_px=criteria.fov_px,
                           sensor_width_px=self.scene.sensor_width_px or 0,
                           sensor_height_px=self.scene.sensor_height_px or 0, rate_hz=self.rate_hz, lockstep=self.lockstep,
                           platform=self.platform.kind, scene_markers=True)
        info.header.stamp = to_stamp(stamp0)
        state, reachable = self.platform.start(start_pose(request.task, np.array([value]), self.scene))
        info.start_unreachable = not bool(reachable[0])
        self.episode = Episode(info=info, state=state,
                               seeds=np.array([request.seed], dtype=np.uint64),
                               noise_px=np.array([float(request.noise_px)]), stamp0=stamp0,
                               recent=collections.deque(maxlen=(self.metrics_lag or 0) + 2))
        self._latest_twist = None
        self._started_request = request
        self._episode_pub.publish(info)
        if self.lockstep:
            self._publish_measurement(stamp0)
        response.accepted = True
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        ep = self.episode
        if ep is None or not ep.running:
            response.success, response.message = False, "no episode is running"
        else:
            self._stop("stop_episode", notify=True)
            response.success, response.message = True, f"episode {ep.info.episode} stopped at measurement {ep.k}"
        return response

    def _stop(self, reason: str, notify: bool = False, halt: Halt = Halt.STOPPED) -> None:
        """Stop the running episode; ``notify``: tell the metrics node on episode_stopped (a stop from
        outside, not one of its halts), with the last measurement published and ``halt`` (the arm's halts
        at a fixed rate, else STOPPED)."""
        ep = self.episode
        if ep is not None and ep.running:
            ep.running, ep.stop_reason = False, reason
            if notify:
                notice = EpisodeProgress(episode=ep.info.episode, iteration=ep.k, halt_reason=halt.label,
                                         error_px=float("nan"))
                notice.header.stamp = to_stamp(ep.stamp)
                self._stopped_pub.publish(notice)
            if ep.timings:
                t = np.median(np.array(ep.timings), axis=0) * 1e3
                self.get_logger().info(
                    f"episode {ep.info.episode} stopped ({reason}) at measurement {ep.k}; median per step: twist after "
                    f"{t[0]:.3f} ms, progress after {t[1]:.3f} ms, next measurement {t[2]:.3f} ms later")

    # --- measurements -----------------------------------------------------------------------------

    def _publish_measurement(self, stamp: int) -> None:
        """Measurement k = ep.k of the camera at ep.T, stamped ``stamp`` (the engine's k-th observation, on
        Python floats: ``measure_floats``)."""
        ep = self.episode
        T = ep.state.T_wc[0].tolist()
        u, v, u_noisy, v_noisy, z = measure_floats(self.scene, T, self._noise(ep, ep.k))
        ep.stamp, ep.twist = stamp, None
        frame, episode = self.cfg["camera_frame"], ep.info.episode
        # The simulator's intrinsics are the core's (fx = fy = focal_px, no offset): image coordinates are
        # the core's features.
        messages = [(self._features_pub, wire.encode_features(stamp, frame, episode, ep.k, u_noisy, v_noisy, z))]
        if self.lockstep:  # after the features, so that the controller starts at once (it stamps with theirs)
            self._clock_ns = stamp
            messages.append((self._clock_pub, wire.encode_clock(stamp)))
        messages.append((self._true_pub, wire.encode_features(stamp, frame, episode, ep.k, u, v, z)))
        centre = (T[0][3], T[1][3], T[2][3])
        messages.append((self._pose_pub, wire.encode_pose(stamp, self.cfg["world_frame"], centre,
                                                          quaternion_from_matrix(T))))
        arm_points = None
        if self._joints_pub is not None:
            q = ep.state.q[0]
            messages.append((self._joints_pub, wire.encode_joint_state(stamp, "", self.platform.arm.joint_names, q)))
            arm_points = np.concatenate([arm_kinematics.link_origins(self.platform.arm, q[None])[0], [centre]])
        ep.path.add(centre)
        messages.append((self._markers_pub, self._scene_encoder.encode(stamp, T, ep.path, arm_points, first=ep.k == 0)))
        ep.recent.append((ep.k, messages))
        self._send(messages)

    def _noise(self, ep: Episode, k: int) -> list:
        """Pixel noise of measurement k, N pairs [px]: ``measurement_noise`` of the episode's stream, drawn
        for up to NOISE_CHUNK measurements at once (each draw a pure function of seed and k)."""
        k0, draws = ep.noise
        if not k0 <= k < k0 + len(draws):
            count = max(1, min(NOISE_CHUNK, ep.info.max_iterations + 1 - k))
            draws = measurement_noise(np.repeat(ep.seeds, count), np.repeat(ep.noise_px, count),
                                      np.arange(k, k + count, dtype=np.uint64), self.scene.target_points.shape[0])
            k0, ep.noise = k, (k, draws.tolist())
        return draws[k - k0]

    def _send(self, messages: list) -> None:
        for pub, msg in messages:
            pub.publish(msg)
        self.episode.published_at = time.monotonic()

    def _advance(self, twist: np.ndarray) -> None:
        """Apply ``twist`` (6,) [m/s, rad/s] for one period, then take measurement k + 1."""
        ep = self.episode
        if ep.k >= ep.info.max_iterations:
            self._stop("max_iterations")
            return
        state, info = self.platform.move(ep.state, twist[None], self.dt)
        if info is not None and info.halt[0] != Halt.RUNNING:
            # The arm refused the step. In lockstep the metrics node finds the same halt from the same servo
            # step (and twist); at a fixed rate it cannot know which twist came last: it is told.
            self._stop(Halt(int(info.halt[0])).label, notify=not self.lockstep, halt=Halt(int(info.halt[0])))
            return
        ep.state = state
        ep.k += 1
        stamp = ep.stamp + self.dt_ns if self.lockstep else self.get_clock().now().nanoseconds
        if self.lockstep:
            ready, sent = max(ep.twist_at, ep.progress_at), ep.published_at
            self._publish_measurement(stamp)
            if len(ep.timings) < MAX_TIMINGS:
                ep.timings.append((ep.twist_at - sent, max(ep.progress_at - sent, 0.0), ep.published_at - ready))
        else:
            self._publish_measurement(stamp)

    # --- lockstep -----------------------------------------------------------------------------------

    def _on_twist(self, data: bytes) -> None:
        try:
            stamp, _, twist = wire.decode_twist_stamped(data)
        except cdr.DecodeError as exc:
            self._undecodable("cmd_twist", exc)
            return
        if not all(map(math.isfinite, twist.tolist())):
            self.get_logger().error("non-finite twist ignored", throttle_duration_sec=1.0)
            return
        if not self.lockstep:
            self._latest_twist = (time.monotonic(), twist)
            return
        ep = self.episode
        if ep is None or not ep.running or ep.twist is not None or stamp != ep.stamp:
            return  # not the answer to the pending measurement (late, resent or of another episode)
        ep.twist = twist
        ep.twist_at = time.monotonic()
        self._step_if_ready(ep)

    def _on_progress(self, data: bytes) -> None:
        try:
            _, episode, iteration, halt_reason, _ = wire.decode_progress(data)
        except cdr.DecodeError as exc:
            self._undecodable("episode_progress", exc)
            return
        ep = self.episode
        if ep is None or not ep.running or episode != ep.info.episode:
            return
        if halt_reason != RUNNING:
            self._stop(halt_reason)
        elif self.lockstep and iteration > ep.verdict:
            ep.verdict = iteration
            ep.progress_at = time.monotonic()
            self._step_if_ready(ep)

    def _undecodable(self, topic: str, exc: cdr.DecodeError) -> None:
        """A message that is not what its topic carries: counted and logged, never applied."""
        self.undecodable += 1
        self.get_logger().error(f"{topic}: undecodable message ignored: {exc}", throttle_duration_sec=1.0)

    def _verdict_in(self, ep: Episode) -> bool:
        """The metrics node's verdicts are recent enough for measurement k + 1 (or not awaited)."""
        return self.metrics_lag is None or ep.verdict >= ep.k - self.metrics_lag

    def _step_if_ready(self, ep: Episode) -> None:
        if ep.twist is not None and self._verdict_in(ep):
            self._advance(ep.twist)

    def _resend_if_stuck(self) -> None:
        ep = self.episode
        if ep is not None and ep.running and time.monotonic() - ep.published_at > self.cfg["resend_period_s"]:
            self.resends += 1
            missing = [what for what, here in (("twist", ep.twist is not None), ("progress", self._verdict_in(ep))) if not here]
            # The current measurement, every one after the last verdict (the metrics node may have missed
            # any of them) and the last judged one, whose twist the metrics node may have missed (cmd_twist
            # is volatile: a subscription matched late); controllers answer a resent measurement again
            # without stepping.
            resend = [(k, messages) for k, messages in ep.recent if k >= min(ep.verdict, ep.k)]
            self.get_logger().warning(f"episode {ep.info.episode}: measurement(s) {', '.join(str(k) for k, _ in resend)} "
                                      f"resent, no {' and no '.join(missing)} after {self.cfg['resend_period_s']:g} s "
                                      f"(twist subscriptions matched: {self._twist_sub.get_publisher_count()})",
                                      throttle_duration_sec=5.0)
            for _, messages in resend:
                self._send(messages)

    # --- fixed rate -------------------------------------------------------------------------------

    def _tick(self) -> None:
        ep = self.episode
        if ep is None or not ep.running:
            return
        if not ep.recent:  # measurement 0
            self._publish_measurement(ep.stamp0)
            return
        twist = np.zeros(6)
        if self._latest_twist is not None and time.monotonic() - self._latest_twist[0] <= self.cfg["twist_timeout_s"]:
            twist = self._latest_twist[1]
        self._advance(twist)


def main(args: list[str] | None = None) -> int:
    return run_node(lambda context: SimNode(context=context), args, "sim_node")

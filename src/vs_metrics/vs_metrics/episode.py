"""The halt criteria and metrics of one episode, fed one measurement at a time (no rclpy here).

A thin wrapper of vs_core.halt on one episode: ``FloatTracker``, the criteria of ``observe`` on
Python floats, bit for bit what vs_core.engine.run's batched ``observe`` gives that episode (a numpy
call per quantity costs microseconds at a batch of one), and ``law_failure_halt``; so the metrics
node, a bag replay and the batch engine apply the same criteria. Inputs: features (N, 2) [px] in core
coordinates, depths (N,) [m], camera pose T_wc (4, 4) in the goal frame, as arrays or nested lists
(the node's, cheaper). A measurement whose measured features never came is observed with them NaN:
judged on the true state alone (divergence, max_iterations), never a success or part of a steady window.
"""

from __future__ import annotations

import math

import numpy as np
from vs_interfaces.msg import ControllerStatus

from vs_core.arm import servo_step
from vs_core.camera import Sensor
from vs_core.engine import METRICS
from vs_core.halt import FloatTracker, Halt, HaltCriteria, Tracker, law_failure_halt
from vs_core.platforms import ARM_METRICS, ArmMetrics, ArmPlatform, PlatformState
from vs_graph.convert import matrix_from_quaternion


class EpisodeMetrics:
    """Halt state and metrics of one episode; ``observe`` measurement k = 0, 1, ... in order.

    lockstep: the episode runs in lockstep, where a controller's STALE_INPUT answer can only mean that
    its clock is not the simulation's: it halts the episode (STALE_INPUT). At a fixed rate such answers
    (input late beyond the controller's timeout) are counted in ``stale_answers``. sensor: the episode's
    finite sensor (``vs_graph.convert.episode_sensor``; None: the unbounded image plane), for left_image.

    platform: the arm the camera is on (None: the free camera). Its joints come with every measurement
    (``observe``'s q) and each twist is servoed as the simulator does (``arm_step``), for the arm's halts
    and ``ARM_METRICS`` exactly as vs_core.engine.run computes them; start_unreachable: the episode halts
    at measurement 0 as unreachable_start."""

    def __init__(self, criteria: HaltCriteria, f_star: np.ndarray, lockstep: bool = False,
                 sensor: Sensor | None = None, platform: ArmPlatform | None = None,
                 start_unreachable: bool = False):
        self.criteria = criteria
        self.sensor = sensor
        self.f_star = np.asarray(f_star, dtype=float)[None]
        self._f_star = self.f_star[0].tolist()
        self.lockstep = bool(lockstep)
        self.state: FloatTracker | None = None
        """The halt state (None before measurement 0)."""
        self.halt = Halt.RUNNING
        self.stale_answers = 0
        """Measurements the controller answered with STALE_INPUT."""
        self.platform = platform
        self.reachable = np.array([not start_unreachable])
        self.arm: ArmMetrics | None = None
        self._q: np.ndarray | None = None

    @property
    def tracker(self) -> Tracker | None:
        """The halt state as vs_core's ``Tracker`` of batch (1,) (None before measurement 0)."""
        return None if self.state is None else self.state.tracker()

    @property
    def iteration(self) -> int:
        """Index of the last measurement observed (-1 before the first)."""
        return -1 if self.state is None else self.state.iteration

    @property
    def error_px(self) -> float:
        return float("nan") if self.state is None else self.state.final_error_px

    def observe(self, f_measured, f_true, z_true, T_wc, q: np.ndarray | None = None) -> Halt:
        """Apply the halt criteria to the next measurement (on the arm with its joints q (6,) [rad]); return
        its halt (RUNNING to go on)."""
        f_true = _floats(f_true)
        first = self.state is None
        if first:
            self.state = FloatTracker.start(self.criteria, f_true)
        self.halt = self.state.observe(self.criteria, _floats(f_measured), f_true, self._f_star, _floats(z_true),
                                       _floats(T_wc), self.sensor)
        if self.platform is not None:
            self._q = np.asarray(q, dtype=float)[None]
            if first:
                T = np.asarray(T_wc, dtype=float)[None]
                self.arm = ArmMetrics.start(self.platform, PlatformState(T, self._q), self.reachable)
                if not self.reachable[0]:
                    self.halt = Halt.UNREACHABLE_START
        return self.halt

    def arm_step(self, twist: np.ndarray, dt: float) -> Halt:
        """Servo the last measurement's joints by ``twist`` (6,) [m/s, rad/s] for dt [s] as the simulator
        does (``vs_core.arm.servo_step``): the step enters ``ARM_METRICS``; a refused step halts the episode
        there (JOINT_LIMIT, SINGULARITY). RUNNING on the free camera."""
        if self.platform is None:
            return Halt.RUNNING
        q_next, info = servo_step(self.platform.arm, self._q, np.asarray(twist, dtype=float)[None], dt)
        halt = Halt(int(info.halt[0]))
        self.arm.step(self.platform, np.array([0]), q_next, info, dt)
        if halt != Halt.RUNNING:
            self.halt = halt
        return halt

    def control(self, code: int, law_status: int) -> Halt:
        """Take the controller's status (ControllerStatus code and law_status) for the last measurement:
        a LAW_FAILURE halts there, by its law status; one without a law failure status (the law gave a
        non-finite twist) counts as a singular Jacobian. STALE_INPUT is counted, and halts in lockstep.
        RUNNING for any other code."""
        if code == ControllerStatus.STALE_INPUT:
            self.stale_answers += 1
            if self.lockstep:
                self.halt = Halt.STALE_INPUT
            return self.halt
        if code != ControllerStatus.LAW_FAILURE:
            return Halt.RUNNING
        halt = Halt(int(law_failure_halt(np.asarray(law_status))))
        self.halt = halt if halt != Halt.RUNNING else Halt.SINGULAR_JACOBIAN
        return self.halt

    def end(self, halt: Halt) -> None:
        """End the episode for a reason outside the criteria (vs_core.halt.EXTERNAL_HALTS)."""
        self.halt = halt

    def row(self) -> dict:
        """iterations, the five metrics, halt_reason and the ``ARM_METRICS`` (NaN metrics when nothing was
        observed; the arm's NaN on the free camera)."""
        if self.state is None:
            out = {name: float("nan") for name in METRICS}
            out["iterations"] = 0
        else:
            out = {"iterations": self.iteration}
            out.update({name: getattr(self.state, name) for name in METRICS[1:]})
        out["halt_reason"] = self.halt.label
        columns = None if self.arm is None else self.arm.columns(self.reachable)
        out.update({name: float("nan") if columns is None else columns[name][0].item() for name in ARM_METRICS})
        return out


def pose_rows(position, quaternion) -> list:
    """T_wc (4, 4) as nested lists of floats of a camera_pose: position (x, y, z) [m] and quaternion
    (x, y, z, w), rotated as ``vs_graph.convert.matrix_from_quaternion`` does, the same floats (and its
    ValueError for a zero or non-finite quaternion)."""
    x, y, z, w = quaternion
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 0.0):
        matrix_from_quaternion(x, y, z, w)
    x, y, z, w = x / n, y / n, z / n, w / n
    px, py, pz = position
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), px],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), py],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), pz],
            [0.0, 0.0, 0.0, 1.0]]


def _floats(a):
    """An array as nested lists of floats (lists and tuples pass as they are)."""
    return a if isinstance(a, (list, tuple)) else np.asarray(a, dtype=float).tolist()

"""What carries the camera (docs/spec.md "The arm"): the paper's free-flying camera or a 6-DOF arm.

A platform turns the law's twists into camera poses. ``start`` places B cameras at their start poses (the
arm through its inverse kinematics, some starts out of its reach), ``move`` applies a twist (B, 6) held for
dt. The batch engine calls them on its batches, the simulator node on a batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vs_core import arm as arm_kinematics
from vs_core.geometry import se3_exp, se3_exp_one
from vs_core.halt import Halt

ARM_RATE_HZ = 10.0
"""The arm's default control rate [Hz] (docs/spec.md "The arm"): one iteration is 0.1 s, so the calibrated
gains' largest first steps turn a joint at most about pi rad/s, the UR5e's speed limit."""
ARM_RATE_HZ_RANGE = (0.1, 1000.0)
"""Control rates [Hz] of the arm: from a step every 10 s to 1 kHz (a real-time joint interface)."""


@dataclass(frozen=True)
class PlatformState:
    """B cameras: T_wc (B, 4, 4) in the goal frame; on the arm also q (B, 6) [rad] and the camera Jacobian
    J (B, 6, 6) at q (None on the free platform)."""

    T_wc: np.ndarray
    q: np.ndarray | None = None
    J: np.ndarray | None = None

    def take(self, index) -> "PlatformState":
        """The cameras ``index`` (a boolean mask or indices over B); J keeps its layout (``arm.camera_jacobian``'s
        is batch axis last in memory)."""
        J = None if self.J is None else np.moveaxis(np.moveaxis(self.J, 0, -1)[..., index], -1, 0)
        return PlatformState(self.T_wc[index], None if self.q is None else self.q[index], J)


@dataclass(frozen=True)
class Free:
    """The paper's camera: the twist moves it directly, T_wc <- T_wc exp(twist dt) (docs/spec.md "Geometry and
    camera"). Its iteration is one unit of the twist's time (``iteration_s`` = 1), as in the batch engine."""

    kind = "free"
    iteration_s = 1.0

    def start(self, T_wc: np.ndarray) -> tuple[PlatformState, np.ndarray]:
        """The cameras at T_wc (B, 4, 4); every start is reachable."""
        T_wc = np.asarray(T_wc, dtype=float)
        return PlatformState(T_wc.copy()), np.ones(T_wc.shape[0], bool)

    def move(self, state: PlatformState, twist: np.ndarray, dt: float) -> tuple[PlatformState, None]:
        """The cameras after the body-frame twists (B, 6) held for dt (the twist's time unit)."""
        if twist.shape == (1, 6):  # a node's camera: the product twist * dt on Python floats, the same values
            return PlatformState(state.T_wc @ se3_exp_one([c * dt for c in twist[0].tolist()])), None
        return PlatformState(state.T_wc @ se3_exp(twist * dt)), None


@dataclass(frozen=True)
class ArmPlatform:
    """The camera on ``arm``, servoed at ``rate_hz`` [Hz] (docs/spec.md "The arm"): twists are in m/s and
    rad/s, dt in seconds; ``iteration_s`` = 1 / rate_hz is the batch engine's iteration."""

    arm: arm_kinematics.Arm = field(default_factory=arm_kinematics.ur5e)
    rate_hz: float = ARM_RATE_HZ
    kind = "arm"

    def __post_init__(self) -> None:
        low, high = ARM_RATE_HZ_RANGE
        if not low <= self.rate_hz <= high:  # also False for NaN
            raise ValueError(f"ArmPlatform.rate_hz = {self.rate_hz!r} Hz is outside [{low:g}, {high:g}] Hz")

    @property
    def iteration_s(self) -> float:
        return 1.0 / self.rate_hz

    def start(self, T_wc: np.ndarray) -> tuple[PlatformState, np.ndarray]:
        """The arm at the inverse kinematics of the start poses T_wc (B, 4, 4) (``arm.start_configuration``)
        and reachable (B,); an unreachable start keeps its requested pose (and the goal configuration).

        Each distinct pose is solved once per process (``_start_configurations``)."""
        T_wc = np.asarray(T_wc, dtype=float)
        q, reachable = _start_configurations(self.arm, T_wc)
        k = arm_kinematics.kinematics(self.arm, q)
        T = np.where(reachable[:, None, None], arm_kinematics.pose(self.arm, k), T_wc)
        return PlatformState(T, q, arm_kinematics.camera_jacobian(k)), reachable

    def move(self, state: PlatformState, twist: np.ndarray, dt: float) -> tuple[PlatformState, arm_kinematics.ServoInfo]:
        """The arm after ``arm.servo_step`` of the twists (B, 6) [m/s, rad/s] for dt [s]; the camera pose is
        the forward kinematics of the new joints. Halted episodes (info.halt) stay where they were."""
        q, info = arm_kinematics.servo_step(self.arm, state.q, twist, dt, J=state.J)
        k = arm_kinematics.kinematics(self.arm, q)
        return PlatformState(arm_kinematics.pose(self.arm, k), q, arm_kinematics.camera_jacobian(k)), info


START_CACHE_SIZE = 100_000
"""Start poses whose inverse kinematics a process keeps (``_start_configurations``), about 20 MB."""
_start_cache: dict[tuple[int, bytes], tuple[np.ndarray, bool]] = {}
_start_cache_arms: dict[int, arm_kinematics.Arm] = {}


def _start_configurations(arm: arm_kinematics.Arm, T_wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``arm.start_configuration`` of T_wc (B, 4, 4), each distinct pose solved once and kept for the process:
    a sweep's batches repeat their starts over trials, noise levels, depth modes and methods, and each one
    costs some 100 Newton steps of the arm. An episode's solution does not depend on the others in its batch
    (elementwise arithmetic), so a kept one is the episode's own. Keyed by the arm object (kept alive with
    the entries, so its id is not reused) and the pose's bytes."""
    B = T_wc.shape[0]
    rows = np.ascontiguousarray(T_wc.reshape(B, 16))
    keys = [(id(arm), row.tobytes()) for row in rows]
    if len(_start_cache) + B > START_CACHE_SIZE:
        _start_cache.clear()
        _start_cache_arms.clear()
    missing = list({key: i for i, key in enumerate(keys) if key not in _start_cache}.values())
    if missing:
        q, reachable = arm_kinematics.start_configuration(arm, rows[missing].reshape(-1, 4, 4))
        _start_cache_arms[id(arm)] = arm
        for j, i in enumerate(missing):
            _start_cache[keys[i]] = (q[j], bool(reachable[j]))
    found = [_start_cache[key] for key in keys]
    return (np.array([f[0] for f in found]).reshape(B, arm_kinematics.N_JOINTS),
            np.array([f[1] for f in found], dtype=bool))


ARM_METRICS = (
    "max_joint_speed_rad_s",
    "joint_path_length_rad",
    "max_jacobian_condition",
    "min_joint_limit_margin_rad",
    "scaled_step_fraction",
)
"""Per-episode metrics of the arm (NaN on the free platform, and for an unreachable start): the largest joint
speed applied [rad/s]; the joint-space path length, the sum of the steps' Euclidean norms [rad]; the largest
condition number of the camera Jacobian at a configuration a step was commanded from; the smallest distance
of a joint to a position limit over the configurations [rad]; the fraction of the commanded steps whose
command a limit scaled down (speed limit or singularity slow-down)."""


@dataclass
class ArmMetrics:
    """Running ``ARM_METRICS`` of B episodes, indexed by episode (B,)."""

    max_joint_speed: np.ndarray
    path_length: np.ndarray
    max_condition: np.ndarray
    min_margin: np.ndarray
    scaled_steps: np.ndarray
    steps: np.ndarray

    @classmethod
    def start(cls, platform, state: PlatformState, reachable: np.ndarray) -> "ArmMetrics | None":
        """The metrics before the first step (None on the free platform)."""
        if state.q is None:
            return None
        B = state.q.shape[0]
        margin = np.where(reachable, arm_kinematics.joint_limit_margin(platform.arm, state.q), np.nan)
        return cls(np.zeros(B), np.zeros(B), np.zeros(B), margin, np.zeros(B, np.int64), np.zeros(B, np.int64))

    def step(self, platform, index: np.ndarray, q: np.ndarray, info: arm_kinematics.ServoInfo, dt: float) -> None:
        """Add one commanded step of episodes ``index`` (n,): their new joints q (n, 6) and its ServoInfo."""
        speed = np.abs(info.joint_velocity)
        self.max_joint_speed[index] = np.maximum(self.max_joint_speed[index], np.max(speed, axis=-1))
        self.path_length[index] += np.sqrt(np.sum((info.joint_velocity * dt) ** 2, axis=-1))
        self.max_condition[index] = np.maximum(self.max_condition[index], info.condition)
        self.min_margin[index] = np.minimum(self.min_margin[index], arm_kinematics.joint_limit_margin(platform.arm, q))
        self.scaled_steps[index] += info.scaled
        self.steps[index] += 1

    def columns(self, reachable: np.ndarray) -> dict[str, np.ndarray]:
        """The ``ARM_METRICS`` arrays (B,); NaN where the start was unreachable (and the fraction where no step
        was commanded)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            fraction = np.where(self.steps > 0, self.scaled_steps / self.steps, np.nan)
        values = (self.max_joint_speed, self.path_length, self.max_condition, self.min_margin, fraction)
        return {name: np.where(reachable, v, np.nan) for name, v in zip(ARM_METRICS, values, strict=True)}


def arm_halt(info: arm_kinematics.ServoInfo | None, n: int) -> np.ndarray:
    """The halt codes (n,) of a move: the arm's (JOINT_LIMIT, SINGULARITY) or RUNNING."""
    return np.full(n, Halt.RUNNING, np.int8) if info is None else info.halt


def make_platform(kind: str = "free", urdf: str | None = None, rate_hz: float = ARM_RATE_HZ,
                  camera_mount: np.ndarray | None = None):
    """A platform by name: ``free`` or ``arm`` (the UR5e, or the robot of the URDF text ``urdf``).
    ValueError on one line when the kind, the rate or the robot cannot be used."""
    if kind == "free":
        if urdf is not None:
            raise ValueError("a URDF needs the arm platform (platform arm)")
        return Free()
    if kind != "arm":
        raise ValueError(f"platform must be free or arm, got {kind!r}")
    robot = arm_kinematics.ur5e() if urdf is None and camera_mount is None else arm_kinematics.Arm.from_urdf(
        urdf if urdf is not None else _ur5e_text(), camera_mount=camera_mount,
        goal_configuration=arm_kinematics.UR5E_GOAL_CONFIGURATION if urdf is None else None)
    return ArmPlatform(robot, float(rate_hz))


def _ur5e_text() -> str:
    from importlib import resources

    return resources.files("vs_core").joinpath("data", arm_kinematics.UR5E_URDF).read_text()


PLATFORMS = ("free", "arm")

CAMERA_LINK = "camera_optical_frame"
"""The link ``camera_link_urdf`` adds for the camera (the simulator's camera_frame)."""


def mount_transform(xyz, rpy) -> np.ndarray:
    """The camera mount (4, 4) of a URDF origin: translation xyz (3,) [m] and fixed-axis roll, pitch, yaw
    rpy (3,) [rad], R = Rz(yaw) Ry(pitch) Rx(roll) (URDF's convention). ValueError for non-finite values."""
    xyz, rpy = np.asarray(xyz, dtype=float), np.asarray(rpy, dtype=float)
    if xyz.shape != (3,) or rpy.shape != (3,) or not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise ValueError(f"a camera mount is 3 finite offsets [m] and 3 finite angles [rad], got {xyz!r}, {rpy!r}")
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    R = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                  [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                  [-sp, cp * sr, cp * cr]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, xyz
    return T


def mount_origin(T) -> tuple[np.ndarray, np.ndarray]:
    """(xyz (3,) [m], rpy (3,) [rad]) of a camera mount T (4, 4): ``mount_transform``'s inverse, pitch within
    [-pi/2, pi/2], roll and yaw within [-pi, pi]."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    return T[:3, 3].copy(), np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def camera_link_urdf(text: str, xyz, rpy, link: str = CAMERA_LINK) -> str:
    """The URDF ``text`` with the camera as a link of its own, ``link``, fixed to the chain's last link at the
    origin (xyz [m], rpy [rad]): ``Arm.from_urdf`` of it puts the camera where ``camera_mount =
    mount_transform(xyz, rpy)`` does on ``text`` (and robot_state_publisher gives the camera's frame).
    ValueError when ``text`` is not a URDF or already has a link named ``link``."""
    model = arm_kinematics._build_model(text)
    body = arm_kinematics._frame_type("BODY")
    last = max((i for i, f in enumerate(model.frames) if f.type == body), key=lambda i: (model.frames[i].parentJoint, i))
    if any(f.name == link for f in model.frames):
        raise ValueError(f"URDF: already has a frame named {link!r}")
    end = text.rfind("</robot>")
    if end < 0:
        raise ValueError("URDF: no closing </robot>")
    origin = " ".join(repr(float(v)) for v in xyz), " ".join(repr(float(v)) for v in rpy)
    added = (f'  <link name="{link}"/>\n  <joint name="{link}_mount_joint" type="fixed">\n'
             f'    <parent link="{model.frames[last].name}"/>\n    <child link="{link}"/>\n'
             f'    <origin xyz="{origin[0]}" rpy="{origin[1]}"/>\n  </joint>\n')
    return text[:end] + added + text[end:]

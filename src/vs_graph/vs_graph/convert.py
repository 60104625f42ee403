"""Conversions between the graph's messages and the arrays of vs_core (no maths of the servo here).

Core convention (vs_core.camera): pixel coordinates relative to the principal point, u right, v down,
square pixels of focal length lambda = fx. FeaturePoints carry the camera's own image coordinates
(x, y) of the camera that camera_info describes, converted by ``Intrinsics``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist
from sensor_msgs.msg import CameraInfo

from vs_core.camera import Sensor, check_intrinsics, core_to_image, image_to_core
from vs_core.halt import HaltCriteria

NS_PER_S = 1_000_000_000


# --- time -----------------------------------------------------------------------------------------

def stamp_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) as a builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def period_ns(rate_hz: float) -> int:
    """The period of ``rate_hz`` in whole nanoseconds (1/32 s = 31,250,000 ns exactly)."""
    return int(round(NS_PER_S / rate_hz))


# --- camera ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics [px] of sensor_msgs/CameraInfo's K = [fx 0 cx; 0 fy cy; 0 0 1]."""

    fx: float
    fy: float
    cx: float = 0.0
    cy: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"camera intrinsics: {name} = {value!r} is not finite")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera intrinsics: fx and fy must be > 0 px, got fx={self.fx!r}, fy={self.fy!r}")
        check_intrinsics(self.fx, self.fy, self.cx, self.cy)

    @classmethod
    def from_msg(cls, msg: CameraInfo) -> "Intrinsics":
        """From K of a CameraInfo; ValueError when fx, fy <= 0 or anything is not finite."""
        k = msg.k
        return cls(fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]))

    @property
    def focal_px(self) -> float:
        """lambda of the core: the focal length along x [px]."""
        return self.fx

    @property
    def is_core(self) -> bool:
        """True when image coordinates already are core coordinates (fx = fy, principal point at 0)."""
        return self.fx == self.fy and self.cx == 0.0 and self.cy == 0.0

    def to_core(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Image coordinates x, y (N,) [px] -> core features (N, 2): (x - cx, (y - cy) * fx / fy)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.shape != y.shape:
            return np.stack([x, y], -1)  # its error names the shapes
        xy = np.empty(x.shape + (2,))  # np.stack's values, at a fraction of its cost on a few points
        xy[..., 0] = x
        xy[..., 1] = y
        if self.is_core:
            return xy
        return image_to_core(xy, self.fx, self.fy, self.cx, self.cy)

    def from_core(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Core features f (..., N, 2) -> image coordinates x, y (..., N) [px]."""
        f = np.asarray(f, dtype=float)
        if self.is_core:
            return f[..., 0].copy(), f[..., 1].copy()
        xy = core_to_image(f, self.fx, self.fy, self.cx, self.cy)
        return xy[..., 0], xy[..., 1]

    def to_msg(self, frame_id: str, width: int = 0, height: int = 0) -> CameraInfo:
        """A CameraInfo of an undistorted camera (plumb_bob, D = 0) with these intrinsics.

        width = height = 0 states an unbounded image plane (the simulator's)."""
        msg = CameraInfo()
        msg.header.frame_id = frame_id
        msg.width, msg.height = int(width), int(height)
        msg.distortion_model = "plumb_bob"
        msg.d = [0.0] * 5
        msg.k = [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
        msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        msg.p = [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return msg


# --- features -------------------------------------------------------------------------------------

def fill_points(msg, x: np.ndarray, y: np.ndarray, depth: np.ndarray | None = None):
    """Set u, v (and depth when given) of a FeaturePoints from arrays (N,) [px], [m]; returns msg."""
    msg.u = np.ascontiguousarray(x, dtype=float).ravel().tolist()
    msg.v = np.ascontiguousarray(y, dtype=float).ravel().tolist()
    msg.depth = [] if depth is None else np.ascontiguousarray(depth, dtype=float).ravel().tolist()
    return msg


def point_arrays(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u, v, depth of a FeaturePoints as float arrays (depth empty when not given)."""
    return (np.asarray(msg.u, dtype=float), np.asarray(msg.v, dtype=float), np.asarray(msg.depth, dtype=float))


# --- poses ----------------------------------------------------------------------------------------

def quaternion_from_matrix(R) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix R (3, 3) (Shepperd's method), on Python
    floats; R may also be given as rows of floats, and as a pose's rows (4 of 4: its rotation is read)."""
    rows = R.tolist() if isinstance(R, np.ndarray) else R
    (r00, r01, r02, *_), (r10, r11, r12, *_), (r20, r21, r22, *_) = rows[:3]
    trace = (r00 + r11) + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4.0)
    else:
        M = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
        i = int(np.argmax([r00, r11, r22]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(((1.0 + M[i][i]) - M[j][j]) - M[k][k], 0.0))
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4.0
        v[j] = (M[j][i] + M[i][j]) / s
        v[k] = (M[k][i] + M[i][k]) / s
        q = (v[0], v[1], v[2], (M[k][j] - M[j][k]) / s)
    x, y, z, w = q
    n = math.sqrt(((x * x + y * y) + z * z) + w * w)
    sign = -1.0 if w < 0.0 else 1.0
    return (sign * x / n, sign * y / n, sign * z / n, sign * w / n)


def matrix_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (normalised first; ValueError when it is zero or not finite)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError(f"quaternion ({x}, {y}, {z}, {w}) is zero or not finite")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def fill_pose(msg: PoseStamped, T_wc: np.ndarray) -> PoseStamped:
    """Set msg.pose from a camera pose T_wc (4, 4) in the goal frame (position exact)."""
    T_wc = np.asarray(T_wc, dtype=float)
    p = msg.pose.position
    p.x, p.y, p.z = (float(c) for c in T_wc[:3, 3])
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_matrix(T_wc[:3, :3])
    return msg


def pose_matrix(msg: PoseStamped) -> np.ndarray:
    """T_wc (4, 4) of a PoseStamped."""
    p, o = msg.pose.position, msg.pose.orientation
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(o.x, o.y, o.z, o.w)
    T[:3, 3] = (p.x, p.y, p.z)
    return T


# --- twists ---------------------------------------------------------------------------------------

def twist_array(twist: Twist) -> np.ndarray:
    """(v, w) (6,) [m/s, rad/s] of a geometry_msgs/Twist."""
    v, w = twist.linear, twist.angular
    return np.array([v.x, v.y, v.z, w.x, w.y, w.z], dtype=float)


def fill_twist(twist: Twist, xi: np.ndarray) -> Twist:
    """Set a geometry_msgs/Twist from (v, w) (6,) [m/s, rad/s]."""
    xi = [float(c) for c in np.asarray(xi, dtype=float).ravel()]
    twist.linear.x, twist.linear.y, twist.linear.z = xi[:3]
    twist.angular.x, twist.angular.y, twist.angular.z = xi[3:]
    return twist


# --- halt criteria --------------------------------------------------------------------------------

def episode_sensor(msg) -> Sensor | None:
    """The finite sensor of an EpisodeInfo (its sensor_width_px, sensor_height_px [px]), None for the
    unbounded image plane (both 0, or absent as in a bag older than the fields). ``msg``: the message or
    a mapping of its fields. ValueError naming the fields when only one is 0 or a side is beyond
    vs_core's bound."""
    get = msg.get if isinstance(msg, Mapping) else lambda name: getattr(msg, name, None)
    width, height = (int(get(name) or 0) for name in ("sensor_width_px", "sensor_height_px"))
    if width == height == 0:
        return None
    try:
        return Sensor(width, height)
    except ValueError as exc:
        raise ValueError(f"sensor_width_px = {width}, sensor_height_px = {height} (0 and 0: unbounded): {exc}") from None


HALT_THRESHOLDS = ("success_px", "steady_iterations", "steady_px", "retreat_m", "fov_px")
"""The halt criteria of StartEpisode and EpisodeInfo for which 0 selects the default."""


def halt_criteria(msg) -> HaltCriteria:
    """The HaltCriteria (docs/spec.md "Halt criteria") of a StartEpisode request or an EpisodeInfo.

    ``msg``: the message, or a mapping of its fields (an EpisodeInfo read from a bag; a field it
    lacks, as in a bag older than the field, takes the default). A threshold of 0 selects the default
    (StartEpisode.srv); ValueError naming the field when a threshold is negative or not finite, or
    an iteration count is outside HaltCriteria's range."""
    get = msg.get if isinstance(msg, Mapping) else lambda name: getattr(msg, name, None)
    default = HaltCriteria()
    values = {}
    if get("max_iterations") is not None:
        values["max_iterations"] = get("max_iterations")
    for name in HALT_THRESHOLDS:
        value = get(name)
        if value is None:
            continue
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be finite and >= 0 (0: default {getattr(default, name)!r}), got {value!r}")
        if value > 0:
            values[name] = value
    return HaltCriteria(**values)

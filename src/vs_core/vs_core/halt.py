"""Halt criteria and the five metrics of the paper (section 4; docs/spec.md "Halt criteria", "Metrics").

Measurement k is taken after k control steps (k = 0 is the start) and is checked before its
control step. ``observe`` is called once per measurement by the batch engine (many episodes)
and by the metrics node (one), so both apply the same criteria with the same code.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from vs_core.camera import Sensor
from vs_core.control import LawStatus
from vs_core.enums import LabelledIntEnum
from vs_core.geometry import rotation_angle


class Halt(LabelledIntEnum):
    """Halt reason of an episode; RUNNING while it goes on. SUCCESS .. NO_VALID_DECOMPOSITION and
    LEFT_IMAGE (a finite sensor's, docs/spec.md "Sensor") are the batch engine's; NODE_DIED .. STALE_INPUT
    exist only in the node graph (docs/spec.md "Halt criteria"): NODE_DIED, NO_FEATURES and STOPPED end
    an episode from outside (``EXTERNAL_HALTS``), STALE_INPUT is a lockstep controller that answered a
    measurement as stale (its clock is not the simulation's). JOINT_LIMIT, SINGULARITY and
    UNREACHABLE_START are the arm platform's (vs_core.arm; docs/spec.md "The arm")."""

    RUNNING = 0
    SUCCESS = 1
    STEADY = 2
    MAX_ITERATIONS = 3
    DIVERGED_RETREAT = 4
    DIVERGED_DEPTH = 5
    DIVERGED_FOV = 6
    SINGULAR_JACOBIAN = 7
    HOMOGRAPHY_FAILED = 8
    NO_VALID_DECOMPOSITION = 9
    NODE_DIED = 10
    NO_FEATURES = 11
    STOPPED = 12
    STALE_INPUT = 13
    LEFT_IMAGE = 14
    JOINT_LIMIT = 15
    SINGULARITY = 16
    UNREACHABLE_START = 17


EXTERNAL_HALTS = (Halt.NODE_DIED, Halt.NO_FEATURES, Halt.STOPPED)
"""Halts from outside the criteria and the controller's answers (a node died, the perception lost the
target, the simulator's stop_episode): the episode ends at the last measurement judged."""


LAW_FAILURE_HALT = {
    LawStatus.SINGULAR_JACOBIAN: Halt.SINGULAR_JACOBIAN,
    LawStatus.HOMOGRAPHY_FAILED: Halt.HOMOGRAPHY_FAILED,
    LawStatus.NO_VALID_DECOMPOSITION: Halt.NO_VALID_DECOMPOSITION,
}


def halt_label(code: int) -> str:
    return Halt(int(code)).label


def halt_from_label(label: str) -> Halt:
    try:
        return Halt[label.upper()]
    except KeyError:
        raise ValueError(f"unknown halt reason {label!r}; allowed: {', '.join(h.label for h in Halt)}") from None


def law_failure_halt(status: np.ndarray) -> np.ndarray:
    """Halt codes (...) for LawStatus values (...): RUNNING where the law succeeded."""
    out = np.full(np.shape(status), Halt.RUNNING, dtype=np.int8)
    for law_status, halt in LAW_FAILURE_HALT.items():
        out = np.where(status == law_status, halt, out).astype(np.int8)
    return out


MAX_ITERATIONS = 1_000_000
"""Largest ``max_iterations`` (docs/spec.md "Bounds of the inputs"): a million measurements is 8.7 hours of
servoing at 32 Hz, within the uint32 iteration fields of the episode messages."""
MAX_STEADY_ITERATIONS = 10_000
"""Largest ``steady_iterations`` (docs/spec.md "Bounds of the inputs"): the tracker keeps the last
steady_iterations + 1 errors of every episode."""


@dataclass(frozen=True)
class HaltCriteria:
    """Thresholds of the halt criteria, in pixels, metres and iterations (steady_iterations at most
    MAX_STEADY_ITERATIONS, max_iterations at most MAX_ITERATIONS)."""

    success_px: float = 1.0
    steady_iterations: int = 5
    steady_px: float = 0.1
    max_iterations: int = 300
    retreat_m: float = 10.0
    fov_px: float = 3000.0

    def __post_init__(self) -> None:
        for name in ("success_px", "steady_px", "retreat_m", "fov_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"HaltCriteria.{name} must be positive, got {v!r}")
        for name, most in (("steady_iterations", MAX_STEADY_ITERATIONS), ("max_iterations", MAX_ITERATIONS)):
            v = getattr(self, name)
            try:
                ok = int(v) == v and 1 <= v <= most
            except (OverflowError, ValueError, TypeError):
                ok = False
            if not ok:
                raise ValueError(f"HaltCriteria.{name} must be an integer in 1..{most}, got {v!r}")


def _over_last_axis(ufunc, a: np.ndarray) -> np.ndarray:
    """``ufunc.reduce(a, axis=-1)`` for np.maximum, np.minimum or np.logical_or, as a chain over the
    columns: the same values (NaN propagating as in np.max), without numpy's slow loop over a short
    last axis (a third of ``observe``'s time on the engine's batches)."""
    return functools.reduce(ufunc, np.moveaxis(a, -1, 0))


def point_norms(f: np.ndarray) -> np.ndarray:
    """||f_i|| (..., N) of points f (..., N, 2): np.linalg.norm's values, written out (its reduction
    over an axis of two is most of its time)."""
    u, v = f[..., 0], f[..., 1]
    return np.sqrt(u * u + v * v)


def mean_point_error(f: np.ndarray, f_star: np.ndarray) -> np.ndarray:
    """Mean over points of ||f_i - f_i*|| (...) [px], for f, f_star (..., N, 2)."""
    return np.mean(point_norms(f - f_star), axis=-1)


@dataclass(frozen=True)
class Tracker:
    """Per-episode halt and metric state, all arrays with leading batch shape (...).

    ``errors`` (..., W+1) is a ring of the last W+1 measured errors, W = steady_iterations;
    ``fov_limit`` (..., N) is max(fov_px, ||f_i|| at k = 0).
    """

    iteration: np.ndarray
    errors: np.ndarray
    fov_limit: np.ndarray
    final_error_px: np.ndarray
    final_error_true_px: np.ndarray
    max_feature_excursion_px: np.ndarray
    max_camera_excursion_m: np.ndarray
    max_camera_rotation_deg: np.ndarray
    halt: np.ndarray

    @classmethod
    def start(cls, criteria: HaltCriteria, f_true0: np.ndarray) -> "Tracker":
        """A tracker before measurement 0, for noise-free start features f_true0 (..., N, 2)."""
        batch = f_true0.shape[:-2]
        nan = np.full(batch, np.nan)
        return cls(
            iteration=np.full(batch, -1, dtype=np.int64),
            errors=np.full(batch + (criteria.steady_iterations + 1,), np.nan),
            fov_limit=np.maximum(criteria.fov_px, point_norms(f_true0)),
            final_error_px=nan,
            final_error_true_px=nan.copy(),
            max_feature_excursion_px=np.zeros(batch),
            max_camera_excursion_m=np.zeros(batch),
            max_camera_rotation_deg=np.zeros(batch),
            halt=np.zeros(batch, dtype=np.int8),
        )

    def take(self, index: np.ndarray) -> "Tracker":
        """The trackers of the episodes selected by ``index`` along the first batch axis."""
        return Tracker(**{k: v[index] for k, v in self.__dict__.items()})


def observe(
    tracker: Tracker,
    criteria: HaltCriteria,
    f_measured: np.ndarray,
    f_true: np.ndarray,
    f_star: np.ndarray,
    z_true: np.ndarray,
    T_wc: np.ndarray,
    sensor: Sensor | None = None,
) -> Tracker:
    """Take measurement k = previous + 1 of each episode; return the tracker with its halt.

    f_measured, f_true (..., N, 2) [px]: noisy and noise-free features; f_star (..., N, 2);
    z_true (..., N) [m] true point depths; T_wc (..., 4, 4) camera poses in the goal frame; sensor the
    finite sensor (None: the unbounded image plane). ``halt`` is the first criterion that holds, in the
    order of docs/spec.md: diverged_retreat and diverged_depth (true state, k >= 1), left_image (a true
    point off the sensor, k >= 0), diverged_fov (k >= 1), success, steady, max_iterations; RUNNING otherwise.
    """
    k = tracker.iteration + 1
    e = mean_point_error(f_measured, f_star)
    e_true = mean_point_error(f_true, f_star)
    window = tracker.errors.shape[-1]
    errors = tracker.errors.copy()
    np.put_along_axis(errors, (k % window)[..., None], e[..., None], axis=-1)

    camera_m = np.linalg.norm(T_wc[..., :3, 3], axis=-1)
    rotation_deg = np.degrees(rotation_angle(T_wc[..., :3, :3]))
    radius = point_norms(f_true)
    behind = _over_last_axis(np.logical_or, z_true <= 0.0)
    feature_px = np.where(behind, 0.0, _over_last_axis(np.maximum, radius))

    started = k >= 1
    spread = _over_last_axis(np.maximum, errors) - _over_last_axis(np.minimum, errors)
    steady = (k >= criteria.steady_iterations) & (spread < criteria.steady_px)
    checks = [
        (started & (camera_m > criteria.retreat_m), Halt.DIVERGED_RETREAT),
        (started & behind, Halt.DIVERGED_DEPTH),
        (started & _over_last_axis(np.logical_or, radius > tracker.fov_limit), Halt.DIVERGED_FOV),
        (e < criteria.success_px, Halt.SUCCESS),
        (steady, Halt.STEADY),
        (k >= criteria.max_iterations, Halt.MAX_ITERATIONS),
    ]
    if sensor is not None:
        off_sensor = ~(sensor.contains(f_true) & (z_true > 0.0))
        checks.insert(2, (_over_last_axis(np.logical_or, off_sensor), Halt.LEFT_IMAGE))
    halt = np.full(k.shape, Halt.RUNNING, dtype=np.int8)
    for condition, reason in reversed(checks):
        halt = np.where(condition, reason, halt).astype(np.int8)

    return replace(
        tracker,
        iteration=k,
        errors=errors,
        final_error_px=e,
        final_error_true_px=e_true,
        max_feature_excursion_px=np.maximum(tracker.max_feature_excursion_px, feature_px),
        max_camera_excursion_m=np.maximum(tracker.max_camera_excursion_m, camera_m),
        max_camera_rotation_deg=np.maximum(tracker.max_camera_rotation_deg, rotation_deg),
        halt=halt,
    )


# --- one episode on Python floats ----------------------------------------------------------------

_BLOCK = 128
"""numpy's pairwise summation: blocks of at most this many elements are summed by 8 partial sums."""


def _sum(a: list) -> float:
    """Sum of floats ``a`` (n >= 1) in np.add.reduce's order (sequential below 8 elements, then 8 partial
    sums per block of up to 128, blocks halved pairwise), hence its value bit for bit."""
    n = len(a)
    if n < 8:
        s = a[0]
        for x in a[1:]:
            s = s + x
        return s
    if n <= _BLOCK:
        r = a[:8]
        m = n - n % 8
        for i in range(8, m, 8):
            r = [r[j] + a[i + j] for j in range(8)]
        s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for x in a[m:]:
            s = s + x
        return s
    half = n // 2
    half -= half % 8
    return _sum(a[:half]) + _sum(a[half:])


def _max(a: float, b: float) -> float:
    """np.maximum of two floats (NaN when either is)."""
    return a if a >= b or a != a else b


def _min(a: float, b: float) -> float:
    """np.minimum of two floats (NaN when either is)."""
    return a if a <= b or a != a else b


def _norms(f: list, f_star: list | None = None) -> list:
    """||f_i|| (or ||f_i - f*_i||) of points [(u, v), ...] [px], as ``point_norms`` rounds them."""
    if f_star is None:
        return [math.sqrt(u * u + v * v) for u, v in f]
    out = []
    for (u, v), (us, vs) in zip(f, f_star):
        du, dv = u - us, v - vs
        out.append(math.sqrt(du * du + dv * dv))
    return out


def _mean_norm(f: list, f_star: list, n: int) -> float:
    """``_sum(_norms(f, f_star)) / n`` (n = len(f)): below 8 points summed in the loop, the same order."""
    if n >= 8:
        return _sum(_norms(f, f_star)) / n
    s = None
    for (u, v), (us, vs) in zip(f, f_star):
        du, dv = u - us, v - vs
        r = math.sqrt(du * du + dv * dv)
        s = r if s is None else s + r
    return s / n


def _beyond(radius: list, limit: list) -> bool:
    """Whether any radius exceeds its limit."""
    for r, most in zip(radius, limit):
        if r > most:
            return True
    return False


@dataclass
class FloatTracker:
    """The ``Tracker`` of one episode on Python floats: the metrics node's batch of one, without numpy's
    cost per call. ``observe`` updates it in place with the values, bit for bit, that ``observe`` gives
    that episode's row of a batch (tests/test_halt.py holds it to them); ``tracker()`` is that row.

    Points are sequences of (u, v) pairs [px] (N of them), depths (N,) [m], T_wc rows (at least the
    first three of the 4 x 4 pose, each of four floats) [m]; fields as ``Tracker``'s, errors the ring of
    the last W + 1 measured errors."""

    iteration: int
    errors: list
    fov_limit: list
    final_error_px: float
    final_error_true_px: float
    max_feature_excursion_px: float
    max_camera_excursion_m: float
    max_camera_rotation_deg: float
    halt: int

    @classmethod
    def start(cls, criteria: HaltCriteria, f_true0) -> "FloatTracker":
        """Before measurement 0, for noise-free start features f_true0 [(u, v), ...] [px]."""
        fov = float(criteria.fov_px)
        nan = float("nan")
        return cls(iteration=-1, errors=[nan] * (criteria.steady_iterations + 1),
                   fov_limit=[_max(fov, r) for r in _norms(f_true0)], final_error_px=nan, final_error_true_px=nan,
                   max_feature_excursion_px=0.0, max_camera_excursion_m=0.0, max_camera_rotation_deg=0.0,
                   halt=int(Halt.RUNNING))

    def observe(self, criteria: HaltCriteria, f_measured, f_true, f_star, z_true, T_wc,
                sensor: Sensor | None = None) -> Halt:
        """Take the next measurement (the arguments of ``observe`` for one episode, as floats); return its halt."""
        k = self.iteration + 1
        n = len(f_true)
        if not n or len(f_measured) != n or len(f_star) != n or len(z_true) != n:
            raise ValueError(f"FloatTracker.observe: {len(f_measured)} measured, {n} true, {len(f_star)} goal "
                             f"points and {len(z_true)} depths; wanted the same number, at least one")
        e = _mean_norm(f_measured, f_star, n)
        e_true = _mean_norm(f_true, f_star, n)
        errors = self.errors
        errors[k % len(errors)] = e

        (r00, r01, r02, x), (r10, r11, r12, y), (r20, r21, r22, z) = T_wc[0], T_wc[1], T_wc[2]
        camera_m = math.sqrt(x * x + y * y + z * z)
        a, b, c = r21 - r12, r02 - r20, r10 - r01
        cos = (r00 + r11 + r22 - 1.0) / 2.0
        # np.arctan2 (not math.atan2): numpy may use its own SIMD atan2, and a batch's row must match
        rotation_deg = float(np.arctan2(math.sqrt(a * a + b * b + c * c) / 2.0, cos)) * (180.0 / math.pi)
        radius = _norms(f_true)
        behind = any(d <= 0.0 for d in z_true)
        feature_px = 0.0
        if not behind:
            feature_px = radius[0]
            for r in radius[1:]:
                feature_px = _max(feature_px, r)

        started = k >= 1
        if started and camera_m > criteria.retreat_m:
            halt = Halt.DIVERGED_RETREAT
        elif started and behind:
            halt = Halt.DIVERGED_DEPTH
        elif sensor is not None and _off_sensor(sensor, f_true, z_true):
            halt = Halt.LEFT_IMAGE
        elif started and _beyond(radius, self.fov_limit):
            halt = Halt.DIVERGED_FOV
        elif e < criteria.success_px:
            halt = Halt.SUCCESS
        elif k >= criteria.steady_iterations and _spread(errors) < criteria.steady_px:
            halt = Halt.STEADY
        elif k >= criteria.max_iterations:
            halt = Halt.MAX_ITERATIONS
        else:
            halt = Halt.RUNNING

        self.iteration, self.final_error_px, self.final_error_true_px = k, e, e_true
        self.max_feature_excursion_px = _max(self.max_feature_excursion_px, feature_px)
        self.max_camera_excursion_m = _max(self.max_camera_excursion_m, camera_m)
        self.max_camera_rotation_deg = _max(self.max_camera_rotation_deg, rotation_deg)
        self.halt = int(halt)
        return halt

    def tracker(self) -> Tracker:
        """This episode as a ``Tracker`` of batch (1,)."""
        return Tracker(iteration=np.array([self.iteration], dtype=np.int64), errors=np.array([self.errors]),
                       fov_limit=np.array([self.fov_limit]), final_error_px=np.array([self.final_error_px]),
                       final_error_true_px=np.array([self.final_error_true_px]),
                       max_feature_excursion_px=np.array([self.max_feature_excursion_px]),
                       max_camera_excursion_m=np.array([self.max_camera_excursion_m]),
                       max_camera_rotation_deg=np.array([self.max_camera_rotation_deg]),
                       halt=np.array([self.halt], dtype=np.int8))


def _spread(errors: list) -> float:
    """max - min of the error ring, NaN when any is (as observe's chain of np.maximum and np.minimum)."""
    hi = lo = errors[0]
    for e in errors[1:]:
        hi, lo = _max(hi, e), _min(lo, e)
    return hi - lo


def _off_sensor(sensor: Sensor, f_true, z_true) -> bool:
    """Whether a true point [(u, v), ...] lies off the sensor or at a depth <= 0 (``Sensor.contains``)."""
    hw, hh = sensor.width_px / 2.0, sensor.height_px / 2.0
    return any(not (-hw <= u < hw and -hh <= v < hh and d > 0.0) for (u, v), d in zip(f_true, z_true))

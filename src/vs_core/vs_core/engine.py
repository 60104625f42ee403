"""The batch engine: many episodes of one control law as one array program.

One step of an episode: ``measure`` measurement k (the camera's view of the target plus the noise
of ``measurement_noise``), the halt criteria on it (``halt.observe``), the control law, then
``move`` the camera by the law's twist. ``run`` does all of it for B episodes at once; the
simulator node calls the same ``measure`` and ``move`` on a batch of one (the halt criteria and the
law run in the metrics and controller nodes), so a node-graph episode is the batch engine's.

Episodes that halt are removed from the working arrays, so every step only computes the
running ones. Each episode's arithmetic is independent of the others (per-episode noise
streams, elementwise linear algebra), so its result does not depend on its batch.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vs_core.adaptive import AdaptiveGain
from vs_core.camera import project
from vs_core.control import DOFS, Goal, LawStatus
from vs_core.depth_filter import DepthFilter
from vs_core.halt import Halt, HaltCriteria, Tracker, law_failure_halt, observe
from vs_core.homography import normal_flips
from vs_core.noise import check_noise_px, standard_normal
from vs_core.platforms import ARM_METRICS, ArmMetrics, Free, PlatformState, arm_halt
from vs_core.scene import DEPTH_MODES, ESTIMATED, Scene, camera_points, depth_estimate

METRICS = (
    "iterations",
    "final_error_px",
    "final_error_true_px",
    "max_feature_excursion_px",
    "max_camera_excursion_m",
    "max_camera_rotation_deg",
)
GAIN_COLUMNS = tuple(f"gain_{dof}" for dof in DOFS)
"""The gains an episode ran with (the diagonal of Gamma, per iteration; with an adaptive gain its value at
zero error), one column per DOF."""
SCHEDULE_COLUMNS = ("gain_schedule", "gain_at_infinity", "gain_slope_at_zero")
"""How the gains ran (docs/spec.md "Adaptive gain"): ``constant`` (the other two NaN) or ``adaptive`` with its
gain at infinite error [1/iteration] and slope at zero [1/iteration per unit of error]."""
FLIPS_COLUMN = "decomposition_flips"
"""Steps at which a homography law's chosen plane normal flipped (``homography.normal_flips``); NaN for a law
that decomposes no homography, and for the node graph's rows (its metrics node does not see the choice)."""
RESULT_COLUMNS = ("method", "task", "value", "noise_px", "depth_mode", "trial", "seed", *GAIN_COLUMNS,
                  *SCHEDULE_COLUMNS, *METRICS, "halt_reason", FLIPS_COLUMN, *ARM_METRICS)
"""The columns of a results table (``results.csv``): one row per episode, whatever engine ran it (the arm's
metrics NaN on the free platform)."""


def gain_columns(gains: np.ndarray, schedule: AdaptiveGain | None = None) -> dict:
    """The ``GAIN_COLUMNS`` and ``SCHEDULE_COLUMNS`` of a row, from gains (6,) and the adaptive gain (None:
    constant gains)."""
    out = {name: float(g) for name, g in zip(GAIN_COLUMNS, np.asarray(gains, dtype=float), strict=True)}
    if schedule is None:
        out.update(gain_schedule="constant", gain_at_infinity=math.nan, gain_slope_at_zero=math.nan)
    else:
        out.update(gain_schedule="adaptive", gain_at_infinity=schedule.at_infinity,
                   gain_slope_at_zero=schedule.slope_at_zero)
    return out


def scene_goal(scene: Scene) -> Goal:
    """The goal of every task: noise-free features and depths at T_wc = I."""
    return Goal(scene.goal_features, scene.goal_depths, scene.focal_px)


@dataclass(frozen=True)
class Results:
    """Per-episode outcome, arrays (B,): the metrics of ``METRICS`` and the ``halt`` code; the
    ``gains`` (B, 6) each episode ran with and the adaptive gain ``schedule`` of them all (None: constant);
    ``decomposition_flips`` (``FLIPS_COLUMN``; all NaN for a law that decomposes no homography); ``arm`` the
    ``ARM_METRICS`` arrays (B,) (None on the free platform: NaN columns)."""

    iterations: np.ndarray
    final_error_px: np.ndarray
    final_error_true_px: np.ndarray
    max_feature_excursion_px: np.ndarray
    max_camera_excursion_m: np.ndarray
    max_camera_rotation_deg: np.ndarray
    halt: np.ndarray
    gains: np.ndarray
    decomposition_flips: np.ndarray
    schedule: AdaptiveGain | None = None
    trajectory: "Trajectory | None" = None
    arm: dict | None = None

    def row(self, i: int) -> dict:
        """Episode i as plain Python values: its gains, metrics, halt as its label, its flips and the arm's
        metrics."""
        out = gain_columns(self.gains[i], self.schedule)
        out.update({name: getattr(self, name)[i].item() for name in METRICS})
        out["halt_reason"] = Halt(int(self.halt[i])).label
        out[FLIPS_COLUMN] = self.decomposition_flips[i].item()
        out.update({name: float("nan") if self.arm is None else self.arm[name][i].item() for name in ARM_METRICS})
        return out


@dataclass(frozen=True)
class Trajectory:
    """Recorded steps, NaN after an episode's halt. K = the longest episode's iterations.

    poses (K+1, B, 4, 4) T_wc; features_true, features_measured (K+1, B, N, 2) [px];
    twists (K+1, B, 6) [per iteration] (row k is the twist sent after measurement k); joints (K+1, B, 6)
    [rad] the arm's at measurement k (None on the free platform); depths_true (K+1, B, N) [m] the points'
    true depths at measurement k; depths_used (K+1, B, N) [m] the depths the law was given at step k (the
    depth mode's: with ``estimated`` the filter's estimate; NaN where no law step followed, as twists).
    """

    poses: np.ndarray
    features_true: np.ndarray
    features_measured: np.ndarray
    twists: np.ndarray
    joints: np.ndarray | None = None
    depths_true: np.ndarray | None = None
    depths_used: np.ndarray | None = None


@dataclass(frozen=True)
class Measurement:
    """Measurement k of B episodes: f_true, f_measured (B, N, 2) [px] noise-free and noisy
    features; z_true (B, N) [m] true point depths."""

    f_true: np.ndarray
    f_measured: np.ndarray
    z_true: np.ndarray


def measurement_noise(seeds: np.ndarray, noise_px: np.ndarray, k: np.ndarray | int, n_points: int) -> np.ndarray:
    """Pixel noise (B, N, 2) [px] of measurement k ((B,) or scalar) of B episodes: noise_px (B,) [px]
    times the draws of their streams seeds (B,) uint64 (``noise.standard_normal``)."""
    return noise_px[:, None, None] * standard_normal(seeds, k, (n_points, 2))


def measure(scene: Scene, T_wc: np.ndarray, noise: np.ndarray) -> Measurement:
    """What cameras at T_wc (B, 4, 4) (goal frame) measure of ``scene``'s target, with pixel noise
    (B, N, 2) [px] (``measurement_noise``) added to the true features, then, with a finite sensor, put on
    its pixel grid (``Sensor.quantise``, docs/spec.md "Sensor")."""
    T_wc = np.asarray(T_wc, dtype=float)
    if T_wc.shape[0] == 1:
        return _measure_one(scene, T_wc, np.asarray(noise, dtype=float))
    X_c = camera_points(T_wc, scene.target_points)
    f_true = project(X_c, scene.focal_px)
    f_measured = f_true + noise
    sensor = scene.sensor
    if sensor is not None:
        f_measured = sensor.quantise(f_measured)
    return Measurement(f_true, f_measured, X_c[..., 2])


_TINY = float(np.finfo(float).tiny)


@functools.lru_cache(maxsize=16)
def _target_points(scene: Scene) -> list:
    return scene.target_points.tolist()


def _measure_one(scene: Scene, T_wc: np.ndarray, noise: np.ndarray) -> Measurement:
    """``measure`` of one camera T_wc (1, 4, 4) by ``measure_floats``."""
    u, v, u_noisy, v_noisy, z = measure_floats(scene, T_wc[0].tolist(), noise[0].tolist())
    f_true, f_measured = np.empty((1, len(z), 2)), np.empty((1, len(z), 2))
    f_true[0, :, 0], f_true[0, :, 1], f_measured[0, :, 0], f_measured[0, :, 1] = u, v, u_noisy, v_noisy
    return Measurement(f_true, f_measured, np.array([z]))


def measure_floats(scene: Scene, T_wc: list, noise: list) -> tuple[list, list, list, list, list]:
    """``measure`` of one camera on Python floats, bit for bit its row of a batch: ``camera_points`` (the
    inverse pose, then the points) and ``project`` in their batched order. T_wc: 4 rows of 4 floats (goal
    frame); noise: N pairs [px]. -> true u, v (N,) [px], measured u, v (N,) [px] (on the sensor's grid with
    a finite sensor), true depths z (N,) [m]."""
    (a, d, g, t0), (b, e, h, t1), (c, f, i, t2) = T_wc[0], T_wc[1], T_wc[2]  # R^T row by row
    p0, p1, p2 = -((a * t0 + b * t1) + c * t2), -((d * t0 + e * t1) + f * t2), -((g * t0 + h * t1) + i * t2)
    focal = float(scene.focal_px)
    tiny = _TINY
    us, vs, us_noisy, vs_noisy, zs = [], [], [], [], []
    for (x, y, z), (nu, nv) in zip(_target_points(scene), noise):
        xc, yc, zc = (a * x + b * y + c * z) + p0, (d * x + e * y + f * z) + p1, (g * x + h * y + i * z) + p2
        zd = zc if zc != 0.0 else tiny
        u, v = focal * xc / zd, focal * yc / zd
        us.append(u)
        vs.append(v)
        us_noisy.append(u + nu)
        vs_noisy.append(v + nv)
        zs.append(zc)
    if scene.sensor_width_px is not None:
        us_noisy, vs_noisy = scene.sensor.quantise(np.array([us_noisy, vs_noisy]).T).T.tolist()  # on (N, 2)
    return us, vs, us_noisy, vs_noisy, zs


def move(T_wc: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Camera poses (B, 4, 4) after applying the body-frame twists (B, 6) (v, w) for dt (the twist's
    time unit): ``T_wc @ se3_exp(twist * dt)``, the free platform's ``move``."""
    return Free().move(PlatformState(T_wc), twist, dt)[0].T_wc


def take_state(state: Any, index: np.ndarray) -> Any:
    """A law state (None or a dataclass of arrays with a leading batch axis) for ``index``."""
    if state is None:
        return None
    return dataclasses.replace(state, **{f.name: getattr(state, f.name)[index] for f in dataclasses.fields(state)})


def run(
    law,
    start_poses: np.ndarray,
    seeds: np.ndarray,
    noise_px: np.ndarray,
    depth_mode: str,
    scene: Scene = Scene(),
    criteria: HaltCriteria = HaltCriteria(),
    dt: float = 1.0,
    record: bool = False,
    platform=Free(),
) -> Results:
    """Run B episodes of ``law`` (a ``control`` law for ``scene_goal(scene)``) to their halts.

    start_poses (B, 4, 4) T_wc in the goal frame; seeds (B,) uint64 noise streams
    (``noise.episode_seed``); noise_px (B,) standard deviation [px] on u and v of every point, in
    [0, ``noise.MAX_NOISE_PX``];
    depth_mode one of ``scene.DEPTH_MODES``; dt the duration of one iteration in the twist's
    time unit; platform what carries the camera (``platforms.Free`` or ``platforms.ArmPlatform``, whose
    iteration is its control period: the law's twist per iteration over ``platform.iteration_s`` is the
    arm's command per second). A finite ``scene.sensor`` quantises the measurements and halts
    ``left_image``. A start the arm cannot reach halts at measurement 0 as ``unreachable_start``; a step
    the arm refuses halts the episode as a law failure does (its reason, the step not applied).
    """
    start_poses = np.asarray(start_poses, dtype=float)
    if start_poses.ndim != 3 or start_poses.shape[1:] != (4, 4):
        raise ValueError(f"start_poses must have shape (B, 4, 4), got {start_poses.shape}")
    B = start_poses.shape[0]
    seeds = np.broadcast_to(np.asarray(seeds, dtype=np.uint64), (B,))
    noise_px = np.broadcast_to(check_noise_px(noise_px), (B,))
    if depth_mode not in DEPTH_MODES:
        raise ValueError(f"depth mode must be one of {DEPTH_MODES}, got {depth_mode!r}")

    X_w = scene.target_points
    f_star = scene.goal_features
    sensor = scene.sensor
    n_points = X_w.shape[0]
    fields = {name: np.zeros(B) for name in METRICS}
    fields["iterations"] = np.zeros(B, dtype=np.int64)
    fields["halt"] = np.zeros(B, dtype=np.int8)
    fields["gains"] = np.broadcast_to(law.gains, (B, 6)).copy()
    fields["schedule"] = getattr(law, "schedule", None)
    decomposes = law.selection_state(law.initial_state((1,))) is not None
    flips = fields[FLIPS_COLUMN] = np.zeros(B) if decomposes else np.full(B, np.nan)

    pose, reachable = platform.start(start_poses)
    T = pose.T_wc
    arm_metrics = ArmMetrics.start(platform, pose, reachable)
    X_c = camera_points(T, X_w)
    z_initial = X_c[..., 2].copy()
    tracker = Tracker.start(criteria, project(X_c, scene.focal_px))
    state = law.initial_state((B,))
    depth_filter = DepthFilter.start((B,), n_points, scene.goal_depth_m) if depth_mode == ESTIMATED else None
    idx = np.arange(B)
    steps = [] if record else None

    def finish(where: np.ndarray, halt: np.ndarray) -> None:
        i = idx[where]
        fields["iterations"][i] = tracker.iteration[where]
        for name in METRICS[1:]:
            fields[name][i] = getattr(tracker, name)[where]
        fields["halt"][i] = halt[where]

    while idx.size:
        k = tracker.iteration + 1
        m = measure(scene, T, measurement_noise(seeds[idx], noise_px[idx], k, n_points))
        f_meas, z_true = m.f_measured, m.z_true
        tracker = observe(tracker, criteria, f_meas, m.f_true, f_star, z_true, T, sensor)
        if k[0] == 0 and not reachable.all():
            tracker = dataclasses.replace(tracker, halt=np.where(reachable, tracker.halt, Halt.UNREACHABLE_START)
                                          .astype(np.int8))
        if record:
            steps.append((idx, k, T, m.f_true, f_meas, pose.q, m.z_true))

        running = tracker.halt == Halt.RUNNING
        if not running.all():
            finish(~running, tracker.halt)
            idx, pose, f_meas, z_true = idx[running], pose.take(running), f_meas[running], z_true[running]
            tracker, state, law = tracker.take(running), take_state(state, running), law.take(running)
            depth_filter = take_state(depth_filter, running)
            if not idx.size:
                break

        if depth_filter is not None:
            depth_filter = depth_filter.observe(f_meas, scene.focal_px)
            z = depth_filter.depths
        else:
            z = depth_estimate(depth_mode, z_true, z_initial[idx], scene.goal_depth_m)
        out = law(f_meas, z, state)
        if decomposes:
            flips[idx] += normal_flips(law.selection_state(state), law.selection_state(out.state))
        if record:
            steps.append((idx, None, out.twist, z))
        twist, state = out.twist, out.state
        failed = out.status != LawStatus.OK
        if failed.any():
            finish(failed, law_failure_halt(out.status))
            keep = ~failed
            idx, pose, twist = idx[keep], pose.take(keep), twist[keep]
            tracker, state, law = tracker.take(keep), take_state(state, keep), law.take(keep)
            depth_filter = take_state(depth_filter, keep)
        if depth_filter is not None:
            depth_filter = depth_filter.commanded(twist * dt)
        step_s = dt * platform.iteration_s
        pose, info = platform.move(pose, twist / platform.iteration_s, step_s)
        stopped = arm_halt(info, idx.size) != Halt.RUNNING
        if arm_metrics is not None:
            arm_metrics.step(platform, idx, pose.q, info, step_s)
        if stopped.any():
            finish(stopped, info.halt)
            keep = ~stopped
            idx, pose = idx[keep], pose.take(keep)
            tracker, state, law = tracker.take(keep), take_state(state, keep), law.take(keep)
            depth_filter = take_state(depth_filter, keep)
        T = pose.T_wc

    trajectory = _assemble(steps, B, n_points) if record else None
    arm = None if arm_metrics is None else arm_metrics.columns(reachable)
    return Results(**fields, trajectory=trajectory, arm=arm)


def _assemble(steps: list, B: int, n_points: int) -> Trajectory:
    K = sum(1 for s in steps if s[1] is not None)
    poses = np.full((K, B, 4, 4), np.nan)
    f_true = np.full((K, B, n_points, 2), np.nan)
    f_meas = np.full((K, B, n_points, 2), np.nan)
    twists = np.full((K, B, 6), np.nan)
    joints = None if steps[0][5] is None else np.full((K, B, 6), np.nan)
    z_true, z_used = np.full((K, B, n_points), np.nan), np.full((K, B, n_points), np.nan)
    k_row = -1
    for s in steps:
        if s[1] is not None:
            k_row += 1
            idx, _, T, ft, fm, q, zt = s
            poses[k_row, idx], f_true[k_row, idx], f_meas[k_row, idx], z_true[k_row, idx] = T, ft, fm, zt
            if joints is not None:
                joints[k_row, idx] = q
        else:
            idx, _, tw, z = s
            twists[k_row, idx], z_used[k_row, idx] = tw, z
    return Trajectory(poses, f_true, f_meas, twists, joints, z_true, z_used)

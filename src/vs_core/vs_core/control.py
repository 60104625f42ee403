"""Visual-servo control laws as pure functions of the measured features (paper section 2).

Every law maps measured features f (..., N, 2) [px] and depth estimates z (..., N) [m] to a
camera twist (v, w) (..., 6) in the camera frame [m/iteration, rad/iteration] (a node scales
by its rate), plus a per-episode status and the law's per-episode state.

Sign convention (docs/spec.md "Controllers"): ``f_dot = L (v, w)`` with L from
``camera.interaction_matrix``; the paper's J is -L. Gains are the diagonal of the paper's
6x6 Gamma in the order (Tx, Ty, Tz, wx, wy, wz); in a partitioned law each partition's
gain multiplies its own term, and the coupling term removes the image motion of the velocity
the other partition actually sends. Beyond the paper: PBVS and the switched IBVS/PBVS law
(docs/spec.md "PBVS", "The switched controller").
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vs_core import backends, homography
from vs_core.camera import FOCAL_PX, interaction_matrix
from vs_core.geometry import so3_exp, so3_log
from vs_core.linalg import lstsq

INTERACTIONS = ("current", "goal", "mean")
DECOMPOSITIONS = homography.SELECTION_RULES
"""Which homography solution the 2.5D and KD laws take (docs/spec.md "Solution selection"); the others ignore it."""
DOFS = ("Tx", "Ty", "Tz", "wx", "wy", "wz")
"""The six DOFs of a twist and of the gains, in their order."""


class LawStatus(enum.IntEnum):
    """Why a law could or could not produce a twist for an episode."""

    OK = 0
    SINGULAR_JACOBIAN = 1
    HOMOGRAPHY_FAILED = 2
    NO_VALID_DECOMPOSITION = 3


@dataclass(frozen=True)
class Goal:
    """What a law servoes to: goal features f* (..., N, 2) [px], their depths z* (..., N) [m]."""

    features: np.ndarray
    depths: np.ndarray
    focal_px: float = FOCAL_PX

    def __post_init__(self) -> None:
        f = np.asarray(self.features, dtype=float)
        z = np.asarray(self.depths, dtype=float)
        if f.ndim < 2 or f.shape[-1] != 2 or f.shape[-2] < 3:
            raise ValueError(f"goal features must have shape (..., N, 2) with N >= 3, got {f.shape}")
        if z.shape[-1:] != f.shape[-2:-1]:
            raise ValueError(f"goal depths must have shape (..., {f.shape[-2]}), got {z.shape}")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(z)) and np.all(z > 0)):
            raise ValueError("goal features must be finite and goal depths finite and positive")
        if not (np.isfinite(self.focal_px) and self.focal_px > 0):
            raise ValueError(f"focal_px must be positive, got {self.focal_px!r}")
        object.__setattr__(self, "features", f)
        object.__setattr__(self, "depths", z)

    @property
    def n_points(self) -> int:
        return self.features.shape[-2]

    @functools.cached_property
    def points(self) -> np.ndarray:
        """The target's points X* (..., N, 3) [m] in the goal camera frame: z* (u*/lambda, v*/lambda, 1)."""
        m = np.concatenate([self.features / self.focal_px, np.ones(self.features.shape[:-1] + (1,))], axis=-1)
        return self.depths[..., None] * m

    @functools.cached_property
    def centre(self) -> np.ndarray:
        """The target's centre X*_o (..., 3) [m] in the goal camera frame: the mean of ``points``."""
        return np.mean(self.points, axis=-2)

    @functools.cached_property
    def square(self) -> "tuple[np.ndarray, np.ndarray, np.ndarray] | None":
        """The goal points as OpenCV's IPPE_SQUARE takes a square marker, when they are one (4 points, one goal,
        equal sides and right angles to 1e-9 of the side): (object points (4, 3) [m] in that solver's layout
        ``side / 2 * [(-1, 1, 0), (1, 1, 0), (1, -1, 0), (-1, -1, 0)]``, R (3, 3), t (3,) [m] of the goal camera
        frame in the marker's, X_marker = R X* + t). None otherwise (then ``_pnp`` uses IPPE on the points)."""
        X = self.points
        if X.shape != (4, 3):
            return None
        side = float(np.linalg.norm(X[1] - X[0]))
        ex, ey = (X[1] - X[0]) / side, (X[0] - X[3]) / side
        R = np.stack([ex, ey, np.cross(ex, ey)])
        t = -R @ X.mean(axis=0)
        layout = side / 2.0 * np.array([[-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0]])
        if not np.allclose(X @ R.T + t, layout, rtol=0.0, atol=1e-9 * side):
            return None
        return layout, R, t

    @functools.cached_property
    def segment(self) -> tuple[int, int]:
        """PC&SH's segment (i, j): ``longest_segment`` of the (first) goal, found once per goal."""
        return longest_segment(self.features.reshape(-1, *self.features.shape[-2:])[0])

    @functools.cached_property
    def interaction(self) -> np.ndarray:
        """L* (..., 2N, 6) at the goal features and depths (``interaction_matrix``; read-only), found once per goal."""
        L = interaction_matrix(self.features, self.depths, self.focal_px)
        L.setflags(write=False)
        return L

    @functools.cached_property
    def sigma(self) -> np.ndarray:
        """PC&SH's sigma* (...) [px] of the goal features (``polygon_sigma``), found once per goal."""
        return polygon_sigma(self.features)

    @functools.cached_property
    def segment_angle(self) -> np.ndarray:
        """PC&SH's theta* (...) [rad]: ``segment_angle`` of the goal features on ``segment``, found once per goal."""
        return segment_angle(self.features, *self.segment)


@dataclass(frozen=True)
class LawOutput:
    """twist (..., 6) [per iteration]; status (...) LawStatus values; state for the next step;
    error_norm (...) the infinity norm of the law's error vector (docs/spec.md "Adaptive gain"), which
    ``vs_core.adaptive`` schedules the gain on."""

    twist: np.ndarray
    status: np.ndarray
    state: Any
    error_norm: np.ndarray | None = None


def infinity_norm(*parts: np.ndarray) -> np.ndarray:
    """max |x_i| (...) over the last axes of ``parts`` (each (..., n_j)), the norm vpAdaptiveGain takes."""
    return functools.reduce(np.maximum, [np.maximum.reduce(np.abs(p), axis=-1) for p in parts])


def _stack(arrays: list, axis: int) -> np.ndarray:
    """np.stack of the arrays broadcast to one shape along a new ``axis`` < 0, as one np.concatenate (np.stack
    and np.broadcast_arrays, where the shapes agree, cost microseconds of Python)."""
    shape = arrays[0].shape
    if any(a.shape != shape for a in arrays):
        arrays = np.broadcast_arrays(*arrays)
    new_axis = (Ellipsis, None) + (slice(None),) * (-1 - axis)
    return np.concatenate([a[new_axis] for a in arrays], axis)


def point_error(f: np.ndarray, f_star: np.ndarray) -> np.ndarray:
    """Stacked point error e = f - f* (..., 2N), interleaved like ``interaction_matrix`` rows."""
    d = np.asarray(f, dtype=float) - f_star
    return d.reshape(d.shape[:-2] + (-1,))


def interaction(goal: Goal, f: np.ndarray, z: np.ndarray, choice: str) -> np.ndarray:
    """L (..., 2N, 6) at the current features (``current``), at the goal (``goal``) or their
    mean (``mean``), as ViSP's vpServo CURRENT / DESIRED / MEAN."""
    if choice == "current":
        return interaction_matrix(f, z, goal.focal_px)
    L_goal = goal.interaction
    if choice == "goal":
        return np.broadcast_to(L_goal, np.broadcast_shapes(f.shape[:-2], L_goal.shape[:-2]) + L_goal.shape[-2:])
    if choice == "mean":
        return 0.5 * (interaction_matrix(f, z, goal.focal_px) + L_goal)
    raise ValueError(f"interaction must be one of {INTERACTIONS}, got {choice!r}")


def check_gains(gains: np.ndarray) -> np.ndarray:
    g = np.asarray(gains, dtype=float)
    if g.shape[-1:] != (6,):
        raise ValueError(f"gains must have shape (..., 6) ({', '.join(DOFS)}), got {g.shape}")
    if not np.all(np.isfinite(g)) or np.any(g < 0):
        raise ValueError(f"gains must be finite and non-negative, got {g}")
    return g


# LawStatus codes as int8 scalars, for np.where (IntEnum members as its operands are several times slower)
_CODE_OK, _CODE_SINGULAR_JACOBIAN, _CODE_HOMOGRAPHY_FAILED, _CODE_NO_VALID_DECOMPOSITION = (
    np.int8(s) for s in (LawStatus.OK, LawStatus.SINGULAR_JACOBIAN, LawStatus.HOMOGRAPHY_FAILED,
                         LawStatus.NO_VALID_DECOMPOSITION)
)


def _status(ok: np.ndarray, failure: LawStatus) -> np.ndarray:
    return np.where(ok, _CODE_OK, np.int8(failure))


@dataclass(frozen=True)
class Law:
    """What every law has: its goal, gains (6,) or per episode (B, 6), interaction choice."""

    goal: Goal
    gains: np.ndarray
    interaction: str = "current"
    name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", check_gains(self.gains))
        if self.interaction not in INTERACTIONS:
            raise ValueError(f"interaction must be one of {INTERACTIONS}, got {self.interaction!r}")

    def take(self, index: np.ndarray) -> "Law":
        """The law for the episodes ``index`` of its batch, where gains are per episode."""
        if self.gains.ndim == 1:
            return self
        return dataclasses.replace(self, gains=self.gains[index])

    def initial_state(self, batch_shape: tuple[int, ...]) -> Any:
        return None

    def selection_state(self, state: Any) -> "homography.HomographyState | None":
        """The homography solution state within ``state`` (the chosen normal, for
        ``homography.normal_flips``); None for a law that decomposes no homography."""
        return None


@dataclass(frozen=True)
class IBVS(Law):
    """Classic IBVS (paper eqs. 1-3): ``(v, w) = -Gamma L^+ (f - f*)``, L stacked over all points."""

    name: ClassVar[str] = "ibvs"

    def __call__(self, f: np.ndarray, z: np.ndarray, state: None = None) -> LawOutput:
        L = interaction(self.goal, f, z, self.interaction)
        e = point_error(f, self.goal.features)
        x, ok = lstsq(L, e)
        return LawOutput(-self.gains * x, _status(ok, LawStatus.SINGULAR_JACOBIAN), None,
                         infinity_norm(e / self.goal.focal_px))


LAWS: dict[str, type] = {IBVS.name: IBVS}


def make_law(method: str, goal: Goal, gains: np.ndarray, interaction: str = "current",
             decomposition: str = "continuity", **options):
    """The control law of ``method`` (one of ``LAWS``) for ``goal`` with diagonal ``gains`` (..., 6).
    ``decomposition`` (one of ``DECOMPOSITIONS``) is checked for every method and used by the laws
    that decompose a homography (``HomographyLaw``); ``options``: fields of that law (e.g.
    ``Switched``'s thresholds), its defaults otherwise."""
    try:
        cls = LAWS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; allowed: {', '.join(LAWS)}") from None
    if decomposition not in DECOMPOSITIONS:
        raise ValueError(f"decomposition must be one of {DECOMPOSITIONS}, got {decomposition!r}")
    extra = {"decomposition": decomposition} if issubclass(cls, HomographyLaw) else {}
    return cls(goal=goal, gains=gains, interaction=interaction, **extra, **options)


def polygon_sigma(f: np.ndarray) -> np.ndarray:
    """sigma (...) [px]: square root of the area of the feature polygon f (..., N, 2), points in order."""
    u, v = f[..., 0], f[..., 1]
    u_next = np.concatenate([u[..., 1:], u[..., :1]], -1)  # np.roll(u, -1, axis=-1), at a fraction of its cost
    v_next = np.concatenate([v[..., 1:], v[..., :1]], -1)
    twice_area = np.add.reduce(u * v_next - u_next * v, axis=-1)  # np.sum's value, without its wrapper
    return np.sqrt(np.abs(twice_area) / 2.0)


SEGMENT_TIE = 1e-9
"""Segments within this relative length of the longest tie (docs/spec.md "Controllers")."""


def longest_segment(f_star: np.ndarray) -> tuple[int, int]:
    """Indices (i, j), i < j, of the longest segment between points of f_star (N, 2); ties (within
    ``SEGMENT_TIE``, so that round-off cannot break them) go to the lowest indices (docs/spec.md).

    Without comparing all N^2 pairs: the farthest point from any point is a vertex of the convex
    hull, so only points whose farthest hull vertex is (nearly) as far as the longest segment can
    end one; typically a handful. O(N log N + N h) for h hull vertices, once per goal (h = N only
    when every point is on the hull, e.g. on a circle: 1.7 s at 10,000 points).
    """
    f = np.asarray(f_star, dtype=float)
    if f.ndim != 2 or f.shape[-1] != 2:
        raise ValueError(f"the segment is chosen on one goal, shape (N, 2); got {f.shape}")
    if f.shape[0] < 2:
        raise ValueError(f"a segment needs at least 2 points, got {f.shape[0]}")
    hull = f[_hull_vertices(f)]
    farthest = np.empty(len(f))  # squared distance of each point to its farthest hull vertex
    block = max(1, _BLOCK_PAIRS // len(hull))
    for start in range(0, len(f), block):
        dx = f[start:start + block, 0, None] - hull[:, 0]
        dy = f[start:start + block, 1, None] - hull[:, 1]
        farthest[start:start + block] = (dx * dx + dy * dy).max(axis=1)
    floor = np.sqrt(farthest.max()) * (1.0 - SEGMENT_TIE)
    ends = np.flatnonzero(np.sqrt(farthest) >= floor * (1.0 - 1e-12))  # slack: rounding of the two sides
    for k, i in enumerate(ends[:-1]):
        d = f[ends[k + 1:]] - f[i]
        hit = np.flatnonzero(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) >= floor)
        if hit.size:
            return int(i), int(ends[k + 1 + hit[0]])
    raise AssertionError("unreachable: the longest segment's ends are among the candidates")


_BLOCK_PAIRS = 1 << 20  # (point, hull vertex) pairs per block of the search: its memory stays bounded


def _hull_vertices(f: np.ndarray) -> np.ndarray:
    """Indices of the convex hull's vertices of points f (N, 2) (Andrew's monotone chain; collinear
    and repeated points left out; one index for coincident points)."""
    order = np.lexsort((f[:, 1], f[:, 0]))
    pts = f[order].tolist()

    def chain(indices):
        out = []
        for k in indices:
            while len(out) >= 2:
                (ax, ay), (bx, by), (cx, cy) = pts[out[-2]], pts[out[-1]], pts[k]
                if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > 0.0:
                    break
                out.pop()
            out.append(k)
        return out

    lower, upper = chain(range(len(pts))), chain(reversed(range(len(pts))))
    return order[np.unique(lower + upper)]


def segment_angle(f: np.ndarray, i: int, j: int) -> np.ndarray:
    """Angle (...) [rad] between the u axis and the directed segment from point i to point j."""
    d = f[..., j, :] - f[..., i, :]
    return np.arctan2(d[..., 1], d[..., 0])


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


PCSH_XY = [0, 1, 3, 4]  # Tx, Ty, wx, wy
PCSH_Z = [2, 5]  # Tz, wz
_XY, _Z = np.array(PCSH_XY), np.array(PCSH_Z)  # as index arrays (a list is converted at every indexing)


@dataclass(frozen=True)
class PCSH(Law):
    """Corke & Hutchinson's partitioned IBVS (paper eqs. 10-13).

    ``Tz = g_Tz ln(sigma*/sigma)`` (eq. 12) and ``wz = g_wz wrap(theta - theta*)`` (eq. 13 in this
    frame), then ``r_xy = -Gamma_xy L_xy^+ e - L_xy^+ L_z r_z`` (eq. 11) for (Tx, Ty, wx, wy).
    """

    name: ClassVar[str] = "pcsh"

    def __call__(self, f: np.ndarray, z: np.ndarray, state: None = None) -> LawOutput:
        f = np.asarray(f, dtype=float)
        f_star = self.goal.features
        i, j = self.goal.segment
        sigma = polygon_sigma(f)
        sigma_ok = sigma > 0
        log_ratio = np.log(self.goal.sigma / np.where(sigma_ok, sigma, 1.0))
        angle = wrap_angle(segment_angle(f, i, j) - self.goal.segment_angle)
        tz = self.gains[..., 2] * log_ratio
        wz = self.gains[..., 5] * angle
        L = interaction(self.goal, f, z, self.interaction)
        L_xy, L_z = L[..., _XY], L[..., _Z]
        r_z = _stack([tz, wz], -1)
        e = point_error(f, f_star)
        coupling = np.sum(L_z * r_z[..., None, :], axis=-1)
        x, ok_e = lstsq(L_xy, _stack([e, coupling], -2))
        r_xy = -self.gains[..., _XY] * x[..., 0, :] - x[..., 1, :]
        ok = ok_e & sigma_ok
        twist = np.zeros(backends.broadcast_shapes(r_xy.shape[:-1], r_z.shape[:-1]) + (6,))
        twist[..., _XY] = r_xy
        twist[..., _Z] = r_z
        error_norm = infinity_norm(e / self.goal.focal_px, _stack([log_ratio, angle], -1))
        return LawOutput(np.where(ok[..., None], twist, 0.0), _status(ok, LawStatus.SINGULAR_JACOBIAN), None,
                         error_norm)


LAWS[PCSH.name] = PCSH


@dataclass(frozen=True)
class PlaneMotion:
    """The selected homography solution of one step (paper eq. 5, frames of vs_core.homography).

    R (..., 3, 3) goal -> current frame; t_over_d (..., 3) the goal camera centre in the current
    frame over d*; n (..., 3) the plane's unit normal in the goal frame; rho (..., N) z / z* of every
    point; status (...) LawStatus; state the HomographyState for the next step.
    """

    R: np.ndarray
    t_over_d: np.ndarray
    n: np.ndarray
    rho: np.ndarray
    status: np.ndarray
    state: homography.HomographyState


def plane_motion(goal: Goal, f: np.ndarray, state: homography.HomographyState,
                 decomposition: str = "continuity") -> PlaneMotion:
    """Homography from current to goal features by normalised DLT, its decomposition, and the
    solution chosen by visibility and the rule ``decomposition`` (by default continuity with
    ``state``; docs/spec.md "Solution selection")."""
    # one pass: estimate, normalised goal points, decomposition, selection, rho = depth_ratio
    _, ok_h, rho, (R, t_over_d, n, ok_d, new_state) = homography.homography_step(f, goal.features, state, goal.focal_px,
                                                                                 decomposition)
    ok_d &= ok_h & (rho > 0).all(axis=-1)
    status = np.where(ok_h, np.where(ok_d, _CODE_OK, _CODE_NO_VALID_DECOMPOSITION), _CODE_HOMOGRAPHY_FAILED)
    return PlaneMotion(R, t_over_d, n, np.where(ok_d[..., None], rho, 1.0), status, new_state)


@dataclass(frozen=True)
class HomographyLaw(Law):
    """A law that carries the previous homography solution from step to step; ``decomposition`` (one of
    ``DECOMPOSITIONS``) is the rule that picks the solution."""

    decomposition: str = "continuity"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.decomposition not in DECOMPOSITIONS:
            raise ValueError(f"decomposition must be one of {DECOMPOSITIONS}, got {self.decomposition!r}")

    def initial_state(self, batch_shape: tuple[int, ...]) -> homography.HomographyState:
        return homography.HomographyState.initial(batch_shape)

    def selection_state(self, state: homography.HomographyState) -> homography.HomographyState:
        return state


@dataclass(frozen=True)
class VS25D(HomographyLaw):
    """2.5D visual servoing (Malis, Chaumette, Boudet; paper eqs. 5-7).

    Features of one reference point: e_v = (x - x*, y - y*, log rho) in normalised coordinates,
    rho = z / z* from the homography, and theta*u of the camera's rotation from its goal. The
    rotation is servoed on its own, ``w = -Gamma_w theta u``; the translation cancels the image
    motion of that rotation, ``v = L_v^-1 (-Gamma_v e_v - L_vw w)``, with L_v at the depth
    estimate z_ref of the reference point (the paper's d* rho).
    """

    reference_point: int = 0
    name: ClassVar[str] = "2.5d"

    def __call__(self, f: np.ndarray, z: np.ndarray, state: homography.HomographyState) -> LawOutput:
        f = np.asarray(f, dtype=float)
        motion = plane_motion(self.goal, f, state, self.decomposition)
        r = self.reference_point
        lam = self.goal.focal_px
        theta_u = so3_log(np.swapaxes(motion.R, -1, -2))
        w = -self.gains[..., 3:] * theta_u

        def blocks(x, y, inv_z):
            # d/dt (x, y, log z) = L_v v + L_vw w for a point at normalised (x, y), depth 1/inv_z.
            Lvw = np.stack([
                np.stack([x * y, -(1 + x**2), y], -1),
                np.stack([1 + y**2, -x * y, -x], -1),
                np.stack([-y, x, np.zeros_like(x)], -1),
            ], -2)
            return inv_z, x * inv_z, y * inv_z, Lvw

        x, y = f[..., r, 0] / lam, f[..., r, 1] / lam
        cur = blocks(x, y, 1.0 / z[..., r])
        if self.interaction == "current":
            a, b, c, Lvw = cur
        else:
            goal = blocks(self.goal.features[..., r, 0] / lam, self.goal.features[..., r, 1] / lam,
                          1.0 / self.goal.depths[..., r])
            a, b, c, Lvw = goal if self.interaction == "goal" else [0.5 * (p + q) for p, q in zip(cur, goal)]
        # L_v = [[-a, 0, b], [0, -a, c], [0, 0, -a]], inverted in closed form.
        e_v = np.stack([x - self.goal.features[..., r, 0] / lam, y - self.goal.features[..., r, 1] / lam,
                        np.log(motion.rho[..., r])], -1)
        rhs = -self.gains[..., :3] * e_v - np.sum(Lvw * w[..., None, :], axis=-1)
        v = np.stack([-rhs[..., 0] / a - b * rhs[..., 2] / a**2, -rhs[..., 1] / a - c * rhs[..., 2] / a**2,
                      -rhs[..., 2] / a], -1)
        return _partitioned_output(v, w, motion.status, motion.state, infinity_norm(e_v, theta_u))


@dataclass(frozen=True)
class KD(HomographyLaw):
    """Deguchi's partitioned law (paper eqs. 8-9).

    Translation from the decomposition, ``v = Gamma_v d_hat t/d*`` with d_hat the mean of the
    depth estimates; rotation by IBVS on the rotational columns after removing the image motion
    of that translation, ``w = -Gamma_w L_w^+ e - L_w^+ L_v v``.
    """

    name: ClassVar[str] = "kd"

    def __call__(self, f: np.ndarray, z: np.ndarray, state: homography.HomographyState) -> LawOutput:
        f = np.asarray(f, dtype=float)
        motion = plane_motion(self.goal, f, state, self.decomposition)
        d_hat = np.add.reduce(z, axis=-1) / z.shape[-1]  # np.mean's value, without its wrapper
        v = self.gains[..., :3] * d_hat[..., None] * motion.t_over_d
        L = interaction(self.goal, f, z, self.interaction)
        L_v, L_w = L[..., :3], L[..., 3:]
        e = point_error(f, self.goal.features)
        x, ok = lstsq(L_w, _stack([e, np.sum(L_v * v[..., None, :], axis=-1)], -2))
        w = -self.gains[..., 3:] * x[..., 0, :] - x[..., 1, :]
        status = np.where((motion.status == _CODE_OK) & ~ok, _CODE_SINGULAR_JACOBIAN, motion.status)
        return _partitioned_output(v, w, status, motion.state, infinity_norm(motion.t_over_d, e / self.goal.focal_px))


def _partitioned_output(v: np.ndarray, w: np.ndarray, status: np.ndarray, state, error_norm: np.ndarray) -> LawOutput:
    twist = np.concatenate([v, w] if v.shape == w.shape else np.broadcast_arrays(v, w), axis=-1)
    ok = (status == _CODE_OK) & np.isfinite(twist).all(axis=-1)
    status = np.where((status == _CODE_OK) & ~ok, _CODE_SINGULAR_JACOBIAN, status).astype(np.int8, copy=False)
    return LawOutput(np.where(ok[..., None], twist, 0.0), status, state, error_norm)


LAWS[VS25D.name] = VS25D
LAWS[KD.name] = KD


# --- beyond the paper: position-based servoing and the switched controller ------------------------

PBVS_FRAMES = ("camera", "target")
"""Where PBVS's translation error lives: the camera's path to its goal or the target centre's."""
POSE_SOURCES = ("homography", "pnp")
"""Where PBVS's pose comes from: the homography decomposition or OpenCV's PnP on the known target."""


@dataclass(frozen=True)
class Pose:
    """The goal camera's pose in the current camera frame, X = R X* + t, for one step.

    R (..., 3, 3) goal -> current frame; t (..., 3) [m] the goal camera's centre in the current
    frame; status (...) LawStatus; state the HomographyState for the next step.
    """

    R: np.ndarray
    t: np.ndarray
    status: np.ndarray
    state: homography.HomographyState


def goal_pose(goal: Goal, f: np.ndarray, state: homography.HomographyState, source: str = "homography",
              decomposition: str = "continuity") -> Pose:
    """The pose (``Pose``) of the goal camera seen from the camera that measures f (..., N, 2) [px].

    ``homography``: R and t/d* of ``plane_motion`` (solution rule ``decomposition``), t = (t/d*) n^T X*_o (n^T X*_o = d* for the
    target's centre on the plane). ``pnp``: OpenCV's IPPE solution of the perspective-n-point
    problem for the goal points ``Goal.points`` (a plane), one episode at a time (OpenCV's iterative
    solver where IPPE gives no finite pose); its failure (no solution, or a point behind the
    camera) is NO_VALID_DECOMPOSITION. ``state`` is carried
    through unchanged by ``pnp``.
    """
    if source == "homography":
        motion = plane_motion(goal, f, state, decomposition)
        d = np.sum(motion.n * goal.centre, axis=-1)
        return Pose(motion.R, motion.t_over_d * d[..., None], motion.status, motion.state)
    if source == "pnp":
        R, t, ok = _pnp(goal, np.asarray(f, dtype=float))
        status = np.where(ok, _CODE_OK, _CODE_NO_VALID_DECOMPOSITION).astype(np.int8)
        return Pose(R, t, status, state)
    raise ValueError(f"pose source must be one of {POSE_SOURCES}, got {source!r}")


def _pnp(goal: Goal, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """cv2.solvePnP per episode: R (..., 3, 3), t (..., 3) [m], ok (...). The IPPE solver, for a square
    target (``Goal.square``) its square-marker form SOLVEPNP_IPPE_SQUARE (the same poses to 1e-7, half the
    time), on the episodes without a finite pose then the iterative solver; checks after the loop, batched."""
    import cv2

    batch = f.shape[:-2]
    n_points = f.shape[-2]
    image = np.ascontiguousarray(f.reshape(-1, n_points, 2))
    model = np.ascontiguousarray(np.broadcast_to(goal.points, batch + (n_points, 3)).reshape(-1, n_points, 3))
    camera = np.array([[goal.focal_px, 0.0, 0.0], [0.0, goal.focal_px, 0.0], [0.0, 0.0, 1.0]])
    n = image.shape[0]
    square = goal.square
    rvecs, tvecs = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    found = np.zeros(n, dtype=bool)
    flags, first = ((cv2.SOLVEPNP_IPPE_SQUARE, square[0]) if square is not None else (cv2.SOLVEPNP_IPPE, None))
    for b in range(n):
        try:
            found[b], rvec, tvec = cv2.solvePnP(model[b] if first is None else first, image[b], camera, None,
                                                flags=flags)
        except cv2.error:  # e.g. goal points that are not on one plane
            continue
        rvecs[b], tvecs[b] = rvec[:, 0], tvec[:, 0]
    R = so3_exp(np.where(np.isfinite(rvecs), rvecs, 0.0))
    if square is not None:  # the marker's pose -> the goal camera's: X = R_m (R_g X* + t_g) + t_m
        R, tvecs = R @ square[1], R @ square[2] + tvecs
    found &= np.isfinite(rvecs).all(-1) & np.isfinite(tvecs).all(-1)
    for b in np.flatnonzero(~found):  # IPPE is NaN on an exactly frontal view: OpenCV's iterative solver
        try:
            ok_b, rvec, tvec = cv2.solvePnP(model[b], image[b], camera, None, flags=cv2.SOLVEPNP_ITERATIVE)
        except cv2.error:
            continue
        if ok_b and np.isfinite(rvec).all() and np.isfinite(tvec).all():
            R[b], tvecs[b], found[b] = so3_exp(rvec[:, 0]), tvec[:, 0], True
    ok = found & np.isfinite(tvecs).all(-1) & np.isfinite(R).all((-2, -1))
    depth = np.einsum("bj,bnj->bn", R[:, 2], model) + tvecs[:, 2:3]
    ok &= (depth > 0).all(-1)
    R = np.where(ok[:, None, None], R, np.eye(3))
    t = np.where(ok[:, None], tvecs, 0.0)
    return R.reshape(batch + (3, 3)), t.reshape(batch + (3,)), ok.reshape(batch)


def pose_error(goal: Goal, pose: Pose) -> np.ndarray:
    """PBVS's error norm (...), dimensionless: sqrt(|t|^2 / |X*_o|^2 + theta^2), the translation over
    the goal's distance to the target centre and the rotation angle theta [rad] (docs/spec.md "PBVS")."""
    theta_u = so3_log(np.swapaxes(pose.R, -1, -2))
    return np.sqrt(np.sum(pose.t * pose.t, -1) / np.sum(goal.centre * goal.centre, -1)
                   + np.sum(theta_u * theta_u, -1))


def image_error(goal: Goal, f: np.ndarray) -> np.ndarray:
    """IBVS's error norm (...) [px]: the root mean square point error sqrt(|f - f*|^2 / N)."""
    e = point_error(f, goal.features)
    return np.sqrt(np.sum(e * e, -1) / goal.n_points)


@dataclass(frozen=True)
class PBVS(HomographyLaw):
    """Position-based servoing (docs/spec.md "PBVS"), the classic translation + theta*u law.

    ``w = -Gamma_w theta u``, theta u of the camera's rotation from its goal (as in 2.5D). Frame
    ``camera``: ``v = Gamma_v t``, t the goal camera's centre in the current frame, so the camera's
    centre goes straight to its goal. Frame ``target``: ``v = Gamma_v (X_o - X*_o) + X_o x w``,
    X_o = R X*_o + t the target's centre in the current frame, so that centre goes straight to its
    goal position in the camera frame and its image on a straight line. The pose comes from
    ``pose_source`` (``goal_pose``); the depth estimates z and the interaction choice are not used.
    """

    frame: ClassVar[str] = "camera"
    pose_source: ClassVar[str] = "homography"
    name: ClassVar[str] = "pbvs"

    def selection_state(self, state: homography.HomographyState) -> "homography.HomographyState | None":
        return state if self.pose_source == "homography" else None

    def __call__(self, f: np.ndarray, z: np.ndarray, state: homography.HomographyState) -> LawOutput:
        pose = goal_pose(self.goal, f, state, self.pose_source, self.decomposition)
        (v, w), error_norm = self.velocity(pose, with_error_norm=True)
        return _partitioned_output(v, w, pose.status, pose.state, error_norm)

    def velocity(self, pose: Pose, with_error_norm: bool = False):
        """(v (..., 3), w (..., 3)) [per iteration] of this law for ``pose``; with_error_norm: and the
        infinity norm (...) of its error (the translation error [m] and theta u [rad]; docs/spec.md
        "Adaptive gain"), as ((v, w), norm)."""
        theta_u = so3_log(np.swapaxes(pose.R, -1, -2))
        w = -self.gains[..., 3:] * theta_u
        if self.frame == "camera":
            e_t, v = pose.t, self.gains[..., :3] * pose.t
        else:
            centre = np.einsum("...ij,...j->...i", pose.R, self.goal.centre) + pose.t
            e_t = centre - self.goal.centre
            v = self.gains[..., :3] * e_t + np.cross(centre, w)
        return ((v, w), infinity_norm(e_t, theta_u)) if with_error_norm else (v, w)


@dataclass(frozen=True)
class PBVSTarget(PBVS):
    """PBVS in the target frame: the straight image path of the target's centre."""

    frame: ClassVar[str] = "target"
    name: ClassVar[str] = "pbvs-target"


@dataclass(frozen=True)
class PBVSPnP(PBVS):
    """PBVS (camera frame) with the pose from OpenCV's PnP."""

    pose_source: ClassVar[str] = "pnp"
    name: ClassVar[str] = "pbvs-pnp"


@dataclass(frozen=True)
class PBVSTargetPnP(PBVS):
    """PBVS in the target frame with the pose from OpenCV's PnP."""

    frame: ClassVar[str] = "target"
    pose_source: ClassVar[str] = "pnp"
    name: ClassVar[str] = "pbvs-target-pnp"


PBVS_VARIANTS = {(cls.frame, cls.pose_source): cls.name for cls in (PBVS, PBVSTarget, PBVSPnP, PBVSTargetPnP)}
"""(frame, pose source) -> method name of every PBVS variant."""
for _cls in (PBVS, PBVSTarget, PBVSPnP, PBVSTargetPnP):
    LAWS[_cls.name] = _cls


SWITCH_STARTS = ("ibvs", "pbvs")
_MODE_IBVS, _MODE_PBVS = np.int8(0), np.int8(1)


@dataclass(frozen=True)
class SwitchedState:
    """The switched law's memory, batched over (...): pose the HomographyState of its pose; mode (...)
    int8, 0 IBVS, 1 PBVS (the law of the last step); level (...) the inactive law's error norm when it
    last became inactive (NaN until the first valid pose)."""

    pose: homography.HomographyState
    mode: np.ndarray
    level: np.ndarray


@dataclass(frozen=True)
class Switched(HomographyLaw):
    """Gans and Hutchinson's switched IBVS / PBVS (docs/spec.md "The switched controller").

    Each step runs the law of ``mode`` and first decides whether to switch: running IBVS, it
    switches to PBVS (camera frame, homography pose) when PBVS's error norm (``pose_error``) rises
    above ``max(pose_floor, ratio * level)``; running PBVS, back to IBVS when IBVS's
    (``image_error`` [px]) rises above ``max(image_floor_px, ratio * level)``, or when the pose
    error falls below ``pose_floor / ratio`` (near the goal, where IBVS is the more precise);
    level is the inactive law's error when it last became inactive. ``start``: the law of the
    first step. Only a valid pose switches.
    """

    start: str = "ibvs"
    ratio: float = 1.25
    image_floor_px: float = 5.0
    pose_floor: float = 1.0
    name: ClassVar[str] = "switched"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.start not in SWITCH_STARTS:
            raise ValueError(f"switched start must be one of {SWITCH_STARTS}, got {self.start!r}")
        for field, value, low in (("ratio", self.ratio, 1.0), ("image_floor_px", self.image_floor_px, 0.0),
                                  ("pose_floor", self.pose_floor, 0.0)):
            if not (math.isfinite(value) and value >= low):
                raise ValueError(f"switched {field} must be finite and >= {low:g}, got {value!r}")

    def initial_state(self, batch_shape: tuple[int, ...]) -> SwitchedState:
        mode = _MODE_IBVS if self.start == "ibvs" else _MODE_PBVS
        return SwitchedState(homography.HomographyState.initial(batch_shape), np.full(batch_shape, mode, np.int8),
                             np.full(batch_shape, np.nan))

    def selection_state(self, state: SwitchedState) -> homography.HomographyState:
        return state.pose

    def __call__(self, f: np.ndarray, z: np.ndarray, state: SwitchedState) -> LawOutput:
        f = np.asarray(f, dtype=float)
        pose = goal_pose(self.goal, f, state.pose, "homography", self.decomposition)
        pose_ok = pose.status == _CODE_OK
        e_image, e_pose = image_error(self.goal, f), pose_error(self.goal, pose)
        in_ibvs = state.mode == _MODE_IBVS
        inactive = np.where(in_ibvs, e_pose, e_image)
        level = np.where(np.isnan(state.level) & pose_ok, inactive, state.level)
        floor = np.where(in_ibvs, self.pose_floor, self.image_floor_px)
        grown = inactive > np.maximum(floor, self.ratio * level)  # False while level is NaN
        near_goal = ~in_ibvs & (e_pose < self.pose_floor / self.ratio)
        switch = pose_ok & (grown | near_goal)
        mode = np.where(switch, _MODE_PBVS - state.mode, state.mode).astype(np.int8)
        level = np.where(switch, np.where(in_ibvs, e_image, e_pose), level)

        ibvs = IBVS(self.goal, self.gains, self.interaction)(f, z)
        (v, w), pbvs_norm = PBVS(self.goal, self.gains).velocity(pose, with_error_norm=True)
        pbvs = _partitioned_output(v, w, pose.status, None, pbvs_norm)
        use_pbvs = mode == _MODE_PBVS
        twist = np.where(use_pbvs[..., None], pbvs.twist, ibvs.twist)
        status = np.where(use_pbvs, pbvs.status, ibvs.status).astype(np.int8)
        return LawOutput(twist, status, SwitchedState(pose.state, mode, level),
                         np.where(use_pbvs, pbvs.error_norm, ibvs.error_norm))


LAWS[Switched.name] = Switched

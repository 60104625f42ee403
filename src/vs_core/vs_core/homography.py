"""Planar homography between the current and the goal image: estimation, decomposition, selection.

Pure numpy, batched over leading axes, no ROS. Used by the 2.5D (paper section 2.2) and KD
(section 2.3) control laws.

Conventions (shared by the whole project)
-----------------------------------------
- Pixel coordinates (u, v) are relative to the principal point, u right, v down, in px.
  Camera frame: x right, y down, z forward (ROS optical frame). Square pixels, focal length
  ``focal_px`` (lambda) in px. Normalised coordinates m = (u / focal_px, v / focal_px, 1).
- A 3-D point X* in the goal camera frame and X in the current camera frame satisfy
  X = R X* + t: R (3, 3) rotates goal-frame coordinates into the current frame, t (m) is the
  goal camera's centre expressed in the current frame.
- The target plane is n^T X* = d* in the goal frame: n is its unit normal pointing away from the
  goal camera ((0, 0, 1) for a fronto-parallel goal), d* > 0 (m) the goal camera's distance to it.
- Then z m = z* H m*, with z, z* the depths of the point in the two cameras, and

      H = R + (t / d*) n^T.

  This is the paper's eq. 5, H = R (I - t_p n^T / d), in this frame convention: t_p = -R^T t.
  H is defined up to scale; at its physical scale its middle singular value is 1, and then
  (H m*)_z = z / z* > 0 for every point in front of both cameras.

Batching: every function accepts leading batch axes and processes each batch element on its own
(no reduction across the batch) with elementwise arithmetic (+ - * / sqrt, comparisons), so an
element's result is bit-identical whether it is computed alone or inside a batch. Internally
arrays are laid out component-first, batch-last ((3, 3, B) for a stack of matrices) so that
every operation runs on contiguous length-B vectors.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "DEFAULT_FOCAL_PX",
    "Decomposition",
    "HomographyState",
    "decompose_homography",
    "depth_ratio",
    "estimate_homography",
    "normalised_points",
    "select_solution",
]

DEFAULT_FOCAL_PX = 780.0
DEFAULT_DEGENERACY_TOL = 1e-9
DEFAULT_ROTATION_TOL = 1e-10

_JACOBI_SWEEPS = 4
_RANK2_TOL = 1e-12  # sigma_2^2 / sigma_1^2 at or below this: H is taken as of rank <= 1
_TINY = np.finfo(np.float64).tiny
_SQRT2 = np.sqrt(2.0)
_EYE = np.eye(3)
_E3 = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------------
# validation and layout


def _as_array(name, x, tail, min_points=None):
    a = np.asarray(x, dtype=np.float64)
    core = len(tail)
    ok = a.ndim >= core and all(w is None or a.shape[a.ndim - core + i] == w for i, w in enumerate(tail))
    if ok and min_points is not None:
        ok = a.shape[-2] >= min_points
    if not ok:
        want = ", ".join("N" if w is None else str(w) for w in tail)
        extra = f" with N >= {min_points}" if min_points is not None else ""
        raise ValueError(f"{name} must have shape (..., {want}){extra}, got {a.shape}")
    return a


def _broadcast_batch(named):
    """Broadcast batch shape of arrays given as (name, array, number of core axes)."""
    try:
        return np.broadcast_shapes(*(a.shape[: a.ndim - c] for _, a, c in named))
    except ValueError:
        desc = ", ".join(f"{n} {a.shape}" for n, a, _ in named)
        raise ValueError(f"batch axes do not broadcast: {desc}") from None


def _check_focal(focal_px):
    f = np.asarray(focal_px, dtype=np.float64)
    if f.ndim != 0 or not np.isfinite(f) or f <= 0.0:
        raise ValueError(f"focal_px must be a finite positive scalar in px, got {focal_px!r}")
    return float(f)


def _where(mask, a, b):
    """np.where(mask, a, b), returning an operand unchanged when the mask is uniform (same result)."""
    shape = np.broadcast_shapes(mask.shape, np.shape(a), np.shape(b))
    if np.shape(a) == shape and mask.all():
        return a
    if np.shape(b) == shape and not mask.any():
        return b
    return np.where(mask, a, b)


def _to_cols(a, batch, n_core):
    """(batch..., *core) -> (*core, B), contiguous, after broadcasting to ``batch``."""
    core = a.shape[a.ndim - n_core :]
    flat = np.broadcast_to(a, batch + core).reshape((-1,) + core)
    return np.ascontiguousarray(np.moveaxis(flat, 0, -1))


def _from_cols(x, batch):
    """(*core, B) -> (batch..., *core)."""
    return np.ascontiguousarray(np.moveaxis(x, -1, 0)).reshape(batch + x.shape[:-1])


# ---------------------------------------------------------------------------------------------
# small linear algebra on (..., 3, B) vectors and (..., 3, 3, B) matrices; fixed rounding order


def _dot(a, b):
    return a[..., 0, :] * b[..., 0, :] + a[..., 1, :] * b[..., 1, :] + a[..., 2, :] * b[..., 2, :]


def _cross(a, b):
    return np.stack(
        [
            a[..., 1, :] * b[..., 2, :] - a[..., 2, :] * b[..., 1, :],
            a[..., 2, :] * b[..., 0, :] - a[..., 0, :] * b[..., 2, :],
            a[..., 0, :] * b[..., 1, :] - a[..., 1, :] * b[..., 0, :],
        ],
        axis=-2,
    )


def _matvec(m, x):
    return m[..., :, 0, :] * x[..., None, 0, :] + m[..., :, 1, :] * x[..., None, 1, :] + m[..., :, 2, :] * x[..., None, 2, :]


def _matmul(a, b):
    return (
        a[..., :, 0, None, :] * b[..., None, 0, :, :]
        + a[..., :, 1, None, :] * b[..., None, 1, :, :]
        + a[..., :, 2, None, :] * b[..., None, 2, :, :]
    )


def _outer(a, b):
    return a[..., :, None, :] * b[..., None, :, :]


def _unit(x):
    return x / np.sqrt(_dot(x, x))[..., None, :]


def _gram(h):
    """h^T h for (3, 3, B), exactly symmetric."""
    return h[0, :, None] * h[0, None, :] + h[1, :, None] * h[1, None, :] + h[2, :, None] * h[2, None, :]


def _sum0(x):
    """Sum over axis 0, sequentially (the same rounding for every batch size)."""
    acc = x[0]
    for i in range(1, x.shape[0]):
        acc = acc + x[i]
    return acc


def _jacobi(g, vectors, sweeps=None):
    """Eigen-decomposition of symmetric (3, 3, B) stacks by cyclic Jacobi rotations.

    A fixed number of sweeps (quadratic convergence: 3x3 stacks reach machine precision in 4),
    no data-dependent control flow, accurate for clustered eigenvalues (near-pure rotations).
    Returns unsorted eigenvalues [d0, d1, d2] (each (B,)) and, if ``vectors``, V (3, 3, B) whose
    column j is the unit eigenvector of d_j.
    """
    sweeps = _JACOBI_SWEEPS if sweeps is None else sweeps
    d = [g[0, 0].copy(), g[1, 1].copy(), g[2, 2].copy()]
    off = {(0, 1): g[0, 1].copy(), (0, 2): g[0, 2].copy(), (1, 2): g[1, 2].copy()}
    zero = np.zeros_like(d[0])
    v = [[zero + float(i == j) for j in range(3)] for i in range(3)] if vectors else None
    for _ in range(sweeps):
        for p, q, r in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
            apq = off[(p, q)]
            delta = d[q] - d[p]
            # tan of the rotation angle, the smaller root (Golub & Van Loan, symmetric Schur)
            twice = apq + apq
            tan = twice / (delta + np.copysign(np.sqrt(delta * delta + twice * twice), delta) + _TINY)
            c = 1.0 / np.sqrt(1.0 + tan * tan)
            s = tan * c
            d[p] = d[p] - tan * apq
            d[q] = d[q] + tan * apq
            off[(p, q)] = zero
            kp, kq = (min(p, r), max(p, r)), (min(q, r), max(q, r))
            apr, aqr = off[kp], off[kq]
            off[kp] = c * apr - s * aqr
            off[kq] = s * apr + c * aqr
            if vectors:
                for i in range(3):
                    vip, viq = v[i][p], v[i][q]
                    v[i][p] = c * vip - s * viq
                    v[i][q] = s * vip + c * viq
    if not vectors:
        return d
    return d, np.stack([np.stack(row) for row in v])


def _median3(a, b, c):
    return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))


def _sorted_eigh(g):
    """Ascending eigenvalues (3, B) and eigenvectors (3, 3, B) (columns) of symmetric (3, 3, B)."""
    d, v = _jacobi(g, vectors=True)
    size = d[0].shape[0]
    rank1 = (d[0] <= d[1]).astype(np.intp) + (d[2] < d[1])
    rank2 = (d[0] <= d[2]).astype(np.intp) + (d[1] <= d[2])
    base = np.arange(size)
    wf = np.concatenate(d)
    vf = v.reshape(3, 3 * size)
    w_out, v_out = [], []
    for k in range(3):
        idx = (rank1 == k) * size + (rank2 == k) * (2 * size) + base
        w_out.append(wf.take(idx, mode="clip"))  # clip: NaN ranks (never for finite input) stay in range
        v_out.append(vf.take(idx, axis=1, mode="clip"))
    return np.stack(w_out), np.stack(v_out, axis=1)


# ---------------------------------------------------------------------------------------------
# public helpers


def normalised_points(f, focal_px=DEFAULT_FOCAL_PX):
    """Pixel features to normalised homogeneous image coordinates.

    f: (..., N, 2) pixel coordinates (u, v) relative to the principal point, px.
    focal_px: focal length lambda, px.
    Returns m: (..., N, 3) = (u / focal_px, v / focal_px, 1), unitless, in the frame of the
    camera that took the image (x right, y down, z forward).
    """
    a = _as_array("f", f, (None, 2))
    focal = _check_focal(focal_px)
    return np.concatenate([a / focal, np.ones(a.shape[:-1] + (1,))], axis=-1)


def depth_ratio(H, m_star):
    """Depth ratio rho_i = z_i / z*_i of each point, from the homography (rho of eq. 6).

    H: (..., 3, 3) homography at its physical scale (middle singular value 1, sign such that
    points in front give positive values), as returned by ``estimate_homography``.
    m_star: (..., N, 3) normalised goal points (z component 1).
    Returns (..., N): (H m*_i)_z, which is z_i / z*_i because z m = z* H m*.
    """
    H = _as_array("H", H, (3, 3))
    m_star = _as_array("m_star", m_star, (None, 3))
    return H[..., None, 2, 0] * m_star[..., 0] + H[..., None, 2, 1] * m_star[..., 1] + H[..., None, 2, 2] * m_star[..., 2]


# ---------------------------------------------------------------------------------------------
# estimation


def _hartley(x):
    """Hartley normalisation of (N, 2, B) points: centroid to 0, mean distance to sqrt(2).
    Returns the normalised points, the centroid (2, B), the scale (B,) and a validity mask (B,)."""
    n = x.shape[0]
    centroid = _sum0(x) / n
    dx = x - centroid
    mean_dist = _sum0(np.sqrt(dx[:, 0] * dx[:, 0] + dx[:, 1] * dx[:, 1])) / n
    good = np.isfinite(mean_dist) & (mean_dist > 0.0)
    scale = _SQRT2 / _where(good, mean_dist, 1.0)
    return dx * scale, centroid, scale, good


def _det2(a, b, c):
    """det[(a, 1), (b, 1), (c, 1)] for (2, B) points."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _basis_map(p):
    """(4, 2, B) points -> M (3, 3, B) mapping e1, e2, e3, (1, 1, 1) to the four homogeneous
    points (up to scale), and the smallest |det| of the four point triples (B,)."""
    p0, p1, p2, p3 = p
    lam = [_det2(p3, p1, p2), _det2(p0, p3, p2), _det2(p0, p1, p3)]
    l3 = _det2(p0, p1, p2)
    m = np.stack(
        [
            np.stack([lam[0] * p0[0], lam[1] * p1[0], lam[2] * p2[0]]),
            np.stack([lam[0] * p0[1], lam[1] * p1[1], lam[2] * p2[1]]),
            np.stack(lam),
        ]
    )
    a = [np.abs(x) for x in lam + [l3]]
    return m, np.minimum(np.minimum(a[0], a[1]), np.minimum(a[2], a[3]))


def _four_point(p, q):
    """Homography through 4 correspondences q (goal) -> p (current), (4, 2, B) each: the null
    vector of the 8 x 9 DLT system in closed form, H ~ M_p adj(M_q). Returns H (3, 3, B) up to
    scale and the conditioning measure (B,)."""
    mp, cond_p = _basis_map(p)
    mq, cond_q = _basis_map(q)
    c0, c1, c2 = mq[:, 0], mq[:, 1], mq[:, 2]
    adj = np.stack([_cross(c1, c2), _cross(c2, c0), _cross(c0, c1)])
    return _matmul(mp, adj), np.minimum(cond_p, cond_q)


def _isotropy(p):
    """4 det(C) / tr(C)^2 of the 2x2 scatter C of centred (N, 2, B) points: 1 for isotropic
    points, 0 when they are all collinear."""
    a = _sum0(p[:, 0] * p[:, 0])
    b = _sum0(p[:, 0] * p[:, 1])
    c = _sum0(p[:, 1] * p[:, 1])
    trace = a + c
    return 4.0 * (a * c - b * b) / (trace * trace)


def _dlt_svd(p, q):
    """Least-squares homography q (goal) -> p (current), (N, 2, B) each with N >= 5, from the SVD
    of the 2N x 9 DLT system. Returns H (3, 3, B) up to scale and a conditioning measure (B,):
    the smaller of sigma_8 / sigma_1 and the two images' ``_isotropy``."""
    x, y = p[:, 0], p[:, 1]
    xs, ys = q[:, 0], q[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    row_u = np.stack([xs, ys, one, zero, zero, zero, -x * xs, -x * ys, -x], axis=-1)
    row_v = np.stack([zero, zero, zero, xs, ys, one, -y * xs, -y * ys, -y], axis=-1)
    a = np.moveaxis(np.concatenate([row_u, row_v], axis=0), -2, 0)  # (B, 2N, 9)
    _, sv, vh = np.linalg.svd(a, full_matrices=False)
    h = np.ascontiguousarray(np.moveaxis(vh[:, -1, :].reshape(-1, 3, 3), 0, -1))
    return h, np.minimum(sv[:, 7] / sv[:, 0], np.minimum(_isotropy(p), _isotropy(q)))


def estimate_homography(f, f_star, focal_px=DEFAULT_FOCAL_PX, degeneracy_tol=DEFAULT_DEGENERACY_TOL):
    """Homography from point correspondences by the normalised DLT (linear least squares, sec. 2.2).

    f, f_star: (..., N, 2) current and goal pixel features (u, v), px, relative to the principal
        point, N >= 4 corresponding points; the batch axes broadcast.
    focal_px: focal length lambda, px.
    degeneracy_tol: conditioning threshold in Hartley-normalised coordinates. N == 4: the smallest
        |det| of the four point triples of either image (4 for a square, 0 when three points are
        collinear). N > 4: the smaller of sigma_8 / sigma_1 of the 2N x 9 DLT matrix (0 when its
        null space is not one-dimensional) and, for each image, 4 det / trace^2 of the points'
        2x2 scatter matrix (1 for isotropic points, 0 when all are collinear).

    Each image is Hartley-normalised (centroid to 0, mean distance sqrt 2). N == 4: the 8 x 9
    system is solved exactly in closed form (its null vector is the unique homography through the
    4 points, mapping a projective basis); N > 4: the last right singular vector of 2N x 9.

    Returns (H, ok):
      H: (..., 3, 3), m ~ H m* on normalised coordinates (goal -> current, eq. 5), scaled to
         middle singular value 1 and signed so that sum_i m_i^T H m*_i > 0 (points in front);
         the identity where not ok.
      ok: (...) bool, False for non-finite input, coincident or collinear points (any three of
         four collinear when N == 4), a rank-deficient system, or H of rank <= 1.
    """
    f = _as_array("f", f, (None, 2), min_points=4)
    f_star = _as_array("f_star", f_star, (None, 2), min_points=4)
    n_pts = f.shape[-2]
    if f_star.shape[-2] != n_pts:
        raise ValueError(f"f and f_star must have the same number of points, got {f.shape} and {f_star.shape}")
    focal = _check_focal(focal_px)
    batch = _broadcast_batch([("f", f, 2), ("f_star", f_star, 2)])
    fc = _to_cols(f, batch, 2)  # (N, 2, B)
    fsc = _to_cols(f_star, batch, 2)

    with np.errstate(all="ignore"):
        ok = np.isfinite(fc).all(axis=(0, 1)) & np.isfinite(fsc).all(axis=(0, 1))
        x = _where(ok, fc, 0.0) / focal
        xs = _where(ok, fsc, 0.0) / focal
        p, cp, sp, good_p = _hartley(x)
        q, cq, sq, good_q = _hartley(xs)
        hn, cond = _four_point(p, q) if n_pts == 4 else _dlt_svd(p, q)
        ok &= good_p & good_q & (cond > degeneracy_tol)

        # H = Tp^-1 Hn Tq, T = [[s, 0, -s cx], [0, s, -s cy], [0, 0, 1]]
        a0 = sq * hn[:, 0]
        a1 = sq * hn[:, 1]
        a2 = hn[:, 2] - cq[0] * a0 - cq[1] * a1
        a = np.stack([a0, a1, a2], axis=1)
        h = np.stack([a[0] / sp + cp[0] * a[2], a[1] / sp + cp[1] * a[2], a[2]])

        peak = np.abs(h).reshape(9, -1).max(axis=0)
        ok &= np.isfinite(peak) & (peak > 0.0)
        h = h / _where(ok, peak, 1.0)
        g0, g1, g2 = _jacobi(_gram(h), vectors=False)
        hi, mid = np.maximum(np.maximum(g0, g1), g2), _median3(g0, g1, g2)
        ok &= mid > _RANK2_TOL * hi
        h = h / np.sqrt(_where(ok, mid, 1.0))

        ones = np.ones((n_pts, 1) + x.shape[2:])
        m = np.concatenate([x, ones], axis=1)
        ms = np.concatenate([xs, ones], axis=1)
        score = _sum0(_dot(m, _matvec(h, ms)))
        ok &= np.isfinite(score) & (score != 0.0)
        h = _where(score < 0.0, -h, h)
        ok &= np.isfinite(h).all(axis=(0, 1))
        h = _where(ok, h, _EYE[:, :, None])
    return _from_cols(h, batch), ok.reshape(batch)


# ---------------------------------------------------------------------------------------------
# decomposition


@dataclasses.dataclass(frozen=True)
class Decomposition:
    """The four (R, t/d*, n) solutions of H = R + (t/d*) n^T (eq. 5), batched over (...).

    R: (..., 4, 3, 3) rotations, goal frame -> current frame.
    t_over_d: (..., 4, 3) t / d*, unitless: the goal camera's centre in the current frame over d*.
    n: (..., 4, 3) unit plane normals in the goal frame.
    valid: (..., 4) bool. Solutions 0 and 1 have n_z >= 0; 2 and 3 are their opposites
        (R, -t/d*, -n). Where the motion is a rotation only (t = 0, n undetermined) solution 0 is
        (R, 0, (0, 0, 1)) and 1..3 repeat it, marked invalid. Where t is parallel to n the two
        pairs coincide (duplicates, all valid). For an unusable H (non-finite, rank <= 1, or a
        reflection: orthogonal with det H < 0) all four are invalid and (I, 0, (0, 0, 1)).
    rotation_only: (...) bool, True where H was taken as a pure rotation.
    """

    R: np.ndarray
    t_over_d: np.ndarray
    n: np.ndarray
    valid: np.ndarray
    rotation_only: np.ndarray

    @property
    def batch_shape(self):
        return self.rotation_only.shape


def decompose_homography(H, rotation_tol=DEFAULT_ROTATION_TOL):
    """Analytic decomposition of H = R + (t/d*) n^T (eq. 5 in this project's frames), 4 solutions.

    Method: the SVD-based construction of Faugeras and Zhang, in the form of Ma, Soatto, Kosecka
    and Sastry (An Invitation to 3-D Vision, sec. 5.3.3), on the eigen-decomposition of H^T H by
    batched Jacobi rotations. With H^T H = V diag(s1^2, s2^2, s3^2) V^T, s1 >= s2 = 1 >= s3 after
    scaling and v1, v2, v3 the columns of V, the vectors
    u+- = (sqrt(1 - s3^2) v1 +- sqrt(s1^2 - 1) v3) / sqrt(s1^2 - s3^2) span with v2 the two planes
    that H maps isometrically; then n = v2 x u, R maps (v2, u, n) onto the orthonormalised
    (H v2, H u, H v2 x H u), and t/d* = (H - R) n.

    H: (..., 3, 3) homography on normalised coordinates (m ~ H m*), any positive scale (it is
        rescaled to middle singular value 1). A negative scale gives wrong solutions.
    rotation_tol: H is taken as a pure rotation where s1^2 - s3^2 <= rotation_tol (that gap is
        about 2 |t/d*| for small motions).

    Returns a ``Decomposition``; never NaN. Conditioning: n is determined to about eps / |t/d*|
    (harmless, as n stops mattering when t -> 0), and only to about sqrt(eps) where t/d* is
    parallel to n (the two solutions merge, e.g. translation along the optical axis of a
    fronto-parallel goal).
    """
    H = _as_array("H", H, (3, 3))
    batch = H.shape[:-2]
    hc = _to_cols(H, batch, 2)
    size = hc.shape[-1]
    with np.errstate(all="ignore"):
        ok = np.isfinite(hc).all(axis=(0, 1))
        h = _where(ok, hc, _EYE[:, :, None])
        peak = np.abs(h).reshape(9, -1).max(axis=0)
        ok &= peak > 0.0
        h = h / _where(ok, peak, 1.0)
        w, v = _sorted_eigh(_gram(h))
        ok &= w[1] > _RANK2_TOL * w[2]
        g1 = _where(ok, w[1], 1.0)
        h = h / np.sqrt(g1)
        lo = np.maximum((w[1] - w[0]) / g1, 0.0)  # 1 - s3^2
        hi = np.maximum((w[2] - w[1]) / g1, 0.0)  # s1^2 - 1
        gap = lo + hi
        # all singular values 1: a rotation if det H > 0; a reflection (a mirrored image) has no
        # solution with t = 0, and its others (t/d* = -2 R n for any n) are undetermined
        proper = _dot(h[:, 0], _cross(h[:, 1], h[:, 2])) > 0.0
        ok &= (gap > rotation_tol) | proper
        rot = ok & (gap <= rotation_tol)
        flat = ~ok | rot
        sa = _where(flat, 1.0, np.sqrt(lo))
        sb = _where(flat, 0.0, np.sqrt(hi))
        den = _where(flat, 1.0, np.sqrt(gap))
        v1, v2, v3 = v[:, 2], v[:, 1], v[:, 0]

        wa = _unit(_matvec(h, v2))
        rs, ts, ns = [], [], []
        for sign in (1.0, -1.0):
            u = (sa * v1 + sign * (sb * v3)) / den
            hu = _matvec(h, u)
            wb = _unit(hu - _dot(wa, hu) * wa)
            wc = _cross(wa, wb)
            normal = _cross(v2, u)
            r_k = _outer(wa, v2) + _outer(wb, u) + _outer(wc, normal)
            t_k = _matvec(h, normal) - _matvec(r_k, normal)
            flip = np.copysign(1.0, normal[2])
            rs.append(r_k)
            ts.append(t_k * flip)
            ns.append(normal * flip)

        r_all = np.stack(rs + rs)  # (4, 3, 3, B)
        t_all = np.stack([ts[0], ts[1], -ts[0], -ts[1]])  # (4, 3, B)
        n_all = np.stack([ns[0], ns[1], -ns[0], -ns[1]])
        r_all = _where(rot, r_all[:1], r_all)  # rotation only: solution 0 = (R, 0, e3) everywhere
        t_all = _where(flat, 0.0, t_all)
        n_all = _where(flat, _E3[:, None], n_all)
        keep = ok & np.isfinite(r_all).all(axis=(1, 2)) & np.isfinite(t_all).all(axis=1) & np.isfinite(n_all).all(axis=1)
        valid = keep & np.stack([np.ones(size, dtype=bool), ~rot, ~rot, ~rot])
        r_all = _where(keep[:, None, None], r_all, _EYE[:, :, None])
        t_all = _where(keep[:, None], t_all, 0.0)
        n_all = _where(keep[:, None], n_all, _E3[:, None])
    return Decomposition(
        R=_from_cols(r_all, batch),
        t_over_d=_from_cols(t_all, batch),
        n=_from_cols(n_all, batch),
        valid=_from_cols(valid, batch),
        rotation_only=rot.reshape(batch),
    )


# ---------------------------------------------------------------------------------------------
# selection


@dataclasses.dataclass(frozen=True)
class HomographyState:
    """Per-episode memory of the previously selected solution, batched over (...).

    n_prev: (..., 3) unit plane normal in the goal frame: the selection reference.
    t_prev: (..., 3) t / d*, unitless, selected at the previous iteration (current frame then).
    R_prev: (..., 3, 3) rotation goal frame -> current frame, selected at the previous iteration.
    has_prev: (...) bool, False until a solution with a determined normal has been selected.
    """

    n_prev: np.ndarray
    t_prev: np.ndarray
    R_prev: np.ndarray
    has_prev: np.ndarray

    def __post_init__(self):
        b = np.shape(self.has_prev)
        for name, tail in (("n_prev", (3,)), ("t_prev", (3,)), ("R_prev", (3, 3))):
            if np.shape(getattr(self, name)) != b + tail:
                raise ValueError(
                    f"HomographyState.{name} must have shape {b + tail} for has_prev of shape {b}, "
                    f"got {np.shape(getattr(self, name))}"
                )

    @classmethod
    def initial(cls, batch_shape=()):
        """State before the first iteration (no previous solution), batch shape ``batch_shape``."""
        batch_shape = tuple(int(b) for b in batch_shape) if np.iterable(batch_shape) else (int(batch_shape),)
        return cls(
            n_prev=np.broadcast_to(_E3, batch_shape + (3,)).copy(),
            t_prev=np.zeros(batch_shape + (3,)),
            R_prev=np.broadcast_to(_EYE, batch_shape + (3, 3)).copy(),
            has_prev=np.zeros(batch_shape, dtype=bool),
        )

    @property
    def batch_shape(self):
        return self.has_prev.shape

    def __getitem__(self, index):
        """Index the batch axes, e.g. ``state[3]``, ``state[2:5]`` or ``state[mask]``."""
        return HomographyState(
            n_prev=self.n_prev[index],
            t_prev=self.t_prev[index],
            R_prev=self.R_prev[index],
            has_prev=self.has_prev[index],
        )

    def where(self, mask, other):
        """Elementwise choice: this state where ``mask`` (bool, broadcast to the batch), else ``other``."""
        mask = np.asarray(mask, dtype=bool)
        return HomographyState(
            n_prev=np.where(mask[..., None], self.n_prev, other.n_prev),
            t_prev=np.where(mask[..., None], self.t_prev, other.t_prev),
            R_prev=np.where(mask[..., None, None], self.R_prev, other.R_prev),
            has_prev=np.where(mask, self.has_prev, other.has_prev),
        )


def select_solution(dec, m_star, state):
    """Pick the physical solution of a decomposition; the previous iteration resolves the ambiguity
    (sec. 2.2).

    dec: ``Decomposition``, batch shape (...).
    m_star: (..., N, 3) normalised goal points (z component 1); its batch axes broadcast to (...).
    state: ``HomographyState`` with batch shape (...) (``HomographyState.initial`` at k = 0).

    Kept: valid solutions with every point in front of the goal camera, n^T m*_i > 0
    (z*_i = d* / n^T m*_i), and in front of the current camera,
    (R m*_i + (t/d*) n^T m*_i)_z = z_i / z*_i > 0, the current camera on the same side of the
    plane as the goal camera (an opaque target is seen from its front only):
    d / d* = 1 + (R n)^T (t/d*) > 0, d the current camera's distance to the plane (det H for an
    exact decomposition, so a mirrored image has no solution).
    Chosen among the kept: the smallest 1 - n^T n_ref, with n_ref = n_prev if ``has_prev`` else
    the goal normal (0, 0, 1); the first in index order on ties. The normal alone is compared
    because the true n is constant over an episode (the plane is fixed in the goal frame), whereas
    R and t/d* change at every step by the control motion.

    Returns (R (..., 3, 3), t_over_d (..., 3), n (..., 3), ok (...), new_state). Where no
    solution is kept: ok False, R = I, t_over_d = 0, n = (0, 0, 1), state unchanged. Where
    ``dec.rotation_only`` (n undetermined), n_prev and has_prev are carried over unchanged.
    """
    if not isinstance(dec, Decomposition):
        raise TypeError(f"dec must be a Decomposition, got {type(dec).__name__}")
    if not isinstance(state, HomographyState):
        raise TypeError(f"state must be a HomographyState, got {type(state).__name__}")
    m_star = _as_array("m_star", m_star, (None, 3))
    batch = dec.batch_shape
    if state.batch_shape != batch:
        raise ValueError(f"state batch shape {state.batch_shape} must equal the decomposition's {batch}")
    if _broadcast_batch([("decomposition R", dec.R, 3), ("m_star", m_star, 2)]) != batch:
        raise ValueError(f"m_star of shape {m_star.shape} does not broadcast to the batch shape {batch}")

    r_all = _to_cols(dec.R, batch, 3)  # (4, 3, 3, B)
    t_all = _to_cols(dec.t_over_d, batch, 2)  # (4, 3, B)
    n_all = _to_cols(dec.n, batch, 2)
    ms = _to_cols(m_star, batch, 2)[None]  # (1, N, 3, B)
    size = ms.shape[-1]
    with np.errstate(all="ignore"):
        nm = _dot(n_all[:, None], ms)  # (4, N, B)
        depth = _dot(r_all[:, None, 2], ms) + t_all[:, None, 2] * nm
        side = 1.0 + _dot(_matvec(r_all, n_all), t_all)
        kept = _to_cols(dec.valid, batch, 1) & (nm > 0.0).all(axis=1) & (depth > 0.0).all(axis=1) & (side > 0.0)
        has_prev = state.has_prev.reshape(-1)
        n_ref = _where(has_prev, _to_cols(state.n_prev, batch, 1), _E3[:, None])
        dist = _where(kept, 1.0 - _dot(n_all, n_ref), np.inf)
    k = np.argmin(dist, axis=0)
    ok = kept.any(axis=0)
    base = k * size + np.arange(size)
    r = r_all.reshape(4, 9, size).transpose(1, 0, 2).reshape(9, 4 * size).take(base, axis=1).reshape(3, 3, size)
    t = t_all.transpose(1, 0, 2).reshape(3, 4 * size).take(base, axis=1)
    n = n_all.transpose(1, 0, 2).reshape(3, 4 * size).take(base, axis=1)
    r = _where(ok, r, _EYE[:, :, None])
    t = _where(ok, t, 0.0)
    n = _where(ok, n, _E3[:, None])

    r, t, n = _from_cols(r, batch), _from_cols(t, batch), _from_cols(n, batch)
    ok = ok.reshape(batch)
    learn = ok & ~dec.rotation_only
    new_state = HomographyState(
        n_prev=_where(learn[..., None], n, state.n_prev),
        t_prev=_where(ok[..., None], t, state.t_prev),
        R_prev=_where(ok[..., None, None], r, state.R_prev),
        has_prev=state.has_prev | learn,
    )
    return r, t, n, ok, new_state

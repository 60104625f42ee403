"""Tests of vs_core.homography against geometric oracles and OpenCV.

Frames (as in the module): X = R X* + t maps goal-camera coordinates to current-camera
coordinates, the plane is n^T X* = d* in the goal frame, and H = R + (t/d*) n^T maps goal
normalised coordinates to current ones.
"""

import itertools
import re

import cv2
import numpy as np
import pytest

from vs_core.homography import (
    Decomposition,
    HomographyState,
    decompose_homography,
    depth_ratio,
    estimate_homography,
    normalised_points,
    select_solution,
)

pytestmark = pytest.mark.unit

FOCAL = 780.0
K = np.diag([FOCAL, FOCAL, 1.0])
E3 = np.array([0.0, 0.0, 1.0])

# the project's geometry: 0.1 m square target, goal camera 1.4 m away, fronto-parallel
SQUARE_GOAL = np.array([[-0.05, -0.05, 1.4], [0.05, -0.05, 1.4], [0.05, 0.05, 1.4], [-0.05, 0.05, 1.4]])
GOAL_DEPTH = 1.4


def rotation(rotvec):
    return cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3, 1))[0]


def project(X):
    """(..., N, 3) camera-frame points, m -> (..., N, 2) pixels."""
    return FOCAL * X[..., :2] / X[..., 2:3]


class Scene:
    """A planar scene seen from the goal and the current camera."""

    def __init__(self, R, t, n, d, X_star):
        self.R, self.t, self.n, self.d, self.X_star = R, t, n, d, X_star
        self.X = X_star @ R.T + t
        self.f_star = project(X_star)
        self.f = project(self.X)
        self.H = R + np.outer(t / d, n)  # eq. 5 in the project's frames


def random_scene(rng, n_points, translation=0.3):
    """Random plane and pose, points in front of both cameras, both cameras on the plane's front side."""
    while True:
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 1.0
        n /= np.linalg.norm(n)
        d = rng.uniform(0.5, 3.0)
        angles = 2 * np.pi * np.arange(n_points) / n_points + rng.uniform(-0.3, 0.3, n_points)
        radii = rng.uniform(0.15, 0.4, n_points)
        m_star = np.stack([radii * np.cos(angles), radii * np.sin(angles), np.ones(n_points)], axis=-1)
        if (m_star @ n < 0.2).any():
            continue
        X_star = m_star * (d / (m_star @ n))[:, None]
        R = rotation(rng.normal(size=3) * 0.35)
        t = rng.normal(size=3) * translation * d
        X = X_star @ R.T + t
        if (X[:, 2] < 0.1 * d).any() or d + (R @ n) @ t < 0.1 * d:
            continue
        return Scene(R, t, n, d, X_star)


def solution_errors(dec, R, t_over_d, n, check_n=True):
    """(..., 4) max-abs error of each solution against the truth; inf for invalid solutions."""
    err = np.maximum(np.abs(dec.R - R[..., None, :, :]).max((-2, -1)), np.abs(dec.t_over_d - t_over_d[..., None, :]).max(-1))
    if check_n:
        err = np.maximum(err, np.abs(dec.n - n[..., None, :]).max(-1))
    return np.where(dec.valid, err, np.inf)


def stack_scenes(scenes):
    return {k: np.array([getattr(s, k) for s in scenes]) for k in ("R", "t", "n", "d", "f", "f_star", "H")}


# ---------------------------------------------------------------------------------------------
# estimation


@pytest.mark.parametrize("n_points", [4, 5, 6, 8])
def test_estimate_recovers_true_homography(n_points):
    rng = np.random.default_rng(10 + n_points)
    s = stack_scenes([random_scene(rng, n_points) for _ in range(300)])
    # the oracle itself: R + (t/d*) n^T has middle singular value 1
    np.testing.assert_allclose(np.linalg.svd(s["H"], compute_uv=False)[:, 1], 1.0, atol=1e-12)
    H, ok = estimate_homography(s["f"], s["f_star"], FOCAL)
    assert ok.all()
    np.testing.assert_allclose(H, s["H"], rtol=0, atol=1e-9)
    # rho = z / z* (eq. 6) straight from H, against the scene's depths
    m_star = normalised_points(s["f_star"], FOCAL)
    z_star = s["d"][:, None] / np.einsum("bni,bi->bn", m_star, s["n"])
    X_star = m_star * z_star[..., None]
    z = np.einsum("bij,bnj->bni", s["R"], X_star)[..., 2] + s["t"][:, None, 2]
    np.testing.assert_allclose(depth_ratio(H, m_star), z / z_star, rtol=1e-9)


def test_estimate_four_points_interpolates_noisy_features_like_opencv():
    """With noisy features the 4-point solution still maps every f*_i exactly onto f_i, at least
    as exactly as cv2.findHomography does."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = random_scene(rng, 4)
        f = s.f + rng.normal(scale=2.0, size=s.f.shape)
        H, ok = estimate_homography(f, s.f_star, FOCAL)
        assert ok
        H_px = K @ H @ np.linalg.inv(K)  # pixel homography, image 1 = goal, image 2 = current
        mapped = cv2.perspectiveTransform(s.f_star[None], H_px)[0]
        np.testing.assert_allclose(mapped, f, atol=1e-8)
        H_cv, _ = cv2.findHomography(s.f_star, f, 0)  # DLT plus iterative refinement
        mapped_cv = cv2.perspectiveTransform(s.f_star[None], H_cv)[0]
        np.testing.assert_allclose(mapped, mapped_cv, atol=1e-3)
        assert np.abs(mapped - f).max() <= np.abs(mapped_cv - f).max() + 1e-9


def test_estimate_least_squares_with_noise_is_near_optimal():
    """N > 4 with noise: the algebraic (DLT) fit reprojects almost as well as OpenCV's
    reprojection-error minimiser, and much better than the noise-free truth does."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        s = random_scene(rng, 8)
        f = s.f + rng.normal(scale=1.0, size=s.f.shape)
        H, ok = estimate_homography(f, s.f_star, FOCAL)
        assert ok
        H_cv, _ = cv2.findHomography(s.f_star, f, 0)

        def rms(H_px):
            return np.sqrt(np.mean(np.sum((cv2.perspectiveTransform(s.f_star[None], H_px)[0] - f) ** 2, -1)))

        ours = rms(K @ H @ np.linalg.inv(K))
        assert ours <= 1.05 * rms(H_cv) + 1e-9
        assert ours < rms(K @ s.H @ np.linalg.inv(K))


def test_estimate_sign_and_scale_convention():
    rng = np.random.default_rng(5)
    s = random_scene(rng, 6)
    H, ok = estimate_homography(s.f, s.f_star, FOCAL)
    m, m_star = normalised_points(s.f, FOCAL), normalised_points(s.f_star, FOCAL)
    assert ok
    assert np.einsum("ni,ij,nj->", m, H, m_star) > 0
    assert np.linalg.svd(H, compute_uv=False)[1] == pytest.approx(1.0, abs=1e-13)
    # the result does not depend on the scale of pixel units once focal_px is consistent
    H2, _ = estimate_homography(s.f * 2, s.f_star * 2, 2 * FOCAL)
    np.testing.assert_allclose(H2, H, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# decomposition


def test_decomposition_contains_truth_random():
    rng = np.random.default_rng(20)
    s = stack_scenes([random_scene(rng, 4) for _ in range(1000)])
    H, ok = estimate_homography(s["f"], s["f_star"], FOCAL)
    dec = decompose_homography(H)
    assert ok.all() and dec.valid.all() and not dec.rotation_only.any()
    err = solution_errors(dec, s["R"], s["t"] / s["d"][:, None], s["n"]).min(-1)
    assert err.max() < 1e-8
    # every solution is a proper rotation and reproduces H (eq. 5)
    np.testing.assert_allclose(np.einsum("...ji,...jk->...ik", dec.R, dec.R), np.broadcast_to(np.eye(3), dec.R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(dec.R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(dec.n, axis=-1), 1.0, atol=1e-12)
    rebuilt = dec.R + dec.t_over_d[..., :, None] * dec.n[..., None, :]
    np.testing.assert_allclose(rebuilt, np.broadcast_to(H[:, None], rebuilt.shape), atol=1e-12)


def test_decomposition_near_pure_rotation():
    rng = np.random.default_rng(21)
    R = np.array([rotation(rng.normal(size=3) * 0.4) for _ in range(400)])
    n = rng.normal(size=(400, 3))
    n[:, 2] = np.abs(n[:, 2]) + 1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    direction = rng.normal(size=(400, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    # |t/d*| = 1e-12 is below rotation_tol (the gap s1^2 - s3^2 is about 2 |t/d*|): taken as a
    # rotation, with n undetermined; above it n is known to about eps / |t/d*| only
    for size, tol, rotation_only in ((1e-5, 1e-8, False), (1e-6, 1e-8, False), (1e-9, 1e-4, False), (1e-12, 2e-12, True)):
        t = direction * size
        H = R + t[:, :, None] * n[:, None, :]
        dec = decompose_homography(H)
        assert (dec.rotation_only == rotation_only).all()
        err = solution_errors(dec, R, t, n, check_n=not rotation_only).min(-1)
        assert err.max() < tol, (size, err.max())
        err_rt = solution_errors(dec, R, t, n, check_n=False).min(-1)
        assert err_rt.max() < 1e-12
    # exactly a rotation: one solution, t/d* = 0
    dec = decompose_homography(R)
    assert dec.rotation_only.all()
    np.testing.assert_array_equal(dec.valid, np.broadcast_to([True, False, False, False], dec.valid.shape))
    np.testing.assert_allclose(dec.R[:, 0], R, atol=1e-14)
    assert not dec.t_over_d.any()
    np.testing.assert_array_equal(dec.n[:, 0], np.broadcast_to(E3, (400, 3)))


def test_decomposition_translation_along_normal():
    """t parallel to n: the two solution pairs merge (a branch point of the decomposition)."""
    rng = np.random.default_rng(22)
    for _ in range(200):
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 1
        n /= np.linalg.norm(n)
        R = rotation(rng.normal(size=3) * 0.4)
        t_goal = rng.uniform(-0.8, 0.8) * n  # goal-frame displacement along the normal
        t = R @ t_goal
        dec = decompose_homography(R + np.outer(t, n))
        # generic rounding makes the merged pairs split by ~sqrt(eps): hence 1e-7, not 1e-8
        assert solution_errors(dec, R, t, n).min() < 1e-7


def project_task_cases():
    """Start poses of the project's tasks t1..t4 as (name, R, t) of X = R X* + t."""
    cases = []
    for a in range(30, 211, 30):  # t1: rotation about the optical axis
        cases.append((f"t1-{a}", rotation([0, 0, np.radians(a)]).T, np.zeros(3)))
    for tau in (-1.0, -0.5, -0.1, 0.1, 0.5, 1.0):  # t2: along the optical axis, + = forward
        cases.append((f"t2-{tau}", np.eye(3), np.array([0.0, 0.0, -tau])))
    for b in (10, 45, 80):  # t3: rotation about the camera's y axis
        cases.append((f"t3-{b}", rotation([0, np.radians(b), 0]).T, np.zeros(3)))
    centre = np.array([0.0, 0.0, GOAL_DEPTH])
    for g in (10, 45, 80):  # t4: target rotated about the world y axis through its centre
        R = rotation([0, np.radians(g), 0])
        cases.append((f"t4-{g}", R, centre - R @ centre))
    return cases


@pytest.mark.parametrize("name,R,t", project_task_cases(), ids=[c[0] for c in project_task_cases()])
def test_project_geometry(name, R, t):
    f_star = project(SQUARE_GOAL)
    f = project(SQUARE_GOAL @ R.T + t)
    H, ok = estimate_homography(f, f_star, FOCAL)
    assert ok
    np.testing.assert_allclose(H, R + np.outer(t / GOAL_DEPTH, E3), atol=1e-12)
    dec = decompose_homography(H)
    pure_rotation = not t.any()
    assert bool(dec.rotation_only) == pure_rotation
    assert solution_errors(dec, R, t / GOAL_DEPTH, E3, check_n=not pure_rotation).min() < 1e-12
    R_sel, t_sel, n_sel, ok_sel, _ = select_solution(dec, normalised_points(f_star, FOCAL), HomographyState.initial())
    assert ok_sel
    np.testing.assert_allclose(R_sel, R, atol=1e-12)
    np.testing.assert_allclose(t_sel, t / GOAL_DEPTH, atol=1e-12)
    np.testing.assert_allclose(n_sel, E3, atol=1e-12)


def opencv_solutions(H):
    """OpenCV's decomposition of our H (normalised coordinates, goal -> current).

    cv2.decomposeHomographyMat(H_px, K) takes a pixel homography mapping image 1 to image 2 and
    returns (R, t, n) with H_px ~ K (R + t n^T) K^-1, n in image 1's camera frame and t the
    translation over the plane distance of camera 1. With image 1 = goal and image 2 = current,
    H_px = K H K^-1 and OpenCV's (R, t, n) are exactly this project's (R, t/d*, n): X = R X* + t.
    OpenCV treats H as a pure rotation when max |H^T H - I| < 1e-3 (one solution, n = 0).
    """
    _, Rs, ts, ns = cv2.decomposeHomographyMat(K @ H @ np.linalg.inv(K), K)
    return [(np.asarray(r), np.asarray(tt).ravel(), np.asarray(nn).ravel()) for r, tt, nn in zip(Rs, ts, ns)]


PERMUTATIONS_4 = np.array(list(itertools.permutations(range(4))))


def test_matches_opencv_decomposition():
    rng = np.random.default_rng(30)
    compared = 0
    for i in range(300):
        s = random_scene(rng, 4)
        noise = 0.0 if i % 2 else 1.0  # noisy features give a general H: still exactly decomposable
        H, ok = estimate_homography(s.f + rng.normal(scale=noise, size=s.f.shape), s.f_star, FOCAL)
        Hn = H / np.linalg.svd(H, compute_uv=False)[1]
        if np.abs(Hn.T @ Hn - np.eye(3)).max() < 1e-2:
            continue  # OpenCV's pure-rotation shortcut
        dec = decompose_homography(H)
        cv = opencv_solutions(H)
        assert len(cv) == 4 and dec.valid.all()
        ours = np.concatenate([dec.R.reshape(4, 9), dec.t_over_d, dec.n], axis=1)
        theirs = np.array([np.concatenate([r.ravel(), t, n]) for r, t, n in cv])
        dist = np.abs(ours[:, None] - theirs[None]).max(-1)  # (ours, OpenCV's): the largest entry difference
        best = dist[np.arange(4), PERMUTATIONS_4].max(-1).min()
        assert best < 1e-8
        compared += 1
    assert compared > 250


def test_matches_opencv_pure_rotation():
    R = rotation([0.1, -0.3, 0.2])
    (R_cv, t_cv, n_cv), = opencv_solutions(R)
    dec = decompose_homography(R)
    assert dec.rotation_only and dec.valid.tolist() == [True, False, False, False]
    np.testing.assert_allclose(dec.R[0], R_cv, atol=1e-14)
    np.testing.assert_array_equal(dec.t_over_d[0], t_cv)  # zero; OpenCV's n is 0, ours (0, 0, 1)


# ---------------------------------------------------------------------------------------------
# disambiguation


def trajectory_case():
    """Plane tilted 50 deg about x, camera moving from a rotated, translated start to the goal."""
    tilt = np.radians(50.0)
    n = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    d = 1.0
    centre = np.array([0.0, 0.0, d / n[2]])
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(n, e1)
    X_star = np.array([centre + 0.15 * (a * e1 + b * e2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    w0, t0 = np.array([0.3, 0.0, 0.0]), np.array([0.3, 0.0, -0.3])
    steps = [(rotation((1 - k / 50) * w0), (1 - k / 50) * t0) for k in range(51)]
    return n, d, X_star, steps


def test_disambiguation_follows_true_solution_where_naive_rule_fails():
    n, d, X_star, steps = trajectory_case()
    f_star = project(X_star)
    m_star = normalised_points(f_star, FOCAL)
    state = HomographyState.initial()
    naive_right, tracked_right, swapped = [], [], []
    for R, t in steps:
        X = X_star @ R.T + t
        assert (X[:, 2] > 0).all()
        H, ok = estimate_homography(project(X), f_star, FOCAL)
        dec = decompose_homography(H)
        assert ok

        def right(sel):
            R_s, t_s, n_s, ok_s = sel[:4]
            err = max(np.abs(R_s - R).max(), np.abs(t_s - t / d).max())
            if t.any():
                err = max(err, np.abs(n_s - n).max())
            return bool(ok_s) and err < 1e-9

        naive = select_solution(dec, m_star, HomographyState.initial())
        tracked = select_solution(dec, m_star, state)
        state = tracked[4]
        naive_right.append(right(naive))
        tracked_right.append(right(tracked))
        if t.any():
            # the other physical solution (normal n' != n, n'_z > 0) and its distance to the axis
            others = [k for k in range(4) if dec.valid[k] and dec.n[k, 2] > 0 and np.abs(dec.n[k] - n).max() > 1e-6]
            swapped.append(any(dec.n[k, 2] > n[2] for k in others))
    assert naive_right[0] and not swapped[0]
    assert not all(naive_right) and any(swapped)  # the premise: the naive rule fails somewhere
    assert all(tracked_right)
    np.testing.assert_allclose(state.n_prev, n, atol=1e-9)  # the last step (t = 0) keeps n_prev


def test_select_rejects_solutions_behind_cameras():
    s = random_scene(np.random.default_rng(40), 4)
    dec = decompose_homography(s.H)
    m_star = normalised_points(s.f_star, FOCAL)
    R, t, n, ok, _ = select_solution(dec, m_star, HomographyState.initial())
    assert ok and n @ E3 > 0 and (m_star @ n > 0).all()
    # goal points on both sides of every candidate plane's horizon: nothing is in front
    wide = np.array([[50.0, 0.0, 1.0], [-50.0, 0.0, 1.0], [0.0, 50.0, 1.0], [0.0, -50.0, 1.0]])
    R, t, n, ok, new = select_solution(dec, wide, HomographyState.initial())
    assert not ok
    np.testing.assert_array_equal(R, np.eye(3))
    np.testing.assert_array_equal(t, np.zeros(3))
    np.testing.assert_array_equal(n, E3)
    assert not new.has_prev
    # H of the wrong sign: every solution puts the points behind the current camera
    R, t, n, ok, _ = select_solution(decompose_homography(-s.H), m_star, HomographyState.initial())
    assert not ok


def test_select_rejects_plane_seen_from_behind():
    """A camera behind the plane can see the points in front of it (a transparent target): the
    decomposition recovers that motion, but the selection requires the goal camera's side."""
    rng = np.random.default_rng(41)
    flip = np.diag([-1.0, 1.0, -1.0])  # half a turn about y: looking back at the plane z* = 1
    m_star = normalised_points(project(SQUARE_GOAL), FOCAL)
    X_star = m_star  # the goal square scaled onto the plane z* = 1 (d* = 1)
    for i in range(20):
        R = rotation(rng.normal(size=3) * 0.1) @ flip
        c = np.array([0.0, 0.0, 2.0]) + rng.normal(size=3) * 0.1  # current camera centre, goal frame
        t = -R @ c
        X = X_star @ R.T + t
        assert (X[:, 2] > 0).all() and 1 + (R @ E3) @ t < 0
        H, ok = estimate_homography(project(X), project(X_star), FOCAL)
        dec = decompose_homography(H)
        assert ok and np.linalg.det(H) < 0
        assert solution_errors(dec, R, t, E3).min() < 1e-9
        assert not select_solution(dec, m_star, HomographyState.initial())[3]
    # the limit: the exact mirror image of the goal, H = diag(-1, 1, 1), orthogonal but improper
    H, ok = estimate_homography(project(X_star) * [-1.0, 1.0], project(X_star), FOCAL)
    np.testing.assert_allclose(H, np.diag([-1.0, 1.0, 1.0]), atol=1e-14)
    dec = decompose_homography(H)
    assert ok and not dec.valid.any() and not dec.rotation_only


def test_state_learns_and_keeps_normal_on_pure_rotation():
    n, d, X_star, steps = trajectory_case()
    f_star = project(X_star)
    m_star = normalised_points(f_star, FOCAL)
    R, t = steps[0]
    dec = decompose_homography(estimate_homography(project(X_star @ R.T + t), f_star, FOCAL)[0])
    *_, state = select_solution(dec, m_star, HomographyState.initial())
    assert state.has_prev
    np.testing.assert_allclose(state.n_prev, n, atol=1e-9)
    R_rot = rotation([0.0, 0.1, 0.0])
    R_s, t_s, n_s, ok, state2 = select_solution(decompose_homography(R_rot), m_star, state)
    assert ok
    np.testing.assert_allclose(R_s, R_rot, atol=1e-14)
    np.testing.assert_array_equal(state2.n_prev, state.n_prev)
    np.testing.assert_allclose(state2.R_prev, R_rot, atol=1e-14)
    # a rotation at the first iteration does not mark the normal as known
    *_, state3 = select_solution(decompose_homography(R_rot), m_star, HomographyState.initial())
    assert not state3.has_prev


def test_state_helpers():
    s = HomographyState.initial((2, 3))
    assert s.batch_shape == (2, 3) and s.n_prev.shape == (2, 3, 3) and s.R_prev.shape == (2, 3, 3, 3)
    assert HomographyState.initial(5).batch_shape == (5,)
    assert HomographyState.initial().batch_shape == ()
    other = HomographyState(
        n_prev=np.ones((2, 3, 3)), t_prev=np.ones((2, 3, 3)), R_prev=np.ones((2, 3, 3, 3)), has_prev=np.ones((2, 3), bool)
    )
    mask = np.array([[True, False, True], [False, False, True]])
    mixed = s.where(mask, other)
    np.testing.assert_array_equal(mixed.has_prev, ~mask)
    np.testing.assert_array_equal(mixed.n_prev[0, 1], np.ones(3))
    np.testing.assert_array_equal(mixed.n_prev[0, 0], E3)
    assert mixed[1].batch_shape == (3,) and mixed[mask].batch_shape == (3,)
    with pytest.raises(ValueError, match=re.escape("(2, 3)")):
        HomographyState(n_prev=np.ones((2, 3)), t_prev=np.ones((3,)), R_prev=np.ones((3, 3)), has_prev=np.array(True))


# ---------------------------------------------------------------------------------------------
# degenerate input and validation


def test_degenerate_points_give_ok_false_and_no_nan():
    f_star = project(SQUARE_GOAL)
    line = np.array([[-30.0, 0.0], [-10.0, 0.0], [10.0, 0.0], [30.0, 0.0]])
    three_collinear = np.array([[-30.0, -30.0], [0.0, 0.0], [30.0, 30.0], [30.0, -30.0]])
    same = np.full((4, 2), 12.0)
    nan = f_star.copy()
    nan[2, 1] = np.nan
    inf = f_star.copy()
    inf[0, 0] = np.inf
    good = f_star + np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 0.5], [0.3, 0.0]])
    f = np.stack([line, three_collinear, same, nan, inf, good])
    with np.errstate(all="raise"):
        H, ok = estimate_homography(f, f_star, FOCAL)
        H_rev, ok_rev = estimate_homography(f_star, f, FOCAL)  # degenerate goal image
    np.testing.assert_array_equal(ok, [False] * 5 + [True])
    np.testing.assert_array_equal(ok_rev, [False] * 5 + [True])
    assert np.isfinite(H).all() and np.isfinite(H_rev).all()
    np.testing.assert_array_equal(H[:5], np.broadcast_to(np.eye(3), (5, 3, 3)))
    H_good, _ = estimate_homography(good, f_star, FOCAL)
    np.testing.assert_array_equal(H[5], H_good)  # bad neighbours do not leak
    # N > 4 (SVD path): collinear, and NaN
    line6 = np.stack([np.linspace(-40, 40, 6), np.linspace(-20, 20, 6)], -1)
    ring6 = 30 * np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], -1)
    nan6 = ring6.copy()
    nan6[3] = np.nan
    H6, ok6 = estimate_homography(np.stack([line6, nan6, ring6 + 1]), ring6, FOCAL)
    np.testing.assert_array_equal(ok6, [False, False, True])
    assert np.isfinite(H6).all()


def test_degenerate_homography_decomposition():
    rank1 = np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0])
    Hs = np.stack([np.full((3, 3), np.nan), np.zeros((3, 3)), rank1, np.where(np.eye(3) > 0, np.inf, 0.0)])
    with np.errstate(all="raise"):
        dec = decompose_homography(Hs)
    assert not dec.valid.any() and not dec.rotation_only.any()
    for a in (dec.R, dec.t_over_d, dec.n):
        assert np.isfinite(a).all()
    np.testing.assert_array_equal(dec.R, np.broadcast_to(np.eye(3), dec.R.shape))
    R, t, n, ok, new = select_solution(dec, normalised_points(project(SQUARE_GOAL), FOCAL), HomographyState.initial(4))
    assert not ok.any() and not new.has_prev.any()
    np.testing.assert_array_equal(R, np.broadcast_to(np.eye(3), (4, 3, 3)))
    np.testing.assert_array_equal(n, np.broadcast_to(E3, (4, 3)))
    assert not t.any()


@pytest.mark.parametrize(
    "f,f_star,shape",
    [
        (np.zeros((4, 3)), np.zeros((4, 2)), "(4, 3)"),
        (np.zeros((3, 2)), np.zeros((3, 2)), "(3, 2)"),
        (np.zeros(8), np.zeros((4, 2)), "(8,)"),
        (np.zeros((4, 2)), np.zeros((5, 2)), "(5, 2)"),
        (np.zeros((2, 4, 2)), np.zeros((3, 4, 2)), "(3, 4, 2)"),
    ],
)
def test_estimate_rejects_bad_shapes(f, f_star, shape):
    with pytest.raises(ValueError, match=re.escape(shape)):
        estimate_homography(f, f_star, FOCAL)


def test_other_bad_inputs():
    f_star = project(SQUARE_GOAL)
    for focal in (0.0, -780.0, np.nan, np.array([780.0, 780.0])):
        with pytest.raises(ValueError, match="focal_px"):
            estimate_homography(f_star, f_star, focal)
    with pytest.raises(ValueError, match=re.escape("(3, 4)")):
        decompose_homography(np.zeros((3, 4)))
    dec = decompose_homography(np.eye(3)[None].repeat(2, 0))
    with pytest.raises(ValueError, match=re.escape("(4, 2)")):
        select_solution(dec, np.zeros((4, 2)), HomographyState.initial(2))
    with pytest.raises(ValueError, match=re.escape("(3,)")):
        select_solution(dec, np.ones((4, 3)), HomographyState.initial(3))
    with pytest.raises(ValueError, match=re.escape("(3, 4, 3)")):
        select_solution(dec, np.ones((3, 4, 3)), HomographyState.initial(2))
    with pytest.raises(TypeError):
        select_solution(np.eye(3), np.ones((4, 3)), HomographyState.initial(2))


# ---------------------------------------------------------------------------------------------
# batching and determinism


def mixed_batch(rng, n_points, size):
    f, f_star = [], []
    for i in range(size):
        s = random_scene(rng, n_points)
        fi = s.f + rng.normal(scale=0.5, size=s.f.shape)
        if i % 17 == 3:
            fi[1] = np.nan
        if i % 23 == 5:
            fi[:] = fi[0]
        f.append(fi)
        f_star.append(s.f_star)
    return np.array(f), np.array(f_star)


@pytest.mark.parametrize("n_points", [4, 6])
def test_batch_of_many_equals_batch_of_one(n_points):
    rng = np.random.default_rng(50 + n_points)
    f, f_star = mixed_batch(rng, n_points, 96)
    H, ok = estimate_homography(f, f_star, FOCAL)
    dec = decompose_homography(H)
    m_star = normalised_points(f_star, FOCAL)
    prev = HomographyState.initial(96)
    *_, prev = select_solution(dec, m_star, prev)  # a state with a mix of has_prev
    prev = prev.where(np.arange(96) % 3 == 0, HomographyState.initial(96))
    out = select_solution(dec, m_star, prev)
    for i in range(96):
        H1, ok1 = estimate_homography(f[i : i + 1], f_star[i : i + 1], FOCAL)
        H0, ok0 = estimate_homography(f[i], f_star[i], FOCAL)
        assert np.array_equal(H1[0], H[i]) and np.array_equal(H0, H[i]) and ok0 == ok[i] == ok1[0]
        d0 = decompose_homography(H[i])
        for field in ("R", "t_over_d", "n", "valid", "rotation_only"):
            assert np.array_equal(getattr(d0, field), getattr(dec, field)[i]), field
        o0 = select_solution(d0, m_star[i], prev[i])
        for a, b in zip(o0[:4], out[:4]):
            assert np.array_equal(a, b[i])
        for field in ("n_prev", "t_prev", "R_prev", "has_prev"):
            assert np.array_equal(getattr(o0[4], field), getattr(out[4], field)[i])
    # leading batch axes of any rank; a shared goal image broadcasts
    H2, ok2 = estimate_homography(f.reshape(8, 12, n_points, 2), f_star[0], FOCAL)
    H3, ok3 = estimate_homography(f, np.broadcast_to(f_star[0], f.shape), FOCAL)
    assert np.array_equal(H2.reshape(H3.shape), H3) and np.array_equal(ok2.ravel(), ok3)
    d2 = decompose_homography(H2)
    assert d2.R.shape == (8, 12, 4, 3, 3) and d2.valid.shape == (8, 12, 4)
    sel2 = select_solution(d2, normalised_points(f_star[0], FOCAL), HomographyState.initial((8, 12)))
    sel3 = select_solution(decompose_homography(H3), normalised_points(f_star[0], FOCAL), HomographyState.initial(96))
    assert np.array_equal(sel2[0].reshape(96, 3, 3), sel3[0])


def test_a_large_batch_equals_its_rows_alone():
    """Batch 8192, 4 points (timed in benchmarks/bench_core_backends.py): every result finite and
    nearly every selection found; sampled rows equal the same episode computed alone."""
    rng = np.random.default_rng(60)
    size = 8192
    f_star = project(SQUARE_GOAL)
    poses = [(rotation(rng.normal(size=3) * 0.2), rng.normal(size=3) * 0.1) for _ in range(size)]
    f = np.array([project(SQUARE_GOAL @ R.T + t) for R, t in poses]) + rng.normal(scale=0.5, size=(size, 4, 2))
    m_star = normalised_points(f_star, FOCAL)
    state = HomographyState.initial(size)
    H, ok = estimate_homography(f, f_star, FOCAL)
    dec = decompose_homography(H)
    sel = select_solution(dec, m_star, state)
    assert ok.all() and sel[3].mean() > 0.99
    for a in (H, dec.R, dec.t_over_d, dec.n, sel[0], sel[1], sel[2]):
        assert np.isfinite(a).all()
    for i in rng.choice(size, 12, replace=False):
        assert np.array_equal(estimate_homography(f[i], f_star, FOCAL)[0], H[i])
        d1 = decompose_homography(H[i])
        assert np.array_equal(d1.R, dec.R[i]) and np.array_equal(d1.n, dec.n[i])
        assert np.array_equal(select_solution(d1, m_star, state[i])[0], sel[0][i])


def test_decomposition_type_is_frozen():
    dec = decompose_homography(np.eye(3))
    assert isinstance(dec, Decomposition)
    with pytest.raises(AttributeError):
        dec.R = None

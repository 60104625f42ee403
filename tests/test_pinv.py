"""vs_core.linalg.lstsq is the Moore-Penrose pseudo-inverse solve of numpy.linalg.pinv: on random,
rank-deficient and nearly rank-deficient matrices (condition 1e4 to 1e14), with one or several
right-hand sides, wide and tall; it fails only where A or b is not finite or A = 0 faces a nonzero
b; an episode's result is its row of any batch, bit for bit, on either path (Cholesky or SVD)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bits import identical
from vs_core import backends, linalg
from vs_core.linalg import lstsq

pytestmark = pytest.mark.unit

FAST_PATH_RTOL = 2e-6
"""The Cholesky path answers only below condition 1e5: cond^2 eps, about 1e-6 relative, at most."""
SVD_PATH_RTOL = 1e-12
"""The SVD path factors A as pinv does: the same singular values, the products in another order."""


def pinv_solution(A, b):
    return np.einsum("...ij,...j->...i", np.linalg.pinv(A), b)


def relative_error(x, ref):
    return np.linalg.norm(x - ref, axis=-1) / np.maximum(np.linalg.norm(ref, axis=-1), 1e-300)


def conditioned(rng, batch, m, n, cond):
    """A (batch, m, n) = U diag(s) V^T, s from 1 down to 1/cond, log-spaced; U, V random orthogonal."""
    U = np.linalg.qr(rng.normal(size=(batch, m, m)))[0][..., :n]
    V = np.linalg.qr(rng.normal(size=(batch, n, n)))[0]
    s = np.geomspace(1.0, 1.0 / cond, min(m, n))
    return (U[..., : s.size] * s) @ np.swapaxes(V[..., : s.size], -1, -2)


def took_fast_path(A, b):
    """Which episodes the Cholesky path answers (the rest go to the SVD)."""
    b = b[..., None, :]
    xp, (x, fast) = backends.run(linalg._normal_equations, A.shape[:-2], [(A, 2), (b, 2)])
    return xp.pack(fast, bool)


@pytest.mark.parametrize("shape", [(8, 6), (8, 3), (8, 4), (6, 6), (40, 6), (3, 6)])
def test_random_matrices_give_the_pseudo_inverse_solution(shape):
    rng = np.random.default_rng(sum(shape))
    A = rng.normal(size=(200, *shape)) * rng.choice([1e-3, 1.0, 1e3], size=(200, 1, 1))
    b = rng.normal(size=(200, shape[0]))
    x, ok = lstsq(A, b)
    assert ok.all()
    # the normal equations' error model: about cond(A)^2 eps relative (random square ones reach 1e4)
    bound = 1e-12 + 10 * np.finfo(float).eps * np.linalg.cond(A) ** 2
    assert np.all(relative_error(x, pinv_solution(A, b)) < bound)


@pytest.mark.parametrize("log_cond", range(4, 15))
def test_nearly_rank_deficient_matrices_give_the_pseudo_inverse_solution(log_cond):
    rng = np.random.default_rng(log_cond)
    A = conditioned(rng, 100, 8, 6, 10.0**log_cond)
    A[50:] *= rng.uniform(0.1, 100.0, size=(50, 1, 6))  # columns of unequal norms, as L's
    b = rng.normal(size=(100, 8))
    x, ok = lstsq(A, b)
    assert ok.all()
    err = relative_error(x, pinv_solution(A, b))
    fast = took_fast_path(A, b)
    cond = np.linalg.cond(A)
    assert np.all(cond[fast] < 1e5), "the fast path answered a matrix of condition above 1e5"
    assert np.all(err[fast] < FAST_PATH_RTOL), err[fast].max()
    assert np.all(err[~fast] < SVD_PATH_RTOL), err[~fast].max()
    if log_cond >= 6:
        assert not fast.any()


@pytest.mark.parametrize("rank", [0, 1, 3, 5])
def test_rank_deficient_matrices_are_solved_along_what_they_span(rank):
    """The defect this guards: a rank-deficient A was a failure (x = 0, ok False), not A^+ b."""
    rng = np.random.default_rng(rank)
    A = rng.normal(size=(60, 8, rank)) @ rng.normal(size=(60, rank, 6))
    A[:20, :, 4] = A[:20, :, 1]  # exactly repeated columns as well
    b = rng.normal(size=(60, 8))
    x, ok = lstsq(A, b)
    ref = pinv_solution(A, b)
    if rank == 0:  # A = 0: no motion at all for a nonzero b
        assert not ok.any() and (x == 0).all()
        return
    assert ok.all()
    np.testing.assert_allclose(x, ref, rtol=0, atol=SVD_PATH_RTOL * np.abs(ref).max())
    # Moore-Penrose: the residual is orthogonal to the range, x lies in the row space
    residual = np.einsum("bij,bj->bi", A, x) - b
    assert np.abs(np.einsum("bij,bi->bj", A, residual)).max() < 1e-9
    row_space = np.linalg.pinv(A) @ A
    np.testing.assert_allclose(np.einsum("bij,bj->bi", row_space, x), x, atol=1e-9)


def test_several_right_hand_sides_are_solved_as_one_each():
    rng = np.random.default_rng(3)
    A = conditioned(rng, 30, 8, 3, 1e8)
    A[:10] = rng.normal(size=(10, 8, 3))
    A[10:15, :, 2] = A[10:15, :, 0]
    b = rng.normal(size=(30, 2, 8))
    x, ok = lstsq(A, b)
    assert ok.all() and x.shape == (30, 2, 3)
    for k in range(2):
        x_k, _ = lstsq(A, b[:, k])
        assert identical(x[:, k], x_k)
        assert relative_error(x_k, pinv_solution(A, b[:, k])).max() < FAST_PATH_RTOL


def test_singular_values_at_the_threshold_are_dropped_as_pinv_drops_them():
    rng = np.random.default_rng(4)
    U = np.linalg.qr(rng.normal(size=(8, 8)))[0][:, :6]
    V = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    b = rng.normal(size=8)
    for tiny in (1e-13, 1e-16, 1e-18, 0.0):
        A = (U * [1.0, 0.5, 0.2, 0.1, 0.05, tiny]) @ V.T
        x, ok = lstsq(A, b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.pinv(A) @ b, rtol=SVD_PATH_RTOL)
        for rcond in (1e-10, 0.3):
            np.testing.assert_allclose(lstsq(A, b, rcond)[0], np.linalg.pinv(A, rcond) @ b, rtol=SVD_PATH_RTOL)


def test_failures_are_non_finite_input_zero_matrices_and_overflow_never_nan():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(9, 8, 6))
    b = rng.normal(size=(9, 8))
    A[0, 2, 3] = np.nan
    A[1, 0, 0] = np.inf
    b[2, 5] = -np.inf
    A[3] = 0.0
    A[4], b[4] = 0.0, 0.0  # nothing to move for: x = 0 and fine
    A[5] *= 1e-200  # A^T A underflows: the SVD answers
    A[6] *= 1e200  # A^T A overflows: the SVD answers
    A[7, :, 5] = 1e-320 * rng.normal(size=8)  # a subnormal column: kept, x overflows
    A[7, :, :5] = 0.0
    x, ok = lstsq(A, b)
    np.testing.assert_array_equal(ok, [False, False, False, False, True, True, True, False, True])
    assert (x[~ok] == 0).all() and (x[4] == 0).all() and np.isfinite(x).all()
    np.testing.assert_allclose(x[5:7], pinv_solution(A[5:7], b[5:7]), rtol=1e-12)


def test_wide_matrices_give_the_minimum_norm_solution():
    rng = np.random.default_rng(6)
    A = rng.normal(size=(10, 4, 6))
    b = rng.normal(size=(10, 4))
    x, ok = lstsq(A, b)
    assert ok.all()
    np.testing.assert_allclose(np.einsum("bij,bj->bi", A, x), b, atol=1e-12)
    np.testing.assert_allclose(x, pinv_solution(A, b), atol=1e-12)


def test_bad_shapes_and_thresholds_are_refused_with_what_was_received():
    with pytest.raises(ValueError, match=r"A must have shape .* got \(8,\)"):
        lstsq(np.ones(8), np.ones(8))
    with pytest.raises(ValueError, match=r"b must have shape \(\.\.\., 8\)"):
        lstsq(np.ones((8, 6)), np.ones(6))
    with pytest.raises(ValueError, match="rcond must be in"):
        lstsq(np.ones((8, 6)), np.ones(8), rcond=-1.0)


def mixed_batch(rng, size):
    """Well-conditioned, ill-conditioned, rank-deficient, zero and non-finite episodes, shuffled."""
    A = rng.normal(size=(size, 8, 6))
    kind = np.arange(size) % 6
    A[kind == 1] = conditioned(rng, int((kind == 1).sum()), 8, 6, 1e9)
    A[kind == 2, :, 3] = A[kind == 2, :, 0]
    A[kind == 3] = 0.0
    A[kind == 4, 1, 1] = np.nan
    A[kind == 5] = conditioned(rng, int((kind == 5).sum()), 8, 6, 3e4)
    order = rng.permutation(size)
    return A[order], rng.normal(size=(size, 8))


@pytest.mark.parametrize("seed", range(3))
def test_an_episode_is_its_row_of_any_batch_on_either_path_bit_for_bit(seed, monkeypatch):
    """More than FLOAT_BATCH ill-conditioned episodes take the SVD path on arrays, fewer on floats."""
    rng = np.random.default_rng(10 + seed)
    A, b = mixed_batch(rng, 48)
    x, ok = lstsq(A, b)
    for size in (1, 2, backends.FLOAT_BATCH, backends.FLOAT_BATCH + 1, 17):
        for start in range(0, 48 - size + 1, 7):
            rows = slice(start, start + size)
            x_rows, ok_rows = lstsq(A[rows], b[rows])
            assert identical(x_rows, x[rows]) and identical(ok_rows, ok[rows]), (size, start)
    for i in range(0, 48, 5):
        x_one, ok_one = lstsq(A[i], b[i])
        assert identical(x_one, x[i]) and ok_one == ok[i]
    monkeypatch.setattr(backends, "FLOAT_BATCH", 0)  # everything on arrays
    for i in range(0, 48, 5):
        x_one, ok_one = lstsq(A[i], b[i])
        assert identical(x_one, x[i]) and ok_one == ok[i]
    monkeypatch.setattr(backends, "FLOAT_BATCH", 48)  # everything on floats
    assert all(identical(p, q) for p, q in zip(lstsq(A, b), (x, ok)))


@settings(max_examples=30)
@given(st.integers(1, 6), st.integers(0, 2**32 - 1), st.floats(-12.0, 12.0))
def test_the_solution_meets_the_moore_penrose_conditions(rank, seed, log_scale):
    """Whatever the rank and the scale: A^T (A x - b) = 0 and x in the row space of A."""
    rng = np.random.default_rng(seed)
    A = (rng.normal(size=(8, rank)) @ rng.normal(size=(rank, 6))) * 10.0**log_scale
    b = rng.normal(size=8) * 10.0**log_scale
    x, ok = lstsq(A, b)
    assert ok
    u, s, vt = np.linalg.svd(A)
    kept = s > linalg.PINV_RCOND * s[0]
    normal = A.T @ (A @ x - b)
    assert np.linalg.norm(normal) <= 1e-9 * s[0] * np.linalg.norm(b)
    outside_row_space = vt[~kept] @ x
    assert np.linalg.norm(outside_row_space) <= 1e-9 * np.linalg.norm(x) + 1e-300

"""Small batched linear algebra, written elementwise over the batch.

Each episode's result is computed by the same sequence of floating-point operations
whatever the batch size, so a batch of one equals its slice of a batch of many, bit for
bit, and it is several times faster than LAPACK called once per small matrix.
"""

from __future__ import annotations

import math

import numpy as np

RCOND = 1e-10
"""A Cholesky pivot below RCOND times the largest diagonal of A^T A flags rank deficiency."""


def lstsq(A: np.ndarray, b: np.ndarray, rcond: float = RCOND) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares solutions x (..., n) of A x = b for A (..., m, n), b (..., m), m >= n.

    b may also hold k right-hand sides as (..., k, m), giving x (..., k, n) from one
    factorisation. Cholesky factorisation of the normal equations, i.e. ``x = A^+ b`` for A of
    full column rank. Returns ``(x, ok)``; where ``ok`` (...) is False, A is rank deficient
    (relative pivot below ``rcond``) or not finite, and x is 0 there, never NaN.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim < 2 or A.shape[-2] < A.shape[-1]:
        raise ValueError(f"A must have shape (..., m, n) with m >= n, got {A.shape}")
    if b.shape[-1:] != A.shape[-2:-1]:
        raise ValueError(f"b must have shape (..., {A.shape[-2]}) to match A {A.shape}, got {b.shape}")
    m, n = A.shape[-2:]
    multi = b.ndim == A.ndim
    n_rhs = b.shape[-2] if multi else 1
    batch = np.broadcast_shapes(A.shape[:-2], b.shape[:-2] if multi else b.shape[:-1])
    A = np.broadcast_to(A, batch + (m, n))
    b = np.broadcast_to(b if multi else b[..., None, :], batch + (n_rhs, m))
    if math.prod(batch) == 1:
        x, ok = _lstsq_one(A.reshape(m, n).T.tolist(), b.reshape(n_rhs, m).tolist(), rcond)
        x, ok = np.array(x).reshape(batch + (n_rhs, n)), np.full(batch, ok)
    else:
        # Batch-last copies: every product below is a contiguous vector operation over episodes.
        At = np.moveaxis(A.reshape(-1, m, n), 0, -1).copy()  # (m, n, B)
        bt = np.swapaxes(np.moveaxis(b.reshape(-1, n_rhs, m), 0, -1), 0, 1).copy()  # (m, k, B)
        M = [[_dot(At[:, i], At[:, j]) if j <= i else None for j in range(n)] for i in range(n)]
        y = [_dot(At[:, i], bt) for i in range(n)]
        scale = np.max(np.stack([M[i][i] for i in range(n)]), axis=0)
        ok = np.isfinite(scale) & (scale > 0) & np.all(np.isfinite(np.stack(y)), axis=(0, 1))
        L, ok = _cholesky(M, ok, rcond * np.where(ok, scale, 1.0), np.where, np.sqrt)
        x = np.where(ok, np.stack(_substitute(L, y)), 0.0)  # (n, k, B)
        x, ok = np.moveaxis(x, (0, 1), (-1, -2)).reshape(batch + (n_rhs, n)), ok.reshape(batch)
    return (x if multi else x[..., 0, :]), ok


def _lstsq_one(cols: list, rhs: list, rcond: float) -> tuple[list, bool]:
    """One episode (a node's call) on Python floats: columns of A (n lists of m), right-hand sides
    (k lists of m) -> (x as k lists of n, ok). The vector path's operations in the same order, so
    bit-identical to it, and ~20x faster than numpy on length-1 arrays."""
    n = len(cols)
    M = [[_dot(cols[i], cols[j]) if j <= i else None for j in range(n)] for i in range(n)]
    ys = [[_dot(cols[i], r) for i in range(n)] for r in rhs]
    scale = max(M[i][i] for i in range(n))
    ok = all(math.isfinite(M[i][i]) for i in range(n)) and scale > 0 and all(math.isfinite(v) for y in ys for v in y)
    L, ok = _cholesky(M, ok, rcond * (scale if ok else 1.0), lambda c, a, b: a if c else b, math.sqrt)
    return ([_substitute(L, y) for y in ys] if ok else [[0.0] * n for _ in ys]), ok


def _cholesky(M, ok, floor, where, sqrt):
    """Lower factor L (nested lists) of M (lower triangle as nested lists, entries (B,) arrays or
    floats); ``ok`` cleared where a pivot falls below ``floor``."""
    n = len(M)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j][j]
        for k in range(j):
            d = d - L[j][k] * L[j][k]
        ok = ok & (d > floor)
        L[j][j] = sqrt(where(ok, d, 1.0))
        for i in range(j + 1, n):
            s = M[i][j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / L[j][j]
    return L, ok


def _substitute(L, y):
    """x with L L^T x = y, by forward then back substitution (entries arrays or floats)."""
    n = len(L)
    z = [None] * n
    for i in range(n):
        s = y[i]
        for k in range(i):
            s = s - L[i][k] * z[k]
        z[i] = s / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        s = z[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s / L[i][i]
    return x


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over the first axis of a * b, in a fixed sequential order (np.sum's pairwise
    order depends on the memory layout, hence on the batch size)."""
    s = a[0] * b[0]
    for k in range(1, len(a)):
        s = s + a[k] * b[k]
    return s

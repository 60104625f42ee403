"""Small batched linear algebra, written elementwise over the batch.

Each episode's result is computed by the same sequence of floating-point operations whatever the
batch size and backend (vs_core.backends), so a batch of one equals its slice of a batch of many,
bit for bit, and it is several times faster than LAPACK called once per small matrix.
"""

from __future__ import annotations

import numpy as np

from vs_core import backends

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
    multi = b.ndim == A.ndim
    if not multi:
        b = b[..., None, :]
    batch = np.broadcast_shapes(A.shape[:-2], b.shape[:-2])
    xp, (x, ok) = backends.run(_lstsq, batch, [(A, 2), (b, 2)], rcond)
    x, ok = xp.pack(x), xp.pack(ok, bool)
    return (x if multi else x[..., 0, :]), ok


def _lstsq(xp, A: list, b: list, rcond: float) -> tuple[list, object]:
    """``lstsq`` on trees (vs_core.backends): A as m rows of n, b as k right-hand sides of m ->
    (x as k solutions of n, ok)."""
    cols = [list(c) for c in zip(*A)]
    n = len(cols)
    M = [[_dot(cols[i], cols[j]) if j <= i else None for j in range(n)] for i in range(n)]
    y = [[_dot(cols[i], r) for i in range(n)] for r in b]
    diagonal = [M[i][i] for i in range(n)]
    scale = diagonal[0]
    for d in diagonal[1:]:
        scale = xp.maximum(scale, d)
    ok = xp.all_finite(diagonal) & (scale > 0.0) & xp.all_finite(v for rhs in y for v in rhs)
    L, ok = _cholesky(xp, M, ok, rcond * xp.where(ok, scale, 1.0))
    zero = [0.0] * n
    return [xp.where(ok, _substitute(L, rhs), zero) for rhs in y], ok


def _cholesky(xp, M, ok, floor):
    """Lower factor L (nested lists) of M (its lower triangle as nested lists); ``ok`` cleared
    where a pivot falls below ``floor``."""
    n = len(M)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j][j]
        for k in range(j):
            d = d - L[j][k] * L[j][k]
        ok = ok & (d > floor)
        L[j][j] = xp.sqrt(xp.where(ok, d, 1.0))
        for i in range(j + 1, n):
            s = M[i][j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / L[j][j]
    return L, ok


def _substitute(L, y):
    """x with L L^T x = y, by forward then back substitution."""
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


def _dot(a: list, b: list):
    """Sum of a[k] * b[k] in a fixed sequential order (np.sum's pairwise order depends on the
    memory layout, hence on the batch size)."""
    s = a[0] * b[0]
    for k in range(1, len(a)):
        s = s + a[k] * b[k]
    return s

"""The Moore-Penrose pseudo-inverse solve of the control laws, batched over episodes.

``lstsq`` returns ``x = A^+ b`` (docs/spec.md "Pseudo-inverse"), the paper's ``J^+ e`` (eq. 3).
Most episodes take the fast path, a Cholesky factorisation of the normal equations written
elementwise over the batch (several times faster than LAPACK called once per small matrix); the
few whose matrix is rank deficient or poorly conditioned take an exact pseudo-inverse from
LAPACK's SVD, one matrix at a time. Either way each episode's result is computed by the same
sequence of floating-point operations whatever its batch and backend (vs_core.backends), so a
batch of one equals its row of a batch of many, bit for bit.
"""

from __future__ import annotations

import functools
import math
import operator

import numpy as np

from vs_core import backends

PINV_RCOND = 1e-15
"""Singular values at or below PINV_RCOND times the largest are dropped (numpy.linalg.pinv's default)."""

CONDITION_LIMIT = 1e10
"""The fast path answers where ``trace(A^T A) trace((A^T A)^-1)``, an upper bound of the condition
number of A^T A, is below CONDITION_LIMIT: then A has full column rank and a condition number
below 1e5, and the normal equations lose at most about 6 of the 16 digits."""

_PIVOT_FLOOR = 1e-10
"""A Cholesky pivot of A^T A at or below _PIVOT_FLOOR times its largest diagonal entry leaves
the fast path before the bound is computed (its square root would be meaningless)."""

_NORMAL_SCALE = float(np.finfo(np.float64).tiny) / _PIVOT_FLOOR
"""The fast path also needs the largest diagonal of A^T A above this: pivots compared with
_PIVOT_FLOOR times it are then normal numbers, not subnormals that lost their precision."""


def lstsq(A: np.ndarray, b: np.ndarray, rcond: float = PINV_RCOND) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-norm least-squares solutions x = A^+ b (..., n) for A (..., m, n), b (..., m).

    A^+ is the Moore-Penrose pseudo-inverse with the singular values at or below ``rcond`` times
    the largest dropped, as ``numpy.linalg.pinv(A, rcond)``: a rank-deficient A is solved along
    the directions it has. b may also hold k right-hand sides as (..., k, m), giving x (..., k, n).
    Returns ``(x, ok)``; ``ok`` (...) is False, and x is 0 there (never NaN), where A or b is not
    finite, where A^+ is zero (A = 0) while b is not, or where x overflows.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim < 2 or 0 in A.shape[-2:]:
        raise ValueError(f"A must have shape (..., m, n) with m, n >= 1, got {A.shape}")
    if b.shape[-1:] != A.shape[-2:-1]:
        raise ValueError(f"b must have shape (..., {A.shape[-2]}) to match A {A.shape}, got {b.shape}")
    if not (math.isfinite(rcond) and 0.0 <= rcond < 1.0):
        raise ValueError(f"rcond must be in [0, 1), got {rcond!r}")
    multi = b.ndim == A.ndim
    if not multi:
        b = b[..., None, :]
    batch = backends.broadcast_shapes(A.shape[:-2], b.shape[:-2])
    size = math.prod(batch)
    x = None
    if A.shape[-2] >= A.shape[-1]:
        if 0 < size <= backends.FLOAT_BATCH and A.shape[-1] <= _UNROLLED_MAX_N:
            x, fast = _fast_path_on_floats(A, b, batch)  # None where Python raises and IEEE gives inf or NaN
        if x is None:
            xp, (x, fast) = backends.run(_normal_equations, batch, [(A, 2), (b, 2)])
            x, fast = xp.pack(x), xp.pack(fast, bool)
    else:  # wide: A^T A is singular
        x, fast = np.zeros(batch + b.shape[-2:-1] + A.shape[-1:]), np.zeros(batch, bool)
    ok = fast.copy()
    if not (fast.item() if size == 1 else fast.all()):
        _pseudo_inverse_where(~fast, A, b, batch, rcond, x, ok)
    return (x if multi else x[..., 0, :]), ok


def _fast_path_on_floats(A: np.ndarray, b: np.ndarray, batch: tuple) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``_normal_equations`` of a small batch, episode by episode, its every operation in the same order:
    the dot products as numpy's elementwise products summed by ``np.add.accumulate`` along m (sequential,
    as ``_dot``), the rest on Python floats by ``_unrolled_fast_path``. A (batch'..., m, n), b (batch'..., k,
    m) -> (x (batch..., k, n), fast (batch...)), or (None, None) where Python raises (then the backends'
    route, whose arrays give IEEE's inf or NaN)."""
    m, n = A.shape[-2:]
    k = b.shape[-2]
    if A.shape[:-2] != batch:
        A = np.broadcast_to(A, batch + (m, n))
    if b.shape[:-2] != batch:
        b = np.broadcast_to(b, batch + (k, m))
    xs, flags = [], []
    try:
        if m <= _UNROLLED_MAX_M:
            solve = _unrolled_fast_path(n, k, m)
            xs = [solve(A_e + b_e) for A_e, b_e in zip(A.reshape(-1, m * n).tolist(), b.reshape(-1, k * m).tolist())]
        else:
            solve = _unrolled_fast_path(n, k)
            for A_e, b_e in zip(A.reshape(-1, m, n), b.reshape(-1, k, m)):
                columns = A_e.T
                # products[i, j] = column i times row j of (columns, b), summed along m: A^T A, then A^T b
                products = columns[:, None, :] * np.concatenate((columns, b_e))
                xs.append(solve(np.add.accumulate(products, axis=-1)[..., -1].ravel().tolist()))
    except (ZeroDivisionError, ValueError):
        return None, None
    flags = [x is not None for x in xs]
    xs = [[[0.0] * n] * k if x is None else x for x in xs]
    return np.array(xs).reshape(batch + (k, n)), np.array(flags).reshape(batch)


def _pseudo_inverse_where(where, A, b, batch, rcond, x, ok):
    """x and ok, in place, where ``where`` (batch): A^+ b from the SVD of each finite A."""
    flat = (-1,)
    x, ok = x.reshape(flat + x.shape[len(batch):], copy=False), ok.reshape(flat, copy=False)  # views: written
    where = where.reshape(flat)
    A = np.broadcast_to(A, batch + A.shape[-2:]).reshape(flat + A.shape[-2:])
    b = np.broadcast_to(b, batch + b.shape[-2:]).reshape(flat + b.shape[-2:])
    finite = np.isfinite(A[where]).all(axis=(-2, -1)) & np.isfinite(b[where]).all(axis=(-2, -1))
    todo = np.flatnonzero(where)[finite]
    x[where] = 0.0
    ok[where] = False
    if todo.size:
        u, s, vt = np.linalg.svd(A[todo], full_matrices=False)  # LAPACK, one matrix at a time
        xp, (x_svd, finite) = backends.run(_svd_solve, todo.shape, [(u, 2), (s, 1), (vt, 2), (b[todo], 2)], rcond)
        moves = (s[:, 0] > 0.0) | (b[todo] == 0.0).all(axis=(-2, -1))  # A = 0 gives no motion
        x[todo], ok[todo] = xp.pack(x_svd), xp.pack(finite, bool) & moves


def _normal_equations(xp, A: list, b: list) -> tuple[list, object]:
    """The fast path on trees (vs_core.backends): A as m rows of n, b as k right-hand sides of m ->
    (x as k solutions of n, fast); where not ``fast`` the caller takes the SVD path."""
    cols = [list(c) for c in zip(*A)]
    n = len(cols)
    M = [[_dot(cols[i], cols[j]) if j <= i else None for j in range(n)] for i in range(n)]
    y = [[_dot(cols[i], r) for i in range(n)] for r in b]
    diagonal = [M[i][i] for i in range(n)]
    scale = diagonal[0]
    for d in diagonal[1:]:
        scale = xp.maximum(scale, d)
    fast = xp.all_finite(diagonal) & (scale > _NORMAL_SCALE) & xp.all_finite(v for rhs in y for v in rhs)
    L, fast = _cholesky(xp, M, fast, _PIVOT_FLOOR * xp.where(fast, scale, 1.0))
    fast = fast & (_sum(diagonal) * _trace_of_inverse(L) < CONDITION_LIMIT)
    x = [_substitute(L, rhs) for rhs in y]
    fast = fast & xp.all_finite(v for solution in x for v in solution)
    zero = [0.0] * n
    return [xp.where(fast, solution, zero) for solution in x], fast


_UNROLLED_MAX_N = 8
"""Largest n whose fast path on floats runs as generated straight-line code (its size grows as n^3)."""
_UNROLLED_MAX_M = 32
"""Largest m whose dot products are part of that code (else numpy's); its size grows as n^2 m."""


@functools.cache
def _unrolled_fast_path(n: int, k: int, m: int | None = None):
    """The fast path for n unknowns and k right-hand sides as one generated function of straight-line
    float arithmetic (no loops, no list indexing), ``solve(s)`` -> x as k solutions of n, or None where
    ``_normal_equations`` clears ``fast``. s: the n (n + k) dot products of column i of A with row j of
    (A^T, b), row by row (A^T A, then A^T b, in each row); given m, the m n entries of A then the k m of
    b instead, row by row, and the dot products are computed as ``_dot`` does. Each expression is
    written as the loops of ``_dot``, ``_cholesky``, ``_trace_of_inverse`` and ``_substitute`` compute
    it (Python evaluates ``a - b * c - d * e`` as ``(a - b * c) - d * e``), so its value is theirs bit
    for bit; a pivot or bound that fails returns at once."""
    def terms(head, products, op):
        return head + "".join(f" {op} {p}" for p in products)

    # M's upper triangle (the same products, summed alike) is unpacked, never read
    sums = [f"m{i}_{j}" if j < n else f"y{j - n}_{i}" for i in range(n) for j in range(n + k)]
    y = [f"y{r}_{i}" for r in range(k) for i in range(n)]
    diagonal = [f"m{i}_{i}" for i in range(n)]
    if m is None:
        code = ["def solve(s):", f"    {', '.join(sums)}, = s"]
    else:
        a = [[f"a{q}_{i}" for i in range(n)] for q in range(m)]
        rhs = [[f"b{r}_{q}" for q in range(m)] for r in range(k)]
        code = ["def solve(s):", f"    {', '.join(v for row in a + rhs for v in row)}, = s"]
        code += [f"    m{i}_{j} = {' + '.join(f'{a[q][i]} * {a[q][j]}' for q in range(m))}"
                 for i in range(n) for j in range(i + 1)]
        code += [f"    y{r}_{i} = {' + '.join(f'{a[q][i]} * {rhs[r][q]}' for q in range(m))}"
                 for r in range(k) for i in range(n)]
    code += [
        f"    if not (all(map(isfinite, ({', '.join(diagonal)},))) and all(map(isfinite, ({', '.join(y)},)))):",
        "        return None",
        f"    scale = max(({', '.join(diagonal)},))",
        "    if not scale > NORMAL_SCALE:",
        "        return None",
        "    floor = PIVOT_FLOOR * scale",
    ]
    for j in range(n):  # _cholesky
        code += [f"    d = {terms(f'm{j}_{j}', [f'l{j}_{q} * l{j}_{q}' for q in range(j)], '-')}",
                 "    if not d > floor:",
                 "        return None",
                 f"    l{j}_{j} = sqrt(d)"]
        code += [f"    l{i}_{j} = ({terms(f'm{i}_{j}', [f'l{i}_{q} * l{j}_{q}' for q in range(j)], '-')}) / l{j}_{j}"
                 for i in range(j + 1, n)]
    for j in range(n):  # _trace_of_inverse: W = L^-1 column by column
        code.append(f"    w{j}_{j} = 1.0 / l{j}_{j}")
        code += [f"    w{i}_{j} = -({terms(f'l{i}_{j} * w{j}_{j}', [f'l{i}_{q} * w{q}_{j}' for q in range(j + 1, i)], '+')})"
                 f" / l{i}_{i}" for i in range(j + 1, n)]
    squares = [f"w{i}_{j} * w{i}_{j}" for j in range(n) for i in range(j, n)]
    code += [f"    trace = {terms(squares[0], squares[1:], '+')}",
             f"    if not ({terms(diagonal[0], diagonal[1:], '+')}) * trace < CONDITION_LIMIT:",
             "        return None"]
    for r in range(k):  # _substitute
        code += [f"    z{r}_{i} = ({terms(f'y{r}_{i}', [f'l{i}_{q} * z{r}_{q}' for q in range(i)], '-')}) / l{i}_{i}"
                 for i in range(n)]
        code += [f"    x{r}_{i} = ({terms(f'z{r}_{i}', [f'l{q}_{i} * x{r}_{q}' for q in range(i + 1, n)], '-')}) / l{i}_{i}"
                 for i in reversed(range(n))]
    x = [[f"x{r}_{i}" for i in range(n)] for r in range(k)]
    code += [f"    x = [{', '.join('[' + ', '.join(row) + ']' for row in x)}]",
             f"    if not all(map(isfinite, ({', '.join(v for row in x for v in row)},))):",
             "        return None",
             "    return x"]
    namespace = {"isfinite": math.isfinite, "sqrt": math.sqrt, "NORMAL_SCALE": _NORMAL_SCALE,
                 "PIVOT_FLOOR": _PIVOT_FLOOR, "CONDITION_LIMIT": CONDITION_LIMIT}
    exec(compile("\n".join(code), f"<lstsq fast path n={n} k={k}>", "exec"), namespace)
    return namespace["solve"]


def _trace_of_inverse(L):
    """trace((L L^T)^-1), the squared Frobenius norm of L^-1 (L lower triangular, nested lists)."""
    n = len(L)
    squares = []
    for j in range(n):
        column = [1.0 / L[j][j]]  # W = L^-1, column j from row j down
        for i in range(j + 1, n):
            s = L[i][j] * column[0]
            for k in range(j + 1, i):
                s = s + L[i][k] * column[k - j]
            column.append(-s / L[i][i])
        squares.extend(w * w for w in column)
    return _sum(squares)


def _svd_solve(xp, u: list, s: list, vt: list, b: list, rcond: float) -> tuple[list, object]:
    """A^+ b on trees from A = U diag(s) V^T: u as m rows of r, s the r singular values in
    descending order, vt as r rows of n, b as k right-hand sides of m -> (x as k solutions of n,
    finite); x is 0 where not finite."""
    u_cols = [list(c) for c in zip(*u)]
    kept = [s_i > rcond * s[0] for s_i in s]
    inverse = [xp.where(k, 1.0 / xp.where(k, s_i, 1.0), 0.0) for k, s_i in zip(kept, s)]
    x = []
    for rhs in b:
        c = [_dot(u_i, rhs) * inv for u_i, inv in zip(u_cols, inverse)]
        x.append([_dot(column, c) for column in zip(*vt)])
    finite = xp.all_finite(v for solution in x for v in solution)
    return xp.where(finite, x, [[0.0] * len(vt[0])] * len(b)), finite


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


def _sum(xs: list):
    """Sequential sum of the list ``xs``."""
    s = xs[0]
    for x in xs[1:]:
        s = s + x
    return s


def _dot(a: list, b: list):
    """Sum of a[k] * b[k] in a fixed sequential order (np.sum's pairwise order depends on the
    memory layout, hence on the batch size)."""
    products = map(operator.mul, a, b)
    s = next(products)
    for p in products:
        s = s + p
    return s

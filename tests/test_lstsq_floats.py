"""vs_core.linalg's fast path on Python floats (a small batch, a controller's batch of one): its generated
straight-line dot products (or numpy's), Cholesky, condition bound and substitution give every episode the
bits of the loops on floats and of its row of a batch of 8192 on arrays, on random and the laws' matrices."""

import numpy as np
import pytest

from bits import identical
from vs_core import backends, linalg
from vs_core.camera import interaction_matrix
from vs_core.control import PCSH_XY

pytestmark = pytest.mark.unit


def random_problems(rng, size, m, n, k):
    """A (size, m, n) over ten decades of column scales (some off the fast path), b (size, k, m)."""
    A = rng.normal(size=(size, m, n)) * 10.0 ** rng.uniform(-5.0, 5.0, size=(size, 1, n))
    A[::97, :, -1] = A[::97, :, 0] * (1.0 + 1e-9)  # nearly rank deficient: the bound fails
    A[1::211] *= 1e-160  # A^T A below the normal scale
    b = rng.normal(size=(size, k, m))
    b[3::401, 0, 0] = np.inf
    return A, b


def interaction_problems(rng, size):
    """IBVS's L (size, 8, 6) with e (size, 1, 8) and PC&SH's L_xy (size, 8, 4) with (e, coupling) (size, 2, 8)
    of four points around the image centre at 0.3-3 m (some nearly collinear)."""
    f = rng.uniform(-400.0, 400.0, size=(size, 4, 2))
    f[::50, 2] = f[::50, 0] + 1e-7 * (f[::50, 1] - f[::50, 0])
    z = rng.uniform(0.3, 3.0, size=(size, 4))
    L = interaction_matrix(f, z)
    e = rng.normal(size=(size, 1, 8)) * 30.0
    return [(L, e), (L[..., PCSH_XY], np.concatenate([e, rng.normal(size=(size, 1, 8))], axis=1))]


class LoopFloats(backends.Floats):
    """The float backend, under another name."""


def generic_floats(A, b):
    """_normal_equations's loops on floats, for one episode (A (m, n), b (k, m))."""
    return linalg._normal_equations(LoopFloats((1,)), A.tolist(), b.tolist())


def unrolled(A, b):
    """The unrolled fast path of one episode: (x (k, n), fast)."""
    x, fast = linalg._fast_path_on_floats(A[None], b[None], (1,))
    return x[0], bool(fast[0])


def check(A, b, rows):
    x, ok = linalg.lstsq(A, b)  # 8192 on arrays
    assert ok.any() and not ok.all()  # both paths taken
    for i in rows:
        x_one, ok_one = linalg.lstsq(A[i], b[i])
        assert identical(x_one, x[i]) and ok_one == ok[i], i
        got, fast = unrolled(A[i], b[i])
        want, want_fast = generic_floats(A[i], b[i])
        assert fast == want_fast and identical(got, np.array(want)), i


@pytest.fixture(params=["unrolled dots", "numpy dots"])
def dots(request, monkeypatch):
    """Either route of the dot products (numpy's above _UNROLLED_MAX_M)."""
    if request.param == "numpy dots":
        monkeypatch.setattr(linalg, "_UNROLLED_MAX_M", 0)


@pytest.mark.parametrize("m, n, k", [(8, 6, 1), (8, 4, 2), (8, 3, 2), (3, 3, 1), (12, 8, 3), (1, 1, 1), (40, 6, 1)])
def test_random_problems_give_the_loops_and_the_batch_bit_for_bit(m, n, k, dots):
    rng = np.random.default_rng(m * 100 + n * 10 + k)
    A, b = random_problems(rng, 8192, m, n, k)
    check(A, b, range(0, 8192, 37))


def test_the_laws_matrices_give_the_loops_and_the_batch_bit_for_bit(dots):
    rng = np.random.default_rng(7)
    for A, b in interaction_problems(rng, 8192):
        x, ok = linalg.lstsq(A, b)
        assert ok.mean() > 0.9
        for i in range(0, 8192, 41):
            x_one, ok_one = linalg.lstsq(A[i], b[i])
            assert identical(x_one, x[i]) and ok_one == ok[i], i
            got, fast = unrolled(A[i], b[i])
            want, want_fast = generic_floats(A[i], b[i])
            assert fast == want_fast and identical(got, np.array(want)), i


def test_the_unrolled_path_runs_on_floats_up_to_its_size_and_the_loops_beyond(monkeypatch):
    calls = []
    fast_path = linalg._fast_path_on_floats
    monkeypatch.setattr(linalg, "_fast_path_on_floats",
                        lambda A, b, batch: calls.append(A.shape[-1]) or fast_path(A, b, batch))
    rng = np.random.default_rng(3)
    for n in (linalg._UNROLLED_MAX_N, linalg._UNROLLED_MAX_N + 1):
        A, b = rng.normal(size=(20, n + 3, n)), rng.normal(size=(20, n + 3))
        x, ok = linalg.lstsq(A, b)
        assert ok.all()
        above = slice(3, 4 + backends.FLOAT_BATCH)
        one = [linalg.lstsq(A[i], b[i]) for i in range(3)] + [linalg.lstsq(A[above], b[above])]
        assert all(identical(xi, x[i]) for i, (xi, _) in enumerate(one[:3]))
        assert identical(one[3][0], x[above])
    assert calls == [linalg._UNROLLED_MAX_N] * 3  # not n + 1, not a batch above FLOAT_BATCH

"""vs_core.backends: the Python-float primitives round and order special values as numpy does,
and each two-backend algorithm gives an episode the same bits on either backend, at every batch
size around the hand-over (``FLOAT_BATCH``). The homography's algorithms are covered episode by
episode in test_homography_scalar.py; here interaction_matrix and lstsq."""

import collections
import itertools
import math

import numpy as np
import pytest

from bits import identical
from vs_core import backends, linalg
from vs_core.camera import interaction_matrix
from vs_core.linalg import lstsq

pytestmark = pytest.mark.unit

SPECIAL = [0.0, -0.0, 1.0, -1.0, 2.5, -2.5, 5e-324, 1e308, math.inf, -math.inf, math.nan]


def test_identical_tells_the_sign_of_zero_and_nan():
    assert identical(np.array([0.0, np.nan]), np.array([0.0, np.nan]))
    assert not identical(np.array([0.0]), np.array([-0.0]))
    assert not identical(np.array([np.nan]), np.array([1.0]))


@pytest.mark.parametrize("name", ["minimum", "maximum", "copysign"])
def test_binary_float_primitives_equal_numpy_on_special_values(name):
    fl, ar = getattr(backends.Floats, name), getattr(backends.Arrays, name)
    for a, b in itertools.product(SPECIAL, repeat=2):
        got, want = fl(a, b), ar(np.float64(a), np.float64(b))
        assert isinstance(got, float) and identical(got, want), (name, a, b, got, want)


@pytest.mark.parametrize("name", ["abs", "sqrt", "isfinite", "not_"])
def test_unary_float_primitives_equal_numpy_or_raise_where_numpy_gives_nan(name):
    fl, ar = getattr(backends.Floats, name), getattr(backends.Arrays, name)
    for a in SPECIAL:
        with np.errstate(invalid="ignore"):
            want = ar(np.float64(a))
        if name == "sqrt" and a < 0.0:
            assert np.isnan(want)
            with pytest.raises(ValueError):  # run's cue to take the array backend
                fl(a)
        else:
            assert identical(fl(a), want), (name, a)


def test_float_argmin_equals_numpy_first_nan_else_first_minimum():
    for xs in itertools.product(SPECIAL[:4] + SPECIAL[-3:], repeat=3):
        assert backends.Floats.argmin(list(xs)) == np.argmin(np.array(xs)), xs


@pytest.fixture
def paths(monkeypatch):
    """Counts backends.run's calls by (algorithm, backend that returned the result)."""
    counts = collections.Counter()
    run = backends.run

    def counting(algorithm, batch, inputs, *args):
        xp, out = run(algorithm, batch, inputs, *args)
        counts[algorithm.__name__, type(xp).__name__] += 1
        return xp, out

    monkeypatch.setattr(backends, "run", counting)
    fast_path = linalg._fast_path_on_floats

    def counting_fast_path(A, b, batch):  # lstsq's normal equations on floats, outside run
        out = fast_path(A, b, batch)
        counts["_normal_equations", "Floats"] += out[0] is not None
        return out

    monkeypatch.setattr(linalg, "_fast_path_on_floats", counting_fast_path)
    return counts


def interaction_inputs(rng, size):
    f = rng.normal(size=(size, 5, 2)) * 100.0
    f[1, 2] = 0.0
    f[2, 0, 1] = -0.0
    f[6, 3, 0] = np.inf
    z = rng.uniform(0.3, 3.0, size=(size, 5))
    z[4, 0], z[5, 2], z[8, 1] = np.nan, -1.0, -0.0
    return f, z


def lstsq_inputs(rng, size, k):
    A = rng.normal(size=(size, 8, 6))
    A[1, :, 5] = A[1, :, 0]  # rank deficient: the SVD path
    A[2, 3, 1] = np.nan
    A[3, 0, 0] = np.inf
    A[4] = 0.0
    A[5] *= 1e-200  # A^T A underflows: the SVD path
    A[7] *= 1e200  # A^T A overflows: the SVD path
    A[9, :, 2] = A[9, :, 1] * (1.0 + 1e-12)  # nearly rank deficient: the SVD path
    b = rng.normal(size=(size, k, 8) if k else (size, 8))
    b[10, ..., 2] = np.nan
    return A, b


def algorithms(rng):
    """(name, function, inputs of 24 episodes with the batch axis first, the first algorithm it runs)."""
    return [
        ("interaction_matrix", interaction_matrix, interaction_inputs(rng, 24), "_interaction_rows"),
        ("lstsq, one rhs", lstsq, lstsq_inputs(rng, 24, 0), "_normal_equations"),
        ("lstsq, two rhs", lstsq, lstsq_inputs(rng, 24, 2), "_normal_equations"),
    ]


def as_list(out):
    return list(out) if isinstance(out, tuple) else [out]


@pytest.mark.parametrize("case", range(3))
def test_every_small_batch_equals_its_rows_of_a_large_one_on_either_backend(case, monkeypatch, paths):
    name, fn, inputs, first = algorithms(np.random.default_rng(20 + case))[case]
    hand_over = backends.FLOAT_BATCH
    many = as_list(fn(*inputs))
    assert paths[first, "Arrays"] == 1 and not paths[first, "Floats"]
    for size in range(1, hand_over + 2):
        for start in (0, 5, 24 - size):
            rows = slice(start, start + size)
            small = as_list(fn(*(x[rows] for x in inputs)))
            assert all(identical(a, b[rows]) for a, b in zip(small, many, strict=True)), (name, size, start)
    # every batch the default gave to floats, on arrays instead; and all 24 episodes on floats
    monkeypatch.setattr(backends, "FLOAT_BATCH", 0)
    for size in range(1, 8):
        small = as_list(fn(*(x[:size] for x in inputs)))
        assert all(identical(a, b[:size]) for a, b in zip(small, many, strict=True)), (name, size)
    monkeypatch.setattr(backends, "FLOAT_BATCH", 24)
    assert all(identical(a, b) for a, b in zip(as_list(fn(*inputs)), many, strict=True)), name
    floats = paths[first, "Floats"]
    if name == "interaction_matrix":  # a batch with row 8's zero depth runs on arrays
        assert 0 < floats < 3 * hand_over + 1
    else:
        assert floats == 3 * hand_over + 1


def test_a_zero_depth_runs_its_call_on_arrays_and_gives_inf(paths):
    f = np.array([[[10.0, 20.0], [-30.0, 5.0]]])
    L = interaction_matrix(f, np.array([[1.0, 0.0]]))
    assert paths["_interaction_rows", "Arrays"] == 1 and not paths["_interaction_rows", "Floats"]
    assert np.isinf(L[0, 2:4, :3]).sum() == 4 and np.isfinite(L[0, 2:4, 3:]).all() and np.isfinite(L[0, :2]).all()
    assert identical(L[0, :2], interaction_matrix(f[:, :1], np.array([[1.0]]))[0])
    assert paths["_interaction_rows", "Floats"] == 1


def test_lstsq_on_floats_flags_what_the_arrays_flag(paths):
    A, b = lstsq_inputs(np.random.default_rng(5), 12, 0)
    x, ok = lstsq(A, b)
    # not finite (2, 3, 10), zero (4); the rank-deficient and under- or overflowing ones are solved
    np.testing.assert_array_equal(np.flatnonzero(~ok), [2, 3, 4, 10])
    assert (x[~ok] == 0.0).all()
    np.testing.assert_allclose(x[ok], np.einsum("bij,bj->bi", np.linalg.pinv(A[ok]), b[ok]), rtol=1e-9, atol=1e-12)
    assert paths["_svd_solve", "Floats"] == 1  # the five finite ones off the fast path (1, 4, 5, 7, 9), as one batch
    x_one, ok_one = zip(*(lstsq(A[i], b[i]) for i in range(12)))
    assert paths["_normal_equations", "Floats"] == 12 and paths["_svd_solve", "Floats"] == 1 + 5
    np.testing.assert_array_equal(ok_one, ok)
    assert all(identical(a, x[i]) for i, a in enumerate(x_one))

"""The small-batch path of vs_core.homography (Python floats, episode by episode: a controller
node's batch of one) against the batched path (numpy arrays): equal row by row, bit for bit, for
estimate, decompose, select, the fused step, and the 2.5D and KD laws over multi-step episodes
with their states carried.

``identical`` is exact: same shape, dtype, values, NaN positions and signs of zeros. Inputs mix
noisy and noise-free scenes with near-degenerate and degenerate ones (NaN, inf, coincident,
collinear, mirrored, pure rotations, extreme scales), so every branch of the algorithms runs.
"""

import collections
import math

import numpy as np
import pytest

from bits import identical
from vs_core import backends, control, engine, gains, tasks
from vs_core import homography as hg
from vs_core.camera import project
from vs_core.geometry import axis_rotation, make_pose, se3_exp, so3_exp
from vs_core.scene import Scene, camera_points

pytestmark = pytest.mark.unit

FOCAL = 780.0
E3 = np.array([0.0, 0.0, 1.0])


def assert_rows_identical(one, many, i, what):
    """``one`` (the batch-of-one result for row i, leading axis of length 1 or none) against row i."""
    for k, (a, b) in enumerate(zip(one, many)):
        assert identical(a, b[i]), f"{what}[{k}], row {i}: {a!r} != {b[i]!r}"


@pytest.fixture
def runs(monkeypatch):
    """Counts the runs of vs_core.homography's algorithms by path: "floats" (a small batch,
    episode by episode on Python floats), "fallback" (a small batch that Python raised on, run on
    arrays instead) and "arrays" (larger batches)."""
    counts = collections.Counter()
    run = backends.run

    def counting(algorithm, batch, inputs, *args):
        xp, out = run(algorithm, batch, inputs, *args)
        if algorithm.__module__ == hg.__name__:
            small = 0 < math.prod(batch) <= backends.FLOAT_BATCH
            counts["floats" if isinstance(xp, backends.Floats) else "fallback" if small else "arrays"] += 1
        return xp, out

    monkeypatch.setattr(backends, "run", counting)
    return counts


# ---------------------------------------------------------------------------------------------
# inputs

KINDS = (
    "noisy", "exact", "very noisy", "nan", "inf", "coincident", "collinear", "three collinear",
    "mirrored", "identity", "rotation about z", "180 deg about z", "tiny", "huge", "near coincident",
    "along the axis", "degenerate goal",
)


def features(rng, n_points, size):
    """(f, f_star, kind) of ``size`` correspondences (N = n_points), cycling through ``KINDS``."""
    f, f_star, kinds = [], [], []
    for i in range(size):
        kind = KINDS[i % len(KINDS)]
        angles = 2 * np.pi * np.arange(n_points) / n_points + rng.uniform(-0.3, 0.3, n_points)
        radii = rng.uniform(0.03, 0.06, n_points)
        X_star = np.stack([radii * np.cos(angles), radii * np.sin(angles), 1.4 + rng.normal(0, 0.05, n_points)], -1)
        R, t = so3_exp(rng.normal(size=3) * 0.3), rng.normal(size=3) * 0.1
        if kind in ("rotation about z", "180 deg about z"):
            R, t = axis_rotation("z", np.pi if kind.startswith("180") else rng.uniform(-3, 3)), np.zeros(3)
        elif kind == "along the axis":
            X_star[:, 2] = 1.4  # fronto-parallel: t parallel to n, the two solution pairs merge
            R, t = np.eye(3), np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)])
        fs = project(X_star, FOCAL)
        fi = project(X_star @ R.T + t, FOCAL)
        fi = fi + rng.normal(scale={"noisy": 0.5, "very noisy": 5.0}.get(kind, 0.0), size=fi.shape)
        if kind == "nan":
            fi[rng.integers(n_points), rng.integers(2)] = np.nan
        elif kind == "inf":
            fi[rng.integers(n_points), rng.integers(2)] = -np.inf
        elif kind == "coincident":
            fi[:] = fi[0]
        elif kind == "collinear":
            fi[:, 1] = 0.5 * fi[:, 0] + 3.0
        elif kind == "three collinear":
            fi[2] = 0.3 * fi[0] + 0.7 * fi[1]
        elif kind == "mirrored":
            fi = fs * [-1.0, 1.0]
        elif kind == "identity":
            fi = fs.copy()
        elif kind == "tiny":
            fi, fs = fi * 1e-7, fs * 1e-7
        elif kind == "huge":
            fi = fi * 1e140
        elif kind == "near coincident":
            fi[1] = fi[0] + 1e-9
        elif kind == "degenerate goal":
            fs = np.repeat(fs[:1], n_points, axis=0)
        f.append(fi)
        f_star.append(fs)
        kinds.append(kind)
    return np.array(f), np.array(f_star), np.array(kinds)


def homographies(rng, size):
    """(size, 3, 3) matrices for the decomposition: physical H, pure and near-pure rotations,
    reflections, rank-deficient, zero, non-finite, extreme and negative scales, random."""
    out = []
    for i in range(size):
        R = so3_exp(rng.normal(size=3) * 0.5)
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 1.0
        n /= np.linalg.norm(n)
        t = rng.normal(size=3) * 0.2
        H = [
            R + np.outer(t, n),
            R,
            R + 1e-12 * np.outer(rng.normal(size=3), n),
            (R + np.outer(t, n)) * rng.choice([1e-200, 1e-5, 3.0, 1e200]),
            -(R + np.outer(t, n)),
            np.diag([-1.0, 1.0, 1.0]) @ R,
            np.outer(rng.normal(size=3), rng.normal(size=3)),
            np.zeros((3, 3)),
            np.where(np.eye(3) > 0, np.nan, R),
            np.where(np.eye(3) > 0, np.inf, 0.0),
            np.eye(3) + np.outer([0.0, 0.0, 0.2], E3),
            np.diag([1.0 + rng.uniform(-0.3, 0.3), 1.0, 1.0]),  # n = e1 exactly: n_z is a signed zero
            rng.normal(size=(3, 3)),
        ][i % 13]
        out.append(H)
    return np.array(out)


# ---------------------------------------------------------------------------------------------
# the comparison itself


def test_identical_tells_one_ulp_and_the_sign_of_zero():
    a = np.array([1.0, 0.0, np.nan])
    assert identical(a, a.copy())
    assert not identical(a, np.array([np.nextafter(1.0, 2.0), 0.0, np.nan]))
    assert not identical(a, np.array([1.0, -0.0, np.nan]))
    assert not identical(a, a.astype(np.float32))
    assert not identical(a[None], a)


def test_a_one_ulp_change_on_the_float_path_is_caught(monkeypatch):
    """The tests below can fail: a float path whose sqrt is off by one ulp differs from the
    batched path on most rows."""
    rng = np.random.default_rng(1)
    f, f_star, _ = features(rng, 4, 34)
    H, ok = hg.estimate_homography(f, f_star, FOCAL)
    monkeypatch.setattr(backends.Floats, "sqrt", staticmethod(lambda x: math.nextafter(math.sqrt(x), math.inf)))
    differ = [not identical(hg.estimate_homography(f[i : i + 1], f_star[i : i + 1], FOCAL)[0][0], H[i]) for i in range(34)]
    assert sum(differ) > 10


# ---------------------------------------------------------------------------------------------
# estimate, decompose, select


@pytest.mark.parametrize("n_points", [4, 5, 6, 8])
def test_estimate_batch_of_one_equals_its_row(n_points, runs):
    rng = np.random.default_rng(100 + n_points)
    size = 3 * len(KINDS)
    f, f_star, kinds = features(rng, n_points, size)
    many = hg.estimate_homography(f, f_star, FOCAL)
    shared = hg.estimate_homography(f, f_star[0], FOCAL)  # one goal image for all: broadcast
    assert runs["arrays"] == 2
    for i in range(size):
        one = hg.estimate_homography(f[i : i + 1], f_star[i : i + 1], FOCAL)
        assert_rows_identical([x[0] for x in one], many, i, "(1,)")
        assert_rows_identical(hg.estimate_homography(f[i], f_star[i], FOCAL), many, i, "()")
        one_shared = hg.estimate_homography(f[i][None, None], f_star[0], FOCAL)  # batch (1, 1)
        assert_rows_identical([x[0, 0] for x in one_shared], shared, i, "(1, 1)")
    ok = many[1]
    assert ok[np.isin(kinds, ["noisy", "exact", "very noisy", "identity", "rotation about z", "huge", "mirrored"])].all()
    assert not ok[np.isin(kinds, ["nan", "inf", "coincident", "collinear", "degenerate goal"])].any()
    # the float path ran for every call; it fell back to arrays only where Python raised
    assert runs["floats"] + runs["fallback"] == 3 * size
    assert runs["fallback"] <= (0 if n_points == 4 else 3 * 3 * 5)  # (N > 4: x / 0 in the isotropy of 0 points)
    # small batches: each episode on Python floats, or all on arrays where one raises
    for k in range(2, backends.FLOAT_BATCH + 2):
        for start in (0, 5, 20):
            rows = slice(start, start + k)
            assert all(identical(a, b[rows]) for a, b in zip(hg.estimate_homography(f[rows], f_star[rows], FOCAL), many))


def test_the_fallback_where_python_floats_raise_is_the_batched_path(runs):
    """N > 4 points all at the principal point, or NaN (then replaced by 0): their isotropy is
    0 / 0, which raises on Python floats; that call runs again on arrays and equals its row."""
    ring = 30 * np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], -1)
    nan = ring.copy()
    nan[2, 0] = np.nan
    f = np.stack([np.zeros((6, 2)), nan] + [ring * (1.0 + 0.01 * k) + k for k in range(8)])
    many = hg.estimate_homography(f, ring, FOCAL)
    for i in range(len(f)):
        assert_rows_identical([x[0] for x in hg.estimate_homography(f[i : i + 1], ring, FOCAL)], many, i, "estimate")
    assert runs["arrays"] == 1 and runs["fallback"] == 2 and runs["floats"] == len(f) - 2
    np.testing.assert_array_equal(many[1], [False, False] + [True] * 8)
    # a small batch with one such episode runs on arrays as a whole
    assert all(identical(a, b[:4]) for a, b in zip(hg.estimate_homography(f[:4], ring, FOCAL), many))
    assert runs["fallback"] == 3
    # batch shape (): no batch axes at all on the arrays either, through the fused step too
    assert all(identical(a, b[0]) for a, b in zip(hg.estimate_homography(f[0], ring, FOCAL), many))
    state = states(np.random.default_rng(3), len(f))
    steps = flatten(hg.homography_step(f, ring, state, FOCAL))
    for i in (0, 1, 5):
        assert all(identical(a, b[i]) for a, b in zip(flatten(hg.homography_step(f[i], ring, state[i], FOCAL)), steps))
    assert runs["fallback"] == 6


def test_decompose_batch_of_one_equals_its_row(runs):
    rng = np.random.default_rng(7)
    f, f_star, _ = features(rng, 4, 2 * len(KINDS))
    H = np.concatenate([hg.estimate_homography(f, f_star, FOCAL)[0], homographies(rng, 104)])
    many = hg.decompose_homography(H)
    fields = ("R", "t_over_d", "n", "valid", "rotation_only")
    for i in range(len(H)):
        one, alone = hg.decompose_homography(H[i : i + 1]), hg.decompose_homography(H[i])
        assert_rows_identical([getattr(one, k)[0] for k in fields], [getattr(many, k) for k in fields], i, "(1,)")
        assert_rows_identical([getattr(alone, k) for k in fields], [getattr(many, k) for k in fields], i, "()")
    # every branch: pure rotations, all solutions valid, none valid, duplicates (t parallel to n)
    assert many.rotation_only.any() and many.valid.all(-1).any() and (~many.valid.any(-1)).any()
    # only H of rank <= 1 (a unit vector of 0) raised on Python floats
    low_rank = sum(np.isfinite(h).all() and np.linalg.matrix_rank(h) <= 1 for h in H)
    assert 0 < runs["fallback"] <= 2 * low_rank
    for k in range(2, backends.FLOAT_BATCH + 2):
        for rows in (slice(34, 34 + k), slice(50, 50 + k)):
            small = hg.decompose_homography(H[rows])
            assert all(identical(getattr(small, f), getattr(many, f)[rows]) for f in fields)


def states(rng, size):
    """A mix of HomographyState rows: initial, learnt normals (including the reversed one)."""
    n_prev = rng.normal(size=(size, 3))
    n_prev[: size // 4] = E3
    n_prev[size // 4 : size // 2] = -E3
    n_prev /= np.linalg.norm(n_prev, axis=-1, keepdims=True)
    return hg.HomographyState(
        n_prev=n_prev,
        t_prev=rng.normal(size=(size, 3)),
        R_prev=so3_exp(rng.normal(size=(size, 3))),
        has_prev=rng.random(size) < 0.6,
    )


def decomposition_row(dec, index):
    return hg.Decomposition(**{k: getattr(dec, k)[index] for k in ("R", "t_over_d", "n", "valid", "rotation_only")})


def test_select_batch_of_one_equals_its_row_over_steps(runs):
    rng = np.random.default_rng(8)
    f, f_star, _ = features(rng, 4, 3 * len(KINDS))
    size = len(f)
    m_star = hg.normalised_points(f_star, FOCAL)
    state = states(rng, size)
    seen = collections.Counter()
    for step in range(4):
        f_step = f + rng.normal(scale=0.3, size=f.shape) * (step > 0)
        dec = hg.decompose_homography(hg.estimate_homography(f_step, f_star, FOCAL)[0])
        if step == 3:  # a shared goal: m_star broadcast to the batch
            m_star = np.broadcast_to(m_star[0], m_star.shape)
            dec = hg.decompose_homography(hg.estimate_homography(f_step, f_star[0], FOCAL)[0])
        many = hg.select_solution(dec, m_star, state)
        flat = list(many[:4]) + [getattr(many[4], k) for k in ("n_prev", "t_prev", "R_prev", "has_prev")]
        for i in range(size):
            for index in (slice(i, i + 1), i):
                out = hg.select_solution(decomposition_row(dec, index), m_star[index], state[index])
                got = list(out[:4]) + [getattr(out[4], k) for k in ("n_prev", "t_prev", "R_prev", "has_prev")]
                if isinstance(index, slice):
                    got = [g[0] for g in got]
                assert_rows_identical(got, flat, i, f"select step {step}")
        for rows in (slice(0, 2), slice(10, 15), slice(30, 37)):
            out = hg.select_solution(decomposition_row(dec, rows), m_star[rows], state[rows])
            got = list(out[:4]) + [getattr(out[4], k) for k in ("n_prev", "t_prev", "R_prev", "has_prev")]
            assert all(identical(a, b[rows]) for a, b in zip(got, flat)), f"select step {step}, rows {rows}"
        ok, new = many[3], many[4]
        seen["no solution"] += int((~ok).sum())
        seen["learnt"] += int((new.has_prev & ~state.has_prev).sum())
        seen["rotation only, normal carried"] += int((dec.rotation_only & ok & state.has_prev).sum())
        seen["normal changed"] += int((ok & ~dec.rotation_only & (np.abs(new.n_prev - state.n_prev).max(-1) > 0)).sum())
        state = new.where(rng.random(size) < 0.8, states(rng, size))
    assert all(seen[k] > 0 for k in ("no solution", "learnt", "rotation only, normal carried", "normal changed")), seen
    assert runs["fallback"] == 0


def flatten(out):
    """homography_step's or select_solution's output as a flat list of arrays."""
    items = []
    for x in out:
        if isinstance(x, hg.HomographyState):
            items += [x.n_prev, x.t_prev, x.R_prev, x.has_prev]
        elif isinstance(x, tuple):
            items += flatten(x)
        else:
            items.append(x)
    return items


def test_homography_step_is_the_chain_of_the_separate_calls(runs):
    rng = np.random.default_rng(9)
    f, f_star, _ = features(rng, 4, 2 * len(KINDS))
    size = len(f)
    state = states(rng, size)

    def chain(f, f_star, state):
        H, ok = hg.estimate_homography(f, f_star, FOCAL)
        m_star = hg.normalised_points(f_star, FOCAL)
        selection = hg.select_solution(hg.decompose_homography(H), np.broadcast_to(m_star, f.shape[:-1] + (3,)), state)
        return H, ok, hg.depth_ratio(H, m_star), selection

    for goal in (f_star, f_star[0]):  # per episode, and one shared goal
        many = flatten(hg.homography_step(f, goal, state, FOCAL))
        assert all(identical(a, b) for a, b in zip(many, flatten(chain(f, goal, state))))
        for i in range(size):
            g = goal if goal.ndim == 2 else goal[i]
            one = flatten(hg.homography_step(f[i : i + 1], g, state[i : i + 1], FOCAL))
            assert_rows_identical([x[0] for x in one], many, i, "(1,)")
            assert_rows_identical(flatten(hg.homography_step(f[i], g, state[i], FOCAL)), many, i, "()")
        for rows in (slice(0, 3), slice(9, 15), slice(20, 27)):
            g = goal if goal.ndim == 2 else goal[rows]
            small = flatten(hg.homography_step(f[rows], g, state[rows], FOCAL))
            assert all(identical(a, b[rows]) for a, b in zip(small, many))
    assert runs["fallback"] == 0


# ---------------------------------------------------------------------------------------------
# the laws a controller node calls with a batch of one


def start_poses(rng):
    specs = [("t1", 30.0), ("t1", 90.0), ("t1", 180.0), ("t1", 210.0), ("t2", -0.5), ("t2", 0.6),
             ("t3", 20.0), ("t3", 70.0), ("t4", 30.0), ("t4", 75.0)]
    poses = [tasks.start_pose(t, np.array([v]))[0] for t, v in specs]
    poses += [np.eye(4), make_pose(axis_rotation("z", 0.3), [0.0, 0.0, 0.0])]  # at the goal; rotation only
    poses += [make_pose(so3_exp(rng.normal(size=3) * 0.2), rng.normal(size=3) * 0.05) for _ in range(6)]
    return np.array(poses)


@pytest.mark.parametrize("interaction", ["current", "mean"])
@pytest.mark.parametrize("method", ["kd", "2.5d"])
def test_law_batch_of_one_equals_its_row_over_an_episode(method, interaction, runs):
    """Twelve steps of B episodes, the state carried: the law called on each episode alone (batch
    (1,) as a controller node does, and ()) equals its row of the batched call, bit for bit, also
    through a homography failure and a mirrored image on the way."""
    rng = np.random.default_rng(10)
    scene = Scene()
    law = control.make_law(method, engine.scene_goal(scene), gains.load_gains(method), interaction)
    T = start_poses(rng)
    size = len(T)
    state = law.initial_state((size,))
    noise = np.where(np.arange(size) % 2 == 0, 0.7, 0.0)[:, None, None]
    statuses = collections.Counter()
    for step in range(12):
        X_c = camera_points(T, scene.target_points)
        f = project(X_c, scene.focal_px) + noise * rng.normal(size=(size, 4, 2))
        z = X_c[..., 2]
        if step == 4:
            f[0] = [[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]]  # collinear: no homography
            f[1] = scene.goal_features * [-1.0, 1.0]  # mirrored: no valid decomposition
            f[2, 1, 0] = np.nan
        out = law(f, z, state)
        many = [out.twist, out.status] + flatten([out.state])
        for i in range(size):
            one = law(f[i : i + 1], z[i : i + 1], state[i : i + 1])
            alone = law(f[i], z[i], state[i])
            assert_rows_identical([x[0] for x in [one.twist, one.status] + flatten([one.state])], many, i, f"step {step}")
            assert_rows_identical([alone.twist, alone.status] + flatten([alone.state]), many, i, f"step {step}")
        for rows in (slice(0, 4), slice(10, 16)):  # small batches: episode by episode on Python floats
            small = law(f[rows], z[rows], state[rows])
            assert all(identical(a, b[rows]) for a, b in zip([small.twist, small.status] + flatten([small.state]), many))
        statuses.update(control.LawStatus(s).name for s in out.status)
        T = T @ se3_exp(out.twist)
        state = out.state
    assert {"OK", "HOMOGRAPHY_FAILED", "NO_VALID_DECOMPOSITION"} <= set(statuses), statuses
    assert runs["floats"] == 12 * (2 * size + 2) and runs["fallback"] == 0

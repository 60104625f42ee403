"""Why vs_core has two backends (vs_core.backends): each algorithm on Python floats and on numpy
arrays, at a controller node's batch of one, at the hand-over batch and at the engine's batch.

Method: one thread; inputs from the scene (t1 start poses, 60 to 61 deg, noise 0.5 px, 4 points
unless said otherwise, true depths). For every two-backend algorithm (interaction_matrix, lstsq
in the IBVS and KD shapes, the homography chain) and every law built on them, the backend is
forced by setting ``backends.FLOAT_BATCH`` (0: arrays; the batch size: floats) and the call is
timed with time.perf_counter: at batch 1 and ``FLOAT_BATCH`` the median of ``--calls`` calls,
best of ``--rounds`` rounds; at batch 8192 the best of ``--rounds`` calls on arrays and one call
on floats. Both backends' results are checked equal bit for bit. Figures in us per call; * marks
the backend each batch size runs on by default. Run: `make bench` or
`python benchmarks/bench_core_backends.py [--quick]`.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import contextlib
import dataclasses
import time

import numpy as np

from vs_core import backends, control, engine, gains, tasks
from vs_core import homography as hg
from vs_core.camera import interaction_matrix, project
from vs_core.linalg import lstsq
from vs_core.scene import Scene, camera_points

SCENE = Scene()
GOAL = engine.scene_goal(SCENE)
LARGE = 8192


@contextlib.contextmanager
def backend(name: str, batch: int):
    """Force ``name`` ("floats" or "arrays") for calls of batch ``batch``."""
    saved = backends.FLOAT_BATCH
    backends.FLOAT_BATCH = batch if name == "floats" else 0
    try:
        yield
    finally:
        backends.FLOAT_BATCH = saved


def calls(batch: int) -> dict:
    """Name -> call without arguments, on inputs of ``batch`` episodes."""
    rng = np.random.default_rng(batch)
    starts = np.concatenate([tasks.start_pose("t1", np.array([v])) for v in np.linspace(60.0, 61.0, batch)])
    X_c = camera_points(starts, SCENE.target_points)
    f = project(X_c, SCENE.focal_px) + rng.normal(scale=0.5, size=(batch, 4, 2))
    z = X_c[..., 2]
    focal = SCENE.focal_px
    L = interaction_matrix(f, z, focal)
    e = control.point_error(f, GOAL.features)
    H, _ = hg.estimate_homography(f, GOAL.features, focal)
    dec = hg.decompose_homography(H)
    m_star = hg.normalised_points(GOAL.features, focal)
    state = hg.HomographyState.initial((batch,))
    f6, f6_star = np.concatenate([f, f[:, :2] + 5.0], 1), np.concatenate([GOAL.features, GOAL.features[:2] + 5.0])
    out = {
        "interaction_matrix": lambda: interaction_matrix(f, z, focal),
        "lstsq 8x6 (IBVS)": lambda: lstsq(L, e),
        "lstsq 8x3, 2 rhs (KD)": lambda: lstsq(L[..., 3:], np.stack([e, -e], -2)),
        "estimate_homography": lambda: hg.estimate_homography(f, GOAL.features, focal),
        "estimate, 6 points (SVD)": lambda: hg.estimate_homography(f6, f6_star, focal),
        "decompose_homography": lambda: hg.decompose_homography(H),
        "select_solution": lambda: hg.select_solution(dec, m_star, state),
        "homography_step": lambda: hg.homography_step(f, GOAL.features, state, focal),
    }
    for method in control.LAWS:
        law = control.make_law(method, GOAL, gains.load_gains(method))
        law_state = law.initial_state((batch,))
        out[f"law {method}"] = lambda law=law, s=law_state: law(f, z, s)
    return out


def flat(result) -> list[np.ndarray]:
    """A result (arrays, tuples, dataclasses of arrays) as a flat list of arrays."""
    if isinstance(result, (tuple, list)):
        return [a for r in result for a in flat(r)]
    if dataclasses.is_dataclass(result):
        return [a for f in dataclasses.fields(result) for a in flat(getattr(result, f.name))]
    return [] if result is None else [np.asarray(result)]


def identical(a, b) -> bool:
    return all(
        x.shape == y.shape and x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        and (x.dtype.kind != "f" or np.array_equal(np.signbit(x), np.signbit(y)))
        for x, y in zip(flat(a), flat(b), strict=True)
    )


def timed(fn, n_calls: int, rounds: int) -> tuple[float, object]:
    """(us per call, the result): the median of ``n_calls`` calls, best of ``rounds`` rounds; for
    ``n_calls`` 1 the best of ``rounds`` calls."""
    best = np.inf
    for _ in range(rounds):
        times = np.empty(n_calls)
        for i in range(n_calls):
            t0 = time.perf_counter()
            result = fn()
            times[i] = time.perf_counter() - t0
        best = min(best, float(np.median(times)))
    return best * 1e6, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer calls and rounds, no floats at batch 8192")
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    n_calls, rounds = (50, 2) if args.quick else (args.calls, args.rounds)
    small = backends.FLOAT_BATCH
    sizes = (1, small, LARGE)
    by_size = {b: calls(b) for b in sizes}
    print(f"us per call, one thread; batches up to FLOAT_BATCH = {small} run on floats, larger on arrays (*)")
    head = f"{'algorithm':<24}" + "".join(f"{f'{b}, floats':>14}{f'{b}, arrays':>14}" for b in sizes)
    print(head + f"{'floats/arrays at 1':>20}")
    for name in by_size[1]:
        row, ratio = f"{name:<24}", None
        for b in sizes:
            fn = by_size[b][name]
            with backend("arrays", b):
                t_arrays, on_arrays = timed(fn, n_calls, rounds) if b <= small else timed(fn, 1, rounds)
            if b == LARGE and args.quick:
                t_floats = None
            else:
                with backend("floats", b):
                    t_floats, on_floats = timed(fn, n_calls, rounds) if b <= small else timed(fn, 1, 1)
                if not identical(on_floats, on_arrays):
                    raise SystemExit(f"{name}, batch {b}: the two backends differ")
            mark_f, mark_a = ("*", " ") if b <= small else (" ", "*")
            row += f"{'-' if t_floats is None else f'{t_floats:,.0f}':>13}{mark_f}{t_arrays:>13,.0f}{mark_a}"
            if b == 1:
                ratio = t_floats / t_arrays
        print(row + f"{ratio:>20.2f}")


if __name__ == "__main__":
    main()

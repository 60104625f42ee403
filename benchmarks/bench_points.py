"""What one step of each control law costs as the number of points N grows (issue 11: linear in N).

Method: one thread; a goal of N points on the target plane at the goal depth (the square's four
corners, then points drawn uniformly inside the square, seed 0), the camera at the t4 30 deg start
(rotated and translated, so that every law has work to do), true depths. Each law (vs_core.control,
called directly, no node) is timed with time.process_time at batch 1 (a controller node's call,
Python floats) and batch 8 (numpy arrays): the median of repeated calls, best of ``--rounds``; the
law's goal is built once (the node builds it when the goal arrives). "exponent" is the slope of log
time against log N from the previous N: 1 is linear. Run: `make bench` or
`python benchmarks/bench_points.py [--quick]`.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import math
import time

import numpy as np

from vs_core import control, gains, tasks
from vs_core.camera import project
from vs_core.scene import Scene, camera_points

SCENE = Scene()
SIZES = (4, 100, 1000, 10000)
BATCHES = (1, 8)


def target_points(n: int) -> np.ndarray:
    """N points (N, 3) [m] on the target plane: the four corners, then uniform inside the square."""
    corners = SCENE.target_points
    h = SCENE.target_size_m / 2
    inside = np.random.default_rng(0).uniform(-h, h, size=(n - 4, 2))
    extra = np.column_stack([inside, np.full(n - 4, SCENE.goal_depth_m)])
    return np.concatenate([corners, extra])


def inputs(n: int, batch: int):
    """(goal, f (batch, N, 2) [px], z (batch, N) [m]) at the t4 30 deg start."""
    X_w = target_points(n)
    f_star = project(X_w[None], SCENE.focal_px)[0]
    goal = control.Goal(f_star, X_w[:, 2], SCENE.focal_px)
    T = np.repeat(tasks.start_pose("t4", np.array([30.0]), SCENE), batch, axis=0)
    X_c = camera_points(T, X_w)
    return goal, project(X_c, SCENE.focal_px), X_c[..., 2]


def time_call(fn, calls: int, rounds: int) -> float:
    """Best over ``rounds`` of the median CPU seconds of ``calls`` calls."""
    best = math.inf
    for _ in range(rounds):
        ts = []
        for _ in range(calls):
            c0 = time.process_time()
            fn()
            ts.append(time.process_time() - c0)
        best = min(best, float(np.median(ts)))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="N up to 1000, one round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    sizes = SIZES[:-1] if args.quick else SIZES
    rounds = 1 if args.quick else args.rounds
    print(f"{'law':<6} {'batch':>5} " + " ".join(f"{'N=' + str(n) + ' [ms]':>13}" for n in sizes)
          + "  " + " ".join(f"{'exp ' + str(a) + '->' + str(b):>14}" for a, b in zip(sizes, sizes[1:])))
    for method in control.LAWS:
        for batch in BATCHES:
            times = []
            for n in sizes:
                goal, f, z = inputs(n, batch)
                law = control.make_law(method, goal, gains.load_gains(method))
                state = law.initial_state((batch,))
                calls = max(3, min(200, int(20000 / (n * batch))))
                times.append(time_call(lambda: law(f, z, state), calls, rounds))
            slopes = [math.log(t1 / t0) / math.log(n1 / n0) for (t0, t1), (n0, n1)
                      in zip(zip(times, times[1:]), zip(sizes, sizes[1:]))]
            print(f"{method:<6} {batch:>5} " + " ".join(f"{t * 1e3:>13.3f}" for t in times)
                  + "  " + " ".join(f"{s:>14.2f}" for s in slopes), flush=True)


if __name__ == "__main__":
    main()

"""The batch engine's IBVS held against a textbook IBVS written here, from the paper and the
interaction matrix of Chaumette and Hutchinson, with none of the project's code: numpy.linalg.pinv
for J^+, scipy's matrix exponential for the motion, one scalar gain on all six DOFs (ViSP's and
the Machine Vision Toolbox's lambda). On t1 and t2 starts, with each interaction-matrix choice,
both halt for the same reason at the same measurement and their trajectories agree to TOLERANCE.
"""

import os

import numpy as np
import pytest

from vs_core import control, engine, tasks
from vs_core.halt import Halt
from vs_core.scene import Scene

pytestmark = pytest.mark.unit


def _scipy_expm():
    """scipy.linalg.expm, with scipy's own OpenBLAS on one thread (it reads the variable when it
    loads): a 4 x 4 exponential is no work for a thread pool, whose threads on a loaded machine wait
    milliseconds to be scheduled (20 ms a call measured at load 7 on 2 cores, 30 us on one thread)."""
    saved = os.environ.get("OPENBLAS_NUM_THREADS")
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        from scipy.linalg import expm
    finally:
        if saved is None:
            del os.environ["OPENBLAS_NUM_THREADS"]
        else:
            os.environ["OPENBLAS_NUM_THREADS"] = saved
    return expm


expm = _scipy_expm()
FOCAL_PX = 780.0
SIDE_M, DEPTH_M = 0.1, 1.4
GAIN = 0.1
TOLERANCE = 1e-6
"""Largest difference allowed in the camera centre [m] and in any feature [px], at any step."""

# The halt criteria of docs/spec.md "Halt criteria", restated.
SUCCESS_PX, STEADY_PX, STEADY_WINDOW, MAX_ITERATIONS = 1.0, 0.1, 5, 300
RETREAT_M, FOV_PX = 10.0, 3000.0


def corners():
    h = SIDE_M / 2
    return np.array([[-h, -h, DEPTH_M], [h, -h, DEPTH_M], [h, h, DEPTH_M], [-h, h, DEPTH_M]])


def view(pose):
    """Pixel features (4, 2) and depths (4,) of the corners from a camera at pose (4, 4), world
    frame = goal camera frame, x right, y down, z forward."""
    R, t = pose[:3, :3], pose[:3, 3]
    X = (corners() - t) @ R  # R^T (X_w - t), row by row
    return FOCAL_PX * X[:, :2] / X[:, 2:], X[:, 2]


def interaction(f, Z):
    """Image Jacobian (8, 6) of pixel points: lambda times the normalised-coordinate one,
    d(x, y)/dt = [[-1/Z, 0, x/Z, xy, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -xy, -x]] (v, w)."""
    rows = []
    for (u, v), z in zip(f, Z):
        x, y = u / FOCAL_PX, v / FOCAL_PX
        rows.append(FOCAL_PX * np.array([-1 / z, 0, x / z, x * y, -(1 + x * x), y]))
        rows.append(FOCAL_PX * np.array([0, -1 / z, y / z, 1 + y * y, -x * y, -x]))
    return np.array(rows)


def twist_matrix(xi):
    v, w = xi[:3], xi[3:]
    return np.array([[0, -w[2], w[1], v[0]], [w[2], 0, -w[0], v[1]], [-w[1], w[0], 0, v[2]], [0, 0, 0, 0]])


def rotation_deg(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def textbook_ibvs(start, interaction_choice):
    """Run one noise-free episode with true depths: (halt label, iterations, poses (K+1, 4, 4),
    features (K+1, 4, 2), metrics)."""
    f_star, Z_star = view(np.eye(4))
    pose = start.copy()
    f0, _ = view(pose)
    fov = np.maximum(FOV_PX, np.linalg.norm(f0, axis=1))
    poses, features, excursions, errors = [], [], [], []
    k = 0
    while True:
        f, Z = view(pose)
        poses.append(pose.copy())
        features.append(f)
        excursions.append(0.0 if np.any(Z <= 0) else np.linalg.norm(f, axis=1).max())  # behind: meaningless
        errors.append(np.mean(np.linalg.norm(f - f_star, axis=1)))
        window = errors[-(STEADY_WINDOW + 1):]
        if k >= 1 and np.linalg.norm(pose[:3, 3]) > RETREAT_M:
            halt = "diverged_retreat"
        elif k >= 1 and np.any(Z <= 0):
            halt = "diverged_depth"
        elif k >= 1 and np.any(np.linalg.norm(f, axis=1) > fov):
            halt = "diverged_fov"
        elif errors[-1] < SUCCESS_PX:
            halt = "success"
        elif k >= STEADY_WINDOW and max(window) - min(window) < STEADY_PX:
            halt = "steady"
        elif k >= MAX_ITERATIONS:
            halt = "max_iterations"
        else:
            J = {"current": lambda: interaction(f, Z), "goal": lambda: interaction(f_star, Z_star),
                 "mean": lambda: (interaction(f, Z) + interaction(f_star, Z_star)) / 2}[interaction_choice]()
            xi = -GAIN * np.linalg.pinv(J) @ (f - f_star).ravel()
            pose = pose @ expm(twist_matrix(xi))
            k += 1
            continue
        break
    poses, features = np.array(poses), np.array(features)
    metrics = {"final_error_px": errors[-1],
               "max_feature_excursion_px": max(excursions),
               "max_camera_excursion_m": np.linalg.norm(poses[:, :3, 3], axis=-1).max(),
               "max_camera_rotation_deg": max(rotation_deg(p[:3, :3]) for p in poses)}
    return halt, k, poses, features, metrics


CASES = [("t1", v) for v in (30.0, 90.0, 150.0, 170.0, 180.0)] + [("t2", v) for v in (-1.0, -0.5, 0.2, 0.5, 1.0)]
CHAOTIC = {("t1", 180.0, "mean")}
"""At exactly 180 deg the mean matrix's two smallest singular values are rounding noise (below 1e-17 of
the largest) and the symmetric start is unstable: round-off grows about 80-fold a step until a
singular value crosses pinv's threshold, and which step that is decides the episode in either
implementation. Only its first steps are compared (``test_..._agree_while_the_problem_is_well_posed``)."""


def engine_run(interaction_choice, cases):
    scene = Scene()
    law = control.IBVS(engine.scene_goal(scene), np.full(6, GAIN), interaction_choice)
    starts = np.concatenate([tasks.start_pose(t, np.array([v]), scene) for t, v in cases])
    return starts, engine.run(law, starts, 0, 0.0, "true", scene, record=True)


@pytest.mark.parametrize("interaction_choice", control.INTERACTIONS)
def test_engine_ibvs_equals_a_textbook_ibvs_with_one_scalar_gain(interaction_choice):
    cases = [(t, v) for t, v in CASES if (t, v, interaction_choice) not in CHAOTIC]
    starts, ours = engine_run(interaction_choice, cases)
    halts = set()
    for i, (task, value) in enumerate(cases):
        halt, k, poses, features, metrics = textbook_ibvs(starts[i], interaction_choice)
        case = f"{task} {value:g}, {interaction_choice}"
        assert Halt(int(ours.halt[i])).label == halt and ours.iterations[i] == k, (case, ours.row(i), halt, k)
        steps = slice(0, k + 1)
        assert np.abs(ours.trajectory.poses[steps, i, :3, 3] - poses[:, :3, 3]).max() < TOLERANCE, case
        assert np.abs(ours.trajectory.features_true[steps, i] - features).max() < TOLERANCE, case
        for name, value in metrics.items():
            assert abs(getattr(ours, name)[i] - value) < TOLERANCE, (case, name)
        halts.add(halt)
    assert "success" in halts  # the comparison covers converging episodes, not only failures


def test_at_180_degrees_with_the_mean_matrix_both_agree_while_the_problem_is_well_posed():
    starts, ours = engine_run("mean", [("t1", 180.0)])
    f, Z = view(starts[0])
    f_star, Z_star = view(np.eye(4))
    s = np.linalg.svd((interaction(f, Z) + interaction(f_star, Z_star)) / 2, compute_uv=False)
    assert s[4] / s[0] < 1e-16
    _, k, poses, _, _ = textbook_ibvs(starts[0], "mean")
    assert np.abs(ours.trajectory.poses[:4, 0, :3, 3] - poses[:4, :3, 3]).max() < TOLERANCE

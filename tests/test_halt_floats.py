"""The halt criteria on Python floats (vs_core.halt.FloatTracker, the metrics node's batch of one) give,
bit for bit, what ``observe`` gives each row of a batch, on trajectories that reach every criterion."""

import numpy as np
import pytest

from vs_core.camera import Sensor
from vs_core.geometry import axis_rotation, make_pose
from vs_core.halt import FloatTracker, Halt, HaltCriteria, Tracker, _sum, observe

pytestmark = pytest.mark.unit


def trajectories(rng, batch: int, steps: int, n: int):
    """Random features, depths and poses (steps, batch, ...) that wander, shrink to the goal, blow up,
    go behind the camera, retreat, sit still (steady) and lose measurements (NaN)."""
    f_star = rng.uniform(-300, 300, (batch, n, 2))
    scale = np.exp(rng.uniform(-0.4, 0.1, (batch, 1, 1)) * np.arange(steps)[:, None, None, None] / 4)
    f_true = f_star + rng.normal(0, 80, (batch, n, 2)) * scale
    f_true[:, ::5] = f_true[:1, ::5]  # some episodes stand still: steady
    f_true[:, 1::7] *= np.linspace(1, 40, steps)[:, None, None, None]  # off the image, beyond fov_px
    f_meas = f_true + rng.normal(0, 0.5, f_true.shape)
    f_meas[rng.uniform(size=(steps, batch)) < 0.1] = np.nan
    z = rng.uniform(0.2, 3.0, (steps, batch, n))
    z[rng.uniform(size=(steps, batch, n)) < 0.01] *= -1
    T = np.empty((steps, batch, 4, 4))
    for b in range(batch):
        axis = "xyz"[b % 3]
        for k in range(steps):
            angle = rng.uniform(-np.pi, np.pi) if b % 4 == 0 else 0.02 * k * (b % 5)
            T[k, b] = make_pose(axis_rotation(axis, angle), rng.normal(0, 0.1, 3) + [0, 0, -0.6 * k * (b % 3 == 1)])
    return f_star, f_true, f_meas, z, T


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n, sensor", [(4, None), (4, Sensor(640, 480)), (3, None), (9, Sensor(1024, 1024)), (20, None),
                                       (130, None)])
def test_float_tracker_is_the_row_of_the_batch_bit_for_bit(n, sensor):
    rng = np.random.default_rng(n)
    batch, steps = (24, 40) if n < 20 else (8, 40)
    criteria = HaltCriteria(steady_iterations=4, steady_px=0.5, max_iterations=35, retreat_m=12.0)
    f_star, f_true, f_meas, z, T = trajectories(rng, batch, steps, n)
    tracker = Tracker.start(criteria, f_true[0])
    rows = [FloatTracker.start(criteria, f_true[0, b].tolist()) for b in range(batch)]
    seen = set()
    for k in range(steps):
        tracker = observe(tracker, criteria, f_meas[k], f_true[k], f_star, z[k], T[k], sensor)
        for b, row in enumerate(rows):
            halt = row.observe(criteria, f_meas[k, b].tolist(), f_true[k, b].tolist(), f_star[b].tolist(),
                               z[k, b].tolist(), T[k, b].tolist(), sensor)
            assert halt == tracker.halt[b]
            seen.add(Halt(halt))
            one = row.tracker()
            for name, column in tracker.__dict__.items():
                assert same_bits(getattr(one, name), column[b:b + 1]), (name, k, b)
    assert {Halt.RUNNING, Halt.DIVERGED_DEPTH, Halt.DIVERGED_RETREAT, Halt.MAX_ITERATIONS} <= seen
    assert (Halt.LEFT_IMAGE in seen) == (sensor is not None)


def test_every_criterion_is_reached_by_the_float_tracker():
    """The trajectories above reach success, steady and diverged_fov too (not only the common halts)."""
    rng = np.random.default_rng(4)
    criteria = HaltCriteria(steady_iterations=4, steady_px=0.5, max_iterations=35, success_px=20.0)
    f_star, f_true, f_meas, z, T = trajectories(rng, 24, 40, 4)
    seen = set()
    for b in range(24):
        row = FloatTracker.start(criteria, f_true[0, b].tolist())
        for k in range(40):
            seen.add(row.observe(criteria, f_meas[k, b].tolist(), f_true[k, b].tolist(), f_star[b].tolist(),
                                 z[k, b].tolist(), T[k, b].tolist()))
    assert {Halt.SUCCESS, Halt.STEADY, Halt.DIVERGED_FOV} <= seen


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 15, 16, 17, 64, 127, 128, 129, 255, 256, 1000])
def test_sum_is_numpy_sum_bit_for_bit(n):
    rng = np.random.default_rng(n)
    a = rng.standard_normal((50, n)) * 10.0 ** rng.uniform(-8, 8, (50, n))
    assert same_bits(np.array([_sum(row) for row in a.tolist()]), np.add.reduce(a, axis=-1))


def test_float_tracker_refuses_point_sets_of_different_sizes():
    row = FloatTracker.start(HaltCriteria(), [(1.0, 2.0)] * 4)
    with pytest.raises(ValueError, match="3 measured, 4 true"):
        row.observe(HaltCriteria(), [(1.0, 2.0)] * 3, [(1.0, 2.0)] * 4, [(0.0, 0.0)] * 4, [1.0] * 4, np.eye(4).tolist())

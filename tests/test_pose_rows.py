"""``vs_metrics.episode.pose_rows``, the metrics node's camera pose on floats: bit for bit the matrix of
``vs_graph.convert.matrix_from_quaternion`` with the position as its last column, and its ValueError."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vs_graph.convert import matrix_from_quaternion
from vs_metrics.episode import pose_rows

pytestmark = pytest.mark.unit


def test_the_rows_are_the_matrix_of_the_quaternion_bit_for_bit():
    rng = np.random.default_rng(0)
    quaternions = [tuple(q.tolist()) for q in rng.normal(size=(500, 4)) * rng.choice([1e-3, 1.0, 1e3], size=(500, 1))]
    quaternions += [(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.7071067811865476, 0.0,
                                                                                          0.7071067811865475)]
    for q in quaternions:
        p = tuple(rng.normal(size=3).tolist())  # floats, as wire.decode_pose gives them
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = matrix_from_quaternion(*q), p
        rows = pose_rows(p, q)
        assert all(type(v) is float for row in rows for v in row)
        assert np.array(rows).tobytes() == T.tobytes(), q


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 1.0)])
def test_a_zero_or_non_finite_quaternion_is_refused_as_matrix_from_quaternion_refuses_it(q):
    with pytest.raises(ValueError) as theirs:
        matrix_from_quaternion(*q)
    with pytest.raises(ValueError) as ours:
        pose_rows((0.0, 0.0, 0.0), q)
    assert str(ours.value) == str(theirs.value)

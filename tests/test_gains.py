"""Gain calibration is code (that the committed file is what it produces: tests/test_orchestrator_cli.py)."""

import numpy as np
import pytest

from vs_core import control, engine, gains
from vs_core.halt import Halt, HaltCriteria
from vs_core.scene import Scene

pytestmark = pytest.mark.unit


def test_each_calibrated_gain_is_the_smallest_that_zeroes_its_dof_in_30_iterations():
    g = gains.load_gains("ibvs")
    goal = engine.scene_goal(Scene())
    for i, dof in enumerate(gains.DOFS):
        start = gains.displacement(dof)[None]
        runs = []
        for scalar in (g[i], g[i] - 2 * gains.TOLERANCE):
            law = control.IBVS(goal, np.full(6, scalar))
            runs.append(engine.run(law, start, 0, 0.0, "true", criteria=HaltCriteria(max_iterations=30)))
        assert runs[0].halt[0] == Halt.SUCCESS and runs[0].iterations[0] <= 30, dof
        assert runs[1].halt[0] != Halt.SUCCESS, dof


def test_load_gains_names_the_missing_method(tmp_path):
    p = tmp_path / "gains.yaml"
    p.write_text("ibvs: {Tx: 0.1, Ty: 0.1, Tz: 0.1, wx: 0.1, wy: 0.1, wz: 0.1}\n")
    import pytest

    with pytest.raises(ValueError, match="no gains for method 'kd'"):
        gains.load_gains("kd", p)
    p.write_text("ibvs: {Tx: 0.1}\n")
    with pytest.raises(ValueError, match="lack Ty"):
        gains.load_gains("ibvs", p)

"""Halt criteria and law failures as the graph's messages carry them: ``vs_graph.convert.halt_criteria``
of a StartEpisode request, an EpisodeInfo or a bag's EpisodeInfo row (one function for the simulator,
the metrics node and vs-bag), and ``EpisodeMetrics.control`` of a ControllerStatus."""
from __future__ import annotations

import math

import numpy as np
import pytest
from vs_interfaces.msg import ControllerStatus, EpisodeInfo
from vs_interfaces.srv import StartEpisode

from vs_core.control import LawStatus
from vs_core.halt import LAW_FAILURE_HALT, Halt, HaltCriteria
from vs_graph.convert import HALT_THRESHOLDS, halt_criteria
from vs_metrics.episode import EpisodeMetrics

pytestmark = pytest.mark.unit

CUSTOM = HaltCriteria(success_px=0.5, steady_iterations=4, steady_px=0.05, max_iterations=120, retreat_m=8.0,
                      fov_px=2500.0)
FIELDS = {name: getattr(CUSTOM, name) for name in ("max_iterations",) + HALT_THRESHOLDS}


@pytest.mark.parametrize("make", [lambda f: StartEpisode.Request(**f), lambda f: EpisodeInfo(**f), dict],
                         ids=["StartEpisode", "EpisodeInfo", "bag row"])
def test_the_fields_of_every_message_give_the_same_criteria(make):
    assert halt_criteria(make(FIELDS)) == CUSTOM
    zeros = {**FIELDS, **{name: type(value)(0) for name, value in FIELDS.items() if name != "max_iterations"}}
    assert halt_criteria(make(zeros)) == HaltCriteria(max_iterations=120)  # 0: the docs/spec.md default


def test_a_bag_row_without_the_fields_takes_the_defaults():
    assert halt_criteria({"max_iterations": 40, "method": "pcsh"}) == HaltCriteria(max_iterations=40)
    assert halt_criteria({}) == HaltCriteria()


@pytest.mark.parametrize("name, value", [("success_px", -1.0), ("steady_px", math.nan), ("fov_px", math.inf),
                                         ("retreat_m", -1e-9), ("max_iterations", 0)])
def test_invalid_criteria_are_refused_naming_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        halt_criteria({**FIELDS, name: value})


@pytest.mark.parametrize("law_status, halt", [(int(s), h) for s, h in LAW_FAILURE_HALT.items()]
                         + [(int(LawStatus.OK), Halt.SINGULAR_JACOBIAN), (200, Halt.SINGULAR_JACOBIAN)])
def test_a_law_failure_halts_by_its_law_status(law_status, halt):
    m = EpisodeMetrics(HaltCriteria(), np.zeros((4, 2)))
    assert m.control(ControllerStatus.LAW_FAILURE, law_status) == halt
    assert m.halt == halt and m.row()["halt_reason"] == halt.label


@pytest.mark.parametrize("code", [ControllerStatus.OK, ControllerStatus.HALTED_SUCCESS, ControllerStatus.STALE_INPUT,
                                  ControllerStatus.MALFORMED_INPUT, ControllerStatus.WAITING_FOR_FEATURES])
def test_any_other_status_goes_on(code):
    m = EpisodeMetrics(HaltCriteria(), np.zeros((4, 2)))
    assert m.control(code, int(LawStatus.SINGULAR_JACOBIAN)) == Halt.RUNNING and m.halt == Halt.RUNNING

"""The verdict code of section 7's claims, on synthetic result tables where the answer is known."""

import numpy as np
import pandas as pd
import pytest

from vs_core.engine import RESULT_COLUMNS
from vs_report import claims, tables
from vs_report.claims import CLAIMS, Check, Finding, evaluate

pytestmark = pytest.mark.unit


def episodes_table(rows):
    """A per-episode table (RESULT_COLUMNS) from dicts giving method, task, value, metrics; defaults fill the rest."""
    base = {"noise_px": 0.0, "depth_mode": "true", "trial": 0, "seed": 0, "iterations": 40, "final_error_px": 0.9,
            "final_error_true_px": 0.9, "max_feature_excursion_px": 60.0, "max_camera_excursion_m": 0.01,
            "max_camera_rotation_deg": 10.0, "halt_reason": "success"}
    return pd.DataFrame([{**base, **r} for r in rows], columns=list(RESULT_COLUMNS))


def cells_of(rows):
    return tables.cell_table(episodes_table(rows))


def by_id(claim_id):
    return next(c for c in CLAIMS if c.id == claim_id)


def t1_ibvs(excursion, noises=(0.0, 0.4)):
    return [{"method": "ibvs", "task": "t1", "value": float(v), "noise_px": n, "trial": k,
             "max_camera_excursion_m": excursion(v) * (1 + 0.01 * k)}
            for v in range(30, 180, 10) for n in noises for k in range(1 if n == 0 else 3)]


def test_exponential_retreat_holds_when_the_translation_grows_exponentially():
    f = evaluate(cells_of(t1_ibvs(lambda v: 0.01 * np.exp(0.04 * v))), [by_id("7.1a")])[0]
    assert f.verdict == "reproduced", f.measured
    assert "R^2 1.00" in f.measured


def test_exponential_retreat_fails_when_the_translation_shrinks():
    f = evaluate(cells_of(t1_ibvs(lambda v: 2.0 - v / 100.0)), [by_id("7.1a")])[0]
    assert f.verdict == "not reproduced", f.measured


def t3_errors(method, error, depth="true"):
    return [{"method": method, "task": "t3", "value": float(v), "depth_mode": depth, "final_error_px": error(v),
             "halt_reason": "success" if error(v) < 1 else "diverged_fov",
             "iterations": 50 if error(v) < 1 else 8, "max_camera_excursion_m": 0.05 if error(v) < 1 else 3.0}
            for v in range(10, 85, 5)]


def test_ibvs_instability_onset_near_35_degrees_reproduces():
    f = evaluate(cells_of(t3_errors("ibvs", lambda v: 0.5 if v < 35 else 800.0)), [by_id("7.3a")])[0]
    assert [c.holds for c in f.checks] == [True, True, True, True], f.measured
    assert f.verdict == "reproduced" and "onset 35 deg" in f.measured


def test_ibvs_instability_elsewhere_is_partly_or_not_reproduced():
    late = evaluate(cells_of(t3_errors("ibvs", lambda v: 0.5 if v < 70 else 800.0)), [by_id("7.3a")])[0]
    assert late.verdict == "partly"  # collapses like the paper says, but at 70 deg, not about 35
    assert late.checks[0].holds is False and "onset 70 deg" in late.checks[0].measured
    never = evaluate(cells_of(t3_errors("ibvs", lambda v: 0.5)), [by_id("7.3a")])[0]
    assert never.verdict in ("partly", "not reproduced") and never.checks[0].holds is False


def test_a_claim_on_a_method_that_did_not_run_is_not_run():
    # Only IBVS results: KD's and PC&SH's claims cannot be judged.
    cells = cells_of(t3_errors("ibvs", lambda v: 0.5))
    found = {f.claim.id: f for f in evaluate(cells)}
    assert found["7.3c"].verdict == "not run"  # KD on t3
    assert found["7.3d"].verdict == "not run"  # PC&SH on t3
    assert all("not run" in c.measured for c in found["7.3c"].checks)


def test_every_claim_evaluates_on_an_empty_grid_without_raising():
    cells = cells_of(t3_errors("ibvs", lambda v: 0.5))
    findings = evaluate(cells.iloc[0:0])
    assert {f.verdict for f in findings} == {"not run"}


def test_depth_mode_claim_compares_modes_on_noise_free_cells():
    rows = []
    for depth in ("true", "goal", "initial"):
        rows += t3_errors("kd", lambda v: 0.8 if v < 65 else 5000.0, depth)
    f = evaluate(cells_of(rows), [by_id("7.7c")])[0]
    assert f.verdict == "reproduced", f.measured  # same in every mode, < 1 px mostly, fails from 65 deg
    rows = t3_errors("kd", lambda v: 0.8, "true") + t3_errors("kd", lambda v: 0.8 if v < 30 else 5000.0, "goal") \
        + t3_errors("kd", lambda v: 0.8, "initial")
    f = evaluate(cells_of(rows), [by_id("7.7c")])[0]
    assert f.checks[0].holds is False and f.verdict == "partly"


@pytest.mark.parametrize("holds,verdict", [
    ((True, True), "reproduced"), ((True, False), "partly"), ((False, False), "not reproduced"),
    ((None, None), "not run"), ((True, None), "reproduced"), ((False, None), "not reproduced"),
])
def test_verdict_from_checks(holds, verdict):
    f = Finding(CLAIMS[0], tuple(Check("c", "m", h) for h in holds))
    assert f.verdict == verdict
    assert f.incomplete == (None in holds)


def test_the_claims_cover_section_7_with_known_modelling_choices():
    ids = [c.id for c in CLAIMS]
    assert len(ids) == len(set(ids)) and len(ids) >= 20
    assert {c.section for c in CLAIMS} == {f"7.{k}" for k in range(1, 9)}
    for c in CLAIMS:
        assert c.depends_on and set(c.depends_on) <= set(claims.CHOICES), c.id
        assert c.task in ("t1", "t2", "t3", "t4") and c.methods

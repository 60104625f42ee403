"""The verdict code of section 7's claims, on crafted cell tables whose answer is known.

Every claim has a known-answer case (``CASES``): a cell table on which each of its checks holds, and
one that differs in a single feature the claim reads (a value moved across a threshold of one of
its checks), with the checks that must then hold and the one that must not.
"""

import numpy as np
import pandas as pd
import pytest

from vs_core.engine import METRICS
from vs_report import claims, tables
from vs_report.claims import CLAIMS, Check, Finding, evaluate

pytestmark = pytest.mark.unit

DEPTHS = ("true", "goal", "initial")
DEFAULTS = {"iterations": 40.0, "final_error_px": 0.5, "final_error_true_px": 0.5, "max_feature_excursion_px": 60.0,
            "max_camera_excursion_m": 0.01, "max_camera_rotation_deg": 10.0}


def cells(method, task, values, noises=(0.0,), depth="true", rates=None, **metrics):
    """Cell-table rows (the columns of ``tables.cell_table``) of one method, task and depth mode, one per
    value x noise level. A metric is a number or a function of (value, noise) giving its cell mean;
    ``rates`` a function of (value, noise) giving {halt reason: rate} (default: every episode succeeds)."""
    rows = []
    for v in values:
        for n in noises:
            row = {"method": method, "task": task, "value": float(v), "noise_px": float(n), "depth_mode": depth,
                   "count": 1 if n == 0 else 10}
            for m in METRICS:
                x = metrics.get(m, DEFAULTS[m])
                x = float(x(v, n) if callable(x) else x)
                row.update({f"{m}_mean": x, f"{m}_std": 0.0, f"{m}_median": x})
            given = rates(v, n) if rates else {"success": 1.0}
            row.update({f"rate_{h}": given.get(h, 0.0) for h in tables.HALT_REASONS})
            rows.append(row)
    return rows


def table(*parts):
    return pd.DataFrame([row for part in parts for row in part])


def by_id(claim_id):
    return next(c for c in CLAIMS if c.id == claim_id)


def judge(claim_id, cell_table):
    return evaluate(cell_table, [by_id(claim_id)])[0]


CASES = {}


def case(claim_id):
    """Register ``fn() -> (table where it reproduces, table where it does not, that table's holds per check)``."""
    def register(fn):
        CASES[claim_id] = fn
        return fn
    return register


# --- 7.1 rotation about the optical axis ---------------------------------------------------------

@case("7.1a")
def _():
    def retreat(scale):  # exponential in the angle; at 170 deg 9 m (scale 0.01) or 0.09 m (scale 1e-4)
        return table(cells("ibvs", "t1", range(30, 180, 10), (0.0, 0.4),
                           max_camera_excursion_m=lambda v, n: scale * np.exp(0.04 * v)))
    return retreat(0.01), retreat(1e-4), [False, True]


@case("7.1b")
def _():
    def peak(at_noise):
        return table(cells("kd", "t1", (30, 90, 150, 180), (0.0, 0.4, 0.8),
                           max_camera_excursion_m=lambda v, n: 1.0 if (v, n) == (180, at_noise) else 0.05))
    return peak(0.8), peak(0.4), [False, True]


@case("7.1c")
def _():
    def still(pcsh_peak):
        pcsh = cells("pcsh", "t1", (30, 90, 150, 180), (0.0, 0.8),
                     max_camera_excursion_m=lambda v, n: pcsh_peak if (v, n) == (90, 0.8) else 0.01 + 0.01 * n)
        d25 = cells("2.5d", "t1", (30, 90, 150, 180), (0.0, 0.8),
                    max_camera_excursion_m=lambda v, n: 0.01 + 0.01 * n + (0.02 if v == 180 else 0.0))
        return table(pcsh, d25)
    return still(0.02), still(0.2), [False, True, True, True, True]


@case("7.1d")
def _():
    def error_from_160(recovers_at_170):
        fails = lambda v, n: 500.0 if v >= 160 and not (recovers_at_170 and v == 170) else 0.5  # noqa: E731
        return table(cells("ibvs", "t1", (30, 90, 150, 160, 170, 180, 190), (0.0, 0.4), final_error_px=fails))
    return error_from_160(False), error_from_160(True), [True, False]


@case("7.1e")
def _():
    def kd(fails_at):
        return table(cells("kd", "t1", (30, 90, 170, 180), (0.0, 0.4),
                           final_error_px=lambda v, n: 50.0 if v in fails_at else 0.5))
    return kd({180}), kd({90, 180}), [True, False]


@case("7.1f")
def _():
    def errors(kd_rise):
        rows = []
        for m in ("ibvs", "2.5d", "kd", "pcsh"):
            rise = kd_rise if m == "kd" else 1.0
            rows += cells(m, "t1", (30, 90, 170, 180), (0.0, 0.8),
                          final_error_px=lambda v, n, rise=rise: 0.5 + n + (rise if v >= 170 else 0.0))
        return table(rows)
    return errors(1.0), errors(0.0), [True, True, True, True, True, False]


# --- 7.2 translation along the optical axis -------------------------------------------------------

@case("7.2a")
def _():
    def all_good(pcsh_diverged):
        rows = []
        for m in ("ibvs", "2.5d", "kd", "pcsh"):
            share = pcsh_diverged if m == "pcsh" else 0.0

            def rates(v, n, share=share):
                s = share if (v, n) == (0.5, 0.8) else 0.0
                return {"success": 1.0 - s, "diverged_retreat": s}
            rows += cells(m, "t2", (-0.5, 0.5), (0.0, 0.8), rates=rates)
        return table(rows)
    return all_good(0.0), all_good(0.2), [True, True, True, False]


@case("7.2b")
def _():
    def toward_goal(kd_retreated_factor):
        rows = []
        for m in ("ibvs", "2.5d", "kd"):
            f = kd_retreated_factor if m == "kd" else 1.0
            rows += cells(m, "t2", (-1.0, -0.5, -0.2, 0.2, 0.5, 1.0), (0.0, 0.8),
                          iterations=lambda v, n, f=f: 20 + 40 * abs(v) * (f if v < 0 else 1.0))
        return table(rows)
    return toward_goal(1.0), toward_goal(2.0), [True, True, True, True, True, False]


@case("7.2c")
def _():
    def pcsh(noise_free_extra):
        return table(cells("pcsh", "t2", (-0.5, 0.5), (0.0, 0.8),
                           iterations=lambda v, n: 40 + (0 if v > 0 else (20 if n > 0 else noise_free_extra))))
    return pcsh(10), pcsh(0), [True, False]


# --- 7.3 rotation about the camera's y axis -------------------------------------------------------

def unstable(method, task, values, onset, before_px=0.5, after_iterations=8, after_excursion_m=3.0, depth="true"):
    """Cells of a method that converges below ``onset`` and blows up from it (noise-free)."""
    return cells(method, task, values, depth=depth,
                 final_error_px=lambda v, n: before_px if v < onset else 800.0,
                 iterations=lambda v, n: 50 if v < onset else after_iterations,
                 max_camera_excursion_m=lambda v, n: 0.05 if v < onset else after_excursion_m)


@case("7.3a")
def _():
    values = range(10, 85, 5)
    return (table(unstable("ibvs", "t3", values, 35)), table(unstable("ibvs", "t3", values, 35, after_iterations=50)),
            [True, True, True, False])


@case("7.3b")
def _():
    def d25(at_80):
        return table(cells("2.5d", "t3", (10, 40, 80), (0.0, 0.8),
                           final_error_px=lambda v, n: (at_80 if v == 80 else 1 + v / 40) - (0.5 if (v, n) == (80, 0.8)
                                                                                            else 0.0),
                           iterations=lambda v, n: 100 if n else 40))
    return d25(3.0), d25(8.0), [False, True, True, True, True]


@case("7.3c")
def _():
    def kd(jump_px):
        return table(cells("kd", "t3", (10, 40, 65, 75, 80), (0.0, 0.8),
                           final_error_px=lambda v, n: 0.5 + 0.1 * n if v <= 65 else jump_px,
                           iterations=lambda v, n: 80 if n else 40))
    return kd(5000.0), kd(500.0), [True, False, True, True]


@case("7.3d")
def _():
    def pcsh(error_px):
        return table(cells("pcsh", "t3", (10, 40, 70), (0.0, 0.8), final_error_px=error_px,
                           iterations=lambda v, n: 40 + v + 50 * n),
                     cells("2.5d", "t3", (10, 40, 70), (0.0, 0.8), final_error_px=1.0),
                     cells("kd", "t3", (10, 40, 70), (0.0, 0.8), final_error_px=1.0))
    return pcsh(8.0), pcsh(4.0), [True, False, True, True, True]


# --- 7.4 target rotated about the world y axis ----------------------------------------------------

@case("7.4a")
def _():
    def sub_pixel(d25_slope):
        return table(cells("ibvs", "t4", (10, 40, 80), (0.0, 0.8), final_error_px=lambda v, n: 0.3 + 0.5 * n),
                     cells("2.5d", "t4", (10, 40, 80), (0.0, 0.8),
                           final_error_px=lambda v, n: 0.1 + 0.1 * n + d25_slope * (v - 10) / 70))
    return sub_pixel(0.0), sub_pixel(0.6), [True, True, True, True, True, False]


@case("7.4b")
def _():
    def iterations(ibvs_per_deg, ibvs_base):
        return table(cells("2.5d", "t4", (10, 20, 40, 80), (0.0, 0.8), iterations=lambda v, n: 20 + 20 * n),
                     cells("ibvs", "t4", (10, 20, 40, 80), (0.0, 0.8),
                           iterations=lambda v, n: ibvs_base + ibvs_per_deg * v))
    return iterations(1.0, 20), iterations(0.5, 40), [True, True, False]


@case("7.4c")
def _():
    values = (10, 20, 30, 40, 50, 60)
    late = table(cells("kd", "t4", values, final_error_px=lambda v, n: 3.0 if v == 30 else (0.5 if v < 40 else 800.0),
                       iterations=lambda v, n: 50 if v < 40 else 10))
    return table(unstable("kd", "t4", values, 40, after_iterations=10)), late, [True, False, True]


@case("7.4d")
def _():
    def pcsh(px_at_75):
        return table(cells("pcsh", "t4", (10, 30, 50, 75), (0.0, 0.8),
                           final_error_px=lambda v, n: 0.5 + (px_at_75 - 0.5) * ((v - 10) / 65) ** 2,
                           iterations=lambda v, n: 40 + v + 50 * n))
    return pcsh(4.0), pcsh(8.0), [True, True, False, True, True]


# --- 7.5 - 7.8 depth modes, noise-free -----------------------------------------------------------

@case("7.5a")
def _():
    def modes(pcsh_goal_iterations):
        rows = [r for m in ("2.5d", "kd", "pcsh") for d in DEPTHS
                for r in cells(m, "t1", (30, 90, 150, 180), depth=d,
                               iterations=pcsh_goal_iterations if (m, d) == ("pcsh", "goal") else 40)]
        return table(rows)
    return modes(41), modes(100), [True, True, False]


@case("7.5b")
def _():
    def retreat(initial_equal_at_150):
        def depth(d):
            ratio = 1.0 if d == "true" else 0.5
            return cells("ibvs", "t1", (30, 120, 150, 170), depth=d, max_camera_excursion_m=lambda v, n: (
                0.1 + v / 20) * (1.0 if d == "initial" and initial_equal_at_150 and v == 150 else ratio))
        return table(*(depth(d) for d in DEPTHS))
    return retreat(False), retreat(True), [True, False]


@case("7.5c")
def _():
    def constant_depth(goal_iterations):
        fails_at_180 = lambda v, n: {"diverged_retreat": 1.0} if v == 180 else {"success": 1.0}  # noqa: E731
        return table(*(cells("ibvs", "t1", (30, 90, 180), depth=d, rates=fails_at_180,
                             iterations={"true": 40, "goal": goal_iterations, "initial": 60}[d]) for d in DEPTHS))
    return constant_depth(60), constant_depth(30), [True, True, False]


@case("7.6a")
def _():
    def pcsh(initial_error_px):
        return table(*(cells("pcsh", "t2", (-0.5, 0.5), depth=d, final_error_px=initial_error_px if d == "initial"
                             else 0.5) for d in DEPTHS))
    return pcsh(0.5), pcsh(0.6), [False]


@case("7.6b")
def _():
    def initial_depth(kd_error_px):
        rows = []
        for m in ("ibvs", "2.5d", "kd"):
            rows += cells(m, "t2", (-0.5, 0.5), depth="true", iterations=40)
            rows += cells(m, "t2", (-0.5, 0.5), depth="initial", iterations=50,
                          final_error_px=kd_error_px if m == "kd" else 0.5)
        return table(rows)
    return initial_depth(0.5), initial_depth(1.5), [True, True, True, True, True, False]


@case("7.7a")
def _():
    def ibvs(initial_onset):
        onsets = {"true": 40, "goal": 50, "initial": initial_onset}
        return table(*(cells("ibvs", "t3", (10, 20, 30, 40, 50, 60, 70), depth=d,
                             final_error_px=lambda v, n, d=d: 0.5 if v < onsets[d] else (20.0 if d == "true" else 2000.0))
                       for d in DEPTHS))
    return ibvs(50), ibvs(70), [True, True, False, True]


@case("7.7b")
def _():
    def d25(initial_worse_at):
        error = {"true": lambda v, n: 0.5, "goal": lambda v, n: 5.0,
                 "initial": lambda v, n: 5.0 if v in initial_worse_at else 0.5}
        return table(*(cells("2.5d", "t3", (10, 40, 70, 80), depth=d, final_error_px=error[d]) for d in DEPTHS))
    return d25({10, 40, 70, 80}), d25({70, 80}), [True, False]


@case("7.7c")
def _():
    def kd(onset):
        return table(*(cells("kd", "t3", range(10, 85, 5), depth=d,
                             final_error_px=lambda v, n: 0.8 if v < onset else 5000.0) for d in DEPTHS))
    return kd(65), kd(50), [True, True, False]


@case("7.7d")
def _():
    def pcsh(goal_beyond_65_px):
        beyond = {"goal": goal_beyond_65_px, "initial": 30.0}
        true = cells("pcsh", "t3", (20, 40, 60, 70, 80), final_error_px=lambda v, n: 6 + v / 20)
        constant = [cells("pcsh", "t3", (20, 40, 60, 70, 80), depth=d,
                          final_error_px=lambda v, n, d=d: 2.0 if v <= 65 else beyond[d]) for d in ("goal", "initial")]
        return table(true, *constant)
    return pcsh(30.0), pcsh(5.0), [True, False, True]


@case("7.8a")
def _():
    def ibvs(goal_extra_px):
        return table(*(cells("ibvs", "t4", (10, 40, 80), depth=d, final_error_px=0.5 + (goal_extra_px if d == "goal"
                                                                                          else 0.0)) for d in DEPTHS))
    return ibvs(0.0), ibvs(2.0), [False]


@case("7.8b")
def _():
    def breaks(pcsh_breaks):
        fails_at_80 = lambda v, n: 50.0 if v == 80 else 0.5  # noqa: E731
        error = {("2.5d", "true"): 0.5, ("2.5d", "goal"): fails_at_80, ("2.5d", "initial"): 0.5,
                 ("pcsh", "true"): 0.5, ("pcsh", "goal"): 0.5, ("pcsh", "initial"): fails_at_80 if pcsh_breaks else 0.5}
        return table(*(cells(m, "t4", (10, 40, 80), depth=d, final_error_px=e) for (m, d), e in error.items()))
    return breaks(True), breaks(False), [True, True, False]


@case("7.8c")
def _():
    def kd(initial_onset):
        onsets = {"true": 35, "goal": 40, "initial": initial_onset}
        return table(*(cells("kd", "t4", (10, 20, 30, 35, 40, 45, 50), depth=d,
                             final_error_px=lambda v, n, d=d: 0.5 if v < onsets[d] else 500.0) for d in DEPTHS))
    return kd(40), kd(50), [True, True, False]


# --- the tests -----------------------------------------------------------------------------------

def test_every_claim_of_section_7_has_a_known_answer_case():
    assert len(CLAIMS) == 29
    assert sorted(CASES) == sorted(c.id for c in CLAIMS)


@pytest.mark.parametrize("claim_id", sorted(CASES))
def test_claim_reproduces_on_its_known_answer_table(claim_id):
    good, _, _ = CASES[claim_id]()
    f = judge(claim_id, good)
    assert [c.holds for c in f.checks] == [True] * len(f.checks), f.measured
    assert f.verdict == "reproduced" and not f.incomplete


@pytest.mark.parametrize("claim_id", sorted(CASES))
def test_claim_does_not_reproduce_when_one_of_its_checks_is_broken(claim_id):
    _, bad, holds = CASES[claim_id]()
    f = judge(claim_id, bad)
    assert [c.holds for c in f.checks] == holds, f.measured
    assert f.verdict == ("partly" if any(holds) else "not reproduced")


def test_onset_found_is_named_in_the_measured_text():
    f = judge("7.3a", table(unstable("ibvs", "t3", range(10, 85, 5), 70)))
    assert f.verdict == "partly"  # collapses like the paper says, but at 70 deg, not about 35
    assert f.checks[0].holds is False and "onset 70 deg" in f.checks[0].measured


def test_a_claim_on_cells_the_grid_did_not_run_is_not_run():
    # Only IBVS results: KD's and PC&SH's claims cannot be judged.
    found = {f.claim.id: f for f in evaluate(table(unstable("ibvs", "t3", range(10, 85, 5), 35)))}
    assert found["7.3c"].verdict == "not run"  # KD on t3
    assert found["7.3d"].verdict == "not run"  # PC&SH on t3
    assert all("not run" in c.measured for c in found["7.3c"].checks)


def test_a_check_needing_a_value_the_grid_lacks_is_not_run_and_the_others_still_count():
    good, _, _ = CASES["7.1e"]()
    f = judge("7.1e", good[good["value"] != 180])
    assert [c.holds for c in f.checks] == [None, True]
    assert f.verdict == "reproduced" and f.incomplete and "no cell at task value 180" in f.checks[0].measured


def test_every_claim_on_an_empty_grid_is_not_run():
    findings = evaluate(CASES["7.1a"]()[0].iloc[0:0])
    assert len(findings) == 29 and {f.verdict for f in findings} == {"not run"}


@pytest.mark.parametrize("claim_id,column", [("7.1a", "max_camera_excursion_m_mean"), ("7.5c", "rate_success"),
                                             ("7.2a", "rate_diverged_fov")])
def test_a_metric_missing_from_the_cell_table_is_an_error_naming_it_and_the_claim(claim_id, column):
    good, _, _ = CASES[claim_id]()
    with pytest.raises(claims.MissingMetric, match=rf"claim {claim_id}: .*'{column}'"):
        judge(claim_id, good.drop(columns=column))


def test_a_table_without_the_cell_keys_is_refused():
    with pytest.raises(ValueError, match="depth_mode"):
        evaluate(CASES["7.1a"]()[0].drop(columns="depth_mode"))


def test_crafted_tables_have_the_columns_of_a_real_cell_table():
    real = tables.cell_table(pd.DataFrame([{"method": "ibvs", "task": "t1", "value": 30.0, "noise_px": 0.0,
                                            "depth_mode": "true", "trial": 0, "seed": 0, **DEFAULTS,
                                            "halt_reason": "success"}]))
    assert sorted(CASES["7.1a"]()[0].columns) == sorted(real.columns)


@pytest.mark.parametrize("holds,verdict", [
    ((True, True), "reproduced"), ((True, False), "partly"), ((False, False), "not reproduced"),
    ((None, None), "not run"), ((True, None), "reproduced"), ((False, None), "not reproduced"),
])
def test_verdict_from_checks(holds, verdict):
    f = Finding(CLAIMS[0], tuple(Check("c", "m", h) for h in holds))
    assert f.verdict == verdict
    assert f.incomplete == (None in holds)


def test_failing_cells_are_those_of_the_partly_and_not_reproduced_claims_in_grid_order():
    def finding(claim_id, *holds):
        return Finding(by_id(claim_id), tuple(Check("c", "m", h) for h in holds))
    found = [finding("7.1a", True), finding("7.3a", True, False), finding("7.6a", False), finding("7.3c", None)]
    assert claims.failing(found) == found[1:3]
    assert claims.failing_cells(found, ("pcsh", "kd", "ibvs"), ("t1", "t2", "t3")) == [("pcsh", "t2"), ("ibvs", "t3")]


def test_the_claims_cover_section_7_with_known_modelling_choices():
    ids = [c.id for c in CLAIMS]
    assert len(ids) == len(set(ids))
    assert {c.section for c in CLAIMS} == {f"7.{k}" for k in range(1, 9)}
    for c in CLAIMS:
        assert c.depends_on and set(c.depends_on) <= set(claims.CHOICES), c.id
        assert c.task in ("t1", "t2", "t3", "t4") and c.methods

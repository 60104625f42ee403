"""``vs_report.recommend`` and ``vs-orchestrate recommend`` (docs/spec.md "Which method"): the methods of
the nearest stored cell ranked by success rate, then camera excursion, then iterations; a value or noise
that is not stored is said; a platform, task or depth mode the results lack is "not covered", exit 4; the
report's table marks where the choice changes. On a small results table written here."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from vs_orchestrator import cli
from vs_report import recommend, tables

pytestmark = pytest.mark.unit


def episode(method, value, noise, halt, excursion, iterations, depth="true", task="t1"):
    return {"method": method, "task": task, "value": value, "noise_px": noise, "depth_mode": depth, "trial": 0,
            "seed": 0, "halt_reason": halt, "max_camera_excursion_m": excursion, "iterations": iterations,
            "gain_schedule": "constant"}


RESULTS = pd.DataFrame([
    # t1 150, noise 0.4: kd and pcsh always succeed, kd with less excursion; ibvs half the time
    episode("kd", 150.0, 0.4, "success", 0.1, 50), episode("kd", 150.0, 0.4, "success", 0.1, 60),
    episode("pcsh", 150.0, 0.4, "success", 0.3, 40), episode("pcsh", 150.0, 0.4, "success", 0.3, 40),
    episode("ibvs", 150.0, 0.4, "success", 0.0, 10), episode("ibvs", 150.0, 0.4, "diverged_retreat", 9.0, 20),
    # t1 90: every method succeeds with the same excursion; pcsh is fastest
    episode("kd", 90.0, 0.4, "success", 0.2, 50), episode("pcsh", 90.0, 0.4, "success", 0.2, 30),
    episode("ibvs", 90.0, 0.4, "success", 0.2, 40),
    episode("kd", 150.0, 0.0, "success", 0.1, 45), episode("ibvs", 150.0, 0.0, "success", 0.05, 45),
])


def test_the_methods_are_ranked_by_success_then_excursion_then_iterations():
    r = recommend.rank(RESULTS, "t1", 150.0, 0.4)
    assert r.covered and r.notes == [] and [x["method"] for x in r.rows] == ["kd", "pcsh", "ibvs"]
    assert r.rows[0] == {"method": "kd", "episodes": 2, "success_rate": 1.0, "mean_camera_excursion_m": 0.1,
                         "mean_iterations": 55.0}
    assert [x["method"] for x in recommend.rank(RESULTS, "t1", 90.0, 0.4).rows] == ["pcsh", "ibvs", "kd"]


def test_a_value_or_noise_not_stored_is_ranked_at_the_nearest_and_said():
    r = recommend.rank(RESULTS, "t1", 130.0, 0.5)
    assert r.cell["value"] == 150.0 and r.cell["noise_px"] == 0.4
    assert "between the stored values 90 and 150 deg" in r.notes[0] and "nearest, 150 deg" in r.notes[0]
    assert "outside the stored noises (0 .. 0.4 px)" in r.notes[1]


@pytest.mark.parametrize("kwargs, words", [({"platform": "arm"}, "no 'arm' platform"),
                                           ({"depth_mode": "goal"}, "no depth mode 'goal'"),
                                           ({"task": "t3"}, "no episode of task t3")])
def test_what_the_results_lack_is_not_covered(kwargs, words):
    question = {"task": "t1", "value": 150.0, "noise_px": 0.4, **kwargs}
    r = recommend.rank(RESULTS, **question)
    assert not r.covered and r.rows == [] and words in r.notes[0]


def test_an_arm_platform_is_ranked_apart_when_the_results_have_it():
    arm = RESULTS.assign(platform="camera")
    arm = pd.concat([arm, RESULTS.assign(platform="arm", max_camera_excursion_m=0.5)], ignore_index=True)
    assert recommend.rank(arm, "t1", 150.0, 0.4, platform="arm").rows[0]["mean_camera_excursion_m"] == 0.5


def test_the_choice_table_marks_where_the_choice_changes():
    header, rows = recommend.choice_table(RESULTS, "t1")
    assert header == ["t1 value [deg]", "noise 0 px", "noise 0.4 px"]
    assert rows[0][0] == "90" and rows[0][2].startswith("pcsh (100%, 0.20 m)") and "(changes)" not in rows[0][2]
    assert rows[1][2] == "kd (100%, 0.10 m) (changes)"


def test_the_command_prints_the_ranking_and_exits_4_when_not_covered(tmp_path, capsys):
    tables.write_table(RESULTS, tmp_path, tables.RESULTS)
    argv = ["recommend", "--task", "t1", "--value", "150", "--noise", "0.4", "--results", str(tmp_path)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.index("kd") < out.index("pcsh") < out.index("ibvs") and "100%" in out and "50%" in out
    assert cli.main(argv + ["--json"]) == 0
    assert [r["method"] for r in json.loads(capsys.readouterr().out)["ranking"]] == ["kd", "pcsh", "ibvs"]
    assert cli.main(argv + ["--platform", "arm"]) == cli.NOT_COVERED
    assert "not covered" in capsys.readouterr().out
    assert cli.main(argv[:-1] + [str(tmp_path / "missing")]) == 2


def _choice_by_rank(results, task, depth="true", platform="camera"):
    """The choice table built cell by cell from ``rank`` (what ``choice_table`` computes from one grouping)."""
    rows = results[(results["task"] == task) & (results["depth_mode"] == depth)]
    body, previous = [], {}
    for value in sorted(set(rows["value"])):
        line = [f"{value:g}"]
        at_value = rows[(rows["value"] - value).abs() <= 1e-9]
        for n in sorted(set(rows["noise_px"])):
            at_cell = at_value[(at_value["noise_px"] - n).abs() <= 1e-9]
            best = recommend.rank(at_cell if len(at_cell) else at_value, task, value, n, depth, platform).rows[0]
            name = best["method"] + (" (adaptive)" if best.get("gain_schedule") == "adaptive" else "")
            mark = " (changes)" if n in previous and previous[n] != name else ""
            previous[n] = name
            line.append(f"{name} ({best['success_rate']:.0%}, {best['mean_camera_excursion_m']:.2f} m){mark}")
        body.append(line)
    return body


def _random_results(seed: int) -> pd.DataFrame:
    import numpy as np

    rng = np.random.default_rng(seed)
    n = 3000
    # values 1e-10 apart (rank's tolerance joins them), noise levels not stored at every value, NaN excursions,
    # constant and adaptive gains of one method, excursions whose sums depend on their order
    values = rng.choice([30.0, 40.0, 40.0 + 1e-10, 50.0, 60.0], n)
    noise = rng.choice([0.0, 0.2, 0.4], n)
    noise[values == 60.0] = 0.2
    excursion = rng.lognormal(-2.0, 2.0, n) * 10.0 ** rng.integers(-3, 3, n)
    excursion[rng.random(n) < 0.05] = np.nan
    df = pd.DataFrame([episode(m, v, z, h, x, int(k)) for m, v, z, h, x, k in zip(
        rng.choice(["ibvs", "kd", "pcsh", "2.5d"], n), values, noise,
        rng.choice(["success", "diverged_retreat", "steady"], n, p=[0.8, 0.1, 0.1]), excursion,
        rng.integers(1, 300, n))])
    df.loc[rng.random(n) < 0.2, "gain_schedule"] = "adaptive"
    return df


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_choice_table_is_ranks_first_method_of_every_cell(seed):
    results = _random_results(seed)
    assert recommend.choice_table(results, "t1")[1] == _choice_by_rank(results, "t1")
    one_schedule = results.assign(gain_schedule="constant")
    assert recommend.choice_table(one_schedule, "t1")[1] == _choice_by_rank(one_schedule, "t1")


def _pandas_ranking(rows):
    """rank's rows with each mean as pandas takes it (Series.mean of the group's column): the reference of
    recommend._rankings' sums."""
    keys = ["method", "gain_schedule"] if "gain_schedule" in rows.columns else ["method"]
    ranked = []
    for key, g in rows.groupby(keys, sort=False):
        ranked.append({"method": key[0], "gain_schedule": key[1] if len(key) > 1 else "constant",
                       "episodes": len(g), "success_rate": float((g["halt_reason"] == "success").mean()),
                       "mean_camera_excursion_m": float(g["max_camera_excursion_m"].mean()),
                       "mean_iterations": float(g["iterations"].mean())})
    ranked.sort(key=lambda r: (-r["success_rate"], r["mean_camera_excursion_m"], r["mean_iterations"], r["method"]))
    if len({r["gain_schedule"] for r in ranked}) == 1:
        for r in ranked:
            r.pop("gain_schedule")
    return ranked


def test_each_cells_ranking_from_one_grouping_is_ranks_to_the_bit():
    results = _random_results(3)
    results = results[results["value"] != 40.0 + 1e-10]
    cells = recommend._rankings(results, ("value", "noise_px"))
    assert len(cells) == 3 * 3 + 1
    for (value, noise), ranked in cells.items():
        assert ranked == recommend.rank(results, "t1", value, noise).rows
        assert ranked == _pandas_ranking(results[(results["value"] == value) & (results["noise_px"] == noise)])

"""Sweep configs: the committed ones, ablations, and the message for a paper method missing from LAWS."""

from pathlib import Path

import pytest

import numpy as np
import yaml

from vs_core import control, gains
from vs_core.engine import GAIN_COLUMNS, RESULT_COLUMNS
from vs_core.halt import HaltCriteria
from vs_orchestrator import batch, sweep
from vs_orchestrator.config import GAIN_LIMIT, ConfigError, Episode, gains_table, load, parse, parse_gains

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
BASE = {"methods": ["ibvs"], "tasks": {"t1": [30]}, "noise_px": [0.0], "depth_modes": ["true"], "trials": 1}


def test_committed_configs_cover_the_papers_axes():
    paper, quick = load(REPO / "configs" / "paper.yaml"), load(REPO / "configs" / "quick.yaml")
    for cfg in (paper, quick):
        assert set(cfg.methods) == {"ibvs", "2.5d", "kd", "pcsh"}
        assert set(cfg.tasks) == {"t1", "t2", "t3", "t4"} and set(cfg.depth_modes) == {"true", "goal", "initial"}
        assert 0.0 in cfg.noise_px and max(cfg.noise_px) == 0.8
        assert {a.interaction for a in cfg.ablations} >= {"goal", "mean"}
        assert any(a.gains == "uniform" for a in cfg.ablations)
        assert any(a.scene is not None and a.scene.target_size_m > cfg.scene.target_size_m for a in cfg.ablations)
        by_rule = {a.decomposition: a for a in cfg.ablations if a.decomposition is not None}
        assert set(by_rule) == {"first", "optical_axis"} and cfg.decomposition == "continuity"
        assert {a.trials for a in by_rule.values()} == {cfg.ablations[0].trials}
    assert paper.noise_px == (0.0, 0.2, 0.4, 0.6, 0.8) and paper.trials == 100
    assert [len(v) for v in paper.tasks.values()] == [19, 20, 15, 15]
    # The paper's grid counted from its axes (n_episodes is len(episodes()): tests/test_cli_numbers.py), not listed.
    assert quick.trials == 10 and len(quick.episodes()) < paper.n_episodes / 20


def test_ablation_derives_a_config_and_round_trips():
    cfg = parse({**BASE, "ablations": {"big": {"scene": {"target_size_m": 0.3}, "trials": 5},
                                       "goal": {"interaction": "goal"}}})
    big = cfg.ablation("big")
    assert big.scene.target_size_m == 0.3 and big.scene.focal_px == cfg.scene.focal_px and big.trials == 5
    assert big.ablations == () and big.name == "sweep/big" and big.interaction == "current"
    assert cfg.ablation("goal").interaction == "goal"
    assert parse(cfg.to_dict()) == cfg
    assert cfg.ablations[0].describe(cfg.scene) == "target 0.3 m (167 px wide at the goal); 5 trials per noisy cell"
    with pytest.raises(ValueError, match="no ablation 'x'"):
        cfg.ablation("x")


def test_decomposition_rule_at_the_top_and_in_an_ablation():
    cfg = parse({**BASE, "decomposition": "first", "ablations": {"axis": {"decomposition": "optical_axis"},
                                                                 "goal": {"interaction": "goal"}}})
    assert cfg.decomposition == "first"
    assert cfg.ablation("axis").decomposition == "optical_axis" and cfg.ablation("goal").decomposition == "first"
    assert parse(yaml.safe_load(yaml.safe_dump(cfg.to_dict()))) == cfg
    assert cfg.ablations[0].describe(cfg.scene) == "homography solution: the normal closest to the optical axis"
    assert parse(BASE).decomposition == "continuity"
    with pytest.raises(ConfigError, match=r"^decomposition: 'nearest' is not allowed; allowed: continuity, first, "
                                          r"optical_axis$"):
        parse({**BASE, "decomposition": "nearest"})


def test_graph_compose_is_read_round_trips_and_leaves_the_results_fingerprint_alone():
    """``graph: {compose: true}`` says how the graph engine runs its nodes, not what the results are: a
    sweep stored in one mode resumes in the other."""
    composed = parse({**BASE, "graph": {"compose": True}, "ablations": {"a": {"trials": 2}}})
    assert composed.compose and composed.ablation("a").compose
    assert not parse(BASE).compose and not parse({**BASE, "graph": None}).compose
    assert composed.to_dict()["graph"] == {"compose": True} and "graph" not in parse(BASE).to_dict()
    assert parse(composed.to_dict()) == composed
    plain = parse({**BASE, "ablations": {"a": {"trials": 2}}})
    episodes = composed.episodes()
    assert sweep.fingerprint(composed, episodes, "g") == sweep.fingerprint(plain, episodes, "g")


@pytest.mark.parametrize("graph,needle", [
    ({"compose": "yes"}, "graph.compose: expected true or false, got 'yes'"),
    ({"compose": 1}, "graph.compose: expected true or false, got 1"),
    ({"workers": 2}, "graph: unknown field(s) 'workers'; allowed: compose"),
    ([True], "graph: expected a mapping of compose"),
])
def test_bad_graph_settings_are_refused_by_name(graph, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")
                       .replace("[", r"\[")):
        parse({**BASE, "graph": graph})


@pytest.mark.parametrize("ablations,needle", [
    ({"a": {"interaction": "sideways"}}, "ablations.a.interaction: 'sideways' is not allowed"),
    ({"a": {"colour": 1}},
     "ablations.a: unknown field(s) 'colour'; allowed: interaction, decomposition, scene, gains, trials"),
    ({"a": {"decomposition": "closest"}},
     "ablations.a.decomposition: 'closest' is not allowed; allowed: continuity, first, optical_axis"),
    ({"a": {}}, "ablations.a: expected a non-empty mapping of interaction, decomposition, scene, gains, trials"),
    ({"a/b": {"trials": 2}}, "must be letters, digits"),
    ({"a": {"scene": {"target_size_m": -1}}}, "ablations.a.scene.target_size_m: -1 is outside"),
    ({"a": {"gains": "fast"}}, "ablations.a.gains: 'fast' is no file"),
    ({"a": {"gains": [0.1, 0.2]}}, "ablations.a.gains: 2 values"),
])
def test_bad_ablations_are_refused_by_name(ablations, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        parse({**BASE, "ablations": ablations})


def test_a_paper_method_without_a_law_is_named(monkeypatch):
    monkeypatch.delitem(control.LAWS, "kd")
    with pytest.raises(ConfigError, match=r"methods\[1\]: 'kd' is a method of the paper but has no control law"):
        parse({**BASE, "methods": ["ibvs", "kd"]})


def test_gains_key_takes_a_scalar_six_values_or_a_file_relative_to_the_config(tmp_path):
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"ibvs": dict(zip(gains.DOFS, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))}))
    scalar = parse({**BASE, "gains": 0.25})
    six = parse({**BASE, "gains": [0.1, 0.1, 0.2, 0.3, 0.3, 0.4]})
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump({**BASE, "gains": "mine.yaml",
                                                       "ablations": {"slow": {"gains": 0.05}}}))
    from_file = load(tmp_path / "cfg.yaml")
    assert scalar.gains == 0.25 and six.gains == (0.1, 0.1, 0.2, 0.3, 0.3, 0.4)
    assert from_file.gains == str(tmp_path / "mine.yaml")
    assert gains_table(scalar.gains, ["ibvs", "kd"]) == {m: dict.fromkeys(gains.DOFS, 0.25) for m in ("ibvs", "kd")}
    assert list(gains_table(from_file.gains, ["ibvs"])["ibvs"].values()) == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    for cfg in (scalar, six, from_file):  # config.yaml round trip
        assert parse(yaml.safe_load(yaml.safe_dump(cfg.to_dict()))) == cfg
    assert "gains" not in parse(BASE).to_dict()  # a config without them reads as before
    slow = from_file.ablation("slow")
    assert slow.gains == 0.05 and from_file.ablations[0].describe(from_file.scene) == "one gain 0.05 on every DOF of every method"


@pytest.mark.parametrize("value,needle", [
    (-0.1, "gains: -0.1 is outside [0, 2] per iteration"),
    (2.5, "gains: 2.5 is outside [0, 2]"),
    (0, "gains: 0 on every DOF never moves the camera"),
    (float("nan"), "gains: nan is outside"),
    (True, "gains: expected a number, got True"),
    ([0.1] * 7, "gains: 7 values"),
    ([0.1, 0.1, 0.1, 0.1, 0.1, 3.0], "gains: gain wz = 3.0 is outside [0, 2]"),
    ([0.0] * 6, "gains: every gain is 0: the camera would never move"),
    ([0.1, 0.1, "x", 0.1, 0.1, 0.1], r"gains\[2\]: expected a number, got 'x'"),
    ("uniform", "gains: 'uniform' is no file"),  # uniform is an ablation's, relative to the sweep's gains
    ("missing.yaml", "gains: 'missing.yaml' is no file"),
])
def test_bad_gains_are_refused_with_the_field_and_the_allowed_values(value, needle):
    with pytest.raises(ConfigError, match=needle.replace("[0, 2]", r"\[0, 2\]")):
        parse({**BASE, "gains": value})


def test_a_gains_file_must_have_every_method_of_the_sweep_within_bounds(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump({"ibvs": dict.fromkeys(gains.DOFS, 0.1)}))
    with pytest.raises(ConfigError, match="is not a gains file with every method's six gains: .*no gains for method 'kd'"):
        parse({**BASE, "methods": ["ibvs", "kd"], "gains": str(path)})
    path.write_text(yaml.safe_dump({"ibvs": {**dict.fromkeys(gains.DOFS, 0.1), "Tz": 9.0}}))
    with pytest.raises(ConfigError, match=rf"gains: gain Tz = 9.0 in {path} \(ibvs\) is outside"):
        parse({**BASE, "gains": str(path)})
    path.write_text("ibvs: [1, 2")
    with pytest.raises(ConfigError, match="is not a gains file"):
        parse({**BASE, "gains": str(path)})
    assert GAIN_LIMIT == 2.0
    assert parse_gains("--gains", "uniform", allow_uniform=True) == "uniform"


def test_rows_echo_the_gains_they_ran_with(tmp_path):
    """A gains setting written by the sweep reaches the law, and every row carries it (RESULT_COLUMNS)."""
    path = sweep.write_gains(tmp_path, (0.1, 0.1, 0.2, 0.3, 0.3, 0.05), ["ibvs"])
    episodes = [Episode("ibvs", "t1", 30.0, 0.0, "true", 0), Episode("ibvs", "t2", -0.5, 0.4, "true", 1)]
    short = HaltCriteria(max_iterations=15)
    rows = batch.run_episodes(episodes, 0, criteria=short, gains_path=path)
    default = batch.run_episodes(episodes, 0, criteria=short)
    for row, base in zip(rows, default):
        assert list(row) == list(RESULT_COLUMNS)
        assert [row[c] for c in GAIN_COLUMNS] == [0.1, 0.1, 0.2, 0.3, 0.3, 0.05]
        assert np.array_equal([base[c] for c in GAIN_COLUMNS], gains.load_gains("ibvs"))
    assert rows[0]["final_error_px"] != default[0]["final_error_px"]  # they are the gains the law used
    uniform = gains_table("uniform", ["ibvs"], path)["ibvs"]
    assert set(uniform.values()) == {float(np.median([0.1, 0.1, 0.2, 0.3, 0.3, 0.05]))}

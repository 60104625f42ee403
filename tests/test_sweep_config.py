"""Sweep configs: the committed ones, ablations, and the message for a paper method missing from LAWS."""

from pathlib import Path

import pytest

from vs_core import control
from vs_orchestrator.config import ConfigError, load, parse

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
    assert paper.noise_px == (0.0, 0.2, 0.4, 0.6, 0.8) and paper.trials == 100
    assert [len(v) for v in paper.tasks.values()] == [19, 20, 15, 15]
    assert quick.trials == 10 and len(quick.episodes()) < len(paper.episodes()) / 20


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


@pytest.mark.parametrize("ablations,needle", [
    ({"a": {"interaction": "sideways"}}, "ablations.a.interaction: 'sideways' is not allowed"),
    ({"a": {"colour": 1}}, "ablations.a: unknown field(s) 'colour'; allowed: interaction, scene, gains, trials"),
    ({"a": {}}, "ablations.a: expected a non-empty mapping of interaction, scene, gains, trials"),
    ({"a/b": {"trials": 2}}, "must be letters, digits"),
    ({"a": {"scene": {"target_size_m": -1}}}, "ablations.a.scene.target_size_m: -1 is outside"),
    ({"a": {"gains": "fast"}}, "ablations.a.gains: 'fast' is not allowed; allowed: uniform"),
])
def test_bad_ablations_are_refused_by_name(ablations, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        parse({**BASE, "ablations": ablations})


def test_a_paper_method_without_a_law_is_named(monkeypatch):
    monkeypatch.delitem(control.LAWS, "kd")
    with pytest.raises(ConfigError, match=r"methods\[1\]: 'kd' is a method of the paper but has no control law"):
        parse({**BASE, "methods": ["ibvs", "kd"]})

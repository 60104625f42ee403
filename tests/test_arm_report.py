"""The camera on an arm in sweeps and reports (docs/spec.md "The arm"): the platform as an ablation run on the
whole grid, the camera mount (config, command line, kinematics), the report's "On a real arm" on small crafted
results, and `recommend --platform arm` from the same stored results."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from vs_core import arm as arm_kinematics
from vs_core import tasks
from vs_core.engine import RESULT_COLUMNS
from vs_core.platforms import camera_link_urdf, make_platform, mount_origin, mount_transform
from vs_core.scene import Scene
from vs_orchestrator import batch, cli, sweep
from vs_orchestrator.config import ConfigError, Episode, Platform, parse
from vs_report import arm as arm_report
from vs_report import figures, recommend, report, stored, tables
from vs_report.document import to_markdown


BASE = {"methods": ["ibvs"], "tasks": {"t1": [30]}, "noise_px": [0.0], "depth_modes": ["true"], "trials": 1}
UR5E = (Path(arm_kinematics.__file__).parent / "data" / arm_kinematics.UR5E_URDF).read_text()


# --- the config --------------------------------------------------------------------------------------

@pytest.mark.unit
def test_a_platform_ablation_runs_on_the_whole_grid_and_round_trips():
    cfg = parse({**BASE, "ablations": {"arm": {"platform": "arm"}, "goal": {"interaction": "goal"},
                                       "mounted": {"platform": {"kind": "arm", "rate_hz": 20,
                                                                "mount": {"xyz": [0, 0, 0.05]}}}}})
    arm, goal, mounted = cfg.ablations
    assert arm.whole_grid and mounted.whole_grid and not goal.whole_grid
    assert cfg.ablation("arm").platform == Platform("arm") and cfg.ablation("goal").platform == Platform()
    assert cfg.ablation("mounted").platform == Platform("arm", None, 20.0, (0.0, 0.0, 0.05, 0.0, 0.0, 0.0))
    assert arm.describe(cfg.scene) == "the camera on the UR5e arm at 10 Hz"
    assert mounted.change(cfg.scene) == "the camera on the UR5e arm at 20 Hz, mounted at xyz (0, 0, 0.05) m, rpy (0, 0, 0) rad"
    assert parse(yaml.safe_load(yaml.safe_dump(cfg.to_dict()))) == cfg
    # the sweep's own results do not depend on a platform ablation
    plain = parse(BASE)
    assert sweep.fingerprint(cfg, cfg.episodes(), "") == sweep.fingerprint(plain, plain.episodes(), "")
    assert sweep.fingerprint(cfg.ablation("arm"), cfg.episodes(), "") != sweep.fingerprint(plain, plain.episodes(), "")


@pytest.mark.unit
def test_the_committed_configs_run_the_grid_on_the_arm_too():
    from vs_orchestrator.config import load

    for name in ("quick", "paper"):
        cfg = load(Path(__file__).resolve().parents[1] / "configs" / f"{name}.yaml")
        arm = [a for a in cfg.ablations if a.whole_grid]
        assert [a.name for a in arm] == ["arm"] and arm[0].platform == Platform("arm") and cfg.platform == Platform()
        assert cfg.ablation("arm").n_episodes < cfg.n_episodes


@pytest.mark.parametrize("platform, needle", [
    ({"kind": "arm", "mount": {"xyz": [0, 0]}}, r"^platform\.mount\.xyz: expected three numbers, got \[0, 0\]$"),
    ({"kind": "arm", "mount": {"xyz": [0, 0, 11]}}, r"^platform\.mount\.xyz\[2\]: 11 is outside \[-10, 10\] m$"),
    ({"kind": "arm", "mount": {"rpy": [0, "a", 0]}}, r"^platform\.mount\.rpy\[1\]: expected a number in \[-10, 10\] rad"),
    ({"kind": "arm", "mount": {"xyz": [0, 0, 0], "up": 1}}, r"^platform\.mount: unknown field\(s\) 'up'; allowed: xyz, rpy$"),
    ({"kind": "arm", "mount": [0, 0, 0, 0, 0, 0]}, r"^platform\.mount: expected a mapping of xyz, rpy"),
    ({"kind": "free", "mount": {"xyz": [0, 0, 0.1]}}, r"^platform\.mount: a camera mount needs the arm platform"),
    ({"kind": "arm", "mount": {"xyz": [0, 0, 5]}}, r"^platform: the goal configuration .* no well-conditioned goal$"),
])
@pytest.mark.unit
def test_a_bad_mount_is_refused_on_one_line_naming_the_field(platform, needle):
    with pytest.raises(ConfigError, match=needle) as exc:
        parse({**BASE, "platform": platform})
    assert "\n" not in str(exc.value)


@pytest.mark.unit
def test_an_ablation_to_the_sweeps_own_platform_is_refused():
    with pytest.raises(ConfigError, match=r"^ablations\.same\.platform: the sweep's own platform"):
        parse({**BASE, "platform": "arm", "ablations": {"same": {"platform": "arm"}}})
    assert parse({**BASE, "platform": "arm", "ablations": {"free": {"platform": "free"}}}).ablation("free").platform \
        == Platform()


@pytest.mark.unit
def test_a_zero_mount_is_the_default_camera():
    assert parse({**BASE, "platform": {"kind": "arm", "mount": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]}}}).platform \
        == Platform("arm")


# --- the mount's kinematics -------------------------------------------------------------------------------

@pytest.mark.unit
def test_the_mount_is_a_urdf_origin_as_urdfdom_reads_it():
    """Oracle: the camera as a link of its own fixed at (xyz, rpy) in the URDF, parsed by pinocchio (urdfdom's
    rpy), gives the same camera poses and Jacobians as ``camera_mount = mount_transform(xyz, rpy)``."""
    xyz, rpy = (0.03, -0.02, 0.08), (0.3, -0.2, 1.1)
    mounted = make_platform("arm", None, 10.0, camera_mount=mount_transform(xyz, rpy)).arm
    linked = arm_kinematics.Arm.from_urdf(camera_link_urdf(UR5E, xyz, rpy),
                                          goal_configuration=arm_kinematics.UR5E_GOAL_CONFIGURATION)
    q = np.random.default_rng(3).uniform(-2.0, 2.0, (16, 6))
    np.testing.assert_allclose(arm_kinematics.forward(linked, q), arm_kinematics.forward(mounted, q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(arm_kinematics.jacobian(linked, q), arm_kinematics.jacobian(mounted, q), rtol=0,
                               atol=1e-12)
    # and not the unmounted camera's
    assert np.abs(arm_kinematics.jacobian(arm_kinematics.ur5e(), q) - arm_kinematics.jacobian(mounted, q)).max() > 0.01
    R = mount_transform((0, 0, 0), (0.0, 0.0, math.pi / 2))[:3, :3]  # yaw: x to y
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="already has a frame named 'tool0'"):
        camera_link_urdf(UR5E, xyz, rpy, link="tool0")


@pytest.mark.unit
def test_mount_origin_inverts_mount_transform():
    rng = np.random.default_rng(5)
    for _ in range(50):
        xyz, rpy = rng.uniform(-1, 1, 3), rng.uniform([-math.pi, -math.pi / 2, -math.pi], [math.pi, math.pi / 2, math.pi])
        back = mount_origin(mount_transform(xyz, rpy))
        np.testing.assert_allclose(back[0], xyz, rtol=0, atol=1e-15)
        np.testing.assert_allclose(back[1], rpy, rtol=0, atol=1e-12)
    wrapped = mount_origin(mount_transform((0, 0, 0), (0.0, 0.0, 3 * math.pi / 2)))[1]  # beyond pi: the same frame
    np.testing.assert_allclose(wrapped, [0.0, 0.0, -math.pi / 2], rtol=0, atol=1e-12)


@pytest.mark.unit
def test_a_mount_that_puts_the_start_out_of_reach_halts_unreachable_start():
    """t4 25 deg is within the UR5e's reach with the camera on tool0, not with the camera 0.3 m out along its z."""
    scene, start = Scene(), tasks.start_pose("t4", np.array([25.0]), Scene())
    assert make_platform("arm").start(start)[1][0]
    mounted = Platform("arm", mount=(0.0, 0.0, 0.3, 0.0, 0.0, 0.0))
    assert not mounted.build().start(start)[1][0]
    row = batch.run_episodes([Episode("pcsh", "t4", 25.0, 0.0, "true", 0)], 0, scene, platform=mounted)[0]
    assert row["halt_reason"] == "unreachable_start" and row["iterations"] == 0
    assert math.isnan(row["scaled_step_fraction"])


@pytest.mark.unit
def test_the_episode_command_takes_a_mount(capsys):
    argv = ["episode", "--method", "pcsh", "--task", "t4", "--value", "25", "--platform", "arm", "--json"]
    assert cli.main(argv) == 0
    on_tool0 = json.loads(capsys.readouterr().out)
    assert on_tool0["halt_reason"] != "unreachable_start" and on_tool0["iterations"] > 0
    assert cli.main(argv + ["--mount", "0,0,0.3,0,0,0"]) == 0
    assert json.loads(capsys.readouterr().out)["halt_reason"] == "unreachable_start"
    for bad, needle in ((["--mount", "0,0,0.3"], "argument --mount: 0,0,0.3: expected X,Y,Z,R,P,Y"),
                        (["--mount", "0,0,11,0,0,0"], "argument --mount: z: 11 is outside [-10, 10] m"),
                        (["--mount", "0,0,5,0,0,0"], "no well-conditioned goal")):
        assert cli.main(argv + bad) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1
    assert cli.main(argv[:-3] + ["--mount", "0,0,0.1,0,0,0"]) == 2
    assert "--mount needs --platform arm" in capsys.readouterr().err


# --- the report on crafted results ----------------------------------------------------------------------

def row(method, task, value, halt, scaled=math.nan, noise=0.0, depth="true", trial=0):
    r = {c: 0.0 for c in RESULT_COLUMNS}
    r.update(method=method, task=task, value=float(value), noise_px=noise, depth_mode=depth, trial=trial, seed=0,
             halt_reason=halt, gain_schedule="constant", scaled_step_fraction=scaled, iterations=20,
             max_camera_excursion_m=0.1)
    return r


FREE = pd.DataFrame([row("ibvs", "t1", v, "success") for v in (30, 90, 150)] + [row("ibvs", "t1", 180, "diverged_retreat")]
                    + [row("pcsh", "t1", v, "success") for v in (30, 90, 150, 180)])
ARM = pd.DataFrame([row("ibvs", "t1", 30, "success", 0.0), row("ibvs", "t1", 90, "joint_limit", 0.5),
                    row("ibvs", "t1", 150, "success", 0.2), row("ibvs", "t1", 180, "singularity", 1.0),
                    row("pcsh", "t1", 30, "success", 0.0), row("pcsh", "t1", 90, "success", 0.0),
                    row("pcsh", "t1", 150, "success", 0.1), row("pcsh", "t1", 180, "unreachable_start")])


@pytest.mark.unit
def test_executed_values_are_runs_of_consecutive_stored_values():
    assert arm_report.executed_values(FREE, "ibvs", "t1") == [[30.0, 90.0, 150.0]]
    assert arm_report.executed_values(ARM, "ibvs", "t1") == [[30.0], [150.0]]
    assert arm_report.range_text(arm_report.executed_values(ARM, "ibvs", "t1"), "deg") == "30, 150 deg"
    assert arm_report.range_text(arm_report.executed_values(ARM, "pcsh", "t1"), "deg") == "30 .. 150 deg"
    assert arm_report.range_text([], "deg") == "none"
    assert arm_report.executed_values(ARM, "kd", "t1") is None and arm_report.range_text(None, "deg") == "-"
    # read on the noise-free episodes with true depth only: a noisy or estimated-depth failure leaves it alone
    more = pd.concat([ARM, pd.DataFrame([row("ibvs", "t1", 30, "max_iterations", 0.0, noise=0.4),
                                         row("ibvs", "t1", 30, "diverged_depth", 0.0, depth="goal"),
                                         row("ibvs", "t1", 90, "success", 0.0, noise=0.4)])], ignore_index=True)
    assert arm_report.executed_values(more, "ibvs", "t1") == [[30.0], [150.0]]
    noisy = pd.DataFrame([row("ibvs", "t1", 30, "success", noise=0.4)])
    assert arm_report.executed_values(noisy, "ibvs", "t1") is None


@pytest.mark.unit
def test_halts_and_saturation_of_a_method():
    ibvs = ARM[ARM["method"] == "ibvs"]
    assert arm_report.halt_shares(ibvs) == [("joint_limit", 0.25), ("singularity", 0.25)]
    s = arm_report.saturation(ibvs)
    assert s.stepped == 4 and s.mean_fraction == pytest.approx(0.425) and s.any_share == 0.75
    pcsh = arm_report.saturation(ARM[ARM["method"] == "pcsh"])  # the unreachable start has no fraction
    assert pcsh.stepped == 3 and pcsh.mean_fraction == pytest.approx(0.1 / 3) and pcsh.any_share == pytest.approx(1 / 3)
    free = arm_report.saturation(FREE)
    assert free.stepped == 0 and math.isnan(free.mean_fraction) and arm_report.percent(free.any_share) == "-"


def store(out: Path, raw: dict, results: pd.DataFrame, arm: pd.DataFrame | None) -> None:
    """A results directory as the sweep writes it: config.yaml, the tables, the platform ablation ``arm``."""
    cfg = parse(raw)
    out.mkdir(parents=True)
    (out / stored.CONFIG).write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    tables.write_results(out, results)
    if arm is not None:
        where = out / stored.ABLATIONS / "arm"
        where.mkdir(parents=True)
        tables.write_results(where, arm)
        (where / stored.CONFIG).write_text(yaml.safe_dump(cfg.ablation("arm").to_dict(), sort_keys=False))
        a = cfg.ablations[0]
        stored.AblationInfo("arm", a.describe(cfg.scene), a.change(cfg.scene), (("ibvs", "t1"), ("pcsh", "t1")),
                            len(arm), "arm").write(where)


GRID = {**BASE, "methods": ["ibvs", "pcsh"], "tasks": {"t1": [30, 90, 150, 180]}, "ablations": {"arm": {"platform": "arm"}}}


def arm_section(out: Path) -> str:
    setup = stored.SweepSetup.read(out)
    target = report.Target(out, out, False)
    on_arm = arm_report.load(out, setup, tables.read_results(out))
    return to_markdown(report._arm_blocks(target, setup, on_arm, {}))


@pytest.mark.unit
def test_the_section_puts_the_arm_next_to_the_free_camera(tmp_path):
    store(tmp_path / "out", GRID, FREE, ARM)
    md = arm_section(tmp_path / "out")
    assert md.startswith("## On a real arm") and "stay judged on the free camera" in md
    assert "| IBVS | t1 | 4 / 4 | 75% | 50% | joint_limit 25%, singularity 25% | 30 .. 150 deg | 30, 150 deg |" in md
    assert "| PC&SH | t1 | 4 / 4 | 100% | 75% | unreachable_start 25% | 30 .. 180 deg | 30 .. 150 deg |" in md
    assert "| IBVS | t1 | 4 | 42% | 75% |" in md and "| IBVS | all tasks | 4 | 42% | 75% |" in md
    assert "| PC&SH | t1 | 3 | 3% | 33% |" in md
    assert "[ablations/arm/cells.csv](ablations/arm/cells.csv)" in md


@pytest.mark.unit
def test_without_arm_results_the_section_says_so(tmp_path):
    store(tmp_path / "plain", {**GRID, "ablations": {"goal": {"interaction": "goal"}}}, FREE, None)
    md = arm_section(tmp_path / "plain")
    assert "No arm results in this directory" in md and "`ablations: {arm: {platform: arm}}`" in md
    assert "| IBVS |" not in md
    store(tmp_path / "unstored", GRID, FREE, None)
    assert "its arm ablations are not stored (arm)" in arm_section(tmp_path / "unstored")


@pytest.mark.unit
def test_a_sweep_on_the_arm_with_a_free_ablation_compares_the_same_way(tmp_path):
    out = tmp_path / "out"
    raw = {**GRID, "platform": "arm", "ablations": {"arm": {"platform": "free"}}}  # the ablation's name is "arm"
    store(out, raw, ARM, FREE)
    info = stored.AblationInfo.read(out / stored.ABLATIONS / "arm")
    stored.AblationInfo(info.name, info.description, info.change, info.pairs, info.episodes, "free").write(
        out / stored.ABLATIONS / "arm")
    md = arm_section(out)
    assert "judged on the sweep's own platform, the arm" in md
    assert "| IBVS | t1 | 4 / 4 | 75% | 50% | joint_limit 25%, singularity 25% |" in md


@pytest.mark.unit
def test_the_arm_figure_has_a_panel_per_task(tmp_path):
    figs = figures.render_arm("arm", "the camera on the UR5e arm at 10 Hz", arm_report.success_by_value(FREE),
                              arm_report.success_by_value(ARM), ("ibvs", "pcsh"), ("t1", "t4"), tmp_path)
    assert [f.path for f in figs] == ["arm/arm.png"] and (tmp_path / "arm" / "arm.png").stat().st_size > 1000
    by_value = arm_report.success_by_value(ARM)
    assert by_value[(by_value["method"] == "pcsh") & (by_value["value"] == 180.0)]["success"].item() == 0.0


@pytest.mark.unit
def test_recommend_ranks_the_arm_from_the_stored_ablation(tmp_path, capsys):
    out = tmp_path / "out"
    store(out, GRID, FREE, ARM)
    both = tables.read_by_platform(out)
    assert sorted(set(both["platform"])) == ["arm", "camera"] and len(both) == len(FREE) + len(ARM)
    assert recommend.rank(both, "t1", 90.0, 0.0, platform="arm").rows[0]["method"] == "pcsh"
    assert recommend.rank(both, "t1", 90.0, 0.0, platform="free").rows[0]["success_rate"] == 1.0
    argv = ["recommend", "--task", "t1", "--value", "180", "--results", str(out), "--json"]
    assert cli.main(argv + ["--platform", "arm"]) == 0
    ranking = json.loads(capsys.readouterr().out)["ranking"]
    assert [(r["method"], r["success_rate"]) for r in ranking] == [("ibvs", 0.0), ("pcsh", 0.0)]
    assert cli.main(argv) == 0
    assert json.loads(capsys.readouterr().out)["ranking"][0] == {
        "method": "pcsh", "episodes": 1, "success_rate": 1.0, "mean_camera_excursion_m": 0.1, "mean_iterations": 20.0}
    store(tmp_path / "plain", {**GRID, "ablations": {"goal": {"interaction": "goal"}}}, FREE, None)
    assert cli.main(["recommend", "--task", "t1", "--value", "90", "--platform", "arm", "--results",
                     str(tmp_path / "plain")]) == cli.NOT_COVERED


@pytest.mark.system
def test_run_ablations_runs_a_platform_ablation_on_the_whole_grid(tmp_path):
    """The arm ablation runs every episode of the grid on the arm, those the claims do not read too (the noisy
    ones with goal depth), which the interaction ablation leaves out; with no claim failing, that one does not
    run at all."""
    cfg = parse({**BASE, "methods": ["ibvs", "pcsh"], "tasks": {"t1": [30], "t4": [20]}, "noise_px": [0.0, 0.5],
                 "depth_modes": ["true", "goal"],
                 "ablations": {"arm": {"platform": "arm"}, "goal": {"interaction": "goal"}}})
    results = pd.DataFrame(batch.run_episodes(cfg.episodes(), 0))
    pairs = sweep.run_ablations(cfg, tmp_path, results, workers=1, progress=False, log=lambda _: None)
    goal = tables.read_results(tmp_path / stored.ABLATIONS / "goal")
    assert pairs and len(goal) == 12 and not ((goal["depth_mode"] == "goal") & (goal["noise_px"] > 0)).any()
    where = tmp_path / stored.ABLATIONS / "arm"
    info = stored.AblationInfo.read(where)
    assert info.platform == "arm" and info.episodes == len(cfg.episodes()) == 16
    assert set(info.pairs) == {("ibvs", "t1"), ("ibvs", "t4"), ("pcsh", "t1"), ("pcsh", "t4")}
    arm_rows = tables.read_results(where)
    assert len(arm_rows) == 16 and arm_rows["scaled_step_fraction"].notna().all()
    assert ((arm_rows["depth_mode"] == "goal") & (arm_rows["noise_px"] > 0)).sum() == 4
    assert stored.SweepSetup.read(where).platform == "arm"
    # On a grid of one t1 value no claim is evaluated, so none fails: only the arm runs.
    cfg = parse({**BASE, "ablations": {"arm": {"platform": "arm"}, "goal": {"interaction": "goal"}}})
    results = pd.DataFrame(batch.run_episodes(cfg.episodes(), 0))
    assert sweep.run_ablations(cfg, tmp_path / "b", results, workers=1, progress=False, log=lambda _: None) == []
    assert not (tmp_path / "b" / stored.ABLATIONS / "goal").exists()
    assert stored.AblationInfo.read(tmp_path / "b" / stored.ABLATIONS / "arm").episodes == 1

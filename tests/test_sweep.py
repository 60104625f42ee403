"""Resumable sweeps: chunking, the results store, resume after a kill, process pool and Dask agree; what the
sweep stores for the report (example trajectories, ablations)."""

import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
import yaml

from vs_core import tasks
from vs_core.engine import RESULT_COLUMNS, METRICS
from vs_core.halt import mean_point_error
from vs_orchestrator import batch, sweep
from vs_orchestrator.config import parse
from vs_report import claims, figures, stored, tables

pytestmark = pytest.mark.system

GRID = {
    "name": "small",
    "methods": ["ibvs", "pcsh"],
    "tasks": {"t1": [30, 170], "t2": [-0.5, 0.5], "t3": [40]},
    "noise_px": [0.0, 0.5],
    "depth_modes": [True, "goal"],
    "trials": 3,
}


def config(**change):
    return parse({**GRID, **change})


def quiet(_msg):
    pass


def test_chunks_partition_the_episodes_within_one_method_and_depth_mode():
    cfg = config()
    eps = cfg.episodes()
    todo = [i for i in range(len(eps)) if i % 7 != 3]
    chunks = sweep.plan_chunks(eps, todo, 5)
    assert sorted(i for c in chunks for i in c) == todo
    for c in chunks:
        assert 1 <= len(c) <= 5 and c == sorted(c)
        assert len({(eps[i].method, eps[i].depth_mode) for i in c}) == 1


def test_results_do_not_depend_on_chunking_or_workers(tmp_path):
    cfg = config()
    a = sweep.run_sweep(cfg, tmp_path / "a", workers=1, chunk_size=16, progress=False, log=quiet)
    b = sweep.run_sweep(cfg, tmp_path / "b", workers=2, chunk_size=1000, progress=False, log=quiet)
    assert a.executor == "in-process" and b.executor.startswith("process pool")
    pd.testing.assert_frame_equal(a.results, b.results)
    assert list(a.results.columns) == list(RESULT_COLUMNS) and len(a.results) == len(cfg.episodes())
    # The rows are those of batch.run_episodes over the whole grid in one call.
    direct = pd.DataFrame(batch.run_episodes(cfg.episodes(), cfg.base_seed, cfg.scene, cfg.criteria),
                          columns=list(RESULT_COLUMNS))
    pd.testing.assert_frame_equal(a.results, direct, check_dtype=False)


def test_rerun_of_a_finished_sweep_runs_nothing_and_a_changed_grid_is_refused(tmp_path):
    cfg = config()
    first = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet)
    again = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet)
    assert again.episodes_run == 0 and again.episodes_resumed == len(first.results)
    pd.testing.assert_frame_equal(first.results, again.results)
    with pytest.raises(sweep.PlanMismatch, match="--restart"):
        sweep.run_sweep(config(trials=4), tmp_path, workers=1, progress=False, log=quiet)
    fresh = sweep.run_sweep(config(trials=4), tmp_path, workers=1, progress=False, restart=True, log=quiet)
    assert fresh.episodes_run == len(config(trials=4).episodes())


def another_engine(episodes, base_seed, scene, criteria, interaction, gains_path, decomposition="continuity"):
    return batch.run_episodes(episodes, base_seed, scene, criteria, interaction, gains_path, decomposition)


def test_parts_of_another_engine_are_not_mixed_in(tmp_path):
    cfg = config(methods=["ibvs"], tasks={"t1": [30]})
    sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet)
    with pytest.raises(sweep.PlanMismatch):
        sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, runner=another_engine, log=quiet)


def test_merge_refuses_a_duplicated_or_missing_episode(tmp_path):
    cfg = config(methods=["ibvs"])
    sweep.run_sweep(cfg, tmp_path, workers=1, chunk_size=8, progress=False, log=quiet)
    store = sweep.Store(tmp_path)
    parts = store.parts()
    n = len(cfg.episodes())
    dup = pd.read_parquet(parts[0]).head(1)
    dup.to_parquet(store.dir / "part-99999999.parquet")
    with pytest.raises(RuntimeError, match="1 duplicated"):
        store.merge(n)
    (store.dir / "part-99999999.parquet").unlink()
    parts[1].unlink()
    with pytest.raises(RuntimeError, match=f"for {n} episodes"):
        store.merge(n)


def test_progress_bar_shows_rate_and_time_left(tmp_path, capsys):
    sweep.run_sweep(config(methods=["ibvs"]), tmp_path, workers=1, chunk_size=8, progress=True, log=quiet)
    err = capsys.readouterr().err
    assert "ep/s" in err and "<" in err  # tqdm: "[elapsed<remaining, rate]"
    sweep.run_sweep(config(methods=["ibvs"]), tmp_path / "b", workers=1, progress=False, log=quiet)
    assert capsys.readouterr().err == ""


def run_cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "vs_orchestrator.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def test_sweep_killed_by_a_signal_resumes_to_the_uninterrupted_result(tmp_path):
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump({**GRID, "methods": ["ibvs"], "trials": 12, "noise_px": [0.0, 0.8]}))
    cfg = parse(yaml.safe_load(cfg_path.read_text()))
    n_episodes = len(cfg.episodes())
    common = ["--config", str(cfg_path), "--no-report", "--no-progress", "--chunk-size", "6"]

    proc = run_cli("sweep", "--out", str(tmp_path / "cut"), "--workers", "2", *common)
    parts = tmp_path / "cut" / sweep.PARTS
    deadline = time.monotonic() + 60
    while len(list(parts.glob("part-*.parquet"))) < 3:  # wait for progress, not for time
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no chunk finished within 60 s"
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)  # SIGINT (Ctrl-C) takes the same path
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "rerun to resume" in err
    stored = sweep.Store(tmp_path / "cut").done()
    assert 0 < len(stored) < n_episodes  # it was cut short, and what finished was kept

    resumed = run_cli("sweep", "--out", str(tmp_path / "cut"), "--workers", "2", *common)
    out, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    assert f"{n_episodes - len(stored)} run now" in out and f"{len(stored)} resumed" in out

    whole = sweep.run_sweep(cfg, tmp_path / "whole", workers=1, chunk_size=50, progress=False, log=quiet)
    tables.write_results(tmp_path / "whole", whole.results)
    for name in ("results.csv", "cells.csv"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "cut" / "results.parquet"),
                                  pd.read_parquet(tmp_path / "whole" / "results.parquet"))
    runs = sweep.Store(tmp_path / "cut").runs()
    assert [r["finished"] for r in runs] == [False, True]
    assert sum(r["episodes_run"] for r in runs) == n_episodes


def test_dask_cluster_and_process_pool_give_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    cfg = config(methods=["ibvs", "2.5d"])
    pool = sweep.run_sweep(cfg, tmp_path / "pool", workers=2, chunk_size=10, progress=False, log=quiet)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        sweep.check_scheduler(cluster.scheduler_address)  # answers as a scheduler
        with pytest.raises(ValueError, match="answers, but as Worker, not as a Dask scheduler"):
            sweep.check_scheduler(next(iter(cluster.scheduler_info["workers"])))
        dask = sweep.run_sweep(cfg, tmp_path / "dask", scheduler=cluster.scheduler_address, chunk_size=7,
                               progress=False, log=quiet)
    assert dask.executor.startswith("dask tcp://127.0.0.1")
    pd.testing.assert_frame_equal(pool.results, dask.results)


def test_cell_table_counts_and_rates(tmp_path):
    cfg = config(methods=["ibvs"])
    res = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet).results
    cells = tables.cell_table(res)
    assert len(cells) == len(res.groupby(list(tables.CELL_KEYS)))
    assert cells["count"].sum() == len(res)
    rates = cells[[f"rate_{h}" for h in tables.HALT_REASONS]].sum(axis=1)
    assert (abs(rates - 1) < 1e-12).all()
    one = cells[(cells.noise_px == 0.5) & (cells.task == "t1") & (cells.value == 30.0) & (cells.depth_mode == "true")]
    trials = res[(res.noise_px == 0.5) & (res.task == "t1") & (res.value == 30.0) & (res.depth_mode == "true")]
    assert one["iterations_mean"].item() == trials["iterations"].mean()
    assert one["final_error_px_median"].item() == trials["final_error_px"].median()
    assert one["count"].item() == 3
    # CSV and Parquet hold the same numbers.
    tables.write_table(res, tmp_path, "results")
    back = pd.read_csv(tmp_path / "results.csv", dtype={"depth_mode": str})
    pd.testing.assert_frame_equal(back, pd.read_parquet(tmp_path / "results.parquet"), check_dtype=False)


def test_example_trajectories_are_stored_and_reproduce_their_rows(tmp_path):
    cfg = config()
    results = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet).results
    (tmp_path / stored.TRAJECTORIES).mkdir()
    (tmp_path / stored.TRAJECTORIES / "old.npz").write_bytes(b"")
    picks = figures.examples(results, cfg.methods, cfg.tasks)
    assert sweep.record_trajectories(cfg, tmp_path, results) == len(picks) >= 2
    assert sorted(p.stem for p in (tmp_path / stored.TRAJECTORIES).iterdir()) == \
        sorted(stored.trajectory_stem(row) for row, _ in picks)  # and the stale file is gone
    goal = cfg.scene.goal_features
    for row, _ in picks:
        tr = stored.Trajectory.read(tmp_path, stored.trajectory_stem(row))
        assert {k: tr.row[k] for k in (*METRICS, "halt_reason")} == {k: row[k] for k in (*METRICS, "halt_reason")}
        n = row["iterations"] + 1
        assert tr.features_true.shape == tr.features_measured.shape == (n, 4, 2) and tr.camera_positions.shape == (n, 3)
        # The stored paths are those the metrics were measured on.
        start = tasks.start_pose(row["task"], np.array([row["value"]]), cfg.scene)[0]
        np.testing.assert_allclose(tr.camera_positions[0], start[:3, 3], rtol=0, atol=1e-12)
        assert mean_point_error(tr.features_true[-1], goal) == pytest.approx(row["final_error_true_px"], rel=1e-12)
        assert mean_point_error(tr.features_measured[-1], goal) == pytest.approx(row["final_error_px"], rel=1e-12)
        assert np.linalg.norm(tr.camera_positions, axis=1).max() == pytest.approx(row["max_camera_excursion_m"],
                                                                                  rel=1e-12)


def test_ablations_rerun_the_cells_of_the_failing_claims_and_resume(tmp_path):
    cfg = config(ablations={"goal_L": {"interaction": "goal", "trials": 1}})
    results = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet).results
    pairs = sweep.run_ablations(cfg, tmp_path, results, workers=1, progress=False, log=quiet)
    assert pairs == claims.failing_cells(claims.evaluate(tables.cell_table(results)), cfg.methods, cfg.tasks)
    assert pairs
    where = tmp_path / stored.ABLATIONS / "goal_L"
    # Of those cells' episodes, the ones the claims read: every noise level with true depth, goal depth noise-free.
    cell_episodes = [e for e in cfg.ablation("goal_L").episodes() if (e.method, e.task) in pairs]
    episodes = [e for e in cell_episodes if e.depth_mode == "true" or e.noise_px == 0.0]
    assert {(e.depth_mode, e.noise_px) for e in episodes} == {("true", 0.0), ("true", 0.5), ("goal", 0.0)}
    assert len(episodes) < len(cell_episodes)
    expected = pd.DataFrame(batch.run_episodes(episodes, cfg.base_seed, cfg.scene, cfg.criteria, "goal"),
                            columns=list(RESULT_COLUMNS))
    pd.testing.assert_frame_equal(tables.read_results(where), expected, check_dtype=False)
    info = stored.AblationInfo.read(where)
    assert info.pairs == tuple(pairs) and info.episodes == len(episodes)
    assert info.change == "interaction matrix at the goal" and info.description.endswith("1 trials per noisy cell")
    assert yaml.safe_load((where / stored.CONFIG).read_text())["interaction"] == "goal"
    # A rerun resumes the stored ablation: nothing runs again.
    sweep.run_ablations(cfg, tmp_path, results, workers=1, progress=False, log=quiet)
    assert len(sweep.Store(where).runs()) == 1
    # restart runs it afresh (--restart resumed the ablations, so a code change left them stale)
    sweep.run_ablations(cfg, tmp_path, results, workers=1, progress=False, restart=True, log=quiet)
    assert [r["episodes_run"] for r in sweep.Store(where).runs()] == [len(episodes)]


def test_an_ablation_with_its_own_gains_runs_with_them_and_others_with_the_sweeps(tmp_path):
    from vs_core.engine import GAIN_COLUMNS

    cfg = config(ablations={"slow": {"gains": 0.05, "trials": 1}, "goal_L": {"interaction": "goal", "trials": 1}})
    results = sweep.run_sweep(cfg, tmp_path, workers=1, progress=False, log=quiet).results
    base = sweep.write_gains(tmp_path / "base", [0.1, 0.1, 0.2, 0.3, 0.3, 0.15], cfg.methods)
    pairs = sweep.run_ablations(cfg, tmp_path, results, workers=1, progress=False, gains_path=base, log=quiet)
    assert pairs
    slow = tables.read_results(tmp_path / stored.ABLATIONS / "slow")
    goal = tables.read_results(tmp_path / stored.ABLATIONS / "goal_L")
    assert (slow[list(GAIN_COLUMNS)] == 0.05).all().all()
    assert (goal[list(GAIN_COLUMNS)].to_numpy() == [0.1, 0.1, 0.2, 0.3, 0.3, 0.15]).all()
    assert stored.AblationInfo.read(tmp_path / stored.ABLATIONS / "slow").change == \
        "one gain 0.05 on every DOF of every method"


def test_an_ablation_takes_the_sweeps_rows_of_the_methods_it_does_not_change(tmp_path):
    # The homography solution rule changes 2.5D's law, not IBVS's: IBVS's ablation rows are the sweep's own
    # (its first trials), taken from the sweep's table; 2.5D's run. The tables equal an ablation run in full.
    grid = {"methods": ["ibvs", "2.5d"], "tasks": {"t1": [30, 170], "t3": [40]}, "depth_modes": [True]}
    cfg = config(**grid, ablations={"first": {"decomposition": "first", "trials": 2},
                                    "goal_L": {"interaction": "goal", "trials": 2}})
    acfg = cfg.ablation("first")
    assert sweep.unchanged_methods(cfg, acfg, own_gains=False) == ("ibvs",)
    assert sweep.unchanged_methods(cfg, acfg, own_gains=True) == ()
    assert sweep.unchanged_methods(cfg, cfg.ablation("goal_L"), own_gains=False) == ()
    results = sweep.run_sweep(cfg, tmp_path / "a", workers=1, progress=False, log=quiet).results
    pairs = sweep.run_ablations(cfg, tmp_path / "a", results, workers=1, progress=False, log=quiet)
    sweep.run_ablations(cfg, tmp_path / "b", results, workers=1, progress=False, log=quiet, borrow=False)
    assert any(m == "ibvs" for m, _ in pairs) and any(m == "2.5d" for m, _ in pairs)
    for name in ("first", "goal_L"):
        a, b = tmp_path / "a" / stored.ABLATIONS / name, tmp_path / "b" / stored.ABLATIONS / name
        pd.testing.assert_frame_equal(tables.read_results(a), tables.read_results(b))
        assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    episodes = [e for e in acfg.episodes() if (e.method, e.task) in pairs]
    ran = [r["episodes_run"] for r in sweep.Store(tmp_path / "a" / stored.ABLATIONS / "first").runs()]
    assert ran == [sum(e.method == "2.5d" for e in episodes)] and 0 < ran[0] < len(episodes)
    # what was taken is the sweep's row of each episode, not a re-run
    first = tables.read_results(tmp_path / "a" / stored.ABLATIONS / "first")
    ibvs = first[first["method"] == "ibvs"].reset_index(drop=True)
    keys = list(sweep.EPISODE_KEYS)
    own = results.merge(ibvs[keys], on=keys)[list(RESULT_COLUMNS)]
    pd.testing.assert_frame_equal(ibvs[list(RESULT_COLUMNS)], own)


def test_chunks_of_several_sweeps_on_one_pool_give_each_sweeps_rows(tmp_path):
    # Two sweeps whose chunks share first indices, on one pool, costliest chunk first: each store gets its own.
    a, b = config(trials=2), config(methods=["pcsh"], trials=3)
    runs = sweep.run_sweeps([sweep.SweepSpec(a, tmp_path / "a", cost=lambda eps: len(eps)),
                             sweep.SweepSpec(b, tmp_path / "b", cost=lambda eps: 2 * len(eps))],
                            workers=2, chunk_size=7, progress=False, log=quiet)
    for cfg, run in zip((a, b), runs):
        expected = pd.DataFrame(batch.run_episodes(cfg.episodes(), cfg.base_seed), columns=list(RESULT_COLUMNS))
        pd.testing.assert_frame_equal(run.results, expected, check_dtype=False)
        assert run.episodes_run == len(cfg.episodes())


def test_on_finish_gets_each_sweeps_merged_table_once_and_its_errors_are_raised(tmp_path):
    # A sweep stored already (nothing to run) and one that runs, on one executor: each finished sweep's table
    # is handed over once, the one run() returns; an exception of on_finish ends run_sweeps with it.
    a, b = config(trials=2), config(methods=["pcsh"], trials=3)
    sweep.run_sweep(a, tmp_path / "a", workers=1, progress=False, log=quiet)
    calls = []
    runs = sweep.run_sweeps([sweep.SweepSpec(a, tmp_path / "a"), sweep.SweepSpec(b, tmp_path / "b")], workers=1,
                            chunk_size=7, progress=False, log=quiet, on_finish=lambda k, t: calls.append((k, t)))
    assert sorted(k for k, _ in calls) == [0, 1]
    for k, table in calls:
        pd.testing.assert_frame_equal(table, runs[k].results)
    assert runs[0].episodes_run == 0 and runs[1].episodes_run == len(b.episodes())

    def fails(k, table):
        raise OSError(f"disk full writing sweep {k}")

    with pytest.raises(OSError, match="disk full writing sweep 0"):
        sweep.run_sweeps([sweep.SweepSpec(config(trials=1), tmp_path / "c")], workers=1, progress=False, log=quiet,
                         on_finish=fails)

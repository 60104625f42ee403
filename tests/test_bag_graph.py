"""vs-bag on bags recorded through the live node graph (vs_orchestrator.graph: simulator, controller
and metrics node, each in its own process; the metrics node records one bag per episode).

The episodes are recorded once per session. Every subcommand runs as the installed ``vs-bag``;
metrics recomputed from a bag equal the result the graph reported live; replaying an unchanged
controller gives zero deviation, a changed gain a non-zero one; a recorder killed with SIGKILL
mid-episode leaves a bag that reads up to its last few measurements (exit 4: read in part).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from vs_core import control, engine, gains, tasks
from vs_core.halt import HaltCriteria
from vs_core.noise import episode_seed
from vs_core.scene import Scene
from vs_graph.typestore import project_typestore
from vs_orchestrator import graph
from vs_orchestrator.config import Episode

from bag_helpers import run_vs_bag

pytestmark = pytest.mark.system

RATE = 32.0
BASE_SEED = 7
EPISODES = [Episode("pcsh", "t1", 90.0, 0.3, "true", 0), Episode("pcsh", "t3", 30.0, 0.5, "true", 1),
            Episode("pcsh", "t2", -0.5, 0.0, "true", 0)]
"""One method and depth mode: the graph runs them with one controller process."""


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """Bags of EPISODES recorded through the graph, and the rows the graph reported live."""
    out = tmp_path_factory.mktemp("graph")
    rows = graph.run_episodes(EPISODES, BASE_SEED, options=graph.GraphOptions(
        rate_hz=RATE, bag_dir=out / "bags", log_dir=out / "logs"))
    bags = out / "bags"
    assert [r["halt_reason"] for r in rows].count("node_died") == 0, f"the graph failed (logs: {out / 'logs'})"
    assert len(list(bags.iterdir())) == len(EPISODES)
    return bags, rows


def bag_of(bags: Path, ep: Episode) -> Path:
    from vs_metrics.bag import bag_name

    return bags / bag_name(ep.method, ep.task, ep.value, ep.noise_px, ep.depth_mode, ep.trial)


def test_info_on_a_sweep_directory(recorded):
    bags, rows = recorded
    proc = run_vs_bag("info", "--json", bags)
    assert proc.returncode == 0, proc.stderr
    docs = {Path(d["bag"]).name: d for d in json.loads(proc.stdout)}
    assert len(docs) == len(EPISODES)
    for ep, row in zip(EPISODES, rows):
        d = docs[bag_of(bags, ep).name]
        assert d["complete"] and d["problems"] == []
        assert all(t["count"] == t["recorded"] for t in d["topics"])  # every message metadata.yaml counts
        (e,) = d["episodes"]
        assert (e["method"], e["task"], e["value"], e["noise_px"], e["depth_mode"], e["trial"]) == \
            (ep.method, ep.task, ep.value, ep.noise_px, ep.depth_mode, ep.trial)
        assert (e["halt_reason"], e["iterations"]) == (row["halt_reason"], row["iterations"])
        assert e["measurements"] == row["iterations"] + 1 and e["first_iteration"] == 0
        assert d["duration_s"] == pytest.approx(row["iterations"] / RATE)  # bag time is simulated time
        counts = {t["topic"]: t["count"] for t in d["topics"]}
        assert counts["/features"] == counts["/camera_pose"] == row["iterations"] + 1
    text = run_vs_bag("info", bag_of(bags, EPISODES[0]))
    assert text.returncode == 0 and "/controller/status" in text.stdout and "halt success after" in text.stdout


def test_metrics_recomputed_from_the_bags_equal_the_live_results(recorded):
    bags, rows = recorded
    proc = run_vs_bag("metrics", "--json", bags)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    docs = {Path(d["bag"]).name: d for d in json.loads(proc.stdout)}
    for ep, row in zip(EPISODES, rows):
        d = docs[bag_of(bags, ep).name]
        assert d["ok"] and d["differences"] == [] and d["problems"] == []
        for name in engine.METRICS + ("halt_reason",):
            assert d["recomputed"][name] == row[name], (ep, name)  # the same code on the same inputs
    text = run_vs_bag("metrics", bags)
    assert text.returncode == 0 and f"{len(EPISODES)} of {len(EPISODES)} episodes match" in text.stdout


def test_export_has_every_measurement_with_the_recorded_values(recorded, tmp_path):
    import pandas as pd

    bags, rows = recorded
    out = tmp_path / "steps.parquet"
    proc = run_vs_bag("export", bags, "--out", out)
    assert proc.returncode == 0, proc.stderr
    df = pd.read_parquet(out)
    assert len(df) == sum(r["iterations"] + 1 for r in rows)
    store = project_typestore()
    for ep, row in zip(EPISODES, rows):
        path = bag_of(bags, ep)
        part = df[df.bag == str(path)]
        assert list(part.iteration) == list(range(row["iterations"] + 1))
        assert (part.method == ep.method).all() and (part.depth_mode == ep.depth_mode).all()
        with Reader(path) as reader:
            msgs = {}
            for conn, _, raw in reader.messages():
                msgs.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
        assert np.array_equal(part[[f"u_{i}" for i in range(4)]].to_numpy(), [m.u for m in msgs["/features"]])
        assert np.array_equal(part[[f"v_true_{i}" for i in range(4)]].to_numpy(), [m.v for m in msgs["/features_true"]])
        assert np.array_equal(part.cam_z.to_numpy(), [m.pose.position.z for m in msgs["/camera_pose"]])
        # the controller answers every measurement but the halting one
        assert np.array_equal(part.vz.to_numpy()[:-1], [m.twist.linear.z for m in msgs["/cmd_twist"]])
        assert np.isnan(part.vz.iloc[-1]) and part.status_code.iloc[-1] == -1
        assert list(part.progress_halt) == [m.halt_reason for m in msgs["/episode_progress"]]
        assert part.progress_halt.iloc[-1] == row["halt_reason"]


def test_plot_one_episode_of_a_graph_bag(recorded, tmp_path):
    bags, rows = recorded
    path = bag_of(bags, EPISODES[1])
    proc = run_vs_bag("plot", path, "--episode", 1, "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == [f"{path.name}_ep1_{n}.png" for n in ("camera", "error", "image", "twist")]


def test_replay_an_unchanged_controller_exactly_and_a_changed_gain_not(recorded, ros_domain_id):
    bags, rows = recorded
    path = bag_of(bags, EPISODES[0])
    k = rows[0]["iterations"]
    same = run_vs_bag("replay", "--json", path, "--controller", "pcsh")
    assert same.returncode == 0, same.stdout + same.stderr
    (d,) = json.loads(same.stdout)
    assert d["steps"] == k + 1 and d["compared"] == k  # the halting measurement has no recorded twist
    assert d["max_deviation"] == 0.0 and d["first_differing_iteration"] is None and d["status_differences"] == 0
    g = gains.load_gains("pcsh").copy()
    g[2] *= 1.2  # the Tz gain: sigma's term
    changed = run_vs_bag("replay", "--json", path, "--controller", "pcsh", "--param", f"gains={g.tolist()}")
    assert changed.returncode == 1
    (d,) = json.loads(changed.stdout)
    assert d["max_deviation"] > 1e-3 and d["first_differing_iteration"] == 0
    assert d["parameters"]["gains"] == g.tolist()
    text = run_vs_bag("replay", path, "--controller", "ibvs")
    assert text.returncode == 1 and "first step beyond 1e-09: iteration 0" in text.stdout
    bad = run_vs_bag("replay", path, "--param", "gain=1")
    assert bad.returncode == 2 and "not a controller parameter" in bad.stderr


KILL_AT = 300
"""The measurement at whose progress message the recorder is killed."""


def test_a_killed_recorder_leaves_a_bag_that_reads_to_its_last_measurements(recorded, tmp_path):
    """SIGKILL the metrics node (the recorder) when its progress message of measurement KILL_AT is
    seen: its bag (no footer, no summary, no metadata.yaml) reads up to at most MEASUREMENTS_PER_CHUNK
    measurements before that one. vs-bag says what is missing and exits 4 (a bag read in part), in a
    sweep directory too, where the other bags read in full; no command shows a traceback. The
    recovered measurements are the batch engine's (the graph reproduces it bit for bit at 32 Hz), and
    the controller replays them exactly."""
    from test_graph_engine import ProgressWatch
    from vs_metrics.bag import MEASUREMENTS_PER_CHUNK

    bags = tmp_path / "bags"
    ep = Episode("pcsh", "t1", 90.0, 0.5, "true", 0)
    criteria = HaltCriteria(success_px=1e-6, steady_px=1e-12, max_iterations=4000)  # runs past KILL_AT
    procs = {}
    seen = []

    def on_event(worker, event, details):
        if event == "started":
            procs.update(details["processes"])

    def on_progress(msg):
        if msg.iteration >= KILL_AT and not seen:
            seen.append(msg.iteration)
            os.killpg(procs["metrics"].pid, signal.SIGKILL)

    domains, locks = graph.claim_domains(1)
    watch = ProgressWatch(domains[0], on_progress)
    try:
        rows = graph.run_episodes([ep], 0, criteria=criteria, options=graph.GraphOptions(
            rate_hz=RATE, bag_dir=bags, log_dir=tmp_path / "logs", max_deaths=1, domains=domains, on_event=on_event),
            log=lambda s: None)
    finally:
        watch.close()
        for fh in locks:
            fh.close()
    assert seen and rows[0]["halt_reason"] == "node_died"
    (path,) = bags.iterdir()
    assert not (path / "metadata.yaml").exists()

    info = run_vs_bag("info", "--json", path)
    assert info.returncode == 4, info.stderr
    assert f"vs-bag info: incomplete: {path / (path.name + '.mcap')}: cut short" in info.stderr
    (d,) = json.loads(info.stdout)
    (e,) = d["episodes"]
    assert not d["complete"] and e["halt_reason"] is None
    assert seen[0] - MEASUREMENTS_PER_CHUNK < e["measurements"] < criteria.max_iterations, (seen, e)
    assert any("cut short" in p for p in d["problems"]) and any("no metadata.yaml" in p for p in d["problems"])
    assert any("no episode_result" in p for p in d["problems"])
    text = run_vs_bag("info", path)
    assert "INCOMPLETE" in text.stdout and "missing:" in text.stdout

    metrics = run_vs_bag("metrics", path)  # the criteria come with the episode (EpisodeInfo)
    assert metrics.returncode == 4
    assert f"still running at iteration {e['last_iteration'] - 1}" in metrics.stdout or \
        f"still running at iteration {e['last_iteration']}" in metrics.stdout
    assert "no episode_result recorded" in metrics.stdout and "cut short" in metrics.stderr

    out = tmp_path / "steps.parquet"
    export = run_vs_bag("export", path, "--out", out)
    plot = run_vs_bag("plot", path, "--out", tmp_path / "figs")
    assert export.returncode == 4 and plot.returncode == 4 and "cut short" in export.stderr + plot.stderr
    replay = run_vs_bag("replay", "--json", path)  # what was recovered replays exactly
    assert replay.returncode == 4 and "cut short" in replay.stderr
    (r,) = json.loads(replay.stdout)
    assert r["compared"] >= e["measurements"] - 1 and r["max_deviation"] == 0.0

    sweep = tmp_path / "sweep"  # the killed episode's bag among complete ones
    sweep.mkdir()
    path.rename(sweep / path.name)
    for other in EPISODES[:2]:
        shutil.copytree(bag_of(recorded[0], other), sweep / bag_of(recorded[0], other).name)
    swept = run_vs_bag("info", "--json", sweep)
    assert swept.returncode == 4
    docs = {Path(doc["bag"]).name: doc for doc in json.loads(swept.stdout)}
    assert len(docs) == 3 and not docs[path.name]["complete"]
    assert all(doc["complete"] for name, doc in docs.items() if name != path.name)
    assert {line.split(": ")[2] for line in swept.stderr.splitlines()} == {str(sweep / path.name / (path.name + ".mcap")),
                                                                        str(sweep / path.name)}
    for proc in (info, text, metrics, export, plot, replay, swept):
        assert "Traceback" not in proc.stdout + proc.stderr

    import pandas as pd

    df = pd.read_parquet(out)
    n = e["measurements"]
    assert len(df) == n and list(df.iteration) == list(range(n))
    law = control.make_law("pcsh", engine.scene_goal(Scene()), gains.load_gains("pcsh"))
    seed = episode_seed(0, ep.method, ep.task, ep.value, ep.noise_px, ep.depth_mode, ep.trial)
    ref = engine.run(law, tasks.start_pose("t1", np.array([90.0])), np.array([seed], np.uint64), np.array([0.5]),
                     "true", Scene(), HaltCriteria(success_px=1e-6, steady_px=1e-12, max_iterations=n - 1), dt=1.0,
                     record=True).trajectory
    f = ref.features_measured[:n, 0]
    assert np.array_equal(df[[f"u_{i}" for i in range(4)]].to_numpy(), f[..., 0])
    assert np.array_equal(df[[f"v_{i}" for i in range(4)]].to_numpy(), f[..., 1])

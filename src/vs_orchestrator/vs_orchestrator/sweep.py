"""Resumable sweeps: a grid's episodes in chunks, over a process pool or a Dask cluster.

The unit of work is a *chunk*: consecutive episodes of the grid (``SweepConfig.episodes`` order)
that share a method and a depth mode, run as one batch by ``batch.run_episodes``. Per-episode
results do not depend on the batch they ran in (``vs_core.engine``), so any chunking, any
number of workers and any executor give the same rows.

Results store, under the output directory DIR:

- ``DIR/parts/plan.json``: what the parts belong to (a fingerprint of the config, the gains
  file and the episode list); a rerun with another plan is refused unless ``restart``.
- ``DIR/parts/part-<first>.parquet``: one per finished chunk, written atomically (temporary
  name, then ``os.replace``), rows with the ``RESULT_COLUMNS`` plus ``episode``, the index of the
  episode in the episode list.
- ``DIR/parts/runs.jsonl``: one line per invocation (episodes run, wall time, executor).

A rerun reads the ``episode`` column of the parts, runs only the missing episodes, and the
merge checks that every index is present exactly once: killing a sweep and running it again
loses and duplicates nothing, and gives the same tables as an uninterrupted run.

After the grid, the sweep stores what the report (``vs_report``, which runs nothing) needs besides
the tables (``vs_report.stored``): the example episodes' trajectories (``record_trajectories``) and
the ablations, each a resumable sweep of its own into ``DIR/ablations/<name>/`` (``run_ablations``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import operator
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from vs_core import gains as gains_mod
from vs_core.engine import RESULT_COLUMNS
from vs_orchestrator import batch
from vs_orchestrator.config import Episode, SweepConfig, describe_gains, gains_table
from vs_report import stored
from vs_report.stored import PARTS, RUNS

if TYPE_CHECKING:
    import pandas as pd

PLAN = "plan.json"
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
MIN_CHUNK, MAX_CHUNK = 2048, 8192
CHUNKS_PER_WORKER = 4


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was stopped by SIGINT or SIGTERM; finished chunks are kept for a rerun."""

    def __init__(self, done: int, total: int, where: Path):
        super().__init__(f"interrupted: {done} of {total} episodes stored in {where}; rerun to resume")
        self.done, self.total, self.where = done, total, where


class PlanMismatch(ValueError):
    """DIR/parts belongs to another sweep (config, gains or episode list changed)."""


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """Outcome of ``run_sweep``: the merged table and what this invocation did."""

    results: "pd.DataFrame"  # RESULT_COLUMNS, in episode-list order
    episodes_run: int
    episodes_resumed: int
    elapsed_s: float
    executor: str


@dataclasses.dataclass(frozen=True)
class Job:
    """One chunk to run: the run parameters and the episodes (with their list indices)."""

    config: SweepConfig
    indices: tuple[int, ...]
    episodes: tuple[Episode, ...]
    gains_path: str | None = None
    runner: Callable = batch.run_episodes


def run_job(job: Job) -> tuple[tuple[int, ...], list[dict]]:
    """Rows (``RESULT_COLUMNS``) of one chunk. Top-level so that process pools and Dask can ship it."""
    cfg = job.config
    try:
        on_arm = {} if cfg.platform.kind == "free" else {"platform": cfg.platform}
        rows = job.runner(list(job.episodes), cfg.base_seed, cfg.scene, cfg.criteria, cfg.interaction, job.gains_path,
                          decomposition=cfg.decomposition, **on_arm)
    except Exception as exc:
        first = job.episodes[0]
        raise RuntimeError(f"chunk of {len(job.episodes)} episodes from #{job.indices[0]} "
                           f"({first.method}, depth {first.depth_mode}): {exc}") from exc
    return job.indices, rows


def run_tagged(tagged: tuple[int, Job]) -> tuple[int, tuple[int, ...], list[dict]]:
    """``run_job`` of ``(k, job)``, answered with ``k`` (``run_sweeps``: which sweep the chunk is of)."""
    k, job = tagged
    return (k, *run_job(job))


def default_chunk_size(n_episodes: int, workers: int) -> int:
    """Large chunks for batch efficiency, enough of them to keep every worker busy to the end. A chunk
    costs about its longest episode's steps times the engine's per-step overhead plus its episode-steps,
    so small chunks of long (noisy, 300-iteration) episodes are dominated by the overhead."""
    size = -(-n_episodes // max(1, workers * CHUNKS_PER_WORKER))
    return int(min(MAX_CHUNK, max(MIN_CHUNK, size)))


def plan_chunks(episodes: Sequence[Episode], indices: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Split ``indices`` (into ``episodes``, ascending) into chunks of at most ``chunk_size``, never
    across a (method, depth mode) boundary, evenly sized within each run of one group."""
    if chunk_size < 1:
        raise ValueError(f"chunk size must be >= 1, got {chunk_size}")
    runs: list[list[int]] = []
    for i in indices:
        key = (episodes[i].method, episodes[i].depth_mode)
        if runs and (episodes[runs[-1][-1]].method, episodes[runs[-1][-1]].depth_mode) == key:
            runs[-1].append(i)
        else:
            runs.append([i])
    chunks = []
    for run in runs:
        n = -(-len(run) // chunk_size)
        bounds = [round(k * len(run) / n) for k in range(n + 1)]
        chunks.extend(run[a:b] for a, b in zip(bounds, bounds[1:]))
    return chunks


def runner_name(runner: Callable) -> str:
    """``module.function`` of a chunk runner (through ``functools.partial``)."""
    fn = getattr(runner, "func", runner)
    return f"{fn.__module__}.{fn.__qualname__}"


def fingerprint(cfg: SweepConfig, episodes: Sequence[Episode], gains_text: str,
                runner: Callable = batch.run_episodes) -> str:
    """What makes stored parts valid for a rerun: config, gains, engine, result columns, episode list."""
    h = hashlib.sha256()
    config = cfg.to_dict()
    config.pop("ablations", None)  # run afterwards into stores of their own, not part of these results
    config.pop("graph", None)  # how the graph engine runs its nodes: the same results either way
    h.update(json.dumps({"config": config, "gains": gains_text, "columns": list(RESULT_COLUMNS),
                         "engine": runner_name(runner)}, sort_keys=True).encode())
    h.update("".join(f"{ep.method}|{ep.task}|{ep.value!r}|{ep.noise_px!r}|{ep.depth_mode}|{ep.trial}\n"
                     for ep in episodes).encode())  # one update of the whole list: the digest of line by line
    return h.hexdigest()


class Store:
    """The part files of one sweep under ``DIR/parts`` (module docstring)."""

    def __init__(self, out: Path):
        self.dir = Path(out) / PARTS

    def open(self, plan: dict, restart: bool) -> None:
        """Create the store for ``plan``, or check that the existing one has the same plan."""
        plan_path = self.dir / PLAN
        if restart and self.dir.exists():
            for p in self.dir.iterdir():
                p.unlink()
        self.dir.mkdir(parents=True, exist_ok=True)
        for stale in self.dir.glob(".*.tmp*"):
            stale.unlink()  # a write cut short by a kill
        if plan_path.exists():
            stored = json.loads(plan_path.read_text())
            if stored.get("fingerprint") != plan["fingerprint"]:
                raise PlanMismatch(
                    f"{self.dir} holds parts of another sweep (config, gains file or grid changed: "
                    f"{stored.get('episodes')} episodes stored vs {plan['episodes']} now); "
                    "use another --out or --restart to discard them (`make run RUN_ARGS=--restart`)")
        else:
            _atomic_write_text(plan_path, json.dumps(plan, indent=2) + "\n")

    def parts(self) -> list[Path]:
        return sorted(self.dir.glob("part-*.parquet"))

    def done(self) -> set[int]:
        import pyarrow.parquet as pq

        done: set[int] = set()
        for p in self.parts():
            done.update(pq.read_table(p, columns=["episode"]).column("episode").to_pylist())
        return done

    def write(self, indices: Sequence[int], rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{**r, "episode": i} for i, r in zip(indices, rows)])
        final = self.dir / f"part-{indices[0]:08d}.parquet"
        tmp = self.dir / f".{final.name}.tmp{os.getpid()}"
        pq.write_table(table, tmp)
        os.replace(tmp, final)

    def write_frame(self, rows: "pd.DataFrame") -> None:
        """Rows already known (``RESULT_COLUMNS`` plus ``episode``) as one part, as ``write`` stores a chunk's."""
        self.write([int(i) for i in rows["episode"]], rows.drop(columns="episode").to_dict("records"))

    def merge(self, n_episodes: int):
        """All rows in episode-list order; every index 0..n-1 exactly once, else ``RuntimeError``."""
        import pandas as pd

        frames = [pd.read_parquet(p) for p in self.parts()]
        if not frames:
            raise RuntimeError(f"{self.dir}: no results stored")
        df = pd.concat(frames, ignore_index=True).sort_values("episode", kind="stable")
        idx = df["episode"].to_numpy()
        if len(idx) != n_episodes or (idx != np.arange(n_episodes)).any():
            dup = int(df["episode"].duplicated().sum())
            raise RuntimeError(f"{self.dir}: {len(idx)} rows for {n_episodes} episodes ({dup} duplicated); "
                               "rerun with --restart")
        return df.drop(columns="episode").reset_index(drop=True)[list(RESULT_COLUMNS)]

    def log_run(self, record: dict) -> None:
        with (self.dir / RUNS).open("a") as fh:
            fh.write(json.dumps(record) + "\n")

    def runs(self) -> list[dict]:
        return stored.read_runs(self.dir.parent)


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _serial(jobs: list, workers: int, fn: Callable = run_job) -> Iterator[tuple]:
    for job in jobs:
        yield fn(job)


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: only the parent handles it (and terminates us).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _single_threaded_children():
    """Children inherit one BLAS/OpenMP thread each: with one worker per core, more only contend."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def pool_map(fn: Callable, items: Sequence, workers: int, ordered: bool = False) -> Iterator:
    """``fn`` over ``items`` on a spawn-context process pool of ``workers`` processes (fork after rclpy
    init hangs; spawn is safe everywhere), results as they finish (``ordered``: in item order).
    Closing the iterator early, or an exception, terminates the workers."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_children():
        pool = ctx.Pool(min(workers, len(items)), initializer=_worker_init)
    try:
        yield from (pool.imap if ordered else pool.imap_unordered)(fn, items)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _pool(jobs: list, workers: int, fn: Callable = run_job) -> Iterator[tuple]:
    return pool_map(fn, jobs, workers)


SCHEDULER_TIMEOUT_S = 5.0
"""How long ``check_scheduler`` waits for a Dask scheduler to answer [s]."""
SCHEDULER_TRANSPORTS = ("tcp", "tls", "ws", "wss")
"""Schemes of distributed's comm registry that connect over a TCP socket (``check_scheduler`` tries the
socket first: a refused connection is known at once; distributed would retry until its timeout)."""


def check_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT_S) -> None:
    """Return when ``address`` names a Dask scheduler that answers within ``timeout`` seconds, else raise
    ``ValueError`` saying what is wrong: ``scheme://host:port`` with a scheme of ``distributed.comm``'s
    registry (``host:port`` alone is tcp, as for distributed), then a connection and an ``identity``
    request (what ``distributed.Client`` asks first), each bounded by ``timeout``."""
    import asyncio
    import socket

    from distributed.comm import connect, registry
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.security import Security

    scheme, location = parse_address(address)
    if scheme == "inproc":
        raise ValueError("an inproc address is only reachable inside the process that made it; "
                         "give the scheduler's tcp://host:port")
    if scheme not in registry.backends:
        schemes = "|".join(b for b in registry.backends if b != "inproc")
        raise ValueError(f"unknown scheme {scheme!r}; expected {schemes}://host:port, "
                         "e.g. tcp://127.0.0.1:8786")
    try:
        host, port = parse_host_port(location)
    except ValueError:
        raise ValueError("expected scheme://host:port, e.g. tcp://127.0.0.1:8786") from None
    if not host or not 1 <= port <= 65535:
        raise ValueError("expected a host and a port in 1..65535, e.g. tcp://127.0.0.1:8786")
    if scheme in SCHEDULER_TRANSPORTS:
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except socket.gaierror as exc:
            raise ValueError(f"unknown host {host!r} ({exc.strerror})") from None
        except OSError as exc:
            raise ValueError(f"nothing answers at {host}:{port} ({exc.strerror or 'timed out'})") from None

    async def identity() -> dict:
        comm = await connect(address, timeout=timeout, **Security().get_connection_args("client"))
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> dict:
        return await asyncio.wait_for(identity(), timeout)

    try:
        reply = asyncio.run(bounded())
    except Exception as exc:  # noqa: BLE001 - whatever the attempt raised, the scheduler is not reachable
        why = " ".join(str(exc).split())
        raise ValueError(f"no Dask scheduler answered within {timeout:g} s "
                         f"({type(exc).__name__}{': ' + why if why else ''})") from None
    found = reply.get("type") if isinstance(reply, dict) else None
    if found != "Scheduler":
        raise ValueError(f"answers, but as {found or 'something else'}, not as a Dask scheduler")


def _dask(address: str) -> Callable[..., Iterator[tuple]]:
    def run(jobs: list, workers: int, fn: Callable = run_job) -> Iterator[tuple]:
        from distributed import Client, as_completed

        with Client(address, set_as_default=False) as client:
            futures = client.map(fn, jobs, pure=False)
            try:
                for fut in as_completed(futures, loop=client.loop):
                    yield fut.result()
            finally:
                client.cancel(futures)
    return run


@contextlib.contextmanager
def _sigterm_raises():
    """SIGTERM ends the sweep like Ctrl-C does (finally blocks run, workers are terminated)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def progress_bar(total: int, initial: int, enabled: bool | None, desc: str):
    """A tqdm bar on stderr with rate and time left; ``enabled`` None: only when stderr is a terminal."""
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, disable=not enabled, file=sys.stderr, unit="ep", desc=desc,
                dynamic_ncols=True, smoothing=0.1)


@dataclasses.dataclass
class _Pending:
    """One sweep of ``run_sweeps``: its store opened, what it has stored, its chunks still to run."""

    cfg: SweepConfig
    out: Path
    store: Store
    n_episodes: int
    done: int
    size: int
    jobs: list[Job]
    n_run: int = 0
    elapsed_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """What ``run_sweeps`` runs into one store: ``run_sweep``'s arguments of that name. ``borrowed``: rows
    (``RESULT_COLUMNS`` plus ``episode``, the index into ``episodes``) already known, e.g. the sweep's own
    rows of an ablation's episodes the ablation does not change (``borrowable``): stored as they are, not run.
    ``cost``: the estimated cost of a chunk's episodes (any unit): the chunks run most costly first."""

    cfg: SweepConfig
    out: Path | str
    episodes: Sequence[Episode] | None = None
    restart: bool = False
    gains_path: str | None = None
    borrowed: "pd.DataFrame | None" = None
    cost: Callable[[Sequence[Episode]], float] | None = None
    on_mismatch: str | None = None
    """Logged when the store holds another sweep's parts, which are then discarded (``PlanMismatch`` without)."""


def _open(spec: SweepSpec, workers: int, chunk_size: int | None, runner: Callable,
          log: Callable[[str], None]) -> tuple[_Pending, list[Episode]]:
    cfg, out = spec.cfg, Path(spec.out)
    episodes = list(cfg.episodes() if spec.episodes is None else spec.episodes)
    if not episodes:
        raise ValueError("the sweep has no episodes")
    gains_text = Path(spec.gains_path or gains_mod.default_gains_path()).read_text()
    store = Store(out)
    plan = {"fingerprint": fingerprint(cfg, episodes, gains_text, runner), "episodes": len(episodes),
            "config": cfg.name, "engine": runner_name(runner)}
    try:
        store.open(plan, spec.restart)
    except PlanMismatch:
        if spec.on_mismatch is None:
            raise
        log(spec.on_mismatch)
        store.open(plan, True)
    done = store.done()
    if spec.borrowed is not None and len(spec.borrowed):
        new = spec.borrowed[~spec.borrowed["episode"].isin(done)]
        if len(new):
            store.write_frame(new)
            done.update(int(i) for i in new["episode"])
            log(f"{cfg.name}: {len(new)} episodes it does not change take the sweep's rows")
    todo = [i for i in range(len(episodes)) if i not in done]
    size = chunk_size or default_chunk_size(len(episodes), workers)
    jobs = [Job(cfg, tuple(c), tuple(episodes[i] for i in c), spec.gains_path, runner)
            for c in plan_chunks(episodes, todo, size)]
    return _Pending(cfg, out, store, len(episodes), len(done), size, jobs), episodes


def run_sweeps(
    specs: Sequence[SweepSpec],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    runner: Callable = batch.run_episodes,
    log: Callable[[str], None] = print,
    desc: str | None = None,
    on_finish: Callable[[int, "pd.DataFrame"], None] | None = None,
) -> list[SweepRun]:
    """``run_sweep`` of several sweeps, each into its own store, their chunks on one executor (one process
    pool for all: no pool start-up per sweep, and no worker idle at a sweep's end while another's chunks
    wait); the merged tables in ``specs`` order. With a ``cost`` the chunks run most costly first (which
    chunk runs when changes no row: module docstring). ``on_finish(k, table)``: called with the merged table of
    ``specs[k]`` as soon as its last chunk is stored, on a thread of its own while the other sweeps' chunks
    run (e.g. to write its tables); all calls have returned when this does, and an exception of one is raised."""
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    workers = int(workers or os.cpu_count() or 1)
    pending = [_open(spec, workers, chunk_size, runner, log)[0] for spec in specs]
    jobs = [(k, job) for k, p in enumerate(pending) for job in p.jobs]
    costs = {id(job): specs[k].cost(job.episodes) for k, job in jobs if specs[k].cost is not None}
    if costs:
        jobs.sort(key=lambda kj: -costs.get(id(kj[1]), 0.0))  # stable: uncosted chunks keep their order
    if scheduler and jobs:
        executor, name = _dask(scheduler), f"dask {scheduler}"
    elif workers == 1 or len(jobs) <= 1:
        executor, name = _serial, "in-process"
    else:
        executor, name = _pool, f"process pool ({workers} workers)"
    for p in pending:
        if p.done:
            log(f"resuming {p.out}: {p.done} of {p.n_episodes} episodes stored, {p.n_episodes - p.done} to run")
        if p.jobs:
            log(f"{p.cfg.name}: {sum(len(j.indices) for j in p.jobs)} episodes in {len(p.jobs)} chunks of "
                f"<= {p.size} on {name}")
    left = {k: len(p.jobs) for k, p in enumerate(pending)}
    start = time.perf_counter()
    bar = progress_bar(sum(p.n_episodes for p in pending), sum(p.done for p in pending), progress,
                       desc or (pending[0].cfg.name if len(pending) == 1 else f"{len(pending)} sweeps"))

    def finish(p: _Pending) -> None:
        if p.n_run:
            p.elapsed_s = time.perf_counter() - start
            p.store.log_run({"episodes_run": p.n_run, "elapsed_s": round(p.elapsed_s, 3), "executor": name,
                             "chunk_size": p.size, "finished": p.done + p.n_run == p.n_episodes,
                             "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})

    def merged(k: int) -> "pd.DataFrame":
        table = pending[k].store.merge(pending[k].n_episodes)
        if on_finish is not None:
            on_finish(k, table)
        return table

    from concurrent.futures import ThreadPoolExecutor

    finished: dict[int, object] = {}  # k -> the future of merged(k)
    with ThreadPoolExecutor(1, thread_name_prefix="sweep-finish") as finisher:
        for k in range(len(pending)):
            if not left[k]:  # nothing to run: stored already
                finished[k] = finisher.submit(merged, k)
        try:
            with _sigterm_raises(), bar, contextlib.closing(executor(jobs, workers, run_tagged)) as results:
                for k, indices, rows in results:
                    p = pending[k]
                    p.store.write(indices, rows)
                    p.n_run += len(indices)
                    bar.update(len(indices))
                    left[k] -= 1
                    if not left[k]:
                        finish(p)
                        finished[k] = finisher.submit(merged, k)
        except KeyboardInterrupt:
            for future in finished.values():
                future.cancel()
            raise SweepInterrupted(sum(p.done + p.n_run for p in pending), sum(p.n_episodes for p in pending),
                                   pending[0].store.dir if len(pending) == 1 else Path(pending[0].out).parent) from None
        finally:
            for k, p in enumerate(pending):
                if left[k]:
                    finish(p)
        merged_tables = [finished[k].result() for k in range(len(pending))]
    elapsed = time.perf_counter() - start
    return [SweepRun(table, p.n_run, p.done, p.elapsed_s if p.n_run else elapsed, name)
            for p, table in zip(pending, merged_tables)]


def run_sweep(
    cfg: SweepConfig,
    out: Path | str,
    *,
    episodes: Sequence[Episode] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    restart: bool = False,
    gains_path: str | None = None,
    runner: Callable = batch.run_episodes,
    log: Callable[[str], None] = print,
) -> SweepRun:
    """Run ``episodes`` (default ``cfg.episodes()``) into the store under ``out``, resuming what is
    stored, and return the merged per-episode table.

    workers: processes of the local pool (default ``os.cpu_count()``; 1 runs in this process);
    scheduler: a Dask scheduler address (``tcp://host:port``) to run the chunks on instead;
    progress: tqdm bar on stderr (default: when stderr is a terminal);
    runner: what runs a chunk, a top-level function with the signature of ``batch.run_episodes``
    (another engine plugs in here and keeps resume, progress and the results store).
    """
    spec = SweepSpec(cfg, out, episodes, restart, gains_path)
    return run_sweeps([spec], workers=workers, scheduler=scheduler, chunk_size=chunk_size, progress=progress,
                      runner=runner, log=log)[0]


def record_trajectories(cfg: SweepConfig, out: Path | str, results: "pd.DataFrame", gains_path: str | None = None) -> int:
    """Re-simulate with the batch engine, recording, the example episodes of ``results`` (the sweep's table;
    ``vs_report.figures.examples`` and, in depth mode ``estimated``, ``figures.depth_examples`` pick them) and
    store each as ``DIR/trajectories/<episode>.npz`` (``vs_report.stored.Trajectory``, with the depths the law
    was given), replacing those stored before; returns how many."""
    from vs_report import figures

    where = Path(out) / stored.TRAJECTORIES
    shutil.rmtree(where, ignore_errors=True)
    where.mkdir(parents=True)
    picks = figures.examples(results, cfg.methods, cfg.tasks) + figures.depth_examples(results, cfg.methods, cfg.tasks)
    for row, _why in picks:
        ep = Episode(row["method"], row["task"], float(row["value"]), float(row["noise_px"]), row["depth_mode"],
                     int(row["trial"]))
        res = batch.run_group([ep], cfg.base_seed, cfg.scene, cfg.criteria, cfg.interaction, gains_path, record=True,
                              decomposition=cfg.decomposition, platform=cfg.platform)
        rerun = batch.row(ep, cfg.base_seed, res, 0)
        steps = slice(0, rerun["iterations"] + 1)
        tr = res.trajectory
        stored.Trajectory(tr.features_true[steps, 0], tr.features_measured[steps, 0], tr.poses[steps, 0, :3, 3], rerun,
                          tr.depths_true[steps, 0], tr.depths_used[steps, 0]).write(out, stored.trajectory_stem(rerun))
    return len(picks)


def write_gains(where: Path | str, setting, methods, base_path: Path | str | None = None) -> str:
    """``where/gains.yaml`` for ``methods`` from a gains setting (``config.parse_gains``; "uniform": per
    method the median of its six in ``base_path``, default the calibrated file); returns its path."""
    path = Path(where) / "gains.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# Gains of this run ({describe_gains(setting)}), written by vs_orchestrator.sweep;\n"
                    "# the calibrated file's layout: per method, the diagonal of Gamma per iteration (an adaptive\n"
                    "# gain: its value at zero error, and its parameters under `adaptive`).\n"
                    + yaml.safe_dump(gains_table(setting, methods, base_path), sort_keys=False))
    return str(path.resolve())


def sweep_gains(cfg: SweepConfig, out: Path | str) -> str | None:
    """The gains file of the sweep ``cfg``, ``out/gains.yaml`` (the report shows it): the config's ``gains``
    written out, returned as the path to run with; without them a copy of the calibrated file and None
    (every worker then reads its own installed copy)."""
    if cfg.gains is None:
        Path(out).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(gains_mod.default_gains_path(), Path(out) / "gains.yaml")
        return None
    return write_gains(out, cfg.gains, cfg.methods)


EPISODE_KEYS = ("method", "task", "value", "noise_px", "depth_mode", "trial")
"""The columns of a result row that name its episode (``config.Episode``'s fields)."""


def unchanged_methods(cfg: SweepConfig, acfg: SweepConfig, own_gains: bool) -> tuple[str, ...]:
    """The methods of the variant ``acfg`` of ``cfg`` whose every episode gives the row of the same episode of
    ``cfg``: with the sweep's gains and nothing else changed but the trial count and the homography solution
    rule, every method when the rule is the sweep's, else those whose laws decompose no homography
    (``vs_core.control.make_law`` passes the rule only to a ``HomographyLaw``: IBVS and PC&SH)."""
    from vs_core import control

    if own_gains:
        return ()
    if dataclasses.replace(acfg, name=cfg.name, ablations=cfg.ablations, trials=cfg.trials,
                           decomposition=cfg.decomposition, compose=cfg.compose) != cfg:
        return ()
    if acfg.decomposition == cfg.decomposition:
        return tuple(acfg.methods)
    return tuple(m for m in acfg.methods
                 if m in control.LAWS and not issubclass(control.LAWS[m], control.HomographyLaw))


def borrowed_rows(results: "pd.DataFrame", episodes: Sequence[Episode], methods: Sequence[str]) -> "pd.DataFrame":
    """The rows of ``results`` of those ``episodes`` of ``methods`` it holds, with ``episode``, the index into
    ``episodes`` (``SweepSpec.borrowed``)."""
    import pandas as pd

    key = operator.attrgetter(*EPISODE_KEYS)  # dataclasses.astuple without its deep copies (seconds a grid)
    wanted = pd.DataFrame([(*key(e), i) for i, e in enumerate(episodes) if e.method in methods],
                          columns=[*EPISODE_KEYS, "episode"])
    if wanted.empty:
        return wanted
    rows = results[list(RESULT_COLUMNS)].merge(wanted, on=list(EPISODE_KEYS), how="inner", validate="one_to_one")
    return rows.sort_values("episode", kind="stable").reset_index(drop=True)


def chunk_cost(results: "pd.DataFrame", max_iterations: int) -> Callable[[Sequence[Episode]], float]:
    """An estimate of a chunk's cost for ``SweepSpec.cost``: the mean iterations of its episodes' (method, depth
    mode, noise) in ``results`` (``max_iterations`` where it has none), summed."""
    means = results.groupby(["method", "depth_mode", "noise_px"], sort=False)["iterations"].mean().to_dict()

    def cost(episodes: Sequence[Episode]) -> float:
        return float(sum(means.get((e.method, e.depth_mode, e.noise_px), max_iterations) for e in episodes))
    return cost


def run_ablations(cfg: SweepConfig, out: Path | str, results: "pd.DataFrame", *, workers: int | None = None,
                  scheduler: str | None = None, progress: bool | None = None, gains_path: str | None = None,
                  restart: bool = False, log: Callable[[str], None] = print, cells: "pd.DataFrame | None" = None,
                  borrow: bool = True) -> list[tuple[str, str]]:
    """Run (or resume) every ablation of ``cfg`` into ``out/ablations/<name>/``, a results directory of its
    own (tables, ``config.yaml``, ``ablation.json``), on the (method, task) cells of the claims that do
    not fully reproduce on ``results`` (``vs_report.claims.failing_cells``), the episodes of those the claims
    read (``claims.reads``: every noise level with true depth, the noise-free ones of the other depth modes);
    returns those cells. With none, stored ablations are removed. An ablation that changes the
    platform (``Ablation.whole_grid``) runs on the whole grid instead, whatever the claims. An ablation runs
    with the sweep's gains (``gains_path``, as ``sweep_gains`` returned it) unless it sets its own;
    ``restart`` discards what the ablations stored, as ``run_sweep``'s does for the sweep.

    All ablations' chunks run on one executor (``run_sweeps``), the costliest first (``chunk_cost``). The
    episodes an ablation does not change (``unchanged_methods``) take the sweep's rows of ``results`` instead
    of running again (``borrow``: ``results`` came from the batch engine, which the ablations run on).
    cells: ``tables.cell_table(results)`` when the caller has it."""
    from vs_report import claims, tables

    cells_table = tables.cell_table(results) if cells is None else cells
    pairs = claims.failing_cells(claims.evaluate(cells_table), cfg.methods, cfg.tasks)
    grid = [(m, t) for m in cfg.methods for t in cfg.tasks]
    cost = chunk_cost(results, cfg.max_iterations)
    specs, written = [], []
    for a in cfg.ablations:
        where = Path(out) / stored.ABLATIONS / a.name
        ab_cells = grid if a.whole_grid else pairs
        if not ab_cells:
            shutil.rmtree(where, ignore_errors=True)
            continue
        acfg = cfg.ablation(a.name)
        episodes = [e for e in acfg.episodes() if (e.method, e.task) in ab_cells
                    and (a.whole_grid or claims.reads(e.depth_mode, e.noise_px))]
        where.mkdir(parents=True, exist_ok=True)
        own = (write_gains(where, a.gains, acfg.methods, Path(out) / "gains.yaml") if a.gains is not None
               else gains_path)
        same = unchanged_methods(cfg, acfg, a.gains is not None) if borrow else ()
        specs.append(SweepSpec(acfg, where, episodes, restart, own, borrowed_rows(results, episodes, same) if same
                               else None, cost,
                               f"{where} holds another run of this ablation (its settings, gains or episodes "
                               f"changed, e.g. the {'grid' if a.whole_grid else 'failing claims'}); running it afresh"))
        written.append((a, acfg, where, ab_cells, len(episodes)))

    def store_tables(k: int, results: "pd.DataFrame") -> None:
        # While the other ablations' chunks run (run_sweeps' on_finish).
        a, acfg, where, ab_cells, n = written[k]
        tables.write_results(where, results)
        (where / stored.CONFIG).write_text(yaml.safe_dump(acfg.to_dict(), sort_keys=False))
        stored.AblationInfo(a.name, a.describe(cfg.scene), a.change(cfg.scene) or a.describe(cfg.scene),
                            tuple(ab_cells), n, acfg.platform.kind if a.whole_grid else None).write(where)

    if specs:
        run_sweeps(specs, workers=workers, scheduler=scheduler, progress=progress, log=log, desc="ablations",
                   on_finish=store_tables)
    return pairs

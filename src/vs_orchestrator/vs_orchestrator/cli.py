"""``vs-orchestrate``: run episodes and sweeps of the paper's experiments, calibrate gains.

Exit codes: 0 done; 1 ``calibrate --check`` found a difference; 2 bad input (an argument, a config, a path,
a scheduler address), one line naming it, before any work starts; 3 an internal error, one line
(``VS_ORCHESTRATE_DEBUG=1`` shows the traceback); 4 ``recommend``: the stored results do not cover the
question (no such platform, task or depth mode), said on one line; 130 interrupted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml

from vs_core import gains
from vs_core.adaptive import FIELDS as ADAPTIVE_FIELDS
from vs_core.control import DECOMPOSITIONS, DOFS, INTERACTIONS, LAWS
from vs_core.engine import FLIPS_COLUMN
from vs_core.halt import HaltCriteria
from vs_core.homography import FLIP_ANGLE_DEG
from vs_core.scene import DEPTH_MODES, Scene
from vs_core.tasks import TASKS, get_task

from vs_orchestrator import batch, paths
from vs_orchestrator.config import (ENGINES, LIMITS, ConfigError, Episode, SweepConfig, load, parse_gains, parse_platform,
                                    parse_sensor)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


GRAPH_CHUNK = 32
"""Episodes per chunk of a --engine graph sweep (each chunk starts its worker's nodes once)."""
GRAPH_BAGS, GRAPH_LOGS = "bags", "logs"
"""Where --engine graph writes the episodes' bags (under the sweep's DIR, else the working directory) and,
in a sweep, the node logs."""
VERSIONS = "versions.json"


class UsageError(ValueError):
    """Bad command-line input: reported on one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line, ``vs-orchestrate episode: error: argument --seed: ...``, exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (--help for usage)\n")


def bounded(limit: str):
    """An argparse type: the argument as a number within ``config.LIMITS[limit]``, else an error naming
    the bound (so every numeric flag is refused before anything runs, whatever the engine)."""
    bound = LIMITS[limit]

    def number(text: str) -> int | float:
        try:
            return bound.parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return number


def sensor_sides(text: str) -> tuple[int | None, int | None]:
    """An argparse type: ``--sensor WxH`` [px] or ``none`` as the Scene's (sensor_width_px, sensor_height_px)."""
    try:
        return parse_sensor("--sensor", text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--sensor: ")) from None


def check_arguments(args) -> None:
    """The checks of what one flag's bound (its argparse type) cannot see, before anything runs:
    ``episode --value`` within its task's range, what ``--features image`` and ``--compose`` allow. UsageError naming
    the argument."""
    if getattr(args, "compose", False) and args.engine != "graph":
        raise UsageError("--compose runs the node graph's workers in one process each: add --engine graph")
    if args.command != "episode":
        return
    if args.platform == "free" and args.urdf is not None:
        raise UsageError("--urdf needs --platform arm")
    if args.platform == "free" and args.mount is not None:
        raise UsageError("--mount needs --platform arm")
    try:
        get_task(args.task).check(np.array(args.value))
    except ValueError as exc:
        raise UsageError(f"--value: {exc}") from None
    if args.features == "image":
        if args.engine != "graph":
            raise UsageError("--features image runs the node graph: add --engine graph")
        if args.compose:
            raise UsageError("--compose: --features image runs all its nodes in one process already")
        if args.noise != 0 or args.trial != 0:
            raise UsageError("--features image: features come from images; use --image-noise [grey levels] "
                             "instead of --noise, and no --trial")
        if args.sensor != (None, None):
            raise UsageError("--sensor: --features image renders on the camera node's own sensor; no --sensor")
    try:
        Scene(sensor_width_px=args.sensor[0], sensor_height_px=args.sensor[1])
    except ValueError as exc:  # the target's image at the goal does not fit
        raise UsageError(f"--sensor: {exc}") from None


def _versions(gains_path: str | None = None) -> dict:
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("numpy", "PyYAML", "opencv-python-headless", "ros-jazzy-rclpy", "pandas", "pyarrow", "matplotlib",
                 "dask", "distributed"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    try:
        import subprocess

        here = Path(__file__).resolve().parent
        out["git_commit"] = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        out["git_worktree"] = "modified" if dirty else "clean"
    except (OSError, subprocess.CalledProcessError):
        pass
    # Named relative to the repository or to DIR (the config's gains are written to DIR/gains.yaml), never by
    # the path of this machine's install; the hash says which file it was.
    out["gains_file"] = gains.GAINS_FILE if gains_path else gains.COMMITTED_GAINS
    out["gains_sha256"] = hashlib.sha256(Path(gains_path or gains.default_gains_path()).read_bytes()).hexdigest()
    return out


def _check_engine(engine: str) -> None:
    if engine not in ENGINES:
        raise UsageError(f"--engine {engine}: allowed {', '.join(ENGINES)}")


def _graph_runner(out: Path | None = None, compose: bool = False):
    """batch.run_episodes' stand-in for --engine graph: bags under OUT/bags (else bags/), node logs
    under OUT/logs (else a temporary directory); ``compose``: each worker's nodes in one process."""
    import functools

    from vs_orchestrator import graph

    options = graph.GraphOptions(bag_dir=(out / GRAPH_BAGS) if out else GRAPH_BAGS,
                                 log_dir=(out / GRAPH_LOGS) if out else None, compose=compose)
    return functools.partial(graph.run_episodes, options=options)


# --- path arguments and the scheduler: checked before any work starts (vs_orchestrator.paths) -----------

def _results_layout(ablations=(), graph: bool = False) -> tuple[list[str], list[str]]:
    """(directories, files) a sweep writes under its DIR, relative to it: what ``paths.output_dir`` checks."""
    from vs_orchestrator import sweep
    from vs_report import report, stored, tables

    def store(prefix: str) -> tuple[list[str], list[str]]:
        tabled = [f"{prefix}{stem}{ext}" for stem in (tables.RESULTS, tables.CELLS) for ext in (".parquet", ".csv")]
        return ([f"{prefix}{stored.PARTS}"],
                [f"{prefix}{stored.CONFIG}", f"{prefix}{gains.GAINS_FILE}", *tabled,
                 f"{prefix}{stored.PARTS}/{sweep.PLAN}", f"{prefix}{stored.PARTS}/{stored.RUNS}"])

    dirs, files = store("")
    dirs += [stored.TRAJECTORIES, stored.ABLATIONS, report.FIGURES] + ([GRAPH_BAGS, GRAPH_LOGS] if graph else [])
    files += [VERSIONS] + [f"{stem}{ext}" for stem in (report.REPORT, report.ATLAS) for ext in (".md", ".html")]
    for name in ablations:
        where = f"{stored.ABLATIONS}/{name}"
        more_dirs, more_files = store(f"{where}/")
        dirs += [where, *more_dirs]
        files += [*more_files, f"{where}/{stored.ABLATION_INFO}"]
    return dirs, files


def _sweep_out(args, cfg: SweepConfig) -> Path:
    return paths.output_dir("--out", args.out, *_results_layout((a.name for a in cfg.ablations),
                                                                args.engine == "graph"))


def _check_scheduler(address: str | None) -> None:
    from vs_orchestrator import sweep

    if address is None:
        return
    if not address:
        raise UsageError("--scheduler: empty address; expected scheme://host:port, e.g. tcp://127.0.0.1:8786")
    try:
        sweep.check_scheduler(address)
    except ValueError as exc:
        raise UsageError(f"--scheduler {paths.show(address)}: {exc}") from None


GAINS_FILE_MAX_BYTES = 1 << 16
"""A gains file is a few hundred bytes: a larger file at ``calibrate --out`` is something else."""


def _stored_gains(target: Path, exists_to: str) -> dict:
    """The gains table at ``target`` ({} when it is absent or empty); a ``UsageError`` naming what the file
    holds when it is not a gains file (``exists_to``: what the calibration was about to do with it)."""
    from vs_core.gains import DOFS

    if not target.exists():
        return {}

    def refuse(found: str) -> UsageError:
        return UsageError(f"--out {paths.show(target)}: {found}, not a gains file (a mapping of methods "
                          f"{', '.join(LAWS)} to gains on {', '.join(DOFS)}); refusing to {exists_to} it")

    size = target.stat().st_size
    if size > GAINS_FILE_MAX_BYTES:
        raise refuse(f"holds {size} bytes")
    try:
        raw = yaml.safe_load(target.read_bytes().decode())
    except UnicodeDecodeError:
        raise refuse("holds binary data") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise refuse(f"holds text that is not YAML{f' (line {mark.line + 1})' if mark else ''}") from None
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise refuse(f"holds a YAML {type(raw).__name__} ({str(raw)[:40]!r})" if not isinstance(raw, list)
                     else "holds a YAML list")
    others = [k for k in raw if k not in LAWS]
    if others:
        raise refuse(f"holds the key(s) {', '.join(repr(k)[:40] for k in others[:3])}")
    for method, row in raw.items():
        if not (isinstance(row, dict) and set(row) <= set(DOFS)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row.values())):
            raise refuse(f"holds {method}: {str(row)[:40]!r}")
    return raw


def _image_episode(args, value: float, gains_path: str | None) -> dict:
    """--features image: one episode through the camera and detector nodes (vs_orchestrator.image_loop)."""
    from vs_orchestrator import image_loop

    return image_loop.episode_row(args.method, args.task, value, args.depth, args.interaction, args.seed,
                                  args.max_iterations, args.rate, not args.fixed_rate, args.image_noise, args.blur,
                                  gains_file=gains_path, decomposition=args.decomposition)


ADAPTIVE_PREFIX = "adaptive:"
"""--gains adaptive:L0,LINF,SLOPE: the adaptive gain of docs/spec.md "Adaptive gain"."""


def _gains_option(text: str, method: str):
    """--gains G, --gains Tx,Ty,Tz,wx,wy,wz, --gains adaptive:L0,LINF,SLOPE or --gains FILE, as a
    ``config.parse_gains`` setting."""
    if text.startswith(ADAPTIVE_PREFIX):
        parts = [s.strip() for s in text[len(ADAPTIVE_PREFIX):].split(",")]
        try:
            numbers = [float(s) for s in parts]
        except ValueError:
            numbers = []
        if len(numbers) != len(ADAPTIVE_FIELDS):
            raise UsageError(f"--gains {text}: expected adaptive:L0,LINF,SLOPE (the gain at zero error, at infinite "
                             "error, the slope at zero), three numbers")
        return parse_gains("--gains", {"adaptive": dict(zip(ADAPTIVE_FIELDS, numbers))}, Path.cwd(), [method])
    parts = [s.strip() for s in text.split(",")]
    try:
        numbers = [float(s) for s in parts]
    except ValueError:
        if len(parts) == 1:  # not a number: a gains file
            return parse_gains("--gains", text, Path.cwd(), [method])
        raise UsageError(f"--gains {text}: expected one number, six numbers separated by commas "
                         f"({','.join(DOFS)}) or a gains file") from None
    if len(numbers) not in (1, len(DOFS)):
        raise UsageError(f"--gains: {len(numbers)} values {numbers}; expected a number, six numbers ({', '.join(DOFS)}), "
                         "adaptive:L0,LINF,SLOPE or a gains file")
    return parse_gains("--gains", numbers if len(numbers) > 1 else numbers[0], Path.cwd(), [method])


MOUNT_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


def mount_option(text: str) -> tuple[float, ...]:
    """An argparse type: ``--mount X,Y,Z,R,P,Y``, the camera on the arm's last link (x, y, z [m], roll, pitch,
    yaw [rad]), six numbers each within the config's bounds (``config.LIMITS["mount_m"]``, ``["mount_rad"]``)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(f"{paths.show(text)}: expected X,Y,Z,R,P,Y (x, y, z [m], roll, pitch, "
                                         "yaw [rad]), six numbers")
    out = []
    for i, part in enumerate(parts):
        bound = LIMITS["mount_m" if i < 3 else "mount_rad"]
        try:
            out.append(float(bound.parse(part)))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{MOUNT_NAMES[i]}: {exc}") from None
    return tuple(out)


def _platform_option(args):
    """The Platform of ``--platform``, ``--urdf``, ``--arm-rate`` and ``--mount``; UsageError naming why a robot
    cannot be used."""
    spec = {"kind": args.platform, "rate_hz": args.arm_rate}
    if args.urdf is not None:
        spec["urdf"] = str(paths.input_file("--urdf", args.urdf))
    if args.mount is not None:
        spec["mount"] = {"xyz": list(args.mount[:3]), "rpy": list(args.mount[3:])}
    try:
        return parse_platform("--platform", spec, Path.cwd())
    except ConfigError as exc:
        raise UsageError(str(exc).replace("--platform.urdf", "--urdf").replace("--platform.rate_hz", "--arm-rate")
                         .replace("--platform.mount", "--mount")) from None


def cmd_episode(args) -> int:
    _check_engine(args.engine)
    spec = get_task(args.task)
    value = float(args.value)  # within the task's range (check_arguments)
    ep = Episode(args.method, args.task, value, float(args.noise), args.depth, args.trial)
    setting = _gains_option(args.gains, args.method) if args.gains is not None else None
    with tempfile.TemporaryDirectory(prefix="vs-episode-gains-") as tmp:
        gains_path = None
        if setting is not None:
            from vs_orchestrator import sweep

            gains_path = sweep.write_gains(tmp, setting, [args.method])
        if args.features == "image":  # simulator -> camera images -> marker detector -> controller (image_loop)
            row = _image_episode(args, value, gains_path)
        else:
            if args.engine == "graph":
                paths.output_dir("bag directory", GRAPH_BAGS)
            runner = _graph_runner(compose=args.compose) if args.engine == "graph" else batch.run_episodes
            scene = Scene(sensor_width_px=args.sensor[0], sensor_height_px=args.sensor[1])
            on_arm = {} if args.platform == "free" else {"platform": _platform_option(args)}
            row = runner([ep], args.seed, scene, HaltCriteria(max_iterations=args.max_iterations), args.interaction,
                         gains_path, decomposition=args.decomposition, **on_arm)[0]
    row.pop("trial")
    if args.json:
        print(json.dumps(row))
    else:
        unit = spec.unit
        print(f"{row['method']} on {row['task']} ({spec.description}) = {row['value']:g} {unit}, "
              f"noise {row['noise_px']:g} px, depth {row['depth_mode']}, seed {row['seed']}, trial {args.trial}")
        print("  gains (" + ", ".join(DOFS) + "): " + ", ".join(f"{row[f'gain_{d}']:g}" for d in DOFS)
              + " per iteration" + (f", adaptive: {row['gain_at_infinity']:g} at infinite error, slope at zero "
                                    f"{row['gain_slope_at_zero']:g}" if row["gain_schedule"] == "adaptive" else ""))
        print(f"  halt: {row['halt_reason']} after {row['iterations']} iterations")
        print(f"  final error: {row['final_error_px']:.3f} px measured, {row['final_error_true_px']:.3f} px true")
        print(f"  max feature excursion {row['max_feature_excursion_px']:.1f} px, camera excursion "
              f"{row['max_camera_excursion_m']:.3f} m, camera rotation {row['max_camera_rotation_deg']:.1f} deg")
        if not math.isnan(row[FLIPS_COLUMN]):
            print(f"  homography solution ({args.decomposition}): the plane normal flipped (> {FLIP_ANGLE_DEG:g} deg) "
                  f"at {row[FLIPS_COLUMN]:.0f} steps")
    return 0


def _progress(args) -> bool | None:
    """tqdm bars: off with --no-progress, else on when stderr is a terminal."""
    return False if args.no_progress else None


def _figure_bar(args):
    """``vs_report.report.build``'s progress bar for the figures."""
    from vs_orchestrator import sweep

    return lambda total: sweep.progress_bar(total, 0, _progress(args), "figures")


def cmd_sweep(args) -> int:
    _check_engine(args.engine)
    cfg = load(paths.input_file("--config", args.config))
    from vs_report import report, tables
    from vs_orchestrator import sweep

    out = _sweep_out(args, cfg)
    _check_scheduler(args.scheduler)
    out.mkdir(parents=True, exist_ok=True)
    graph = args.engine == "graph"
    engine = {"runner": _graph_runner(out, args.compose or cfg.compose)} if graph else {}
    gains_path = sweep.sweep_gains(cfg, out)
    run = sweep.run_sweep(cfg, out, workers=args.workers, scheduler=args.scheduler,
                          chunk_size=args.chunk_size or (GRAPH_CHUNK if graph else None),
                          progress=_progress(args), restart=args.restart, gains_path=gains_path, **engine)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    (out / VERSIONS).write_text(json.dumps(_versions(gains_path), indent=2) + "\n")
    cells = tables.cell_table(run.results)
    # The tables are written on a thread of their own while the ablations run (nothing before the report reads them).
    with ThreadPoolExecutor(1, thread_name_prefix="write-results") as writer:
        written = writer.submit(lambda: [tables.write_table(run.results, out, tables.RESULTS),
                                         tables.write_table(cells, out, tables.CELLS)])
        print(tables.summary_text(run.results))
        print(f"{len(run.results)} episodes -> {out / 'results.parquet'}, {out / 'results.csv'} "
              f"({run.episodes_run} run now in {run.elapsed_s:.1f} s, {run.episodes_resumed} resumed)")
        sweep.record_trajectories(cfg, out, run.results, gains_path)
        if cfg.ablations and not args.no_ablations:
            start = time.perf_counter()
            sweep.run_ablations(cfg, out, run.results, workers=args.workers, scheduler=args.scheduler,
                                progress=_progress(args), gains_path=gains_path, restart=args.restart, cells=cells,
                                borrow=not graph)
            print(f"ablations: {len(cfg.ablations)} in {time.perf_counter() - start:.1f} s")
        written.result()
    if not args.no_report:
        path = report.build(out, workers=args.workers, bar=_figure_bar(args))
        print(f"report -> {path}, {path.with_suffix('.html')}")
    return 0


def cmd_report(args) -> int:
    from vs_report import report

    out = paths.input_dir("DIR", args.dir)
    if args.publish is None:
        out = paths.output_dir("DIR", out, *_results_layout())
    if not (out / "config.yaml").exists():
        raise UsageError(f"DIR {paths.show(out)}: no config.yaml; not a sweep directory "
                         "(run `vs-orchestrate sweep` first)")
    if args.publish is None:
        path = report.build(out, workers=args.workers, bar=_figure_bar(args))
        print(f"report -> {path}, {path.with_suffix('.html')}")
        return 0
    dest = paths.output_dir("--publish", args.publish, [report.FIGURES], [f"{report.REPORT}.md"])
    if dest.resolve() == out.resolve():
        raise UsageError(f"--publish {paths.show(dest)}: is DIR itself; name another directory")
    try:
        path = report.build(out, publish=dest, workers=args.workers, bar=_figure_bar(args))
    except report.TooLarge as exc:
        print(f"vs-orchestrate report: error: {exc}", file=sys.stderr)
        return 3
    print(f"report -> {path} ({report.check_size(dest) / 1e6:.2f} MB)")
    return 0


def cmd_calibrate(args) -> int:
    methods = args.methods or list(LAWS)
    target = paths.input_file("--out", args.out) if args.check else paths.output_file("--out", args.out)
    stored = _stored_gains(target, "check" if args.check else "overwrite")
    table = {m: {} for m in LAWS}
    if args.methods:
        table.update(stored)
    table.update(gains.calibrate(methods))
    text = gains.render({m: row for m, row in table.items() if row})
    if args.check:
        if target.read_text() != text:
            print(f"{target} differs from a fresh calibration:\n{text}", file=sys.stderr)
            return 1
        print(f"{target} matches a fresh calibration")
        return 0
    target.write_text(text)
    print(text, end="")
    return 0


NOT_COVERED = 4
"""``recommend``'s exit code when the stored results do not cover the question."""
DEFAULT_RESULTS = os.path.join("results", "quick")
"""``recommend``'s results directory by default: what ``make run`` writes."""


def cmd_recommend(args) -> int:
    from vs_report import recommend, tables

    where = paths.input_dir("--results", args.results)
    try:
        results = tables.read_by_platform(where)
    except FileNotFoundError as exc:
        raise UsageError(f"--results {paths.show(where)}: {exc}") from None
    answer = recommend.rank(results, args.task, args.value, args.noise, args.depth, args.platform)
    if args.json:
        print(json.dumps({"covered": answer.covered, "cell": answer.cell, "notes": answer.notes,
                          "ranking": answer.rows}))
    else:
        question = (f"{args.task} = {args.value:g} {TASKS[args.task].unit}, noise {args.noise:g} px, depth "
                    f"{args.depth}, platform {args.platform}")
        print(f"methods for {question} (results: {where}):")
        for note in answer.notes:
            print(f"  note: {note}")
        if answer.rows:
            print(f"  {'rank':<5}{'method':<20}{'success':>8}{'camera excursion':>18}{'iterations':>12}{'episodes':>10}")
        for i, r in enumerate(answer.rows, 1):
            name = r["method"] + (f" ({r['gain_schedule']} gain)" if "gain_schedule" in r else "")
            print(f"  {i:<5}{name:<20}{r['success_rate']:>8.0%}{r['mean_camera_excursion_m']:>16.3f} m"
                  f"{r['mean_iterations']:>12.1f}{r['episodes']:>10}")
    return 0 if answer.covered else NOT_COVERED


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vs-orchestrate", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("episode", help="run one episode and print its metrics")
    e.add_argument("--method", required=True, choices=list(LAWS))
    e.add_argument("--task", required=True, choices=list(TASKS))
    e.add_argument("--value", required=True, type=float, help="task value, within the task's range (deg for t1, t3, "
                                                              "t4; m for t2)")
    e.add_argument("--noise", type=bounded("noise_px"), default=0.0,
                   help=f"noise standard deviation, {LIMITS['noise_px']}")
    e.add_argument("--depth", default="true", choices=DEPTH_MODES)
    e.add_argument("--interaction", default="current", choices=INTERACTIONS)
    e.add_argument("--decomposition", default="continuity", choices=DECOMPOSITIONS,
                   help="which homography solution 2.5D and KD take (IBVS and PC&SH ignore it)")
    e.add_argument("--gains", metavar="G | Tx,Ty,Tz,wx,wy,wz | adaptive:L0,LINF,SLOPE | FILE",
                   help="gains per iteration: one for all six DOFs (ViSP's and MVTB's lambda), six separated by "
                        "commas, an adaptive gain (ViSP's vpAdaptiveGain: gain at zero error, at infinite error, "
                        "slope at zero; docs/spec.md \"Adaptive gain\"), or a gains file (vs_core/data/gains.yaml's "
                        "layout); default: the calibrated gains")
    e.add_argument("--seed", type=bounded("seed"), default=0, help=f"base seed, {LIMITS['seed']}")
    e.add_argument("--trial", type=bounded("trial"), default=0, help=f"trial index, {LIMITS['trial']}")
    e.add_argument("--max-iterations", type=bounded("max_iterations"), default=300,
                   help=f"halt at this measurement at the latest, {LIMITS['max_iterations']}")
    e.add_argument("--sensor", type=sensor_sides, default=(None, None), metavar="WxH | none",
                   help=f"a finite sensor of W x H px, {LIMITS['sensor_px']} a side, centred on the principal point: "
                        "features on its pixel grid, halt left_image when one leaves it (default none: the paper's "
                        "unbounded image plane)")
    e.add_argument("--engine", default="batch", choices=ENGINES)
    e.add_argument("--compose", action="store_true",
                   help="with --engine graph: run each worker's sim, metrics and controller nodes in one process on "
                        "one executor (about twice the lockstep steps per second) instead of one process per node")
    e.add_argument("--features", default="sim", choices=("sim", "image"),
                   help="with --engine graph: features from the simulator, or from rendered camera images "
                        "through the marker detector node")
    e.add_argument("--fixed-rate", action="store_true",
                   help="--features image: the simulator at a fixed rate on the wall clock instead of lockstep")
    e.add_argument("--rate", type=bounded("rate_hz"), default=32.0,
                   help=f"--features image: measurement rate, {LIMITS['rate_hz']}")
    e.add_argument("--image-noise", type=bounded("image_noise"), default=0.0,
                   help=f"--features image: pixel noise, {LIMITS['image_noise']}")
    e.add_argument("--blur", type=bounded("blur_px"), default=0.0,
                   help=f"--features image: optical blur sigma, {LIMITS['blur_px']}")
    e.add_argument("--platform", default="free", choices=("free", "arm"),
                   help="what carries the camera: free (the paper's) or arm (the UR5e, or --urdf)")
    e.add_argument("--urdf", metavar="FILE", help="the arm's robot: a URDF of 6 revolute joints (needs --platform arm)")
    e.add_argument("--arm-rate", type=bounded("arm_rate_hz"), default=10.0,
                   help=f"the arm's control rate, {LIMITS['arm_rate_hz']} (one iteration per period)")
    e.add_argument("--mount", type=mount_option, metavar="X,Y,Z,R,P,Y",
                   help=f"the camera on the arm's last link: offsets x, y, z {LIMITS['mount_m'].interval()}, roll, "
                        f"pitch, yaw {LIMITS['mount_rad'].interval()} (a URDF origin; default 0,0,0,0,0,0: the optical "
                        "axis along the tool's z axis; needs --platform arm)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_episode)

    s = sub.add_parser("sweep", help="run a grid from a YAML config (resumable), its example trajectories and "
                                     "ablations, then write DIR/report.md")
    s.add_argument("--config", required=True)
    s.add_argument("--out", required=True, help="output directory DIR; rerunning into it resumes the sweep")
    s.add_argument("--engine", default="batch", choices=ENGINES)
    s.add_argument("--compose", action="store_true",
                   help="with --engine graph: run each worker's sim, metrics and controller nodes in one process on "
                        "one executor (also the config's graph: {compose: true})")
    s.add_argument("--workers", type=bounded("workers"),
                   help=f"processes of the local pool, {LIMITS['workers']} (default: every core; 1 = in-process)")
    s.add_argument("--scheduler", help="Dask scheduler address (tcp://host:port): run the chunks on that cluster")
    s.add_argument("--chunk-size", type=bounded("chunk_size"),
                   help=f"episodes per unit of work, {LIMITS['chunk_size']} (default: from the grid and workers)")
    s.add_argument("--restart", action="store_true",
                   help="discard results stored in DIR (the sweep's and its ablations') instead of resuming")
    s.add_argument("--no-report", action="store_true",
                   help="store the results, trajectories and ablations, but write no report (`vs-orchestrate report "
                        "DIR` writes it)")
    s.add_argument("--no-ablations", action="store_true", help="do not run (or resume) the config's ablations")
    s.add_argument("--no-progress", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_sweep)

    r = sub.add_parser("report", help="rebuild DIR/report.md and .html from the results stored in DIR (runs nothing)")
    r.add_argument("dir", metavar="DIR")
    r.add_argument("--workers", type=bounded("workers"),
                   help=f"processes for rendering figures, {LIMITS['workers']} (default: every core)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--publish", metavar="DEST",
                   help="write a copy to commit into DEST instead (report.md and compact PNGs, no atlas, at most 5 MB; "
                        "DIR's data named, not linked), writing nothing into DIR (`make reproduce`)")
    r.set_defaults(func=cmd_report)

    w = sub.add_parser("recommend", help="rank the methods for a task on stored sweep results (success rate, then "
                                         "camera excursion, then iterations); exit 4 when they do not cover it")
    w.add_argument("--task", required=True, choices=list(TASKS))
    w.add_argument("--value", required=True, type=float, help="task value in the task's unit (the nearest stored "
                                                              "value is ranked, and said when it differs)")
    w.add_argument("--noise", type=bounded("noise_px"), default=0.0, help=f"noise, {LIMITS['noise_px']}")
    w.add_argument("--depth", default="true", choices=DEPTH_MODES)
    w.add_argument("--platform", default="camera", help="platform of the stored results (camera, or free: the "
                                                        "paper's free-flying camera; arm: the sweep's, or an "
                                                        "ablation's with platform: arm)")
    w.add_argument("--results", default=DEFAULT_RESULTS, help=f"results directory of a sweep (default: "
                                                              f"{DEFAULT_RESULTS})")
    w.add_argument("--json", action="store_true", help="print one JSON object")
    w.set_defaults(func=cmd_recommend)

    c = sub.add_parser("calibrate", help="calibrate per-DOF gains and write the gains file")
    c.add_argument("--methods", nargs="*", choices=list(LAWS))
    c.add_argument("--out", default=gains.COMMITTED_GAINS)
    c.add_argument("--check", action="store_true", help="exit 1 if the file differs from a fresh calibration")
    c.set_defaults(func=cmd_calibrate)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0), or a bad argument (2; its one-line error is printed)
        return int(exc.code or 0)
    from vs_orchestrator.sweep import SweepInterrupted

    try:
        check_arguments(args)
        return args.func(args)
    except SweepInterrupted as exc:
        print(f"vs-orchestrate {args.command}: {exc}", file=sys.stderr)
        return 130
    except (ConfigError, UsageError, ValueError, FileNotFoundError) as exc:
        print(f"vs-orchestrate {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # never a traceback on the user's terminal, unless asked for
        if os.environ.get("VS_ORCHESTRATE_DEBUG"):
            raise
        why = " ".join(str(exc).split())
        print(f"vs-orchestrate {args.command}: internal error: {type(exc).__name__}: {why} "
              "(VS_ORCHESTRATE_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())

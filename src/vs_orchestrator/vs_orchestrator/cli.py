"""``vs-orchestrate``: run episodes and sweeps of the paper's experiments, calibrate gains."""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np
import yaml

from vs_core import gains
from vs_core.control import INTERACTIONS, LAWS
from vs_core.halt import HaltCriteria
from vs_core.scene import DEPTH_MODES, Scene
from vs_core.tasks import TASKS, get_task

from vs_orchestrator import batch
from vs_orchestrator.config import ENGINES, ConfigError, Episode, load

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


class UsageError(ValueError):
    """Bad command-line input: reported on one line, exit code 2."""


def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("numpy", "PyYAML", "opencv-python-headless", "ros-jazzy-rclpy"):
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
    except (OSError, subprocess.CalledProcessError):
        pass
    out["gains_file"] = str(gains.default_gains_path())
    return out


def _check_engine(engine: str) -> None:
    if engine == "graph":
        raise UsageError("--engine graph: the node-graph engine is not available yet; use --engine batch")


def cmd_episode(args) -> int:
    _check_engine(args.engine)
    spec = get_task(args.task)
    value = spec.check(np.array(args.value)).item()
    if args.noise < 0:
        raise UsageError(f"--noise must be >= 0 px, got {args.noise}")
    if args.trial < 0 or args.seed < 0:
        raise UsageError("--seed and --trial must be >= 0")
    ep = Episode(args.method, args.task, value, float(args.noise), args.depth, args.trial)
    row = batch.run_episodes([ep], args.seed, Scene(), HaltCriteria(max_iterations=args.max_iterations), args.interaction)[0]
    row.pop("trial")
    if args.json:
        print(json.dumps(row))
    else:
        unit = spec.unit
        print(f"{row['method']} on {row['task']} ({spec.description}) = {row['value']:g} {unit}, "
              f"noise {row['noise_px']:g} px, depth {row['depth_mode']}, seed {row['seed']}, trial {args.trial}")
        print(f"  halt: {row['halt_reason']} after {row['iterations']} iterations")
        print(f"  final error: {row['final_error_px']:.3f} px measured, {row['final_error_true_px']:.3f} px true")
        print(f"  max feature excursion {row['max_feature_excursion_px']:.1f} px, camera excursion "
              f"{row['max_camera_excursion_m']:.3f} m, camera rotation {row['max_camera_rotation_deg']:.1f} deg")
    return 0


def write_csv(path: Path, rows: list[dict], columns) -> None:
    """Write rows atomically: a reader never sees a partial file under the final name."""
    tmp = path.with_name(path.name + ".partial")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    tmp.replace(path)


def summarise(rows: list[dict]) -> str:
    """One line per (method, task, depth mode): episodes, success rate, mean iterations."""
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["method"], r["task"], r["depth_mode"]), []).append(r)
    lines = [f"{'method':<7} {'task':<4} {'depth':<8} {'episodes':>8} {'success':>8} {'mean it.':>8} {'max cam. m':>10}"]
    for (m, t, d), rs in cells.items():
        ok = [r for r in rs if r["halt_reason"] == "success"]
        mean_it = np.mean([r["iterations"] for r in ok]) if ok else float("nan")
        cam = max(r["max_camera_excursion_m"] for r in rs)
        lines.append(f"{m:<7} {t:<4} {d:<8} {len(rs):>8} {len(ok) / len(rs):>8.0%} {mean_it:>8.1f} {cam:>10.3f}")
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    _check_engine(args.engine)
    cfg = load(args.config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes = cfg.episodes()
    rows = batch.run_episodes(episodes, cfg.base_seed, cfg.scene, cfg.criteria, cfg.interaction)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    (out / "versions.json").write_text(json.dumps(_versions(), indent=2) + "\n")
    write_csv(out / "results.csv", rows, batch.COLUMNS)
    print(summarise(rows))
    print(f"{len(rows)} episodes -> {out / 'results.csv'}")
    return 0


def cmd_calibrate(args) -> int:
    methods = args.methods or list(LAWS)
    target = Path(args.out)
    table = {m: {} for m in LAWS}
    if args.methods and target.exists():
        table.update(yaml.safe_load(target.read_text()) or {})
    table.update(gains.calibrate(methods))
    text = gains.render({m: row for m, row in table.items() if row})
    if args.check:
        current = target.read_text() if target.exists() else ""
        if current != text:
            print(f"{target} differs from a fresh calibration:\n{text}", file=sys.stderr)
            return 1
        print(f"{target} matches a fresh calibration")
        return 0
    target.write_text(text)
    print(text, end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vs-orchestrate", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("episode", help="run one episode and print its metrics")
    e.add_argument("--method", required=True, choices=list(LAWS))
    e.add_argument("--task", required=True, choices=list(TASKS))
    e.add_argument("--value", required=True, type=float, help="task value (deg for t1, t3, t4; m for t2)")
    e.add_argument("--noise", type=float, default=0.0, help="noise standard deviation [px]")
    e.add_argument("--depth", default="true", choices=DEPTH_MODES)
    e.add_argument("--interaction", default="current", choices=INTERACTIONS)
    e.add_argument("--seed", type=int, default=0, help="base seed")
    e.add_argument("--trial", type=int, default=0)
    e.add_argument("--max-iterations", type=int, default=300)
    e.add_argument("--engine", default="batch", choices=ENGINES)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_episode)

    s = sub.add_parser("sweep", help="run a grid from a YAML config")
    s.add_argument("--config", required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--engine", default="batch", choices=ENGINES)
    s.set_defaults(func=cmd_sweep)

    c = sub.add_parser("calibrate", help="calibrate per-DOF gains and write the gains file")
    c.add_argument("--methods", nargs="*", choices=list(LAWS))
    c.add_argument("--out", default=os.path.join("src", "vs_core", "vs_core", "data", gains.GAINS_FILE))
    c.add_argument("--check", action="store_true", help="exit 1 if the file differs from a fresh calibration")
    c.set_defaults(func=cmd_calibrate)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, UsageError, ValueError) as exc:
        print(f"vs-orchestrate {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""``vs-bag``: look at, measure, export and replay recorded servo episodes (MCAP bags).

BAG is a rosbag2 directory (metadata.yaml and .mcap), a bare .mcap file, or a directory of bags
(a whole sweep), searched recursively. Bags from a camera pipeline (features, goal_features,
camera_info and cmd_twist only) read too; what needs the simulator's truth says so.

Exit codes: 0 done; 1 a recomputed result or a replayed twist differs from the recording, or the
recording is too incomplete to check (``metrics``, ``replay``); 2 bad input (an argument, a path
that is not a bag or cannot be written, unknown message types, a bag with nothing to read): one
line naming it and the problem; 3 an internal error (one line; ``VS_BAG_DEBUG=1`` shows the
traceback); 4 a bag cut short or damaged: read up to where it stops, the rest of it named on stderr.
When several apply: 2, else 4, else 1. The other bags of a directory of bags are read in any case.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from vs_graph.paths import directory_problem, os_error, output_file_problem  # noqa: E402

CRITERIA = {"max_iterations": (int, "iterations"), "success_px": (float, "px"), "steady_iterations": (int, "iterations"),
            "steady_px": (float, "px"), "retreat_m": (float, "m"), "fov_px": (float, "px")}
"""The halt criteria (vs_core.halt.HaltCriteria fields) ``metrics`` takes as options."""
EXIT_DIFFERS = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INCOMPLETE = 4
PRECEDENCE = (EXIT_BAD_INPUT, EXIT_INCOMPLETE, EXIT_DIFFERS)
"""Which exit code wins when several apply."""


class _Run:
    """Collects per-bag errors and warnings of one command, and its exit code."""

    def __init__(self, command: str):
        self.command = command
        self.outcomes: set[int] = set()

    @property
    def code(self) -> int:
        return next((c for c in PRECEDENCE if c in self.outcomes), 0)

    def error(self, text: str) -> None:
        print(f"vs-bag {self.command}: error: {text}", file=sys.stderr)
        self.outcomes.add(EXIT_BAD_INPUT)

    def warn(self, text: str) -> None:
        print(f"vs-bag {self.command}: missing: {text}", file=sys.stderr)

    def read_from(self, stream) -> None:
        """After a bag was read: its problems on stderr, and exit 4 when it was cut short or damaged."""
        from vs_bag.tools import describe_problems, incompleteness

        for p in describe_problems(stream):
            self.warn(p)
        if incompleteness(stream):
            self.outcomes.add(EXIT_INCOMPLETE)

    def differs(self) -> None:
        self.outcomes.add(EXIT_DIFFERS)


def _bags(paths: list[str], run: _Run):
    from vs_bag.read import BagError, find_bags

    for p in paths:
        errors: list[BagError] = []
        try:
            found = find_bags(p, errors)
        except BagError as exc:
            run.error(str(exc))
            continue
        for exc in errors:
            run.error(str(exc))
        yield from found


def cmd_info(args) -> int:
    from vs_bag import tools as bagtools
    from vs_bag.read import BagError

    run = _Run("info")
    docs = []
    for bag in _bags(args.bag, run):
        try:
            d = bagtools.info(bag)
        except BagError as exc:
            run.error(str(exc))
            continue
        docs.append(d)
        for p in d["incomplete"]:
            print(f"vs-bag info: incomplete: {p}", file=sys.stderr)
        if d["incomplete"]:
            run.outcomes.add(EXIT_INCOMPLETE)
        if not args.json:
            print(bagtools.format_info(d))
    if args.json:
        print(json.dumps(docs, indent=1, default=_json_default))
    return run.code


def cmd_metrics(args) -> int:
    from vs_core.halt import HaltCriteria
    from vs_bag import tools as bagtools
    from vs_bag.read import BagError

    run = _Run("metrics")
    criteria = {name: getattr(args, name) for name in CRITERIA if getattr(args, name) is not None}
    for name, value in criteria.items():
        try:
            HaltCriteria(**{name: value})
        except ValueError as exc:
            run.error(f"--{name.replace('_', '-')} {value}: {exc}")
            return run.code
    docs = []
    n_ok = n_all = 0
    for bag in _bags(args.bag, run):
        try:
            results, stream = bagtools.recompute(bag, criteria)
        except BagError as exc:
            run.error(str(exc))
            continue
        run.read_from(stream)
        if not args.json:
            print(f"{bag.path}:")
        for r in results:
            n_all += 1
            n_ok += r.ok
            if not r.ok:
                run.differs()
            if args.json:
                docs.append({"bag": str(bag.path), "episode": r.ctx.episode, "ok": r.ok, "recomputed": r.metrics,
                             "recorded": _result_fields(r.ctx.result), "differences": r.differences,
                             "problems": r.problems})
            else:
                print(bagtools.format_recomputed(r))
    if args.json:
        print(json.dumps(docs, indent=1, default=_json_default))
    elif n_all:
        print(f"{n_ok} of {n_all} episodes match their recorded results")
    return run.code


def _result_fields(result: dict | None) -> dict | None:
    if result is None:
        return None
    from vs_core.engine import METRICS

    return {k: result.get(k) for k in (*METRICS, "halt_reason")}


def cmd_export(args) -> int:
    run = _Run("export")
    if not _output_ok(run, args.out, output_file_problem(args.out)):
        return run.code
    bags = list(_bags(args.bag, run))
    if not bags:
        return run.code
    try:
        return _export(run, bags, args.out)
    except OSError as exc:
        run.error(f"--out {args.out}: {os_error(exc)}")
        return run.code


def _export(run: "_Run", bags: list, out: str) -> int:
    from vs_bag import tools as bagtools
    from vs_bag.read import BagError
    from vs_bag.steps import EpisodeStream, Steps

    writer = bagtools.TableWriter(Path(out))
    n_points = 0
    good = []
    for bag in bags:
        try:
            n_points = max(n_points, bagtools.probe_points(bag))
            good.append(bag)
        except BagError as exc:
            run.error(str(exc))
    episodes = 0
    try:
        for bag in good:
            stream = EpisodeStream(bag)
            try:
                for event in stream:
                    if isinstance(event, Steps):
                        writer.add(bagtools.step_table(event, str(bag.path), n_points))
                    else:
                        episodes += 1
                bagtools.require_messages(stream)
            except BagError as exc:
                run.error(str(exc))
                continue
            run.read_from(stream)
    finally:
        writer.close()
    print(f"{writer.rows} steps of {episodes} episodes from {len(good)} bag(s) -> {out}")
    return run.code


def _output_ok(run: "_Run", out: str, problem: str | None) -> bool:
    """False (and the error) when ``--out`` cannot be written."""
    if problem is not None:
        run.error(f"--out {out}: {problem}")
    return problem is None


def cmd_plot(args) -> int:
    from vs_bag import plot as bagplot
    from vs_bag.read import BagError

    run = _Run("plot")
    if not _output_ok(run, args.out, directory_problem(args.out)):
        return run.code
    total = 0
    for bag in _bags(args.bag, run):
        try:
            paths, stream = bagplot.plot_bag(bag, Path(args.out), args.episode)
        except BagError as exc:
            run.error(str(exc))
            continue
        except OSError as exc:
            run.error(f"--out {args.out}: {os_error(exc)}")
            return run.code
        run.read_from(stream)
        if args.episode is not None and not paths:
            run.error(f"{bag.path}: no episode {args.episode} in this bag")
        total += len(paths)
        for p in paths:
            print(p)
    print(f"{total} figure(s) in {args.out}")
    return run.code


def cmd_replay(args) -> int:
    from vs_bag import replay as bagreplay
    from vs_bag.read import BagError

    run = _Run("replay")
    try:
        overrides = bagreplay.parse_params(args.param)
    except ValueError as exc:
        run.error(str(exc))
        return run.code
    docs = []
    for bag in _bags(args.bag, run):
        try:
            comps, stream = bagreplay.replay_bag(bag, args.controller, overrides, args.tolerance)
        except (BagError, ValueError) as exc:
            run.error(str(exc))
            continue
        run.read_from(stream)
        if not args.json:
            print(f"{bag.path}:")
        for comp in comps:
            if comp.differs(args.tolerance):
                run.differs()
            if args.json:
                docs.append({"bag": str(bag.path), "episode": comp.ctx.episode, "method": comp.method,
                             "parameters": comp.parameters, "steps": comp.steps, "compared": comp.compared,
                             "max_deviation": comp.max_deviation,
                             "max_deviation_iteration": comp.max_deviation_iteration,
                             "first_differing_iteration": comp.first_differing_iteration,
                             "status_differences": comp.status_differences, "problems": comp.problems})
            else:
                print(bagreplay.format_comparison(comp, args.tolerance))
    if args.json:
        print(json.dumps(docs, indent=1, default=_json_default))
    return run.code


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return str(value)


class _Parser(argparse.ArgumentParser):
    """argparse with the command's one-line errors: ``vs-bag <command>: error: <what>``, exit 2."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from vs_core.halt import MAX_ITERATIONS, MAX_STEADY_ITERATIONS, HaltCriteria

    p = _Parser(prog="vs-bag", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    i = sub.add_parser("info", help="episodes, topics and types, message counts, duration, halt reasons")
    i.add_argument("bag", nargs="+", help="bag directory, .mcap file or directory of bags")
    i.add_argument("--json", action="store_true", help="print one JSON document")
    i.set_defaults(func=cmd_info)

    m = sub.add_parser("metrics", help="recompute each episode's metrics and halt reason; exit 1 where they differ")
    m.add_argument("bag", nargs="+")
    most = {"max_iterations": f"1..{MAX_ITERATIONS}", "steady_iterations": f"1..{MAX_STEADY_ITERATIONS}"}
    for name, (kind, unit) in CRITERIA.items():
        m.add_argument(f"--{name.replace('_', '-')}", type=kind,
                       help=f"halt criterion {name} [{unit}; {most.get(name, 'finite, > 0')}] instead of the "
                            f"episode's recorded one (EpisodeInfo; {getattr(HaltCriteria(), name)!r} when the bag "
                            "predates it)")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_metrics)

    pl = sub.add_parser("plot", help="feature trajectories, camera path, error and twist figures (PNG)")
    pl.add_argument("bag", nargs="+")
    pl.add_argument("--episode", type=int, help="only this episode (default: every episode)")
    pl.add_argument("--out", required=True, help="output directory")
    pl.set_defaults(func=cmd_plot)

    e = sub.add_parser("export", help="one tidy table of every step of every episode (Parquet or CSV)")
    e.add_argument("bag", nargs="+")
    e.add_argument("--out", required=True, help="output file, .parquet or .csv")
    e.set_defaults(func=cmd_export)

    r = sub.add_parser("replay", help="feed the recorded features to a controller node; compare its twists")
    r.add_argument("bag", nargs="+")
    r.add_argument("--controller", choices=("ibvs", "2.5d", "kd", "pcsh"),
                   help="controller method (default: the recorded one)")
    r.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="controller parameter override, e.g. gains=[0.1,0.1,0.2,0.1,0.1,0.3] (repeatable)")
    r.add_argument("--tolerance", type=float, default=1e-9,
                   help="largest twist deviation [m/s, rad/s] counted as equal (default 1e-9)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_replay)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2, one line from _Parser)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        if args.command == "export" and Path(args.out).suffix.lower() not in (".parquet", ".csv"):
            print(f"vs-bag export: error: --out {args.out}: the file name must end in .parquet or .csv", file=sys.stderr)
            return EXIT_BAD_INPUT
        if args.command == "replay" and not (args.tolerance >= 0 and math.isfinite(args.tolerance)):
            print(f"vs-bag replay: error: --tolerance must be a finite number >= 0, got {args.tolerance}", file=sys.stderr)
            return EXIT_BAD_INPUT
        return args.func(args)
    except KeyboardInterrupt:
        print(f"vs-bag {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # never a traceback on the user's terminal, unless asked for
        if os.environ.get("VS_BAG_DEBUG"):
            raise
        print(f"vs-bag {args.command}: internal error: {type(exc).__name__}: {exc} (VS_BAG_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())

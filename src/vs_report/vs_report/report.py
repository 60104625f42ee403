"""The report of a sweep directory: its findings first (section 7's claims judged on our data, each not
reproduced one explained, the headline figures, the ablations), then the overview and the set-up.

``build(DIR)`` is a function of what ``vs-orchestrate sweep`` stored in DIR (``vs_report.stored``:
``config.yaml``, ``results.parquet`` or ``results.csv``, ``versions.json``, ``gains.yaml``,
``parts/runs.jsonl``, the example ``trajectories/`` and the ``ablations/<name>/`` results directories)
and runs nothing: what it needs and DIR does not hold (an older directory, a sweep run with
``--no-ablations``), it says it lacks. It writes, all generated:

- ``DIR/report.md`` and ``DIR/report.html`` (the same document; the HTML shows the figures);
- ``DIR/atlas.md`` and ``DIR/atlas.html``, every metric x task x method x depth mode;
- ``DIR/figures/`` (the PNGs, rebuilt from scratch each time), ``DIR/cells.{parquet,csv}``.

``build(DIR, publish=DEST)`` writes instead, and nothing into DIR, a copy to commit (``make reproduce``:
docs/reproduction/): ``DEST/report.md`` and ``DEST/figures/`` as compact PNGs, no atlas, at most
``PUBLISHED_MAX_BYTES`` in all; DIR's data files are named as text (``results/paper/cells.csv``), not linked.
A report names every file relative to DIR, to DEST or to the working directory (the repository), never by an
absolute path.

Ablations are variants of the sweep (interaction matrix, scene, trials, ...: whatever the config lists)
that the sweep ran on the (method, task) cells of the claims that do not fully reproduce
(``claims.failing_cells``), on the episodes the claims read (``claims.reads``); the report evaluates those
claims again on each variant's data and says, per claim, which variant reproduces it or brings it closer, or
what the data show instead. An ablation that changes the platform ran on the whole grid: it is not one of
those, but the section "On a real arm" (``vs_report.arm``), the arm's results next to the free camera's.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import time
from collections.abc import Callable
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from vs_core.gains import COMMITTED_GAINS, DOFS, GAINS_FILE
from vs_core.scene import ESTIMATED
from vs_core.tasks import TASKS

from vs_report import arm as arm_report
from vs_report import claims, figures, recommend, tables
from vs_report.document import Beside, Bullets, Heading, Image, Para, Table, linked_paths, to_html, to_markdown
from vs_report.stored import ABLATIONS, AblationInfo, SweepSetup, Trajectory, read_runs, trajectory_stem

REPORT, ATLAS, FIGURES = "report", "atlas", "figures"
PUBLISHED_MAX_BYTES = 5_000_000
"""At most this many bytes in a published report's directory (report.md and its figures)."""
FAILURE_REASONS = ("diverged_retreat", "diverged_depth", "diverged_fov", "singular_jacobian", "homography_failed",
                   "no_valid_decomposition", "node_died", "no_features", "stopped", "stale_input", "left_image")


@dataclasses.dataclass(frozen=True)
class AblationResult:
    info: AblationInfo
    findings: dict[str, claims.Finding]  # claim id -> finding on the variant's data

    @property
    def name(self) -> str:
        return self.info.name


@dataclasses.dataclass(frozen=True)
class Ablations:
    """The stored ablations of a sweep directory and the configured ones it lacks."""

    results: list[AblationResult]
    missing: list[str]


def _ablation_findings(job: tuple[Path, tuple[str, ...]]) -> list[tuple[str, tuple]]:
    """The claims ``ids`` evaluated on the ablation stored in ``where`` as (claim id, checks); top-level for process
    pools (a claim's checks are closures: the claims travel by id)."""
    where, ids = job
    by_id = {c.id: c for c in claims.CLAIMS}
    evaluated = claims.evaluate(tables.cell_table(tables.read_results(where)), [by_id[i] for i in ids])
    return [(f.claim.id, f.checks) for f in evaluated]


def load_ablations(out: Path, setup: SweepSetup, failing: list[claims.Finding], evaluated=None) -> Ablations:
    """The stored ablation results of ``out``, with the ``failing`` claims evaluated on each; not those that
    change the platform (the claims stay judged on the sweep's: they are "On a real arm"). ``evaluated``: the
    answers of ``_ablation_findings`` to ``_ablation_jobs(out, setup, failing)`` in their order, when they ran
    elsewhere (``build``: on its process pool); else they run here."""
    jobs = _ablation_jobs(out, setup, failing)
    missing = [name for name in setup.ablations if name not in setup.platform_ablations
               and AblationInfo.read(Path(out) / ABLATIONS / name) is None]
    by_id = {f.claim.id: f.claim for f in failing}
    answers = map(_ablation_findings, jobs) if evaluated is None else evaluated
    found = [AblationResult(AblationInfo.read(where), {i: claims.Finding(by_id[i], checks) for i, checks in answer})
             for (where, _), answer in zip(jobs, answers, strict=True)]
    return Ablations(found, missing)


def _ablation_jobs(out: Path, setup: SweepSetup, failing: list[claims.Finding]) -> list[tuple[Path, tuple[str, ...]]]:
    """``_ablation_findings``' jobs of ``load_ablations``, in its order: the stored ablations of the claims."""
    ids = tuple(f.claim.id for f in failing)
    return [(Path(out) / ABLATIONS / name, ids) for name in setup.ablations
            if name not in setup.platform_ablations and AblationInfo.read(Path(out) / ABLATIONS / name) is not None]


def shown_dir(path: Path | str, placeholder: str = "DIR") -> str:
    """``path`` as a report names it: as given when relative, relative to the working directory (the
    repository, under make) when it lies below it, else ``placeholder``; never an absolute path of this machine."""
    path = Path(path)
    if not path.is_absolute():
        return path.as_posix()
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix() or "."
    except ValueError:
        return placeholder


@dataclasses.dataclass(frozen=True)
class Target:
    """Where a report is written (``dest``) and how it names the files of its results directory ``results``:
    in place (``dest`` is DIR) it links them, relative to DIR; published it names them as text under DIR as
    the working directory names it (``results/paper/cells.csv``), since they are not beside the report."""

    results: Path
    dest: Path
    published: bool

    @property
    def results_name(self) -> str:
        return shown_dir(self.results)

    def data(self, rel: str) -> str:
        """DIR's file ``rel`` (relative to DIR) in the report's text."""
        return f"`{self.results_name}/{rel}`" if self.published else f"[{rel}]({rel})"


# --- figures ----------------------------------------------------------------------------------------

def _checks_rows(findings: list[claims.Finding], ablations: list[AblationResult]) -> list[tuple]:
    """``figures.render_checks``' rows: per claim its score under the defaults and under each ablation."""
    return [(f.claim.id, (f.score, *(a.findings[f.claim.id].score if f.claim.id in a.findings else None
                                     for a in ablations))) for f in findings]


def _figure_jobs(target: Target, setup: SweepSetup, cells: pd.DataFrame, results: pd.DataFrame,
                 findings: list[claims.Finding], ablations: list[AblationResult],
                 on_arm: arm_report.ArmResults | None = None) -> tuple[list, list, list]:
    """The rendering jobs (``figures.render``), the example episodes whose trajectory is not stored and the
    depth figure's episodes (``figures.depth_examples``) whose trajectory, with its depths, is not."""
    fig_dir = target.dest / FIGURES
    jobs: list[tuple] = [("checks", (figures.DEFAULTS, *(a.name for a in ablations)),
                          _checks_rows(findings, ablations), fig_dir)]
    if on_arm is not None:
        def executed(run):
            return arm_report.success_by_value(arm_report.range_episodes(run.results))
        free = None if on_arm.free is None else executed(on_arm.free)
        for run in on_arm.arms:
            jobs.append(("arm", _arm_name(run), run.change or "the sweep's own platform", free, executed(run),
                         setup.methods, tuple(setup.tasks), fig_dir))
    for spec in figures.PAPER_FIGURES:
        if spec.task in setup.tasks:
            jobs.append(("paper", spec, cells[cells["task"] == spec.task], setup.methods, fig_dir))
    for a in ablations:
        rows = [(f.claim.id, f.score, a.findings[f.claim.id].score) for f in findings if f.claim.id in a.findings]
        jobs.append(("ablation", a.name, rows, fig_dir))
    if not target.published:
        for t in setup.tasks:
            for m in setup.methods:
                sub = cells[(cells["task"] == t) & (cells["method"] == m)]
                if len(sub):
                    jobs.append(("atlas", t, m, sub, fig_dir))
    unstored = []
    for row, why in figures.examples(results, setup.methods, setup.tasks):
        stem = trajectory_stem(row)
        trajectory = Trajectory.read(target.results, stem)
        if trajectory is None:
            unstored.append(stem)
        else:
            jobs.append(("trajectory", trajectory, row, why, setup.scene, fig_dir))
    depth_entries, depth_unstored = [], []
    for row, why in figures.depth_examples(results, setup.methods, setup.tasks):
        trajectory = Trajectory.read(target.results, trajectory_stem(row))
        if trajectory is None or trajectory.depths_used is None:
            depth_unstored.append(trajectory_stem(row))
        else:
            depth_entries.append((trajectory, row, why))
    if depth_entries:
        jobs.append(("depth", tuple(depth_entries), fig_dir))
    return jobs, unstored, depth_unstored


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: only the parent handles it (and terminates the pool).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


LATE_FIGURES = ("checks", "ablation")
"""The figure kinds that need the ablations' findings (``build`` renders the others while it evaluates those)."""


def _pool(workers: int, n_jobs: int):
    """A spawn-context process pool of ``min(workers, n_jobs)`` (spawn, not fork: the calling process may have
    loaded rclpy, the graph engine, and fork after it hangs), or None for ``workers`` <= 1 or a single job."""
    if workers <= 1 or n_jobs <= 1:
        return None
    return multiprocessing.get_context("spawn").Pool(min(workers, n_jobs), initializer=_ignore_sigint)


def _clear_figures(dest: Path) -> None:
    fig_dir = dest / FIGURES
    shutil.rmtree(fig_dir, ignore_errors=True)
    fig_dir.mkdir(parents=True)


def _collect(results, progress) -> list[list[figures.Figure]]:
    done = []
    for figs in results:
        done.append([dataclasses.replace(f, path=f"{FIGURES}/{f.path}") for f in figs])
        if progress is not None:
            progress.update(1)
    return done


# --- the findings -----------------------------------------------------------------------------------

def _name(method: str) -> str:
    return figures.NAMES.get(method, method)


def _fmt_values(values) -> str:
    return ", ".join(f"{v:g}" for v in values)


def _verdict_cell(f: claims.Finding) -> str:
    return f.verdict + (" (incomplete)" if f.incomplete and f.verdict != "not run" else "")


def _count(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def _scored(f: claims.Finding) -> str:
    held, ran = f.score
    return f"{held} of {ran} checks hold"


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What the ablations did to one claim that does not fully reproduce under the defaults."""

    ran: list[tuple[AblationResult, claims.Finding]]  # the ablations that evaluated it, and their findings
    reproducing: list[tuple[AblationResult, claims.Finding]]
    closer: list[tuple[AblationResult, claims.Finding]]  # more of their checks hold, not all


def outcome(f: claims.Finding, ablations: list[AblationResult]) -> Outcome:
    ran = [(a, a.findings[f.claim.id]) for a in ablations
           if f.claim.id in a.findings and a.findings[f.claim.id].verdict != "not run"]
    held, total = f.score
    repro = [(a, g) for a, g in ran if g.verdict == "reproduced"]
    closer = [(a, g) for a, g in ran if g.verdict != "reproduced" and g.score[0] * total > held * g.score[1]]
    return Outcome(ran, repro, closer)


def explanation(f: claims.Finding, ablations: list[AblationResult]) -> str:
    """Why a claim that is not reproduced under the defaults is not, in a sentence or two from the data: the
    ablations that reproduce it, else those that bring it closer and what the claim's own checks measure
    against what it says (``claims.Finding.shortfall``). Empty for a reproduced claim."""
    if f.verdict == "reproduced":
        return ""
    if f.verdict == "not run":
        return f"Not run on this grid: {f.shortfall}"
    o = outcome(f, ablations)
    if o.reproducing:
        return ("Reproduced by " + " and by ".join(f"`{a.name}` ({a.info.change}; {_scored(g)})" for a, g in o.reproducing)
                + f", vs {_scored(f)} under the defaults: the verdict depends on that modelling choice.")
    lead = "No ablation reproduces it" if o.ran else "No ablation ran on its cells"
    if o.closer:
        lead += "; closer with " + "; ".join(f"`{a.name}` ({_scored(g)}, vs {f.score[0]} of {f.score[1]})"
                                            for a, g in o.closer)
    return f"{lead}. {f.shortfall}"


def _summary(cfg: SweepSetup, results: pd.DataFrame, findings: list[claims.Finding], stored: Ablations) -> Para:
    counts = {v: sum(f.verdict == v for f in findings) for v in claims.VERDICTS}
    text = (f"{len(findings)} claims of section 7 (paraphrased) held against {len(results)} episodes of the "
            f"`{cfg.name}` grid ({len(cfg.methods)} methods, {len(cfg.tasks)} tasks, {len(cfg.noise_px)} noise "
            f"levels, {len(cfg.depth_modes)} depth modes): **{counts['reproduced']} reproduced, {counts['partly']} "
            f"partly, {counts['not reproduced']} not reproduced, {counts['not run']} not run**.")
    failing = claims.failing(findings)
    if not failing:
        return Para(text)
    if not stored.results:
        return Para(text + f" No ablation is stored for the {len(failing)} that do not fully reproduce.")
    outcomes = {f.claim.id: outcome(f, stored.results) for f in failing}
    repro = [i for i, o in outcomes.items() if o.reproducing]
    closer = [i for i, o in outcomes.items() if not o.reproducing and o.closer]
    neither = [i for i, o in outcomes.items() if not o.reproducing and not o.closer]

    def listed(ids: list[str]) -> str:
        return f" ({', '.join(ids)})" if ids else ""
    text += (f" Of the {len(failing)} that do not fully reproduce, {len(repro)} reproduce under one of "
             f"{len(stored.results)} ablations{listed(repro)}, {len(closer)} come closer under one{listed(closer)} "
             f"and {len(neither)} under none{listed(neither)}; each row's explanation says which, or what the "
             "data show instead.")
    return Para(text)


def _claims_blocks(findings: list[claims.Finding], ablations: list[AblationResult]) -> list:
    rows = tuple((f.claim.id, f.claim.statement, f.measured, _verdict_cell(f), explanation(f, ablations) or "-")
                 for f in findings)
    return [Heading(2, "Claims of section 7"),
            Para("Each verdict is computed by `vs_report.claims` from the cell table; the checks behind it, and "
                 "how the claims are read, are under Claim details."),
            Table(("claim", "what the paper says", "measured here", "verdict", "explanation"), rows)]


def _rerun_hint(target: Target) -> str:
    d = target.results_name
    where = " (DIR: this results directory)" if d == "DIR" else ""
    return f"`vs-orchestrate sweep --config {d}/config.yaml --out {d}` stores them{where} (resuming the stored grid)"


def _ablation_blocks(target: Target, cfg: SweepSetup, findings: list[claims.Finding], stored: Ablations,
                     images: dict[str, figures.Figure]) -> list:
    blocks = [Heading(2, "Ablations")]
    failing = claims.failing(findings)
    if not [a for a in cfg.ablations if a not in cfg.platform_ablations]:
        return blocks + [Para("The config defines no ablations" + (" of the claims (those that change the platform "
                                                                   "are under On a real arm)." if cfg.ablations else "."))]
    if not failing:
        return blocks + [Para("Every claim that ran reproduces: no ablation was needed.")]
    ablations = stored.results
    if not ablations:
        return blocks + [Para("Not stored in this directory (a sweep run with `--no-ablations`, or from before the "
                              f"sweep ran them): {_rerun_hint(target)}.")]
    pairs = ablations[0].info.pairs
    blocks.append(Para("The same cells as the claims that do not fully reproduce (" +
                       ", ".join(f"{_name(m)} {t}" for m, t in pairs) +
                       ") run again with one modelling choice changed, on the episodes the claims read (every "
                       "noise level with true depth, the other depth modes noise-free); "
                       "the gains stay those of the main sweep unless the change is the gains. Each ablation's "
                       "table gives, per claim, the verdict and the checks that hold under the defaults and "
                       "under the ablation; its figure shows the same."))
    now = tuple(claims.failing_cells(findings, cfg.methods, cfg.tasks))
    stale = [a.name for a in ablations if a.info.pairs != now]
    if stale:
        blocks.append(Para(f"**Stale:** {', '.join(stale)} ran on other cells than those of the claims that fail "
                           f"now; {_rerun_hint(target)}."))
    if stored.missing:
        blocks.append(Para(f"**Not stored:** {', '.join(stored.missing)}; {_rerun_hint(target)}."))
    blocks.append(Table(("ablation", "change", "episodes", "data"), tuple(
        (a.name, a.info.description, str(a.info.episodes), target.data(f"{ABLATIONS}/{a.name}/cells.csv"))
        for a in ablations)))
    for a in ablations:
        rows = []
        for f in failing:
            g = a.findings.get(f.claim.id)
            if g is None:
                continue
            delta = g.score[0] - f.score[0]
            rows.append((f.claim.id, f"{f.verdict} ({f.score[0]}/{f.score[1]})",
                         f"{g.verdict} ({g.score[0]}/{g.score[1]})",
                         "same" if delta == 0 else f"{delta:+d} check{'s' if abs(delta) > 1 else ''}"))
        improved = sum(r[3] != "same" and r[3].startswith("+") for r in rows)
        blocks += [Heading(3, a.name),
                   Para(f"{a.info.description}; {a.info.episodes} episodes. More checks hold for {improved} of "
                        f"{len(rows)} claims than under the defaults; "
                        f"{_count(sum(r[2].startswith('reproduced') for r in rows), 'reproduces', 'reproduce')}.")]
        table = Table(("claim", f"{figures.DEFAULTS} (held/ran)", f"{a.name} (held/ran)", "change"), tuple(rows))
        fig = images.get(figures.ablation_path(a.name))
        blocks.append(Beside((table, Image(fig.path, fig.caption))) if fig else table)
    return blocks


def _arm_name(run: arm_report.PlatformRun) -> str:
    return "sweep" if not run.data else run.name


def _arm_blocks(target: Target, cfg: SweepSetup, on_arm: arm_report.ArmResults, images: dict[str, figures.Figure]) \
        -> list:
    """The section "On a real arm": per arm run, success, halts and executed task ranges next to the free camera, how often
    the arm's limits scaled each method's command, and the success figure."""
    blocks = [Heading(2, "On a real arm")]
    if not on_arm.arms:
        text = ("No arm results in this directory: the sweep ran on the free camera and "
                + ("its arm ablations are not stored (" + ", ".join(on_arm.missing) + f"); {_rerun_hint(target)}."
                   if on_arm.missing else
                   "its config has no ablation that puts the camera on an arm (`ablations: {arm: {platform: arm}}` "
                   "runs the whole grid again on the UR5e; docs/spec.md \"The arm\")."))
        return blocks + [Para(text)]
    claims_on = ("The claims above are judged on the sweep's own platform, the arm." if cfg.platform != "free" else
                 "The claims above stay judged on the free camera.")
    blocks.append(Para(
        "The grid again with the camera on a 6-DOF arm (docs/spec.md \"The arm\"): the arm must reach the start, stay "
        "off its joint limits and singularities, and its speed limits and singularity slow-down scale the command. "
        f"{claims_on} Per method and task: the share of its episodes (every noise level and depth mode) that succeed "
        "on the free camera and on the arm, the arm's other halts, and the task values each method executes on each "
        "(where its noise-free episode with true depth succeeds: the task's geometry alone, since noise and "
        "estimated depths lower the success on both alike); then how often the arm's limits scale a method's command (`scaled_step_fraction`: its mean over the episodes "
        "that took a step, and the share of those episodes with any step scaled)."
        + ("" if on_arm.free is not None else " This directory holds no free-camera results to compare with.")))
    if on_arm.missing:
        blocks.append(Para(f"**Not stored:** {', '.join(on_arm.missing)}; {_rerun_hint(target)}."))
    free = on_arm.free.results if on_arm.free is not None else None
    for run in on_arm.arms:
        where = run.change or "the sweep's own platform"
        rows, saturated = [], []
        results = run.results
        for m in cfg.methods:
            for t in cfg.tasks:
                a = results[(results["method"] == m) & (results["task"] == t)]
                if a.empty:
                    continue
                f = None if free is None else free[(free["method"] == m) & (free["task"] == t)]
                unit = TASKS[t].unit
                halts = ", ".join(f"{reason} {share:.0%}" for reason, share in arm_report.halt_shares(a)) or "-"
                rows.append((_name(m), t, f"{len(a)}" if f is None else f"{len(f)} / {len(a)}",
                             "-" if f is None or f.empty else f"{(f['halt_reason'] == 'success').mean():.0%}",
                             f"{(a['halt_reason'] == 'success').mean():.0%}", halts,
                             "-" if f is None or f.empty else arm_report.range_text(arm_report.executed_values(f, m, t), unit),
                             arm_report.range_text(arm_report.executed_values(a, m, t), unit)))
                s = arm_report.saturation(a)
                saturated.append((_name(m), t, str(s.stepped), arm_report.percent(s.mean_fraction),
                                  arm_report.percent(s.any_share)))
            whole = arm_report.saturation(results[results["method"] == m])
            if whole.stepped:
                saturated.append((_name(m), "all tasks", str(whole.stepped), arm_report.percent(whole.mean_fraction),
                                  arm_report.percent(whole.any_share)))
        data = target.data(f"{run.data}cells.csv")
        blocks += [Heading(3, f"{_arm_name(run)}: {where}"),
                   Para(f"{len(results)} episodes on the arm ({data}); "
                        + ("the free camera's: the sweep's own." if on_arm.free is not None and not on_arm.free.data
                           else "the free camera's: "
                           + (f"`{on_arm.free.name}`." if on_arm.free is not None else "none stored."))),
                   Table(("method", "task", "episodes (free / arm)", "success, free camera", "success, arm",
                          "other halts on the arm", "task range, free camera", "task range, arm"), tuple(rows)),
                   Para("How often the arm's limits scaled the command (speed limits, singularity slow-down):"),
                   Table(("method", "task", "episodes that took a step", "mean share of steps scaled",
                          "episodes with a step scaled"), tuple(saturated))]
        fig = images.get(figures.arm_path(_arm_name(run)))
        if fig is not None:
            blocks.append(Image(fig.path, fig.caption))
    return blocks


def _overview(target: Target, results: pd.DataFrame) -> list:
    rows = []
    for (m, t, dm), g in results.groupby(["method", "task", "depth_mode"], sort=False):
        h = g["halt_reason"]
        ok = h == "success"
        fail = h.isin(FAILURE_REASONS)
        rows.append((_name(m), t, dm, str(len(g)), f"{ok.mean():.0%}", f"{(h == 'steady').mean():.0%}",
                     f"{(h == 'max_iterations').mean():.0%}", f"{fail.mean():.0%}",
                     f"{g.loc[ok, 'iterations'].mean():.1f}" if ok.any() else "-",
                     f"{g['final_error_px'].median():.3g}"))
    return [Heading(2, "Overview"),
            Para("Halt reasons per method, task and depth mode over all noise levels and task values "
                 f"(cell-level tables: {target.data('cells.csv')}, {target.data('cells.parquet')})."),
            Table(("method", "task", "depth", "episodes", "success", "steady", "max iterations", "diverged or law failure",
                   "mean iterations (successes)", "median remaining error [px]"), tuple(rows))]


def _holds(h: bool | None) -> str:
    return "not run" if h is None else ("yes" if h else "no")


def _details(findings: list[claims.Finding], ablations: list[AblationResult]) -> list:
    blocks = [Heading(2, "Claim details"), Heading(3, "How the claims are read"), Bullets(claims.READING),
              Para("Modelling choices a verdict depends on:"),
              Table(("choice", "as modelled here"), tuple((k, v) for k, v in claims.CHOICES.items()))]
    for f in findings:
        abl = [a for a in ablations if f.claim.id in a.findings]
        header = ("check", "measured", "holds", *(f"{a.name}: measured, holds" for a in abl))
        rows = []
        for k, c in enumerate(f.checks):
            extra = []
            for a in abl:
                ac = a.findings[f.claim.id].checks[k]
                extra.append(f"{ac.measured} ({_holds(ac.holds)})")
            rows.append((c.condition, c.measured, _holds(c.holds), *extra))
        blocks += [Heading(3, f"{f.claim.id}: {_verdict_cell(f)}"),
                   Para(f"{f.claim.statement} Depends on: {', '.join(f.claim.depends_on)}."), Table(header, tuple(rows))]
    return blocks


# --- the set-up -------------------------------------------------------------------------------------

def _shown_value(value) -> str:
    """A versions.json value with no absolute path of the machine that wrote it (older files named the
    installed gains file): such a path is shown by its file name."""
    text = str(value)
    return f"{Path(text).name} (path not shown)" if os.path.isabs(text) else text


def _setup(target: Target, cfg: SweepSetup, results: pd.DataFrame) -> list:
    out = target.results
    s = cfg.scene
    blocks = [Heading(2, "Set-up"), Heading(3, "Geometry and camera")]
    blocks.append(Table(("quantity", "value"), (
        ("focal length", f"{s.focal_px:g} px (7.8 mm over 10 um pixels in the paper)"),
        ("image plane", "unbounded; features are floats relative to the principal point, never rounded"),
        ("target", f"4 corners of a {s.target_size_m:g} m square, {s.focal_px * s.target_size_m / s.goal_depth_m:.1f} px "
                   "wide in the goal image"),
        ("goal", f"camera {s.goal_depth_m:g} m in front of the square, optical axis through its centre"),
        ("goal features", "; ".join(f"({u:g}, {v:g})" for u, v in np.round(s.goal_features, 2)) + " px"),
        ("interaction matrix", f"`{cfg.interaction}`"),
    )))
    blocks += [Heading(3, "Grid"), Table(("axis", "values"), (
        ("methods", ", ".join(_name(m) for m in cfg.methods)),
        *((f"{t} ({TASKS[t].description}) [{TASKS[t].unit}]", _fmt_values(v)) for t, v in cfg.tasks.items()),
        ("noise std [px]", _fmt_values(cfg.noise_px)),
        ("trials", f"{cfg.trials} per noisy cell, 1 per noise-free cell (deterministic)"),
        ("depth modes", ", ".join(cfg.depth_modes)),
        ("episodes", f"{len(results)}"),
    ))]
    gains_file = out / GAINS_FILE
    if gains_file.exists():
        table = yaml.safe_load(gains_file.read_text())
        digest = hashlib.sha256(gains_file.read_bytes()).hexdigest()
        source = (f"a copy of the calibrated file `{COMMITTED_GAINS}`" if cfg.gains is None else
                  f"written from the config's `gains: {cfg.gains}`, not the calibrated ones")
        rows = tuple((_name(m), *(f"{table[m][d]:g}" for d in DOFS)) for m in cfg.methods if m in table)
        blocks += [Heading(3, "Gains"),
                   Para(f"Diagonal of Gamma per iteration, from the sweep's gains file {target.data(GAINS_FILE)} "
                        f"({source}; sha256 `{digest[:16]}`)" +
                        (": per DOF the smallest scalar gain that zeroes a lone error in that DOF in 30 iterations "
                         "(Tx, Ty 0.1 m; Tz 0.5 m retreat; wx, wy 20 deg; wz 90 deg)." if cfg.gains is None else ".")),
                   Table(("method", *DOFS), rows)]
    c = cfg.criteria
    blocks += [Heading(3, "Halt criteria"), Bullets((
        f"success: mean point error < {c.success_px:g} px (measured, noisy features)",
        f"steady: max - min of the error over the last {c.steady_iterations + 1} measurements < {c.steady_px:g} px",
        f"max_iterations: {cfg.max_iterations}",
        f"diverged_retreat: camera more than {c.retreat_m:g} m from the goal; diverged_depth: a point at depth <= 0; "
        f"diverged_fov: a feature beyond max({c.fov_px:g} px, its start distance) from the principal point",
        "a law failure (singular Jacobian, no homography or valid decomposition) halts with its own reason",
        *(() if cfg.scene.sensor is None else
          (f"left_image: a feature off the {cfg.scene.sensor.width_px} x {cfg.scene.sensor.height_px} px sensor "
           "(measured features on its pixel grid)",)),
    ))]
    blocks += [Heading(3, "Seeds"), Para(
        f"Base seed {cfg.base_seed}. Each episode's noise stream is seeded by SHA-256 of (base seed, method, task, "
        "value, noise, depth mode, trial) and drawn by a counter-based generator, so every row reproduces alone: "
        "`vs-orchestrate episode --method M --task T --value V --noise N --depth D --seed S --trial K`.")]
    versions = out / "versions.json"
    if versions.exists():
        v = json.loads(versions.read_text())
        rows = tuple((k, _shown_value(x)) for k, x in v.items() if k not in ("gains_file", "gains_sha256"))
        blocks += [Heading(3, "Versions"), Table(("component", "version"), rows)]
    runs = read_runs(out)
    if runs:
        blocks += [Heading(3, "Runs"), Table(("time", "episodes run", "wall time [s]", "executor", "chunk size", "finished"),
                                             tuple((r["time"], str(r["episodes_run"]), f"{r['elapsed_s']:.1f}", r["executor"],
                                                    str(r["chunk_size"]), "yes" if r["finished"] else "no (resumed later)")
                                                   for r in runs))]
    names = ["results.parquet", "results.csv", "cells.parquet", "cells.csv", "config.yaml", "versions.json", GAINS_FILE]
    present = [n for n in names if (out / n).exists()]
    blocks.append(Heading(3, "Data files"))
    if target.published:
        blocks.append(Para(f"Under `{target.results_name}/`, which `make reproduce` writes and the repository does "
                           f"not hold: {', '.join(f'`{n}`' for n in present)}; each ablation's under "
                           f"`{target.results_name}/{ABLATIONS}/<name>/`."))
    else:
        blocks.append(Bullets(tuple(target.data(n) for n in present)))
    return blocks


# --- the document -----------------------------------------------------------------------------------

def _choice_blocks(results: pd.DataFrame) -> list:  # results: tables.read_by_platform's
    """The last section: the best method of every stored cell per task family (``vs_report.recommend``), as
    ``vs-orchestrate recommend`` ranks them, the cells where the choice changes marked."""
    blocks = [Heading(2, "Which method for my task"),
              Para("Per task and depth mode, the method ranked first on these results at every stored value and "
                   "noise level: highest success rate, then smallest mean camera excursion, then fewest mean "
                   "iterations (docs/spec.md \"Which method\"); in brackets its success rate and excursion. "
                   "\"(changes)\" marks a value where the choice differs from the value above. "
                   "`vs-orchestrate recommend --task T --value V --noise N --depth D --results DIR` ranks every "
                   "method of one cell.")]
    platforms = sorted(set(recommend.platform_of(results).unique()))
    stored_tasks = set(results["task"].unique())
    depths = {t: sorted(set(results.loc[results["task"] == t, "depth_mode"].unique())) for t in TASKS if t in stored_tasks}
    for platform in platforms:
        for task in depths:
            for depth in depths[task]:
                header, rows = recommend.choice_table(results, task, depth, platform)
                if rows:
                    where = f" on the {platform} platform" if len(platforms) > 1 else ""
                    blocks += [Heading(3, f"{task} ({TASKS[task].description}), depth {depth}{where}"),
                               Table(tuple(header), tuple(tuple(r) for r in rows))]
    return blocks


def _depth_blocks(target: Target, depth_figures: list[figures.Figure], unstored: list[str]) -> list:
    """The section of depth mode ``estimated``: how its estimate converges (``figures.render_depth_estimates``)."""
    blocks = [Heading(2, "Estimated depth"),
              Para("Depth mode `estimated` starts every point at the goal depth (a wrong guess on every task but "
                   "t1) and estimates each point's depth from its image motion and the motion the controller sent "
                   "(docs/spec.md \"Estimated depth\"). The figure shows how far the depths each law was given "
                   "were from the true ones, step by step.")]
    if unstored:
        blocks.append(Para(f"**Not stored:** the trajectories with depths of {', '.join(unstored)}; "
                           f"{_rerun_hint(target)}."))
    blocks += [Image(f.path, f.caption) for f in depth_figures]
    return blocks


def compose(target: Target, cfg: SweepSetup, results: pd.DataFrame, findings, stored: Ablations, rendered,
            unstored: list[str], unstored_depth: list[str] = (), on_arm: arm_report.ArmResults | None = None,
            by_platform: pd.DataFrame | None = None) -> tuple[list, list]:
    """The report's and the atlas's blocks: the findings (summary, claims, headline figures, ablations, on a
    real arm), the overview, trajectories, the depth estimate (depth mode ``estimated``) and claim details, then
    the set-up, and last which method to choose (on ``by_platform``, ``tables.read_by_platform``'s table;
    default ``results``)."""
    by_kind: dict[str, list] = {}
    for figs, job in rendered:
        by_kind.setdefault(job[0], []).append((job, figs))
    flat = {kind: [f for _, figs in pairs for f in figs] for kind, pairs in by_kind.items()}
    stamp = time.strftime("%Y-%m-%d %H:%M:%S %z")
    d = target.results_name
    if target.published:
        made = (f"Generated {stamp} by `vs-orchestrate report {d} --publish {shown_dir(target.dest, 'DEST')}` (`make "
                f"reproduce`) from the results in `{d}/`, which that command writes and the repository does not hold; "
                "do not edit. Figures here are compact copies; the full report with the atlas of every metric is "
                f"`vs-orchestrate report {d}`.")
    else:
        made = (f"Generated {stamp} by `vs-orchestrate report` from the results in this directory; do not edit, "
                f"rebuild with `vs-orchestrate report {d}`{' (DIR: this directory)' if d == 'DIR' else ''}. "
                "Also as [report.html](report.html).")
    blocks = [Heading(1, f"Reproduction report: {cfg.name}"),
              Para("Gans, Hutchinson, Corke, 'Performance Tests of Partitioned Approaches to Visual Servo Control', "
                   "section 7, held against our data."),
              _summary(cfg, results, findings, stored), Para(made)]
    blocks += _claims_blocks(findings, stored.results)
    blocks += [Heading(2, "Headline figures")]
    blocks += [Image(f.path, f.caption) for f in flat.get("checks", [])]
    blocks += [Heading(3, "The paper's figures, from our data"),
               Para("Regenerated from our cell means. Surfaces: true depth, one panel per method; pixel errors as "
                    "log10. Depth-mode plots: noise-free.")]
    blocks += [Image(f.path, f.caption) for f in flat.get("paper", [])]
    images = {f.path.removeprefix(f"{FIGURES}/"): f for f in flat.get("ablation", [])}
    blocks += _ablation_blocks(target, cfg, findings, stored, images)
    if on_arm is not None:
        arm_images = {f.path.removeprefix(f"{FIGURES}/"): f for f in flat.get("arm", [])}
        blocks += _arm_blocks(target, cfg, on_arm, arm_images)
    blocks += _overview(target, results)
    blocks += [Heading(2, "Example trajectories"),
               Para("Re-simulated by the batch engine from the stored seeds (a caption says so if the re-run's "
                    "metrics differ from the stored row): IBVS at 170 deg on t1 and, per method and task, the first "
                    "noise-free episode with true depth that does not succeed.")]
    if unstored:
        blocks.append(Para(f"**Not stored:** the trajectories of {', '.join(unstored)} (this directory has no "
                           f"trajectories/ for them); {_rerun_hint(target)}."))
    trajectories = flat.get("trajectory", [])
    blocks += [Image(f.path, f.caption) for f in trajectories] or ([] if unstored else
                                                                   [Para("No example episodes in this grid.")])
    if ESTIMATED in cfg.depth_modes:
        blocks += _depth_blocks(target, flat.get("depth", []), unstored_depth)
    blocks += _details(findings, stored.results)
    atlas = by_kind.get("atlas", [])
    n_atlas = sum(len(figs) for _, figs in atlas)
    blocks += [Heading(2, "Atlas"),
               Para(f"Not in this copy: `vs-orchestrate report {d}` writes `{d}/atlas.html`, every metric x task x "
                    "method x depth mode." if target.published else
                    f"Every metric x task x method x depth mode, {n_atlas} figures: [atlas.html](atlas.html) "
                    "([atlas.md](atlas.md)).")]
    blocks += _setup(target, cfg, results) + _choice_blocks(results if by_platform is None else by_platform)

    atlas_blocks = [Heading(1, f"Atlas: {cfg.name}"),
                    Para("Cell means over the task value, one line per noise level, +-1 standard deviation shaded. "
                         "Back to the [report](report.html).")]
    for job, figs in atlas:
        _, t, m, *_ = job
        atlas_blocks.append(Heading(2, f"{t} ({TASKS[t].description}): {_name(m)}"))
        atlas_blocks += [Image(f.path, f.caption) for f in figs]
    return blocks, atlas_blocks


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


class TooLarge(RuntimeError):
    """A published report beyond its size cap."""


def tree_bytes(paths: list[Path]) -> int:
    """Bytes of the files ``paths`` and of every file under the directories among them."""
    return sum(q.stat().st_size for p in paths for q in ([p] if p.is_file() else p.rglob("*")) if q.is_file())


def check_size(dest: Path, max_bytes: int = PUBLISHED_MAX_BYTES) -> int:
    """The bytes of the published report in ``dest`` (report.md and figures/); ``TooLarge`` beyond ``max_bytes``."""
    size = tree_bytes([dest / f"{REPORT}.md", dest / FIGURES])
    if size > max_bytes:
        raise TooLarge(f"{shown_dir(dest, 'DEST')}: the published report takes {size / 1e6:.3g} MB, more than "
                       f"{max_bytes / 1e6:g} MB")
    return size


def build(out: Path | str, *, publish: Path | str | None = None, workers: int | None = None, bar=None,
          log: Callable[[str], None] = print, max_bytes: int = PUBLISHED_MAX_BYTES) -> Path:
    """Write the report of the sweep directory ``out`` (module docstring); returns report.md's path.

    publish: write a compact copy into that directory instead (report.md, figures/; nothing into ``out``),
    ``TooLarge`` when it holds more than ``max_bytes``; workers: processes rendering the figures (default
    ``os.cpu_count()``; 1 renders in this process); bar: ``bar(total)`` gives a context manager with
    ``update(n)`` (e.g. a tqdm bar), told of each figure job done.
    """
    out = Path(out)
    target = Target(out, Path(publish), True) if publish is not None else Target(out, out, False)
    cfg = SweepSetup.read(out)
    workers = int(workers or os.cpu_count() or 1)
    results = tables.read_results(out)
    cells = tables.cell_table(results)
    if not target.published:
        tables.write_table(cells, out, tables.CELLS)
    findings = claims.evaluate(cells)
    failing = claims.failing(findings)
    on_arm = arm_report.load(out, cfg, results)
    start = time.perf_counter()
    target.dest.mkdir(parents=True, exist_ok=True)
    _clear_figures(target.dest)
    render = functools.partial(figures.render, compact=target.published)
    # On one pool: the ablations' evaluations first, then the figures that need none of them while those run,
    # then the ones that do (LATE_FIGURES); each figure is the same whichever process draws it and when.
    early, _, _ = _figure_jobs(target, cfg, cells, results, findings, [], on_arm)
    early = [j for j in early if j[0] not in LATE_FIGURES]
    n_ablations = len([a for a in cfg.ablations if a not in cfg.platform_ablations]) if failing else 0
    pool = _pool(workers, len(early) + n_ablations + 1)
    with pool or nullcontext():
        evaluations = pool.imap(_ablation_findings, _ablation_jobs(out, cfg, failing)) if pool and failing else None
        drawing = pool.imap(render, early) if pool else None
        stored = load_ablations(out, cfg, failing, evaluations) if failing else Ablations([], [])
        jobs, unstored, unstored_depth = _figure_jobs(target, cfg, cells, results, findings, stored.results, on_arm)
        late = [j for j in jobs if j[0] in LATE_FIGURES]
        with (bar(len(jobs)) if bar else nullcontext()) as progress:
            drawn_late = _collect(pool.imap(render, late) if pool else map(render, late), progress)
            drawn_early = _collect(drawing if pool else map(render, early), progress)
    by_job = iter(drawn_early)
    by_late = iter(drawn_late)
    rendered = [(next(by_late) if j[0] in LATE_FIGURES else next(by_job), j) for j in jobs]
    log(f"figures: {sum(len(f) for f, _ in rendered)} in {time.perf_counter() - start:.1f} s")
    blocks, atlas_blocks = compose(target, cfg, results, findings, stored, rendered, unstored, unstored_depth, on_arm,
                                   tables.read_by_platform(out))
    md = to_markdown(blocks)
    report_md = target.dest / f"{REPORT}.md"
    _write(report_md, md)
    texts = [md]
    if not target.published:
        _write(out / f"{REPORT}.html", to_html(blocks, f"Reproduction report: {cfg.name}"))
        texts.append(to_markdown(atlas_blocks))
        _write(out / f"{ATLAS}.md", texts[-1])
        _write(out / f"{ATLAS}.html", to_html(atlas_blocks, f"Atlas: {cfg.name}", columns=len(cfg.depth_modes)))
    missing = [p for text in texts for p in linked_paths(text) if not (target.dest / p).exists()]
    if missing:
        raise RuntimeError(f"the report links files that do not exist: {', '.join(missing[:5])}")
    if target.published:
        check_size(target.dest, max_bytes)
    return report_md

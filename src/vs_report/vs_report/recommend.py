"""Which method for a task (docs/spec.md "Which method"): the methods ranked on stored sweep results.

Pure: a function of a results table (``RESULT_COLUMNS``, as ``tables.read_results`` returns it). The
question is a task, a value, a noise level, a depth mode and a platform (``camera``, also called ``free``:
the paper's free-flying camera; ``arm``); the answer ranks the methods of the
nearest stored cell by success rate (higher first), then mean camera excursion, then mean iterations (lower
first), and says how the stored cell differs from the question, or that the results do not cover it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from vs_core.tasks import TASKS

DEFAULT_PLATFORM = "camera"
"""The platform of results without a ``platform`` column: the free-flying camera of the paper."""
PLATFORM_NAMES = {"free": DEFAULT_PLATFORM}
"""A config's platform kind -> its name here (the arm's is its own)."""


def platform_name(kind: str) -> str:
    """The name of a config's platform kind in results and questions: ``camera`` for ``free``, else the kind."""
    return PLATFORM_NAMES.get(kind, kind)


RANK_COLUMNS = ("success_rate", "mean_camera_excursion_m", "mean_iterations")
"""The ranking's keys in order: success rate [0..1] (higher first), mean camera excursion [m], mean iterations."""


@dataclass(frozen=True)
class Ranking:
    """The answer to one question: ``rows`` best first (method, gain schedule, episodes and RANK_COLUMNS),
    ``notes`` how the stored cell relates to the question, ``covered`` False when nothing answers it (then
    ``rows`` is empty and ``notes`` says why)."""

    rows: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    covered: bool = True
    cell: dict = field(default_factory=dict)
    """The stored cell ranked: task, value, noise_px, depth_mode, platform."""


def _nearest(stored: list[float], wanted: float, what: str, unit: str) -> tuple[float, str | None]:
    """The stored value nearest ``wanted`` (ties to the lower) and a note when it is not ``wanted``."""
    stored = sorted(stored)
    best = min(stored, key=lambda v: (abs(v - wanted), v))
    if math.isclose(best, wanted, rel_tol=0.0, abs_tol=1e-9):
        return best, None
    if wanted < stored[0] or wanted > stored[-1]:
        where = f"outside the stored {what}s ({stored[0]:g} .. {stored[-1]:g} {unit})"
    else:
        below = max(v for v in stored if v < wanted)
        above = min(v for v in stored if v > wanted)
        where = f"between the stored {what}s {below:g} and {above:g} {unit}"
    return best, f"{what} {wanted:g} {unit} is not stored: {where}; ranked at the nearest, {best:g} {unit}"


def platform_of(results: pd.DataFrame) -> pd.Series:
    """The platform of every row of ``results`` (DEFAULT_PLATFORM where the table has no ``platform``)."""
    if "platform" in results.columns:
        return results["platform"].fillna(DEFAULT_PLATFORM).astype(str)
    return pd.Series(DEFAULT_PLATFORM, index=results.index)


def rank(results: pd.DataFrame, task: str, value: float, noise_px: float, depth_mode: str = "true",
         platform: str = DEFAULT_PLATFORM) -> Ranking:
    """The methods ranked for (task, value [the task's unit], noise_px [px], depth_mode, platform) on the
    stored ``results``; ValueError for a task that does not exist."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    unit = TASKS[task].unit
    platform = platform_name(platform)
    platforms = platform_of(results)
    stored_platforms = sorted(set(platforms))
    if platform not in stored_platforms:
        return Ranking(notes=[f"not covered: the results have no {platform!r} platform (they have "
                              f"{', '.join(stored_platforms) or 'no episodes'})"], covered=False)
    rows = results[(platforms == platform).to_numpy()]
    rows = rows[rows["task"] == task]
    if rows.empty:
        return Ranking(notes=[f"not covered: the results have no episode of task {task} on platform {platform}"],
                       covered=False)
    depths = sorted(set(rows["depth_mode"]))
    if depth_mode not in depths:
        return Ranking(notes=[f"not covered: the results of {task} have no depth mode {depth_mode!r} (they have "
                              f"{', '.join(depths)})"], covered=False)
    rows = rows[rows["depth_mode"] == depth_mode]
    notes = []
    value_at, note = _nearest(sorted(set(rows["value"].astype(float))), float(value), "value", unit)
    notes += [note] if note else []
    rows = rows[(rows["value"] - value_at).abs() <= 1e-9]
    noise_at, note = _nearest(sorted(set(rows["noise_px"].astype(float))), float(noise_px), "noise", "px")
    notes += [note] if note else []
    rows = rows[(rows["noise_px"] - noise_at).abs() <= 1e-9]
    ranked = _rankings(rows)[()]
    cell = {"task": task, "value": value_at, "noise_px": noise_at, "depth_mode": depth_mode, "platform": platform}
    return Ranking(ranked, notes, True, cell)


def _close_to(stored: list[float], value: float) -> list[float]:
    """The values of ``stored`` within ``rank``'s tolerance (1e-9) of ``value``."""
    return [v for v in stored if abs(v - value) <= 1e-9]


def _mean(values: np.ndarray) -> float:
    """``Series.mean`` of float ``values`` (1-D): NaN skipped, the others summed by numpy's pairwise sum in their
    order (pandas' ``nanops.nanmean``, which ``rank`` calls through the group's column), over their count."""
    missing = np.isnan(values)
    if missing.any():
        values = np.where(missing, 0.0, values)
    return float(values.sum() / float(values.size - np.count_nonzero(missing)))


def _rankings(rows: pd.DataFrame, cell_keys: tuple[str, ...] = ()) -> dict[tuple, list[dict]]:
    """``rank``'s rows (its ``Ranking.rows``) of each group of ``rows`` by ``cell_keys`` (none: all ``rows``, key
    ()), keyed by the groups' exact stored values, from one grouping of the table: per group its methods (and
    gain schedules) in order of first appearance, each with its episodes, success rate, mean camera excursion
    (``_mean``: ``Series.mean``'s value) and mean iterations, best first."""
    keys = [*cell_keys, "method", *(["gain_schedule"] if "gain_schedule" in rows.columns else [])]
    success = (rows["halt_reason"] == "success").to_numpy(dtype=bool)
    excursion = rows["max_camera_excursion_m"].to_numpy(dtype=float)
    iterations = rows["iterations"].to_numpy()
    c = len(cell_keys)
    cells: dict[tuple, list[dict]] = {}
    for key, where in rows.groupby(keys, sort=False).indices.items():
        key = key if isinstance(key, tuple) else (key,)
        ranked = cells.setdefault(key[:c], [])
        n = len(where)
        ranked.append({"method": key[c], "gain_schedule": key[c + 1] if len(key) > c + 1 else "constant",
                       "episodes": n, "success_rate": int(np.count_nonzero(success[where])) / float(n),
                       "mean_camera_excursion_m": _mean(excursion[where]),
                       "mean_iterations": int(iterations[where].sum()) / float(n)})
    for ranked in cells.values():
        ranked.sort(key=lambda r: (-r["success_rate"], r["mean_camera_excursion_m"], r["mean_iterations"], r["method"]))
        if len({r["gain_schedule"] for r in ranked}) == 1:
            for r in ranked:
                r.pop("gain_schedule")
    return cells


def choice_table(results: pd.DataFrame, task: str, depth_mode: str = "true",
                 platform: str = DEFAULT_PLATFORM) -> tuple[list[str], list[list[str]]]:
    """The best method of every stored (value, noise) of ``task``, as (header, rows) of a table: one row per
    value, one column per noise level, each cell ``method (success %, excursion m)``; a cell whose choice
    differs from the row above is marked ``(changes)``. Empty rows when nothing is stored. Each cell is
    ``rank``'s first method: from one grouping of the table (``_rankings`` by value and noise) where the cell's value and
    noise are the only stored ones within rank's tolerance, else by ``rank`` itself."""
    platform = platform_name(platform)
    rows = results[(results["task"] == task) & (results["depth_mode"] == depth_mode)
                   & (platform_of(results) == platform).to_numpy()]
    noises = sorted(set(rows["noise_px"].astype(float)))
    values = sorted(set(rows["value"].astype(float)))
    header = [f"{task} value [{TASKS[task].unit}]"] + [f"noise {n:g} px" for n in noises]
    cells = _rankings(rows, ("value", "noise_px")) if len(rows) else {}
    body, previous = [], {}
    for value in values:
        line = [f"{value:g}"]
        alone = _close_to(values, value) == [value]
        at_value = None
        for n in noises:
            ranked = cells.get((value, n)) if alone and _close_to(noises, n) == [n] else None
            if ranked is None:  # rank's own selection: rows of several stored floats, or none at this noise
                if at_value is None:
                    at_value = rows[(rows["value"] - value).abs() <= 1e-9]
                at_cell = at_value[(at_value["noise_px"] - n).abs() <= 1e-9]
                ranked = rank(at_cell if len(at_cell) else at_value, task, value, n, depth_mode, platform).rows
            best = ranked[0]
            name = best["method"] + (" (adaptive)" if best.get("gain_schedule") == "adaptive" else "")
            mark = " (changes)" if n in previous and previous[n] != name else ""
            previous[n] = name
            line.append(f"{name} ({best['success_rate']:.0%}, {best['mean_camera_excursion_m']:.2f} m){mark}")
        body.append(line)
    return header, body

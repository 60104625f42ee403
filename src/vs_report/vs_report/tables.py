"""Result tables of a sweep: the per-episode table and its aggregate per cell, in Parquet and CSV.

A *cell* is one point of the grid: (method, task, value, noise_px, depth_mode); its episodes are
the trials. The cell table has, for every metric of ``vs_core.engine.METRICS`` and for
``decomposition_flips`` (``SUMMARISED``), its mean, sample standard deviation (NaN for a single
trial), median (NaN where the column is: methods without a homography); ``count`` (episodes); and ``rate_<reason>``
for every halt reason (``rate_success`` and the failure rates; they sum to 1).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from vs_core.engine import FLIPS_COLUMN, METRICS, RESULT_COLUMNS
from vs_core.halt import Halt


CELL_KEYS = ("method", "task", "value", "noise_px", "depth_mode")
STATS = ("mean", "std", "median")
SUMMARISED = (*METRICS, FLIPS_COLUMN)
HALT_REASONS = tuple(h.label for h in Halt if h != Halt.RUNNING)
RESULTS, CELLS = "results", "cells"

UNITS = {
    "iterations": "iterations",
    "final_error_px": "px",
    "final_error_true_px": "px",
    "max_feature_excursion_px": "px",
    "max_camera_excursion_m": "m",
    "max_camera_rotation_deg": "deg",
}
LABELS = {
    "iterations": "iterations to halt",
    "final_error_px": "remaining pixel error (measured)",
    "final_error_true_px": "remaining pixel error (noise-free)",
    "max_feature_excursion_px": "max feature excursion",
    "max_camera_excursion_m": "max camera translation",
    "max_camera_rotation_deg": "max camera rotation",
}


def metric_label(metric: str) -> str:
    """Axis label with unit, e.g. ``max camera translation [m]``."""
    return f"{LABELS[metric]} [{UNITS[metric]}]"


def cell_table(results: pd.DataFrame) -> pd.DataFrame:
    """Aggregate per cell of the per-episode table ``results`` (``RESULT_COLUMNS``), in grid order."""
    missing = [c for c in RESULT_COLUMNS if c not in results.columns]
    if missing:
        raise ValueError(f"results lack column(s) {', '.join(missing)}")
    groups = results.groupby(list(CELL_KEYS), sort=False)
    stats = groups[list(SUMMARISED)].agg(list(STATS))
    stats.columns = [f"{m}_{s}" for m, s in stats.columns]
    counts = groups.size().rename("count")
    halts = pd.crosstab([results[k] for k in CELL_KEYS], results["halt_reason"])
    halts = halts.reindex(columns=list(HALT_REASONS), fill_value=0)
    rates = halts.div(halts.sum(axis=1), axis=0)
    rates.columns = [f"rate_{h}" for h in rates.columns]
    out = pd.concat([counts, stats], axis=1).join(rates)
    return out.reset_index()


_CSV_SPECIAL = (",", '"', "\n")  # the csv module's QUOTE_MINIMAL with pandas' "\n" line end


def _csv_fields(column: pd.Series) -> list[str] | None:
    """The CSV text of every value of ``column`` as ``DataFrame.to_csv`` writes it (floats and ints by ``repr``,
    the shortest round trip, NaN and missing strings empty, a string with a comma, a quote or a newline quoted),
    each distinct value formatted once; None for a dtype this does not cover (bool, dates, categories, mixed)."""
    values = column.to_numpy()
    if values.dtype.kind in "fiu" and values.dtype.itemsize == 8:
        # Distinct by bit pattern, so -0.0 and 0.0 (equal as floats) keep their own text.
        bits, where = np.unique(values.view(np.int64), return_inverse=True)
        distinct = bits.view(values.dtype).tolist()
        text = ["" if v != v else repr(v) for v in distinct]
        return [text[i] for i in where.tolist()]
    if values.dtype.kind in "OTU":
        out = []
        for v in column.to_numpy(dtype=object, na_value=None).tolist():
            if v is None:
                out.append("")
            elif not isinstance(v, str):
                return None
            elif any(c in v for c in _CSV_SPECIAL):
                out.append('"' + v.replace('"', '""') + '"')
            else:
                out.append(v)
        return out
    return None


def csv_text(df: pd.DataFrame) -> str:
    """``df.to_csv(index=False)``, the same text, several times faster on a results table (the sweep writes
    one of 332,028 rows): each column's distinct numbers are formatted once. Falls back to pandas for what
    ``_csv_fields`` does not cover, for column names that would need quoting and for a single column (where
    pandas quotes an empty field)."""
    names = [str(c) for c in df.columns]
    if len(names) < 2 or any(not isinstance(c, str) or any(ch in c for ch in _CSV_SPECIAL) or c == ""
                             for c in df.columns):
        return df.to_csv(index=False)
    columns = []
    for c in df.columns:
        fields = _csv_fields(df[c])
        if fields is None:
            return df.to_csv(index=False)
        columns.append(fields)
    lines = [",".join(names)]
    lines += map(",".join, zip(*columns))
    lines.append("")
    return "\n".join(lines)


def write_table(df: pd.DataFrame, out: Path, stem: str) -> list[Path]:
    """``out/stem.parquet`` and ``out/stem.csv``, each written atomically. CSV floats are written in
    their shortest round-trip form (``repr``), so the CSV holds the same numbers as the Parquet; the CSV's
    text is ``DataFrame.to_csv``'s (``csv_text``)."""
    paths = []
    for suffix in (".parquet", ".csv"):
        final = Path(out) / f"{stem}{suffix}"
        tmp = final.with_name(f".{final.name}.tmp{os.getpid()}")
        if suffix == ".parquet":
            df.to_parquet(tmp, index=False)
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(csv_text(df))
        os.replace(tmp, final)
        paths.append(final)
    return paths


def write_results(out: Path, results: pd.DataFrame) -> pd.DataFrame:
    """``out/results.{parquet,csv}`` and ``out/cells.{parquet,csv}`` of the per-episode table ``results``;
    returns the cell table."""
    write_table(results, out, RESULTS)
    cells = cell_table(results)
    write_table(cells, out, CELLS)
    return cells


def read_results(out: Path) -> pd.DataFrame:
    """The per-episode table of a sweep directory: ``results.parquet``, else ``results.csv`` (what the
    node-graph engine writes)."""
    out = Path(out)
    if (out / f"{RESULTS}.parquet").exists():
        return _with_schedule(pd.read_parquet(out / f"{RESULTS}.parquet"))
    if (out / f"{RESULTS}.csv").exists():
        return _with_schedule(pd.read_csv(out / f"{RESULTS}.csv", dtype={"depth_mode": str, "method": str, "task": str,
                                                                         "gain_schedule": str}))
    raise FileNotFoundError(f"{out}: no {RESULTS}.parquet or {RESULTS}.csv (run `vs-orchestrate sweep` first)")


PLATFORM_COLUMN = "platform"
"""The column ``read_by_platform`` adds: what carried the camera (``vs_report.recommend``'s platform names)."""


def read_by_platform(out: Path) -> pd.DataFrame:
    """DIR's per-episode table and those of its ablations that change the platform (``ablations/<name>/``
    with ``AblationInfo.platform``, run on the whole grid), one table with a ``platform`` column: ``camera``
    for the free camera, ``arm`` for the arm (``vs_report.recommend.platform_name``); a platform already
    taken by the sweep or an earlier ablation (in name order) is named by its ablation instead. DIR's own
    platform is its config's (free without a config.yaml)."""
    from vs_report import recommend
    from vs_report.stored import ABLATIONS, CONFIG, AblationInfo, platform_kind

    out = Path(out)
    results = read_results(out)
    if PLATFORM_COLUMN in results.columns:  # a table that says it already
        return results
    import yaml

    kind = platform_kind((yaml.safe_load((out / CONFIG).read_text()) or {}).get("platform")) \
        if (out / CONFIG).exists() else "free"
    frames = [results.assign(**{PLATFORM_COLUMN: recommend.platform_name(kind)})]
    taken = {recommend.platform_name(kind)}
    for where in sorted((out / ABLATIONS).glob("*/")) if (out / ABLATIONS).is_dir() else []:
        info = AblationInfo.read(where)
        if info is None or info.platform is None:
            continue
        try:
            rows = read_results(where)
        except FileNotFoundError:
            continue
        name = recommend.platform_name(info.platform)
        name = info.name if name in taken else name
        taken.add(name)
        frames.append(rows.assign(**{PLATFORM_COLUMN: name}))
    return pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]


def _with_schedule(results: pd.DataFrame) -> pd.DataFrame:
    """A table stored before the adaptive gain existed ran with constant gains: its ``SCHEDULE_COLUMNS``."""
    if "gain_schedule" not in results.columns:
        results = results.assign(gain_schedule="constant", gain_at_infinity=np.nan, gain_slope_at_zero=np.nan)
    return results


def summary_text(results: pd.DataFrame) -> str:
    """One line per (method, task, depth mode): episodes, success rate, mean iterations of the
    successes, largest camera excursion."""
    lines = [f"{'method':<7} {'task':<4} {'depth':<8} {'episodes':>8} {'success':>8} {'mean it.':>8} {'max cam. m':>10}"]
    for (m, t, d), g in results.groupby(["method", "task", "depth_mode"], sort=False):
        ok = g["halt_reason"] == "success"
        mean_it = g.loc[ok, "iterations"].mean() if ok.any() else float("nan")
        lines.append(f"{m:<7} {t:<4} {d:<8} {len(g):>8} {ok.mean():>8.0%} {mean_it:>8.1f} "
                     f"{g['max_camera_excursion_m'].max():>10.3f}")
    return "\n".join(lines)


def cell_lookup(cells: pd.DataFrame, **where) -> pd.DataFrame:
    """Rows of ``cells`` matching every ``column=value`` (a list/tuple value matches any of it)."""
    mask = np.ones(len(cells), dtype=bool)
    for col, val in where.items():
        mask &= cells[col].isin(val).to_numpy() if isinstance(val, (list, tuple, set)) else (cells[col] == val).to_numpy()
    return cells[mask]

"""The claims of the paper's section 7 as code: each one measured on a cell table and judged.

Each claim is a function of the cell table (``tables.cell_table``) that returns *checks*: a
condition of the claim, in words, the figure measured for it, and whether it holds (None when the
grid did not run the cells it needs). The verdict follows from the checks: ``reproduced`` if every
check that ran holds, ``not reproduced`` if none does, ``partly`` otherwise, ``not run`` if no check
ran. A cell table without a column a claim reads is broken, not incomplete: ``MissingMetric``.

How the claims are read is stated once, in ``READING`` (printed in the report).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from vs_core.engine import METRICS

from vs_report.tables import CELL_KEYS, LABELS

FAIL_PX = 10.0
"""Remaining error [px] above which a cell counts as failed (ten times the success threshold)."""

VERDICTS = ("reproduced", "partly", "not reproduced", "not run")

READING = (
    "Claims of sections 7.1-7.4 speak of the paper's 3-D figures (a metric over task value and noise, true "
    "depth). A trend along the task value is measured on the noise-averaged curve (the cell means averaged "
    "over the noise levels); a trend with noise compares the highest noise level with the noise-free one, "
    "averaged over the task values.",
    "Claims of sections 7.5-7.8 compare the depth modes on the noise-free cells (the paper's 2-D figures).",
    f"'Fails', 'unstable', 'cannot zero the error': a cell's mean remaining pixel error above {FAIL_PX:g} px; "
    "the error is the measured one (final_error_px), the one the controller sees.",
    "Where the paper gives an angle ('about 35 degrees'), the onset found must lie in a stated band around it; "
    "bands and thresholds are fixed from the paper's words, not fitted to our data.",
    "Verdict: 'reproduced' when every check of the claim holds, 'not reproduced' when none does, 'partly' "
    "otherwise, 'not run' when the results a check needs are missing.",
    "Explanation of a claim not reproduced: the ablations under which it reproduces; else those under which a "
    "larger share of its checks hold ('closer'), and the claim's first check that falls short, its condition "
    "against the figure measured.",
)

# Modelling choices a verdict can depend on (keys are cited by the claims).
CHOICES = {
    "interaction": "interaction matrix at the current features (ablated: at the goal, the mean)",
    "noise": "noise parameter read as the standard deviation [px], fresh every iteration",
    "gains": "gains calibrated per DOF to zero a lone-DOF error in 30 iterations (ablated: one uniform gain)",
    "halt": "halts: success < 1 px, steady < 0.1 px over 5 iterations, 300 iterations",
    "diverge": "divergence limits: 10 m retreat, 3000 px from the principal point, depth <= 0",
    "depth": "depth modes: goal = 1.4 m for every point, initial = start depths held",
    "homography": "homography by normalised DLT; decomposition chosen closest to the previous one (ablated: the "
                  "first valid one, the one closest to the optical axis)",
    "scene": "0.1 m target at 1.4 m with a 780 px focal length, unbounded image plane (ablated: larger target, "
             "1024 x 1024 px sensor)",
    "pcsh": "PC&SH: sigma from the polygon area, theta from the longest goal segment (a diagonal)",
    "error": f"failure read as remaining (measured) error > {FAIL_PX:g} px",
}


class Missing(LookupError):
    """The results a check needs were not run (method, task, depth mode, noise level or value)."""


class MissingMetric(ValueError):
    """The cell table has no column for a metric (or halt rate) a claim reads."""


@dataclass(frozen=True)
class Check:
    condition: str
    measured: str
    holds: bool | None


@dataclass(frozen=True)
class Claim:
    id: str
    section: str
    statement: str
    depends_on: tuple[str, ...]
    methods: tuple[str, ...]
    task: str
    evaluate: Callable[["Data"], list[Check]] = field(repr=False, compare=False)


@dataclass(frozen=True)
class Finding:
    claim: Claim
    checks: tuple[Check, ...]

    @property
    def verdict(self) -> str:
        ran = [c.holds for c in self.checks if c.holds is not None]
        if not ran:
            return "not run"
        if all(ran):
            return "reproduced"
        return "partly" if any(ran) else "not reproduced"

    @property
    def incomplete(self) -> bool:
        return any(c.holds is None for c in self.checks)

    @property
    def measured(self) -> str:
        return "; ".join(c.measured for c in self.checks)

    @property
    def score(self) -> tuple[int, int]:
        """(checks that hold, checks that ran)."""
        ran = [c.holds for c in self.checks if c.holds is not None]
        return sum(ran), len(ran)

    @property
    def shortfall(self) -> str:
        """What the data show against the claim, one sentence from its own checks: how many fall short, and
        the first of them (a check that fails before one that did not run), its condition against its figure.
        Empty when every check holds."""
        short = sorted((c for c in self.checks if c.holds is not True), key=lambda c: c.holds is None)
        if not short:
            return ""
        first = short[0]
        got = first.measured if first.holds is None else f"measures {first.measured}"
        n = len(short)
        return (f"{n} of {len(self.checks)} check{'s' if len(self.checks) > 1 else ''} fall{'s' if n == 1 else ''} "
                f"short{': first ' if n > 1 else ': '}'{first.condition}' {got}.")


READ_DEPTH = "true"
"""The depth mode whose cells the claims read at every noise level (``READING``)."""


def reads(depth_mode: str, noise_px: float) -> bool:
    """Whether the claims read the cells (and so the episodes) of ``depth_mode`` at ``noise_px`` [px]: every
    noise level with true depth, the noise-free cells of the other depth modes (``READING``). ``Data`` sees no
    other cell, so no finding depends on one."""
    return depth_mode == READ_DEPTH or noise_px == 0.0


class Data:
    """Cell-table access for the claims: curves and surfaces of one (method, task, depth mode), of the cells
    the claims read (``reads``)."""

    def __init__(self, cells: pd.DataFrame):
        missing = [k for k in CELL_KEYS if k not in cells.columns]
        if missing:
            raise ValueError(f"not a cell table: no column(s) {', '.join(missing)}")
        self.cells = cells[np.fromiter(map(reads, cells["depth_mode"], cells["noise_px"]), bool, len(cells))]
        self._surfaces: dict[tuple, pd.DataFrame] = {}

    def surface(self, method: str, task: str, metric: str, depth: str = READ_DEPTH, stat: str = "mean") -> pd.DataFrame:
        """Cell statistic, index task value (ascending), columns noise level [px]; of true depth only (``reads``:
        ValueError for another depth mode, whose noise-free ``curve`` is all the claims read of it)."""
        if depth != READ_DEPTH:
            raise ValueError(f"the claims read the noise-free cells of depth mode {depth!r} only (claims.reads): "
                             "its curve, not its surface")
        return self._surface(method, task, metric, depth, stat)

    def _surface(self, method: str, task: str, metric: str, depth: str, stat: str = "mean") -> pd.DataFrame:
        c = self.cells
        col = metric if metric.startswith("rate_") or metric == "count" else f"{metric}_{stat}"
        if col not in c.columns:
            raise MissingMetric(f"the cell table has no column {col!r} (metric {metric!r})")
        key = (method, task, depth, col)
        if key not in self._surfaces:  # the claims read the same surfaces many times: built once, copies handed out
            sel = c[(c["method"] == method) & (c["task"] == task) & (c["depth_mode"] == depth)]
            if sel.empty:
                raise Missing(f"no {method} {task} results with {depth} depth")
            self._surfaces[key] = sel.pivot(index="value", columns="noise_px", values=col).sort_index().sort_index(axis=1)
        return self._surfaces[key].copy()

    def curve(self, method: str, task: str, metric: str, depth: str = READ_DEPTH, noise: float = 0.0) -> pd.Series:
        """The cell statistic over the task value at one noise level [px] (ValueError for cells the claims do
        not read, ``reads``)."""
        if not reads(depth, noise):
            raise ValueError(f"the claims do not read depth mode {depth!r} at {noise:g} px (claims.reads)")
        s = self._surface(method, task, metric, depth)
        if noise not in s.columns:
            raise Missing(f"no {method} {task} cells at noise {noise:g} px")
        return s[noise]

    def noise_mean(self, method: str, task: str, metric: str, depth: str = READ_DEPTH) -> pd.Series:
        return self.surface(method, task, metric, depth).mean(axis=1)

    def noise_ends(self, method: str, task: str, metric: str, depth: str = READ_DEPTH) -> tuple[float, float, float]:
        """(highest noise level, value-averaged metric at noise 0, the same at the highest noise)."""
        s = self.surface(method, task, metric, depth)
        if 0.0 not in s.columns or len(s.columns) < 2:
            raise Missing(f"{method} {task}: needs noise 0 and a noisy level")
        top = float(s.columns.max())
        return top, float(s[0.0].mean()), float(s[top].mean())


def guard(condition: str, fn: Callable[[], tuple[str, bool]]) -> Check:
    """A check from ``fn`` -> (measured text, holds); ``Missing`` (or a missing cell) makes it a check that
    did not run."""
    try:
        measured, holds = fn()
    except Missing as exc:
        return Check(condition, f"not run ({exc})", None)
    except KeyError as exc:  # a cell the check reads is not in the grid
        return Check(condition, f"not run (no cell {exc})", None)
    return Check(condition, measured, bool(holds))


# --- measuring helpers --------------------------------------------------------------------------

def between(s: pd.Series, low: float = -np.inf, high: float = np.inf) -> pd.Series:
    return s[(s.index >= low - 1e-9) & (s.index <= high + 1e-9)]


def need(s: pd.Series, n: int, what: str) -> pd.Series:
    if len(s.dropna()) < n:
        raise Missing(f"{what}: needs {n} task values, has {len(s.dropna())}")
    return s.dropna()


def at(s: pd.Series, value: float) -> float:
    hits = s[np.isclose(s.index.to_numpy(dtype=float), value)]
    if hits.empty:
        raise Missing(f"no cell at task value {value:g}")
    return float(hits.iloc[0])


def rank_corr(x, y) -> float:
    """Spearman's rank correlation (average ranks for ties); 0 when either side is constant."""
    rx, ry = pd.Series(np.asarray(x, float)).rank(), pd.Series(np.asarray(y, float)).rank()
    if rx.std() == 0 or ry.std() == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def onset(s: pd.Series, threshold: float = FAIL_PX) -> float | None:
    """The smallest task value whose metric exceeds ``threshold`` (None: never)."""
    over = s[s > threshold]
    return float(over.index.min()) if len(over) else None


def fmt(x: float | None, unit: str = "", digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "none" if x is None else str(x)
    return f"{x:.{digits}g}{unit}"


def deg(x: float | None) -> str:
    return "none" if x is None else f"{x:g} deg"


NAMES = {"ibvs": "IBVS", "2.5d": "2.5D", "kd": "KD", "pcsh": "PC&SH"}

CLAIMS: list[Claim] = []


def claim(id_: str, section: str, statement: str, depends_on: tuple[str, ...], methods: tuple[str, ...], task: str):
    def register(fn):
        CLAIMS.append(Claim(id_, section, statement, depends_on, methods, task, fn))
        return fn
    return register


def evaluate(cells: pd.DataFrame, claims: list[Claim] | None = None) -> list[Finding]:
    """The findings of ``claims`` (default: all of section 7) on the cell table ``cells``.

    Raises ``MissingMetric`` naming the claim and the column when ``cells`` lacks a column a claim reads.
    """
    d = Data(cells)
    found = []
    for c in CLAIMS if claims is None else claims:
        try:
            found.append(Finding(c, tuple(c.evaluate(d))))
        except MissingMetric as exc:
            raise MissingMetric(f"claim {c.id}: {exc}") from None
    return found


def failing(findings: list[Finding]) -> list[Finding]:
    """The findings that are ``partly`` or ``not reproduced``: what the ablations rerun."""
    return [f for f in findings if f.verdict in ("partly", "not reproduced")]


def failing_cells(findings: list[Finding], methods, tasks) -> list[tuple[str, str]]:
    """(method, task) cells of the ``failing`` claims, in grid order (``methods``, then ``tasks``)."""
    wanted = {(m, f.claim.task) for f in failing(findings) for m in f.claim.methods}
    return [(m, t) for m in methods for t in tasks if (m, t) in wanted]


# --- shared check builders ----------------------------------------------------------------------

def onset_in_band(d: Data, method: str, task: str, band: tuple[float, float], depth: str = "true",
                  noise_avg: bool = True, limit: float = np.inf) -> Check:
    def fn():
        metric = "final_error_px"
        e = d.noise_mean(method, task, metric, depth) if noise_avg else d.curve(method, task, metric, depth)
        e = need(between(e, high=limit), 3, f"{method} {task}")
        o = onset(e)
        where = f" (error there {fmt(at(e, o), ' px')})" if o is not None else f" (max error {fmt(e.max(), ' px')})"
        return f"{NAMES[method]} error onset {deg(o)}{where}", o is not None and band[0] <= o <= band[1]
    return guard(f"{NAMES[method]}: error exceeds {FAIL_PX:g} px from {band[0]:g}-{band[1]:g} deg on", fn)


def small_before_onset(d: Data, method: str, task: str, bound: float, depth: str = "true") -> Check:
    def fn():
        e = need(d.noise_mean(method, task, "final_error_px", depth), 3, f"{method} {task}")
        o = onset(e)
        before = e[e.index < o] if o is not None else e
        if before.empty:
            return f"{NAMES[method]}: fails from the first value", False
        return f"{NAMES[method]} max error before onset {fmt(before.max(), ' px')}", before.max() < bound
    return guard(f"{NAMES[method]}: error below {bound:g} px before the onset", fn)


def drops_at_onset(d: Data, method: str, task: str, metric: str = "iterations", rises: bool = False,
                   factor: float = 1.0) -> Check:
    """The metric's noise-averaged mean from the onset on is lower (or ``factor`` x higher) than before."""
    def fn():
        e = need(d.noise_mean(method, task, "final_error_px"), 3, f"{method} {task}")
        m = d.noise_mean(method, task, metric)
        o = onset(e)
        if o is None or o == e.index.min():
            return f"{NAMES[method]}: no onset with values before it", False
        before, after = m[m.index < o].mean(), m[m.index >= o].mean()
        ok = after > factor * before if rises else after < before
        return f"{NAMES[method]} {LABELS[metric]} {fmt(before)} before vs {fmt(after)} after", ok
    what = f"{'rises ' + format(factor, 'g') + 'x' if rises else 'drops'} at the onset"
    return guard(f"{NAMES[method]}: {LABELS[metric]} {what}", fn)


def grows_with_noise(d: Data, method: str, task: str, metric: str, factor: float = 1.0) -> Check:
    def fn():
        top, lo, hi = d.noise_ends(method, task, metric)
        return f"{NAMES[method]} {LABELS[metric]} {fmt(lo)} at 0 px vs {fmt(hi)} at {top:g} px", hi > factor * lo
    return guard(f"{NAMES[method]}: {LABELS[metric]} {'grows' if factor == 1 else f'grows {factor:g}x'} with noise", fn)


def trend(d: Data, method: str, task: str, metric: str, low: float = 0.7, depth: str = "true",
          noise_avg: bool = True) -> Check:
    def fn():
        s = d.noise_mean(method, task, metric, depth) if noise_avg else d.curve(method, task, metric, depth)
        s = need(s, 3, f"{method} {task}")
        r = rank_corr(s.index, s.values)
        return f"{NAMES[method]} {LABELS[metric]} rank corr. with angle {r:.2f}", r >= low
    return guard(f"{NAMES[method]}: {LABELS[metric]} rises with the task value (rank corr. >= {low:g})", fn)


def modes_agree(d: Data, method: str, task: str, share: float = 0.8, it_rel: float = 0.1, err_px: float = 1.0) -> Check:
    """Noise-free curves of all depth modes agree (iterations within 10 % or 2, error within 1 px)
    at ``share`` of the task values."""
    def fn():
        its = pd.concat({m: d.curve(method, task, "iterations", m) for m in ("true", "goal", "initial")}, axis=1)
        err = pd.concat({m: d.curve(method, task, "final_error_px", m) for m in ("true", "goal", "initial")}, axis=1)
        it_ok = (its.max(axis=1) - its.min(axis=1)) <= np.maximum(2.0, it_rel * its.max(axis=1))
        err_ok = (err.max(axis=1) - err.min(axis=1)) <= err_px
        frac = float((it_ok & err_ok).mean())
        return f"{NAMES[method]} depth modes agree at {frac:.0%} of values", frac >= share
    return guard(f"{NAMES[method]}: the three depth modes agree at >= {share:.0%} of the values", fn)


# --- 7.1 rotation about the optical axis, with noise ---------------------------------------------

@claim("7.1a", "7.1", "IBVS pulls the camera back along the optical axis, and its maximum translation grows "
       "roughly exponentially with the rotation angle.", ("interaction", "gains"), ("ibvs",), "t1")
def _ibvs_retreat(d):
    def fn(kind):
        s = need(between(d.noise_mean("ibvs", "t1", "max_camera_excursion_m"), 30, 170), 4, "ibvs t1")
        s = s[s > 0]
        r = rank_corr(s.index, s.values)
        x, y = s.index.to_numpy(dtype=float), np.log(s.to_numpy())
        slope, icpt = np.polyfit(x, y, 1)
        r2 = 1 - np.var(y - (slope * x + icpt)) / np.var(y)
        if kind == "rise":
            return (f"IBVS translation {fmt(s.iloc[0], ' m')} at {s.index[0]:g} deg to {fmt(s.iloc[-1], ' m')} "
                    f"at {s.index[-1]:g} deg (rank corr. {r:.2f})", r >= 0.9 and s.iloc[-1] > 0.1)
        return f"log-linear fit R^2 {r2:.2f}, growth x{np.exp(slope * 10):.2f} per 10 deg", r2 >= 0.9 and slope > 0
    return [guard("IBVS translation rises with angle up to 170 deg, beyond 0.1 m", lambda: fn("rise")),
            guard("the growth is exponential (log-linear fit R^2 >= 0.9)", lambda: fn("exp"))]


@claim("7.1b", "7.1", "KD shows one sharp peak of camera translation, at 180 degrees with the strongest noise "
       "(an instability).", ("noise", "homography"), ("kd",), "t1")
def _kd_spike(d):
    def where():
        s = d.surface("kd", "t1", "max_camera_excursion_m")
        v, n = s.stack().idxmax()
        at(s[n], 180.0)
        return f"KD peak {fmt(s.loc[v, n], ' m')} at {v:g} deg, {n:g} px", v == 180.0 and n == s.columns.max()

    def sharp():
        s = d.surface("kd", "t1", "max_camera_excursion_m").stack()
        ratio = s.max() / s.median()
        return f"peak / median of the surface {ratio:.3g}", ratio >= 5
    return [guard("the peak is at 180 deg and the highest noise", where), guard("the peak is >= 5x the median", sharp)]


@claim("7.1c", "7.1", "PC&SH and 2.5D move the camera negligibly, a little more with noise, 2.5D a little more "
       "towards 180 degrees.", ("noise", "homography"), ("pcsh", "2.5d"), "t1")
def _partitioned_still(d):
    checks = []
    for m in ("pcsh", "2.5d"):
        def small(m=m):
            top = d.surface(m, "t1", "max_camera_excursion_m").max().max()
            return f"{NAMES[m]} max translation {fmt(top, ' m')}", top < 0.1
        checks.append(guard(f"{NAMES[m]}: translation < 0.1 m everywhere", small))
        checks.append(grows_with_noise(d, m, "t1", "max_camera_excursion_m"))

    def to_180():
        s = d.noise_mean("2.5d", "t1", "max_camera_excursion_m")
        lo, hi = between(s, 30, 90).mean(), at(s, 180.0)
        return f"2.5D translation {fmt(lo, ' m')} at 30-90 deg vs {fmt(hi, ' m')} at 180 deg", hi > lo
    checks.append(guard("2.5D: more translation at 180 deg than at 30-90 deg", to_180))
    return checks


@claim("7.1d", "7.1", "IBVS leaves an extremely large remaining error above about 160 degrees.",
       ("interaction", "diverge", "error"), ("ibvs",), "t1")
def _ibvs_error_160(d):
    def persists():
        e = need(between(d.noise_mean("ibvs", "t1", "final_error_px"), high=180), 3, "ibvs t1")
        o = onset(e)
        if o is None:
            return f"IBVS never fails up to 180 deg (max {fmt(e.max(), ' px')})", False
        tail = between(e, o, 180)
        return (f"IBVS error {fmt(tail.min(), ' px')}-{fmt(tail.max(), ' px')} from {o:g} to 180 deg",
                bool((tail > FAIL_PX).all()))
    return [onset_in_band(d, "ibvs", "t1", (150, 180), limit=180),
            guard("IBVS: every value from the onset to 180 deg fails", persists)]


@claim("7.1e", "7.1", "KD can no longer zero the error at 180 degrees (it does below).",
       ("homography", "error"), ("kd",), "t1")
def _kd_180(d):
    def at180():
        e = d.noise_mean("kd", "t1", "final_error_px")
        return f"KD error at 180 deg {fmt(at(e, 180.0), ' px')}", at(e, 180.0) > FAIL_PX

    def below():
        e = need(between(d.noise_mean("kd", "t1", "final_error_px"), 30, 170), 2, "kd t1")
        return f"KD max error 30-170 deg {fmt(e.max(), ' px')}", e.max() <= FAIL_PX
    return [guard(f"KD fails (> {FAIL_PX:g} px) at 180 deg", at180), guard("KD converges from 30 to 170 deg", below)]


@claim("7.1f", "7.1", "On the optical-axis rotation every method's remaining error grows with noise; 2.5D's and "
       "KD's also grow as the rotation approaches 180 degrees.", ("noise", "halt"),
       ("ibvs", "2.5d", "kd", "pcsh"), "t1")
def _t1_error_noise(d):
    checks = [grows_with_noise(d, m, "t1", "final_error_px") for m in ("ibvs", "2.5d", "kd", "pcsh")]
    for m in ("2.5d", "kd"):
        def to_180(m=m):
            e = d.noise_mean(m, "t1", "final_error_px")
            lo, hi = between(e, 30, 90).mean(), between(e, 170, 180).mean()
            if not np.isfinite(hi):
                raise Missing("no cells at 170-180 deg")
            return f"{NAMES[m]} error {fmt(lo, ' px')} at 30-90 deg vs {fmt(hi, ' px')} at 170-180 deg", hi > 1.5 * lo
        checks.append(guard(f"{NAMES[m]}: error at 170-180 deg > 1.5x that at 30-90 deg", to_180))
    return checks


# --- 7.2 translation along the optical axis, with noise -----------------------------------------

@claim("7.2a", "7.2", "All methods do well on the optical-axis translation: they zero the error or settle within "
       "a few pixels even with heavy noise.", ("noise", "halt"), ("ibvs", "2.5d", "kd", "pcsh"), "t2")
def _t2_all_good(d):
    checks = []
    for m in ("ibvs", "2.5d", "kd", "pcsh"):
        def fn(m=m):
            e = d.surface(m, "t2", "final_error_px")
            fail = sum(d.surface(m, "t2", r).mean().mean() for r in
                       ("rate_diverged_retreat", "rate_diverged_depth", "rate_diverged_fov", "rate_singular_jacobian",
                        "rate_homography_failed", "rate_no_valid_decomposition"))
            return (f"{NAMES[m]} max cell error {fmt(e.max().max(), ' px')}, divergence/law-failure rate {fail:.1%}",
                    e.max().max() <= 5.0 and fail <= 0.01)
        checks.append(guard(f"{NAMES[m]}: every cell's mean error <= 5 px and <= 1 % failures", fn))
    return checks


@claim("7.2b", "7.2", "IBVS, 2.5D and KD need fewer iterations the closer the start is to the goal, "
       "symmetrically from either side.", ("gains", "depth"), ("ibvs", "2.5d", "kd"), "t2")
def _t2_symmetric(d):
    checks = []
    for m in ("ibvs", "2.5d", "kd"):
        def decreasing(m=m):
            it = d.noise_mean(m, "t2", "iterations")
            neg, pos = need(it[it.index < 0], 2, f"{m} t2 < 0"), need(it[it.index > 0], 2, f"{m} t2 > 0")
            rn, rp = rank_corr(-neg.index, neg.values), rank_corr(pos.index, pos.values)
            return f"{NAMES[m]} rank corr. of iterations with distance {rn:.2f} (retreated), {rp:.2f} (advanced)", \
                min(rn, rp) >= 0.8

        def symmetric(m=m):
            it = d.noise_mean(m, "t2", "iterations")
            pairs = [(at(it, -v), at(it, v)) for v in it.index if v > 0 and np.isclose(it.index, -v).any()]
            if not pairs:
                raise Missing("no mirrored task values")
            a = np.array(pairs)
            asym = float(np.mean(np.abs(a[:, 0] - a[:, 1])) / np.mean(a))
            return f"{NAMES[m]} mirrored-start asymmetry {asym:.0%}", asym <= 0.25
        checks += [guard(f"{NAMES[m]}: iterations fall towards the goal on both sides", decreasing),
                   guard(f"{NAMES[m]}: iterations at -d and +d within 25 %", symmetric)]
    return checks


@claim("7.2c", "7.2", "PC&SH is slightly asymmetric: it needs more iterations when starting retreated.",
       ("pcsh", "gains"), ("pcsh",), "t2")
def _t2_pcsh(d):
    def fn(noise_avg):
        it = d.noise_mean("pcsh", "t2", "iterations") if noise_avg else d.curve("pcsh", "t2", "iterations")
        diffs = [at(it, -v) - at(it, v) for v in it.index if v > 0 and np.isclose(it.index, -v).any()]
        if not diffs:
            raise Missing("no mirrored task values")
        label = "noise-averaged" if noise_avg else "noise-free"
        return f"PC&SH retreated minus advanced iterations {np.mean(diffs):+.3g} ({label})", np.mean(diffs) > 0
    return [guard("PC&SH: more iterations from -d than +d (noise-averaged)", lambda: fn(True)),
            guard("PC&SH: more iterations from -d than +d (noise-free)", lambda: fn(False))]


# --- 7.3 rotation about the camera's y axis, with noise -----------------------------------------

@claim("7.3a", "7.3", "IBVS has very little error up to about 35 degrees, then becomes unstable: very large, "
       "irregular error, large translation, and fewer iterations (a fast instability).",
       ("interaction", "diverge", "scene"), ("ibvs",), "t3")
def _t3_ibvs(d):
    return [onset_in_band(d, "ibvs", "t3", (30, 45)), small_before_onset(d, "ibvs", "t3", 2.0),
            drops_at_onset(d, "ibvs", "t3", "max_camera_excursion_m", rises=True, factor=3.0),
            drops_at_onset(d, "ibvs", "t3", "iterations")]


@claim("7.3b", "7.3", "2.5D does well on the y-axis rotation: at most about 7 px of error, the most at 80 degrees, "
       "little affected by noise (even less error with more noise at large angles), but many more iterations "
       "with noise.", ("homography", "noise", "halt"), ("2.5d",), "t3")
def _t3_25d(d):
    def bound():
        top = d.surface("2.5d", "t3", "final_error_px").max().max()
        return f"2.5D max cell error {fmt(top, ' px')}", top < 7.0

    def where():
        s = d.surface("2.5d", "t3", "final_error_px").max(axis=1)
        return f"2.5D worst angle {s.idxmax():g} deg", s.idxmax() == s.index.max()

    def noise_little():
        top, lo, hi = d.noise_ends("2.5d", "t3", "final_error_px")
        return f"2.5D error {fmt(lo, ' px')} at 0 px vs {fmt(hi, ' px')} at {top:g} px", hi - lo <= 1.0

    def less_at_large():
        s = d.surface("2.5d", "t3", "final_error_px")
        v = s.index.max()
        if v < 70:
            raise Missing("no cell at >= 70 deg")
        top = s.columns.max()
        return (f"2.5D error at {v:g} deg {fmt(s.loc[v, 0.0], ' px')} at 0 px vs {fmt(s.loc[v, top], ' px')} at "
                f"{top:g} px"), s.loc[v, top] < s.loc[v, 0.0]
    return [guard("2.5D: every cell < 7 px", bound), guard("2.5D: the largest error at the largest angle", where),
            guard("2.5D: noise adds <= 1 px of error", noise_little),
            guard("2.5D: at the largest angle, less error at the highest noise", less_at_large),
            grows_with_noise(d, "2.5d", "t3", "iterations", factor=2.0)]


@claim("7.3c", "7.3", "KD keeps the error under 2 px up to 70 degrees, then the error jumps to thousands of "
       "pixels; the error hardly depends on noise, the iterations rise with it.",
       ("homography", "diverge"), ("kd",), "t3")
def _t3_kd(d):
    # "up to 70 degrees, at which point" leaves 70 itself open: judged below 70 and from 75 on.
    def under():
        s = need(between(d.surface("kd", "t3", "final_error_px").max(axis=1), high=65), 2, "kd t3 <= 65")
        return f"KD worst cell error up to 65 deg {fmt(s.max(), ' px')}", s.max() < 2.0

    def jump():
        e = d.noise_mean("kd", "t3", "final_error_px")
        tail = between(e, 75)
        if tail.empty:
            raise Missing("no cells from 75 deg")
        return f"KD error from 75 deg {fmt(tail.min(), ' px')}-{fmt(tail.max(), ' px')}", tail.min() >= 1000

    def noise_free():
        s = need(between(d.surface("kd", "t3", "final_error_px"), high=65).dropna(axis=0), 2, "kd t3 <= 65")
        spread = float((s.max(axis=1) - s.min(axis=1)).max())
        return f"KD error spread over noise levels up to 65 deg {fmt(spread, ' px')}", spread <= 1.0
    return [guard("KD: error < 2 px at every cell up to 65 deg", under),
            guard("KD: error >= 1000 px from 75 deg", jump),
            guard("KD: noise changes the error by <= 1 px up to 65 deg", noise_free),
            grows_with_noise(d, "kd", "t3", "iterations")]


@claim("7.3d", "7.3", "PC&SH is stable on the y-axis rotation but leaves more error than the other partitioned "
       "methods, typically 7 to 10 px; its iterations rise with both angle and noise.",
       ("pcsh", "halt"), ("pcsh", "2.5d", "kd"), "t3")
def _t3_pcsh(d):
    def stable():
        rate = sum(d.surface("pcsh", "t3", r).mean().mean()
                   for r in ("rate_diverged_retreat", "rate_diverged_depth", "rate_diverged_fov"))
        return f"PC&SH divergence rate {rate:.1%}", rate <= 0.01

    def typical():
        med = float(d.surface("pcsh", "t3", "final_error_px").stack().median())
        return f"PC&SH median cell error {fmt(med, ' px')}", 5.0 <= med <= 12.0

    def poorer():
        med = {m: float(d.surface(m, "t3", "final_error_px").stack().median()) for m in ("pcsh", "2.5d", "kd")}
        return (f"median cell error PC&SH {fmt(med['pcsh'], ' px')}, 2.5D {fmt(med['2.5d'], ' px')}, "
                f"KD {fmt(med['kd'], ' px')}", med["pcsh"] > max(med["2.5d"], med["kd"]))
    return [guard("PC&SH: <= 1 % of episodes diverge", stable),
            guard("PC&SH: median cell error within 5-12 px", typical),
            guard("PC&SH: more error than 2.5D and KD (median cell)", poorer),
            trend(d, "pcsh", "t3", "iterations"), grows_with_noise(d, "pcsh", "t3", "iterations")]


# --- 7.4 target rotated about the world y axis, with noise --------------------------------------

@claim("7.4a", "7.4", "IBVS and 2.5D bring the error below 1 px on the target rotation; the error grows with "
       "noise but not with the angle.", ("halt", "noise"), ("ibvs", "2.5d"), "t4")
def _t4_sub_pixel(d):
    checks = []
    for m in ("ibvs", "2.5d"):
        def below(m=m):
            top = d.surface(m, "t4", "final_error_px").max().max()
            return f"{NAMES[m]} max cell error {fmt(top, ' px')}", top < 1.0

        def flat(m=m):
            e = need(d.noise_mean(m, "t4", "final_error_px"), 3, f"{m} t4")
            return f"{NAMES[m]} error range over angles {fmt(e.max() - e.min(), ' px')}", e.max() - e.min() <= 0.5
        checks += [guard(f"{NAMES[m]}: every cell < 1 px", below), grows_with_noise(d, m, "t4", "final_error_px"),
                   guard(f"{NAMES[m]}: error varies <= 0.5 px with the angle", flat)]
    return checks


@claim("7.4b", "7.4", "On the target rotation 2.5D's iterations rise with noise but hardly with the angle, "
       "while IBVS's climb steeply with the angle.", ("gains", "halt"), ("ibvs", "2.5d"), "t4")
def _t4_iterations(d):
    def flat():
        it = need(between(d.noise_mean("2.5d", "t4", "iterations"), 20), 3, "2.5d t4")
        rel = (it.max() - it.min()) / it.mean()
        return f"2.5D iteration range over angles {rel:.0%} of the mean", rel <= 0.3

    def steep():
        it = need(between(d.noise_mean("ibvs", "t4", "iterations"), 20), 3, "ibvs t4")
        ratio = it.iloc[-1] / it.iloc[0]
        return f"IBVS iterations x{ratio:.2f} from {it.index[0]:g} to {it.index[-1]:g} deg", ratio >= 2.0
    return [grows_with_noise(d, "2.5d", "t4", "iterations"),
            guard("2.5D: iterations vary <= 30 % with the angle (from 20 deg)", flat),
            guard("IBVS: iterations at least double from 20 deg to the largest angle", steep)]


@claim("7.4c", "7.4", "KD reduces the error well up to about 40 degrees of target rotation, then becomes unstable "
       "(large, irregular error, fewer iterations: the instability shows in the first iterations).",
       ("homography", "diverge"), ("kd",), "t4")
def _t4_kd(d):
    return [onset_in_band(d, "kd", "t4", (35, 50)), small_before_onset(d, "kd", "t4", 2.0),
            drops_at_onset(d, "kd", "t4", "iterations")]


@claim("7.4d", "7.4", "PC&SH does well for small target rotations but its error rises with the angle, to almost "
       "4 px at 75 degrees; its iterations rise with noise and angle.", ("pcsh", "halt"), ("pcsh",), "t4")
def _t4_pcsh(d):
    def small():
        e = need(between(d.noise_mean("pcsh", "t4", "final_error_px"), high=30), 1, "pcsh t4 <= 30")
        return f"PC&SH error up to 30 deg {fmt(e.max(), ' px')}", e.max() < 1.5

    def at75():
        e = d.noise_mean("pcsh", "t4", "final_error_px")
        return f"PC&SH error at 75 deg {fmt(at(e, 75.0), ' px')}", 2.0 <= at(e, 75.0) <= 6.0
    return [guard("PC&SH: error < 1.5 px up to 30 deg", small), trend(d, "pcsh", "t4", "final_error_px"),
            guard("PC&SH: error at 75 deg within 2-6 px", at75),
            grows_with_noise(d, "pcsh", "t4", "iterations"), trend(d, "pcsh", "t4", "iterations")]


# --- 7.5 - 7.8: depth modes, noise-free ---------------------------------------------------------

@claim("7.5a", "7.5", "On the optical-axis rotation the depth mode changes little for the partitioned methods.",
       ("depth",), ("2.5d", "kd", "pcsh"), "t1")
def _t1_depth_little(d):
    return [modes_agree(d, m, "t1") for m in ("2.5d", "kd", "pcsh")]


@claim("7.5b", "7.5", "IBVS with the goal or the initial depth retreats less than with the true depth as the "
       "rotation grows.", ("depth", "interaction"), ("ibvs",), "t1")
def _t1_ibvs_depth_retreat(d):
    checks = []
    for mode in ("goal", "initial"):
        def fn(mode=mode):
            t = need(between(d.curve("ibvs", "t1", "max_camera_excursion_m", "true"), 120, 179), 1, "ibvs t1 120-170")
            o = d.curve("ibvs", "t1", "max_camera_excursion_m", mode).reindex(t.index)
            return (f"IBVS translation 120-170 deg: {fmt(o.mean(), ' m')} ({mode}) vs {fmt(t.mean(), ' m')} (true)",
                    bool((o < t).all()))
        checks.append(guard(f"IBVS: less translation with {mode} depth at every angle 120-170 deg", fn))
    return checks


@claim("7.5c", "7.5", "IBVS with the goal or initial depth succeeds at every rotation except 180 degrees, at the "
       "cost of more iterations.", ("depth", "diverge"), ("ibvs",), "t1")
def _t1_ibvs_depth_success(d):
    checks = []
    for mode in ("goal", "initial"):
        def fn(mode=mode):
            ok = d.curve("ibvs", "t1", "rate_success", mode)
            others = ok[~np.isclose(ok.index, 180.0)]
            fails = [f"{v:g}" for v, r in others.items() if r < 1]
            return (f"IBVS {mode} depth fails at {', '.join(fails) or 'no angle'} besides 180 deg (180: "
                    f"{'fails' if at(ok, 180.0) < 1 else 'succeeds'})", not fails and at(ok, 180.0) < 1)
        checks.append(guard(f"IBVS {mode} depth: success everywhere but at 180 deg", fn))

    def slower():
        ok_t = d.curve("ibvs", "t1", "rate_success", "true") == 1
        ok_g = d.curve("ibvs", "t1", "rate_success", "goal") == 1
        both = ok_t & ok_g
        if not both.any():
            return "no angle where both succeed", False
        t = d.curve("ibvs", "t1", "iterations", "true")[both].mean()
        g = d.curve("ibvs", "t1", "iterations", "goal")[both].mean()
        return f"IBVS iterations {fmt(g)} (goal) vs {fmt(t)} (true)", g > t
    checks.append(guard("IBVS: more iterations with goal depth than with true depth", slower))
    return checks


@claim("7.6a", "7.6", "PC&SH is not affected at all by the depth mode on the optical-axis translation "
       "(its Tz does not use the Jacobian).", ("pcsh", "depth"), ("pcsh",), "t2")
def _t2_pcsh_depth(d):
    def fn():
        worst = (0.0, "", 0.0, "", 0.0, 0.0)
        for metric in METRICS:
            ref = d.curve("pcsh", "t2", metric, "true")
            for mode in ("goal", "initial"):
                other = d.curve("pcsh", "t2", metric, mode)
                gap = (other - ref).abs() / (1.0 + ref.abs())
                if gap.max() > worst[0]:
                    v = gap.idxmax()
                    worst = (float(gap.max()), metric, float(v), mode, float(other[v]), float(ref[v]))
        gap, metric, v, mode, o, r = worst
        if not metric:
            return "PC&SH depth modes give identical metrics", True
        return (f"PC&SH largest depth-mode difference: {LABELS[metric]} {fmt(o)} ({mode}) vs {fmt(r)} (true) "
                f"at {v:g} m", gap <= 1e-6)
    return [guard("PC&SH: every metric identical across depth modes (noise-free)", fn)]


@claim("7.6b", "7.6", "On the optical-axis translation the initial depth raises the iterations everywhere for the "
       "Jacobian-based methods, with little effect on the remaining error.", ("depth", "gains"),
       ("ibvs", "2.5d", "kd"), "t2")
def _t2_initial_depth(d):
    checks = []
    for m in ("ibvs", "2.5d", "kd"):
        def more(m=m):
            t, i = d.curve(m, "t2", "iterations", "true"), d.curve(m, "t2", "iterations", "initial")
            fewer = [f"{v:g}" for v in t.index if i[v] < t[v]]
            return f"{NAMES[m]} initial depth needs fewer iterations at {', '.join(fewer) or 'no value'} m", not fewer

        def same_error(m=m):
            t, i = d.curve(m, "t2", "final_error_px", "true"), d.curve(m, "t2", "final_error_px", "initial")
            diff = float((i - t).abs().max())
            return f"{NAMES[m]} error change {fmt(diff, ' px')}", diff <= 0.5
        checks += [guard(f"{NAMES[m]}: iterations(initial) >= iterations(true) at every value", more),
                   guard(f"{NAMES[m]}: error within 0.5 px of true depth's", same_error)]
    return checks


@claim("7.7a", "7.7", "On the y-axis rotation IBVS with a constant depth zeroes the error for about 10 degrees "
       "more than with the true depth, but leaves far larger error beyond.", ("depth", "interaction", "error"),
       ("ibvs",), "t3")
def _t3_ibvs_depth(d):
    checks = []
    for mode in ("goal", "initial"):
        def later(mode=mode):
            ot = onset(d.curve("ibvs", "t3", "final_error_px", "true"))
            om = onset(d.curve("ibvs", "t3", "final_error_px", mode))
            if ot is None or om is None:
                return f"IBVS failure onset {deg(ot)} (true), {deg(om)} ({mode})", False
            return f"IBVS failure onset {deg(ot)} (true), {deg(om)} ({mode})", 5 <= om - ot <= 15

        def larger(mode=mode):
            t = d.curve("ibvs", "t3", "final_error_px", "true")
            m = d.curve("ibvs", "t3", "final_error_px", mode)
            om = onset(m)
            if om is None:
                return f"IBVS {mode} depth never fails", False
            ratio = float((m[m.index >= om] / np.maximum(t[t.index >= om], 1e-9)).mean())
            return f"IBVS error beyond the {mode}-depth onset x{ratio:.3g} that of true depth", ratio >= 10
        checks += [guard(f"IBVS {mode} depth fails 5-15 deg later than true depth", later),
                   guard(f"IBVS {mode} depth: error beyond its onset >= 10x true depth's", larger)]
    return checks


@claim("7.7b", "7.7", "On the y-axis rotation 2.5D does much worse with an estimated (goal or initial) depth "
       "than with the true depth, at almost every angle.", ("depth", "homography"), ("2.5d",), "t3")
def _t3_25d_depth(d):
    checks = []
    for mode in ("goal", "initial"):
        def fn(mode=mode):
            t = d.curve("2.5d", "t3", "final_error_px", "true")
            m = d.curve("2.5d", "t3", "final_error_px", mode)
            frac = float((m > t + 1.0).mean())
            return f"2.5D {mode} depth worse by > 1 px at {frac:.0%} of the angles", frac >= 0.75
        checks.append(guard(f"2.5D: {mode} depth worse (> 1 px) at >= 75 % of the angles", fn))
    return checks


@claim("7.7c", "7.7", "On the y-axis rotation KD performs the same in every depth mode, below 1 px for most "
       "angles, and fails beyond about 65 degrees.", ("depth", "homography"), ("kd",), "t3")
def _t3_kd_depth(d):
    def most():
        e = d.curve("kd", "t3", "final_error_px", "true")
        frac = float((e < 1.0).mean())
        return f"KD below 1 px at {frac:.0%} of the angles", frac > 0.5
    return [modes_agree(d, "kd", "t3"), guard("KD: error < 1 px at most angles (true depth)", most),
            onset_in_band(d, "kd", "t3", (60, 75), noise_avg=False)]


@claim("7.7d", "7.7", "On the y-axis rotation PC&SH's error rises slowly and stays near 10 px; with a constant "
       "depth it rises sharply beyond about 65 degrees.", ("pcsh", "depth"), ("pcsh",), "t3")
def _t3_pcsh_depth(d):
    def slow():
        e = need(d.curve("pcsh", "t3", "final_error_px", "true"), 3, "pcsh t3")
        r = rank_corr(e.index, e.values)
        return f"PC&SH true depth: rank corr. {r:.2f}, median {fmt(e.median(), ' px')}", r >= 0.5 and 5 <= e.median() <= 15
    checks = [guard("PC&SH true depth: error rises (rank corr. >= 0.5), median 5-15 px", slow)]
    for mode in ("goal", "initial"):
        def sharp(mode=mode):
            e = d.curve("pcsh", "t3", "final_error_px", mode)
            lo, hi = between(e, high=65).mean(), between(e, 66).mean()
            if not np.isfinite(hi):
                raise Missing("no cells above 65 deg")
            return f"PC&SH {mode} depth: {fmt(lo, ' px')} up to 65 deg vs {fmt(hi, ' px')} beyond", hi >= 3 * lo
        checks.append(guard(f"PC&SH {mode} depth: error beyond 65 deg >= 3x that up to 65 deg", sharp))
    return checks


@claim("7.8a", "7.8", "On the target rotation IBVS varies little between depth modes.", ("depth",), ("ibvs",), "t4")
def _t4_ibvs_depth(d):
    return [modes_agree(d, "ibvs", "t4")]


@claim("7.8b", "7.8", "On the target rotation 2.5D and PC&SH with an estimated depth show sharp error increases "
       "beyond some angle, while 2.5D with the true depth zeroes the error even at very large angles.",
       ("depth", "homography", "pcsh"), ("2.5d", "pcsh"), "t4")
def _t4_depth_break(d):
    def true_25d():
        e = d.curve("2.5d", "t4", "final_error_px", "true")
        return f"2.5D true depth max error {fmt(e.max(), ' px')}", e.max() < 1.0
    checks = [guard("2.5D true depth: error < 1 px at every angle", true_25d)]
    for m in ("2.5d", "pcsh"):
        def breaks(m=m):
            on = {mode: onset(d.curve(m, "t4", "final_error_px", mode)) for mode in ("goal", "initial")}
            return (f"{NAMES[m]} failure onset {deg(on['goal'])} (goal), {deg(on['initial'])} (initial)",
                    any(v is not None for v in on.values()))
        checks.append(guard(f"{NAMES[m]}: goal or initial depth fails (> {FAIL_PX:g} px) beyond some angle", breaks))
    return checks


@claim("7.8c", "7.8", "On the target rotation KD's error rises sharply at about 35 degrees; a constant depth "
       "delays this by about 5 degrees.", ("depth", "homography"), ("kd",), "t4")
def _t4_kd_depth(d):
    checks = [onset_in_band(d, "kd", "t4", (30, 45), noise_avg=False)]
    for mode in ("goal", "initial"):
        def delay(mode=mode):
            ot = onset(d.curve("kd", "t4", "final_error_px", "true"))
            om = onset(d.curve("kd", "t4", "final_error_px", mode))
            ok = ot is not None and om is not None and 5 <= om - ot <= 10
            return f"KD onset {deg(ot)} (true), {deg(om)} ({mode})", ok
        checks.append(guard(f"KD {mode} depth: onset 5-10 deg later than true depth", delay))
    return checks

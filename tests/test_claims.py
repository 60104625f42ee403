"""The verdict code of section 7's claims, on crafted cell tables whose answer is known.

Every claim has a known-answer case (``CASES``): a cell table on which each of its checks holds, its
figures set close to the claim's thresholds, and variants of it that each move one figure across one
threshold, with what every check must then give; every check is broken by at least one variant. So
most changes of a claim's logic fail one of these tests: a threshold or band edge moved by a factor of
1.5 or 0.6, or a comparison turned round (not pinned: the windows of task values a check averages
over and the minimum numbers of values it needs).
"""

import functools
import math

import numpy as np
import pandas as pd
import pytest

from vs_core.engine import FLIPS_COLUMN, METRICS, gain_columns
from vs_core.platforms import ARM_METRICS
from vs_report import claims, tables
from vs_report.claims import CLAIMS, Check, Finding, evaluate

pytestmark = pytest.mark.unit

DEPTHS = ("true", "goal", "initial")
DEFAULTS = {"iterations": 40.0, "final_error_px": 0.5, "final_error_true_px": 0.5, "max_feature_excursion_px": 60.0,
            "max_camera_excursion_m": 0.01, "max_camera_rotation_deg": 10.0}


def cells(method, task, values, noises=(0.0,), depth="true", rates=None, **metrics):
    """Cell-table rows (the columns of ``tables.cell_table``) of one method, task and depth mode, one per
    value x noise level. A metric is a number or a function of (value, noise) giving its cell mean;
    ``rates`` a function of (value, noise) giving {halt reason: rate} (default: every episode succeeds)."""
    rows = []
    for v in values:
        for n in noises:
            row = {"method": method, "task": task, "value": float(v), "noise_px": float(n), "depth_mode": depth,
                   "count": 1 if n == 0 else 10}
            for m in METRICS:
                x = metrics.get(m, DEFAULTS[m])
                x = float(x(v, n) if callable(x) else x)
                row.update({f"{m}_mean": x, f"{m}_std": 0.0, f"{m}_median": x})
            row.update({f"{FLIPS_COLUMN}_{stat}": math.nan for stat in tables.STATS})  # no claim reads them
            given = rates(v, n) if rates else {"success": 1.0}
            row.update({f"rate_{h}": given.get(h, 0.0) for h in tables.HALT_REASONS})
            rows.append(row)
    return rows


def table(*parts):
    return pd.DataFrame([row for part in parts for row in part])


def by_id(claim_id):
    return next(c for c in CLAIMS if c.id == claim_id)


def judge(claim_id, cell_table):
    return evaluate(cell_table, [by_id(claim_id)])[0]


CASES = {}


def case(claim_id):
    """Register ``fn() -> (table, [(variant, holds), ...])``: a table on which claim ``claim_id`` reproduces, close
    to its thresholds, and variants of it each moved across one threshold, with what every check must give there."""
    def register(fn):
        CASES[claim_id] = fn
        return fn
    return register


# --- 7.1 rotation about the optical axis ---------------------------------------------------------

@case("7.1a")
def _():
    def retreat(excursion):
        return table(cells("ibvs", "t1", range(30, 180, 10), (0.0, 0.4), max_camera_excursion_m=excursion))
    exponential = lambda top: lambda v, n: top * np.exp(0.04 * (v - 170))  # noqa: E731
    return retreat(exponential(0.12)), [
        (retreat(exponential(0.09)), [False, True]),  # exponential, but 0.09 m at 170 deg
        (retreat(lambda v, n: 0.12 * (v - 28) / 142), [True, False]),  # rises to 0.12 m, linearly: log-fit R^2 0.76
    ]


@case("7.1b")
def _():
    def peak(at, height=0.3):  # over a flat 0.05 m surface
        return table(cells("kd", "t1", (30, 90, 150, 180), (0.0, 0.4, 0.8),
                           max_camera_excursion_m=lambda v, n: height if (v, n) == at else 0.05))
    return peak((180, 0.8)), [
        (peak((180, 0.4)), [False, True]),  # not at the highest noise
        (peak((150, 0.8)), [False, True]),  # not at 180 deg
        (peak((180, 0.8), height=0.2), [True, False]),  # 4x the median
    ]


@case("7.1c")
def _():
    def still(pcsh=lambda v, n: 0.05 + 0.04 * n, d25=lambda v, n: 0.05 + 0.02 * n, d25_at_180=0.02):
        return table(cells("pcsh", "t1", (30, 90, 150, 180), (0.0, 0.8), max_camera_excursion_m=pcsh),
                     cells("2.5d", "t1", (30, 90, 150, 180), (0.0, 0.8), max_camera_excursion_m=lambda v, n: (
                         d25(v, n) + (d25_at_180 if v == 180 else 0.0))))
    return still(), [  # at most 0.082 m
        (still(pcsh=lambda v, n: 0.12 if (v, n) == (90, 0.8) else 0.05 + 0.04 * n), [False, True, True, True, True]),
        (still(pcsh=lambda v, n: 0.05 - 0.01 * n), [True, False, True, True, True]),  # a little less with noise
        (still(d25_at_180=0.06), [True, True, False, True, True]),  # 0.126 m at 180 deg
        (still(d25=lambda v, n: 0.05 - 0.01 * n), [True, True, True, False, True]),
        (still(d25_at_180=0.0), [True, True, True, True, False]),
    ]


@case("7.1d")
def _():
    def ibvs(fails):
        return table(cells("ibvs", "t1", (30, 90, 150, 160, 170, 180, 190), (0.0, 0.4),
                           final_error_px=lambda v, n: 500.0 if fails(v) else 0.5))
    return ibvs(lambda v: v >= 160), [
        (ibvs(lambda v: v >= 90), [False, True]),  # from 90 deg: too early
        (ibvs(lambda v: v >= 160 and v != 170), [True, False]),  # recovers at 170 deg
    ]


@case("7.1e")
def _():
    def kd(px):
        return table(cells("kd", "t1", (30, 90, 170, 180), (0.0, 0.4), final_error_px=lambda v, n: px.get(v, 9.0)))
    return kd({180: 12.0}), [(kd({180: 9.0}), [False, True]), (kd({180: 12.0, 90: 11.0}), [True, False])]


@case("7.1f")
def _():
    def errors(noise=None, rise=None):  # per method: error added per px of noise, and at 170-180 deg
        rows = []
        for m in ("ibvs", "2.5d", "kd", "pcsh"):
            slope, up = (noise or {}).get(m, 1.0), (rise or {}).get(m, 0.63)
            rows += cells(m, "t1", (30, 90, 170, 180), (0.0, 0.8),
                          final_error_px=lambda v, n, slope=slope, up=up: 0.5 + slope * n + (up if v >= 170 else 0))
        return table(rows)
    shrinks = [(errors(noise={m: -0.1}), [m != n for n in ("ibvs", "2.5d", "kd", "pcsh")] + [True, True])
               for m in ("ibvs", "2.5d", "kd", "pcsh")]
    return errors(), shrinks + [  # 1.7x the error at 30-90 deg towards 180 deg
        (errors(rise={"2.5d": 0.27}), [True, True, True, True, False, True]),  # 1.3x
        (errors(rise={"kd": 0.27}), [True, True, True, True, True, False]),
    ]


# --- 7.2 translation along the optical axis -------------------------------------------------------

@case("7.2a")
def _():
    def all_good(max_px=None, pcsh_diverged=0.032):
        rows = []
        for m in ("ibvs", "2.5d", "kd", "pcsh"):
            top, share = (max_px or {}).get(m, 4.5), pcsh_diverged if m == "pcsh" else 0.0

            def rates(v, n, share=share):
                s = share if (v, n) == (0.5, 0.8) else 0.0
                return {"success": 1.0 - s, "diverged_retreat": s}
            rows += cells(m, "t2", (-0.5, 0.5), (0.0, 0.8), rates=rates,
                          final_error_px=lambda v, n, top=top: top if (v, n) == (-0.5, 0.8) else 0.5)
        return table(rows)
    methods = ("ibvs", "2.5d", "kd", "pcsh")
    return all_good(), [(all_good(max_px={m: 5.5}), [m != k for k in methods]) for m in methods] + [  # 4.5 px at most
        (all_good(pcsh_diverged=0.048), [True, True, True, False]),  # 1.2 % failures (0.8 % in the table)
    ]


@case("7.2b")
def _():
    def toward_goal(retreated=1.5, odd=None):
        def its(m):
            if m == odd:  # rank corr. of iterations with the distance 0.5 on the retreated side
                return lambda v, n: {-1.0: 60, -0.5: 28, -0.2: 40}.get(v, 20 + 40 * v)
            return lambda v, n: 20 + 40 * abs(v) * (retreated if v < 0 else 1.0)
        return table(*(cells(m, "t2", (-1.0, -0.5, -0.2, 0.2, 0.5, 1.0), (0.0, 0.8), iterations=its(m))
                       for m in ("ibvs", "2.5d", "kd")))
    return toward_goal(), [(toward_goal(odd=m), [k != 2 * j for k in range(6)]) for j, m in enumerate(("ibvs", "2.5d",
                                                                                                   "kd"))] + [
        (toward_goal(retreated=1.6), [True, False, True, False, True, False]),  # 28 % asymmetry (23 % in the table)
    ]


@case("7.2c")
def _():
    def pcsh(noise_free_extra=0.3, noisy_extra=0.3):  # iterations from -d above those from +d
        return table(cells("pcsh", "t2", (-0.5, 0.5), (0.0, 0.8),
                           iterations=lambda v, n: 40 + (0 if v > 0 else (noisy_extra if n > 0 else noise_free_extra))))
    return pcsh(), [(pcsh(noise_free_extra=-0.3, noisy_extra=20), [True, False]),
                    (pcsh(noisy_extra=-1.0), [False, True])]


# --- 7.3 rotation about the camera's y axis -------------------------------------------------------

def unstable(method, task, values, onset, before_px=0.5, after_iterations=8, excursion_ratio=60.0, depth="true",
             before=None):
    """Cells of a method that converges below ``onset`` (``before_px`` error, or ``before(v)``) and blows up from it
    (800 px, ``after_iterations``, ``excursion_ratio`` times the translation), noise-free."""
    return cells(method, task, values, depth=depth,
                 final_error_px=lambda v, n: (before(v) if before else before_px) if v < onset else 800.0,
                 iterations=lambda v, n: 50 if v < onset else after_iterations,
                 max_camera_excursion_m=lambda v, n: 0.05 if v < onset else 0.05 * excursion_ratio)


@case("7.3a")
def _():
    def ibvs(onset=35, **kw):
        return table(unstable("ibvs", "t3", range(10, 85, 5), onset, **{"before_px": 1.8, "excursion_ratio": 3.5, **kw}))
    return ibvs(), [
        (ibvs(onset=25), [False, True, True, True]), (ibvs(onset=50), [False, True, True, True]),
        (ibvs(before_px=2.2), [True, False, True, True]),
        (ibvs(excursion_ratio=2.5), [True, True, False, True]),
        (ibvs(after_iterations=50), [True, True, True, False]),
    ]


@case("7.3b")
def _():
    def d25(px=None, noise_px=None, iterations_ratio=2.5):
        px = px or {10: 1.25, 40: 2.0, 80: 6.5}
        noise_px = noise_px or {10: 1.3, 40: 1.3, 80: -0.1}  # at the highest noise
        return table(cells("2.5d", "t3", (10, 40, 80), (0.0, 0.8),
                           final_error_px=lambda v, n: px[v] + (noise_px[v] if n else 0.0),
                           iterations=lambda v, n: 40 * (iterations_ratio if n else 1)))
    return d25(), [  # 6.6 px at most, noise adds 0.83 px
        (d25(px={10: 1.25, 40: 2.0, 80: 7.5}), [False, True, True, True, True]),
        (d25(px={10: 1.25, 40: 5.4, 80: 6.5}), [True, False, True, True, True]),
        (d25(noise_px={10: 1.7, 40: 1.7, 80: -0.1}), [True, True, False, True, True]),  # 1.1 px
        (d25(noise_px={10: 1.3, 40: 1.3, 80: 0.1}), [True, True, True, False, True]),
        (d25(iterations_ratio=1.5), [True, True, True, True, False]),
    ]


@case("7.3c")
def _():
    def kd(below=lambda v, n: 1.2 + 0.9 * n, jump_px=1200.0, iterations=lambda v, n: 80 if n else 40):
        return table(cells("kd", "t3", (10, 40, 65, 75, 80), (0.0, 0.8),
                           final_error_px=lambda v, n: below(v, n) if v <= 65 else jump_px, iterations=iterations))
    return kd(), [  # 1.92 px at most up to 65 deg, noise changes it by 0.72 px
        (kd(below=lambda v, n: 1.38 + 0.9 * n), [False, True, True, True]),
        (kd(jump_px=900.0), [True, False, True, True]),
        (kd(below=lambda v, n: 0.5 + 1.5 * n), [True, True, False, True]),  # 1.2 px
        (kd(iterations=40), [True, True, True, False]),
    ]


@case("7.3d")
def _():
    def pcsh(px=7.3, others_px=1.0, diverged=0.054, iterations=lambda v, n: 40 + v + 50 * n):
        def rates(v, n):
            s = diverged if (v, n) == (40, 0.8) else 0.0
            return {"success": 1.0 - s, "diverged_fov": s}
        return table(cells("pcsh", "t3", (10, 40, 70), (0.0, 0.8), rates=rates, final_error_px=px, iterations=iterations),
                     cells("2.5d", "t3", (10, 40, 70), (0.0, 0.8), final_error_px=others_px),
                     cells("kd", "t3", (10, 40, 70), (0.0, 0.8), final_error_px=others_px))
    return pcsh(), [  # 0.9 % divergences, 7.3 px
        (pcsh(diverged=0.072), [False, True, True, True, True]),  # 1.2 %
        (pcsh(px=4.5), [True, False, True, True, True]), (pcsh(px=13.0), [True, False, True, True, True]),
        (pcsh(others_px=7.5), [True, True, False, True, True]),
        (pcsh(iterations=lambda v, n: {10: 40, 40: 70, 70: 55}[v] + 50 * n), [True, True, True, False, True]),
        (pcsh(iterations=lambda v, n: 40 + v), [True, True, True, True, False]),
    ]


# --- 7.4 target rotated about the world y axis ----------------------------------------------------

@case("7.4a")
def _():
    def sub_pixel(ibvs=lambda v, n: 0.55 + 0.5 * n - 0.4 * (v - 10) / 70,
                  d25=lambda v, n: 0.1 + 0.2 * n + 0.4 * (v - 10) / 70):
        return table(cells("ibvs", "t4", (10, 40, 80), (0.0, 0.8), final_error_px=ibvs),
                     cells("2.5d", "t4", (10, 40, 80), (0.0, 0.8), final_error_px=d25))
    return sub_pixel(), [  # 0.95 px at most, error ranges of 0.4 px over the angles
        (sub_pixel(ibvs=lambda v, n: 0.65 + 0.5 * n - 0.4 * (v - 10) / 70), [False, True, True, True, True, True]),
        (sub_pixel(ibvs=lambda v, n: 0.55 - 0.1 * n - 0.4 * (v - 10) / 70), [True, False, True, True, True, True]),
        (sub_pixel(ibvs=lambda v, n: 0.55 + 0.5 * n - 0.6 * (v - 10) / 70), [True, True, False, True, True, True]),
        (sub_pixel(d25=lambda v, n: 0.5 + 0.2 * n + 0.4 * (v - 10) / 70), [True, True, True, False, True, True]),
        (sub_pixel(d25=lambda v, n: 0.1 - 0.05 * n + 0.4 * (v - 10) / 70), [True, True, True, True, False, True]),
        (sub_pixel(d25=lambda v, n: 0.1 + 0.2 * n + 0.6 * (v - 10) / 70), [True, True, True, True, True, False]),
    ]


@case("7.4b")
def _():
    def iterations(d25_slope=0.3, d25_noise=20, ibvs=None):
        ibvs = ibvs or {10: 30, 20: 40, 40: 50, 80: 88}  # x2.2 from 20 deg, x1.76 from 40 deg
        return table(cells("2.5d", "t4", (10, 20, 40, 80), (0.0, 0.8),
                           iterations=lambda v, n: (20 + d25_noise * n) * (1 + d25_slope * (v - 20) / 60)),
                     cells("ibvs", "t4", (10, 20, 40, 80), (0.0, 0.8), iterations=lambda v, n: ibvs[v]))
    return iterations(), [  # 2.5D's range 26 % of its mean
        (iterations(d25_noise=0), [False, True, True]),
        (iterations(d25_slope=0.4), [True, False, True]),  # 34 %
        (iterations(ibvs={10: 30, 20: 55, 40: 60, 80: 88}), [True, True, False]),  # x1.6
    ]


@case("7.4c")
def _():
    def kd(onset=40, **kw):
        return table(unstable("kd", "t4", (10, 20, 30, 40, 50, 60, 70), onset, **{"before_px": 1.8, **kw}))
    return kd(), [
        (kd(onset=30), [False, True, True]), (kd(onset=60), [False, True, True]),
        (kd(before_px=2.2), [True, False, True]),
        (kd(after_iterations=50), [True, True, False]),
    ]


@case("7.4d")
def _():
    def pcsh(px=None, iterations=lambda v, n: 40 + v + 50 * n):
        px = px or {10: 0.5, 30: 1.4, 40: 1.6, 50: 1.8, 75: 2.2}
        return table(cells("pcsh", "t4", (10, 30, 40, 50, 75), (0.0, 0.8), final_error_px=lambda v, n: px[v],
                           iterations=iterations))
    return pcsh(), [
        (pcsh(px={10: 0.5, 30: 1.55, 40: 1.6, 50: 1.8, 75: 2.2}), [False, True, True, True, True]),
        (pcsh(px={10: 1.45, 30: 1.0, 40: 2.3, 50: 1.42, 75: 2.2}), [True, False, True, True, True]),  # rank corr. 0.3
        (pcsh(px={10: 0.5, 30: 1.4, 40: 1.5, 50: 1.6, 75: 1.8}), [True, True, False, True, True]),
        (pcsh(px={10: 0.5, 30: 1.4, 40: 1.6, 50: 1.8, 75: 6.5}), [True, True, False, True, True]),
        (pcsh(iterations=lambda v, n: 40 + v), [True, True, True, False, True]),
        (pcsh(iterations=lambda v, n: {10: 60, 30: 40, 40: 45, 50: 55, 75: 52}[v] + 50 * n),
         [True, True, True, True, False]),
    ]


# --- 7.5 - 7.8 depth modes, noise-free -----------------------------------------------------------

@case("7.5a")
def _():
    values = (30, 90, 150, 170, 180)
    agree = {"true": ({30: 10, 90: 100}, {}), "goal": ({30: 12, 90: 109}, {150: 1.4}),  # within 2, 10 % and 1 px
             "initial": ({30: 10, 90: 100, 180: 80}, {})}  # (iterations, error) off the defaults; PC&SH agrees at 80 % of the values

    def modes(method="pcsh", **change):  # ``method`` at 80 % agreement, the others at 100 %
        rows = []
        for m in ("2.5d", "kd", "pcsh"):
            for d in DEPTHS:
                its, px = agree[d] if m == method else agree["true"]
                if m == method:
                    its, px = {**its, **change.get(f"{d}_iterations", {})}, {**px, **change.get(f"{d}_px", {})}
                rows += cells(m, "t1", values, depth=d, iterations=lambda v, n, its=its: its.get(v, 40),
                              final_error_px=lambda v, n, px=px: px.get(v, 0.5))
        return table(rows)
    return modes(), [
        (modes("2.5d", goal_iterations={90: 113}), [False, True, True]),
        (modes("kd", goal_iterations={90: 113}), [True, False, True]),
        (modes(goal_iterations={30: 12.5}), [True, True, False]),  # 2.5 iterations apart
        (modes(goal_iterations={90: 113}), [True, True, False]),  # 13 % apart
        (modes(goal_px={150: 1.6}), [True, True, False]),  # 1.1 px apart
        (modes(initial_iterations={170: 80}), [True, True, False]),  # agree at 60 %
    ]


@case("7.5b")
def _():
    def retreat(same=()):
        def depth(d):
            return cells("ibvs", "t1", (30, 90, 120, 150, 170, 180), depth=d, max_camera_excursion_m=lambda v, n: (
                0.1 + v / 20) * (0.5 if d != "true" and 120 <= v <= 170 and (d, v) not in same else 1.0) * (
                1.2 if d != "true" and v == 180 else 1.0))  # more than true depth outside 120-170 deg
        return table(*(depth(d) for d in DEPTHS))
    return retreat(), [(retreat(same={("initial", 150)}), [True, False]), (retreat(same={("goal", 120)}), [False, True])]


@case("7.5c")
def _():
    def constant_depth(goal_iterations=60, success=None):
        success = {("goal", 180): 0.9, ("initial", 180): 0.9, ("true", 180): 0.0, **(success or {})}

        def rates(d):
            return lambda v, n: {"success": success.get((d, v), 1.0), "diverged_retreat": 1 - success.get((d, v), 1.0)}
        return table(*(cells("ibvs", "t1", (30, 90, 180), depth=d, rates=rates(d),
                             iterations={"true": 40, "goal": goal_iterations, "initial": 60}[d]) for d in DEPTHS))
    return constant_depth(), [
        (constant_depth(success={("goal", 90): 0.9}), [False, True, True]),
        (constant_depth(success={("initial", 180): 1.0}), [True, False, True]),
        (constant_depth(goal_iterations=30), [True, True, False]),
    ]


@case("7.6a")
def _():
    def pcsh(initial_px, initial_iterations=40):
        return table(*(cells("pcsh", "t2", (-0.5, 0.5), depth=d,
                             final_error_px=initial_px if d == "initial" else 0.5,
                             iterations=initial_iterations if d == "initial" else 40) for d in DEPTHS))
    return pcsh(0.5 + 1.4e-6), [  # 0.93e-6 apart relative to 1 + the true-depth value
        (pcsh(0.5 + 1.65e-6), [False]),  # 1.1e-6
        (pcsh(0.5, initial_iterations=41), [False]),
    ]


@case("7.6b")
def _():
    def initial_depth(method=None, px=0.95, iterations=(40, 50)):  # ``method``'s initial depth: error, iterations
        rows = []
        for m in ("ibvs", "2.5d", "kd"):
            its, e = (iterations, px) if m == method else ((40, 50), 0.95)  # 0.45 px above true depth's
            rows += cells(m, "t2", (-0.5, 0.5), depth="true", iterations=40)
            rows += cells(m, "t2", (-0.5, 0.5), depth="initial", iterations=lambda v, n, its=its: its[v > 0],
                          final_error_px=e)
        return table(rows)
    variants = []
    for j, m in enumerate(("ibvs", "2.5d", "kd")):
        variants += [(initial_depth(m, iterations=(39, 50)), [k != 2 * j for k in range(6)]),
                     (initial_depth(m, px=1.05), [k != 2 * j + 1 for k in range(6)])]  # 0.55 px
    return initial_depth(), variants


@case("7.7a")
def _():
    def ibvs(goal_onset=45, initial_onset=55, goal_px=240.0, initial_px=240.0):
        onsets = {"true": 40, "goal": goal_onset, "initial": initial_onset}
        beyond = {"true": 20.0, "goal": goal_px, "initial": initial_px}
        return table(*(cells("ibvs", "t3", (*range(10, 75, 5), 43), depth=d,
                             final_error_px=lambda v, n, d=d: 0.5 if v < onsets[d] else beyond[d]) for d in DEPTHS))
    return ibvs(), [  # 5 and 15 deg later, 12x the error
        (ibvs(goal_onset=40), [False, True, True, True]),
        (ibvs(goal_onset=43), [False, True, True, True]),  # 3 deg later
        (ibvs(goal_px=160.0), [True, False, True, True]),  # 8x
        (ibvs(initial_onset=60), [True, True, False, True]),  # 20 deg later
        (ibvs(initial_px=160.0), [True, True, True, False]),
    ]


@case("7.7b")
def _():
    def d25(goal_px=1.7, initial_px=1.7, goal_from=40):  # 1.2 px above true depth's at 3 of the 4 angles
        error = {"true": lambda v, n: 0.5, "goal": lambda v, n: goal_px if v >= goal_from else 0.5,
                 "initial": lambda v, n: initial_px if v != 10 else 0.5}
        return table(*(cells("2.5d", "t3", (10, 40, 70, 80), depth=d, final_error_px=error[d]) for d in DEPTHS))
    return d25(), [(d25(initial_px=1.3), [True, False]), (d25(goal_px=0.5), [False, True]),
                   (d25(goal_from=70), [False, True])]  # at half the angles


@case("7.7c")
def _():
    def kd(onset=65, below_px=0.9, goal_onset=None, below_from=10):  # below_px from below_from, 1.2 px before
        def depth(d):
            o = goal_onset if d == "goal" and goal_onset else onset
            return cells("kd", "t3", range(10, 85, 5), depth=d, final_error_px=lambda v, n: (
                5000.0 if v >= o else (below_px if v >= below_from else 1.2)))
        return table(*(depth(d) for d in DEPTHS))
    return kd(), [  # below 1 px at 73 % of the angles
        (kd(goal_onset=40), [False, True, True]),
        (kd(below_px=1.2), [True, False, True]), (kd(below_from=40), [True, False, True]),  # at 33 %
        (kd(onset=55), [True, True, False]), (kd(onset=80), [True, True, False]),
    ]


@case("7.7d")
def _():
    def pcsh(true_px=(5.0, 5.8, 5.5, 5.2, 6.0), goal_ratio=3.3, initial_ratio=3.3):  # rank corr. 0.6, median 5.5
        values = (20, 40, 60, 70, 80)
        beyond = {"goal": 2.0 * goal_ratio, "initial": 2.0 * initial_ratio}
        true = cells("pcsh", "t3", values, final_error_px=lambda v, n: dict(zip(values, true_px))[v])
        constant = [cells("pcsh", "t3", values, depth=d, final_error_px=lambda v, n, d=d: 2.0 if v <= 65 else beyond[d])
                    for d in ("goal", "initial")]
        return table(true, *constant)
    return pcsh(), [
        (pcsh(true_px=(5.0, 6.0, 5.5, 5.2, 5.8)), [False, True, True]),  # rank corr. 0.3
        (pcsh(true_px=(4.0, 4.8, 4.5, 4.2, 5.0)), [False, True, True]),  # median 4.5 px
        (pcsh(true_px=(15.5, 16.3, 16.0, 15.7, 16.5)), [False, True, True]),  # median 16 px
        (pcsh(goal_ratio=2.5), [True, False, True]),
        (pcsh(initial_ratio=2.5), [True, True, False]),
    ]


@case("7.8a")
def _():
    def ibvs(goal_extra_px):
        return table(*(cells("ibvs", "t4", (10, 40, 80), depth=d, final_error_px=0.5 + (goal_extra_px if d == "goal"
                                                                                          else 0.0)) for d in DEPTHS))
    return ibvs(0.0), [(ibvs(2.0), [False])]


@case("7.8b")
def _():
    def breaks(true_px=0.95, d25_breaks=True, pcsh_breaks=True):
        fails_at_80 = lambda v, n: 50.0 if v == 80 else 0.5  # noqa: E731
        error = {("2.5d", "true"): true_px, ("2.5d", "goal"): fails_at_80 if d25_breaks else 0.5,
                 ("2.5d", "initial"): 0.5, ("pcsh", "true"): 0.5, ("pcsh", "goal"): 0.5,
                 ("pcsh", "initial"): fails_at_80 if pcsh_breaks else 0.5}
        return table(*(cells(m, "t4", (10, 40, 80), depth=d, final_error_px=e) for (m, d), e in error.items()))
    return breaks(), [
        (breaks(true_px=1.05), [False, True, True]),
        (breaks(d25_breaks=False), [True, False, True]),
        (breaks(pcsh_breaks=False), [True, True, False]),
    ]


@case("7.8c")
def _():
    def kd(true=35, goal=40, initial=45):
        onsets = {"true": true, "goal": goal, "initial": initial}
        return table(*(cells("kd", "t4", (*range(10, 70, 5), 38), depth=d,
                             final_error_px=lambda v, n, d=d: 0.5 if v < onsets[d] else 500.0) for d in DEPTHS))
    return kd(), [  # 5 and 10 deg later
        (kd(true=25, goal=30, initial=35), [False, True, True]), (kd(true=50, goal=55, initial=60), [False, True, True]),
        (kd(goal=35), [True, False, True]), (kd(goal=38), [True, False, True]),  # 0 and 3 deg later
        (kd(initial=50), [True, True, False]),  # 15 deg later
    ]


# --- the tests -----------------------------------------------------------------------------------

@functools.cache
def built(claim_id):
    """``CASES[claim_id]()``, built once for all of the claim's tests, each of which reads one of its tables
    (neither the tests nor the verdict code change a table in place)."""
    return CASES[claim_id]()


VARIANTS = [(cid, k) for cid in sorted(CASES) for k in range(len(built(cid)[1]))]


def test_every_claim_of_section_7_has_a_known_answer_case():
    assert len(CLAIMS) == 29
    assert sorted(CASES) == sorted(c.id for c in CLAIMS)
    for cid in CASES:  # every check of a claim is broken by one of its variants
        _, variants = built(cid)
        assert all(not all(column) for column in zip(*(holds for _, holds in variants))), cid


@pytest.mark.parametrize("claim_id", sorted(CASES))
def test_claim_reproduces_on_its_known_answer_table(claim_id):
    good, _ = built(claim_id)
    f = judge(claim_id, good)
    assert [c.holds for c in f.checks] == [True] * len(f.checks), f.measured
    assert f.verdict == "reproduced" and not f.incomplete


@pytest.mark.parametrize("claim_id,variant", VARIANTS)
def test_claim_does_not_reproduce_when_a_threshold_is_crossed(claim_id, variant):
    table_, holds = built(claim_id)[1][variant]
    f = judge(claim_id, table_)
    assert [c.holds for c in f.checks] == holds, f.measured
    assert f.verdict == ("partly" if any(holds) else "not reproduced")


def test_onset_found_is_named_in_the_measured_text():
    f = judge("7.3a", table(unstable("ibvs", "t3", range(10, 85, 5), 70)))
    assert f.verdict == "partly"  # collapses like the paper says, but at 70 deg, not about 35
    assert f.checks[0].holds is False and "onset 70 deg" in f.checks[0].measured


def test_a_claim_on_cells_the_grid_did_not_run_is_not_run():
    # Only IBVS results: KD's and PC&SH's claims cannot be judged.
    found = {f.claim.id: f for f in evaluate(table(unstable("ibvs", "t3", range(10, 85, 5), 35)))}
    assert found["7.3c"].verdict == "not run"  # KD on t3
    assert found["7.3d"].verdict == "not run"  # PC&SH on t3
    assert all("not run" in c.measured for c in found["7.3c"].checks)


def test_a_check_needing_a_value_the_grid_lacks_is_not_run_and_the_others_still_count():
    good, _ = CASES["7.1e"]()
    f = judge("7.1e", good[good["value"] != 180])
    assert [c.holds for c in f.checks] == [None, True]
    assert f.verdict == "reproduced" and f.incomplete and "no cell at task value 180" in f.checks[0].measured


def test_every_claim_on_an_empty_grid_is_not_run():
    findings = evaluate(CASES["7.1a"]()[0].iloc[0:0])
    assert len(findings) == 29 and {f.verdict for f in findings} == {"not run"}


def test_the_claims_read_every_noise_level_with_true_depth_and_the_other_depth_modes_noise_free():
    # What the ablations run (vs_orchestrator.sweep.run_ablations) rests on this: no other cell reaches a claim.
    full = table(*(cells("kd", "t4", (20, 40), (0.0, 0.4, 0.8), depth) for depth in DEPTHS))
    d = claims.Data(full)
    assert sorted(set(zip(d.cells["depth_mode"], d.cells["noise_px"]))) == \
        [("goal", 0.0), ("initial", 0.0), ("true", 0.0), ("true", 0.4), ("true", 0.8)]
    assert [claims.reads(m, n) for m, n in [("true", 0.8), ("goal", 0.0), ("goal", 0.2), ("estimated", 0.4)]] == \
        [True, True, False, False]
    assert list(d.surface("kd", "t4", "iterations").columns) == [0.0, 0.4, 0.8]
    assert list(d.curve("kd", "t4", "iterations", "initial").index) == [20.0, 40.0]
    with pytest.raises(ValueError, match="noise-free cells of depth mode 'goal'"):
        d.noise_mean("kd", "t4", "iterations", "goal")
    with pytest.raises(ValueError, match="do not read depth mode 'goal' at 0.4 px"):
        d.curve("kd", "t4", "iterations", "goal", noise=0.4)


def test_no_finding_depends_on_a_cell_the_claims_do_not_read():
    # Every known-answer table with the noisy cells of goal and initial depth added, each failing: same checks.
    for claim_id in sorted(CASES):
        good, _ = CASES[claim_id]()
        keys = good[["method", "task", "value"]].drop_duplicates().itertuples(index=False)
        wild = table(*(cells(m, t, [v], (0.2, 0.8), depth, rates=lambda v, n: {"diverged_fov": 1.0},
                             iterations=300.0, final_error_px=1e4, max_camera_excursion_m=10.0)
                       for m, t, v in keys for depth in ("goal", "initial")))
        both = pd.concat([good, wild], ignore_index=True)
        assert judge(claim_id, both).checks == judge(claim_id, good).checks, claim_id


@pytest.mark.parametrize("claim_id,column", [("7.1a", "max_camera_excursion_m_mean"), ("7.5c", "rate_success"),
                                             ("7.2a", "rate_diverged_fov")])
def test_a_metric_missing_from_the_cell_table_is_an_error_naming_it_and_the_claim(claim_id, column):
    good, _ = CASES[claim_id]()
    with pytest.raises(claims.MissingMetric, match=rf"claim {claim_id}: .*'{column}'"):
        judge(claim_id, good.drop(columns=column))


def test_a_table_without_the_cell_keys_is_refused():
    with pytest.raises(ValueError, match="depth_mode"):
        evaluate(CASES["7.1a"]()[0].drop(columns="depth_mode"))


def test_crafted_tables_have_the_columns_of_a_real_cell_table():
    real = tables.cell_table(pd.DataFrame([{"method": "ibvs", "task": "t1", "value": 30.0, "noise_px": 0.0,
                                            "depth_mode": "true", "trial": 0, "seed": 0,
                                            **gain_columns(np.full(6, 0.1)), **DEFAULTS, "halt_reason": "success",
                                            FLIPS_COLUMN: math.nan, **{m: math.nan for m in ARM_METRICS}}]))
    assert sorted(CASES["7.1a"]()[0].columns) == sorted(real.columns)


@pytest.mark.parametrize("holds,verdict", [
    ((True, True), "reproduced"), ((True, False), "partly"), ((False, False), "not reproduced"),
    ((None, None), "not run"), ((True, None), "reproduced"), ((False, None), "not reproduced"),
])
def test_verdict_from_checks(holds, verdict):
    f = Finding(CLAIMS[0], tuple(Check("c", "m", h) for h in holds))
    assert f.verdict == verdict
    assert f.incomplete == (None in holds)


def test_failing_cells_are_those_of_the_partly_and_not_reproduced_claims_in_grid_order():
    def finding(claim_id, *holds):
        return Finding(by_id(claim_id), tuple(Check("c", "m", h) for h in holds))
    found = [finding("7.1a", True), finding("7.3a", True, False), finding("7.6a", False), finding("7.3c", None)]
    assert claims.failing(found) == found[1:3]
    assert claims.failing_cells(found, ("pcsh", "kd", "ibvs"), ("t1", "t2", "t3")) == [("pcsh", "t2"), ("ibvs", "t3")]


def test_the_claims_cover_section_7_with_known_modelling_choices():
    ids = [c.id for c in CLAIMS]
    assert len(ids) == len(set(ids))
    assert {c.section for c in CLAIMS} == {f"7.{k}" for k in range(1, 9)}
    for c in CLAIMS:
        assert c.depends_on and set(c.depends_on) <= set(claims.CHOICES), c.id
        assert c.task in ("t1", "t2", "t3", "t4") and c.methods

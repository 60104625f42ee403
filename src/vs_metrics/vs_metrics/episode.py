"""The halt criteria and metrics of one episode, fed one measurement at a time (no ROS here).

A thin wrapper of vs_core.halt (``Tracker``, ``observe``, ``LAW_FAILURE_HALT``) on a batch of one,
called exactly as vs_core.engine.run calls it, so the metrics node, a bag replay and the batch
engine apply the same criteria with the same code. Arrays: features (N, 2) [px] in core
coordinates, depths (N,) [m], camera pose T_wc (4, 4) in the goal frame.
"""

from __future__ import annotations

import numpy as np

from vs_core.control import LawStatus
from vs_core.engine import METRICS
from vs_core.halt import LAW_FAILURE_HALT, Halt, HaltCriteria, Tracker, observe

LAW_FAILURE_CODE = 30
"""vs_interfaces/ControllerStatus.LAW_FAILURE."""


def law_failure_halt(code: int, law_status: int) -> Halt:
    """The halt of a controller status: RUNNING unless the law failed. A LAW_FAILURE without a law
    status (the law gave a non-finite twist) counts as a singular Jacobian."""
    if code != LAW_FAILURE_CODE:
        return Halt.RUNNING
    try:
        status = LawStatus(law_status)
    except ValueError:
        status = LawStatus.OK
    return LAW_FAILURE_HALT.get(status, Halt.SINGULAR_JACOBIAN)


def episode_criteria(info) -> HaltCriteria:
    """The HaltCriteria an EpisodeInfo carries (ValueError when they are invalid)."""
    return HaltCriteria(success_px=float(info.success_px), steady_iterations=int(info.steady_iterations),
                        steady_px=float(info.steady_px), max_iterations=int(info.max_iterations),
                        retreat_m=float(info.retreat_m), fov_px=float(info.fov_px))


class EpisodeMetrics:
    """Halt state and metrics of one episode; ``observe`` measurement k = 0, 1, ... in order."""

    def __init__(self, criteria: HaltCriteria, f_star: np.ndarray):
        self.criteria = criteria
        self.f_star = np.asarray(f_star, dtype=float)[None]
        self.tracker: Tracker | None = None
        self.halt = Halt.RUNNING

    @property
    def iteration(self) -> int:
        """Index of the last measurement observed (-1 before the first)."""
        return -1 if self.tracker is None else int(self.tracker.iteration[0])

    @property
    def error_px(self) -> float:
        return float("nan") if self.tracker is None else float(self.tracker.final_error_px[0])

    def observe(self, f_measured: np.ndarray, f_true: np.ndarray, z_true: np.ndarray, T_wc: np.ndarray) -> Halt:
        """Apply the halt criteria to the next measurement; return its halt (RUNNING to go on)."""
        f_true = np.asarray(f_true, dtype=float)[None]
        if self.tracker is None:
            self.tracker = Tracker.start(self.criteria, f_true)
        self.tracker = observe(self.tracker, self.criteria, np.asarray(f_measured, dtype=float)[None], f_true,
                               self.f_star, np.asarray(z_true, dtype=float)[None], np.asarray(T_wc, dtype=float)[None])
        self.halt = Halt(int(self.tracker.halt[0]))
        return self.halt

    def control(self, code: int, law_status: int) -> Halt:
        """Take the controller's status for the last measurement: a law failure halts there."""
        halt = law_failure_halt(code, law_status)
        if halt != Halt.RUNNING:
            self.halt = halt
        return halt

    def end(self, halt: Halt) -> None:
        """End the episode for a reason outside the criteria (node_died)."""
        self.halt = halt

    def row(self) -> dict:
        """iterations, the five metrics and halt_reason (NaN metrics when nothing was observed)."""
        if self.tracker is None:
            out = {name: float("nan") for name in METRICS}
            out["iterations"] = 0
        else:
            out = {"iterations": self.iteration}
            out.update({name: getattr(self.tracker, name)[0].item() for name in METRICS[1:]})
        out["halt_reason"] = self.halt.label
        return out

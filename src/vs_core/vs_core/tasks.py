"""The four canonical tasks (paper section 3, docs/spec.md "Tasks") as start configurations.

Every task is expressed as a start pose of the camera relative to the fixed target of
``scene.Scene``; the goal is always ``T_wc = I``. Task t4 moves the target in the paper; here
the equivalent camera pose is used (the inverse motion about the square's centre), so every
metric measures the camera relative to the pose where the image error is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_core.geometry import axis_rotation, make_pose
from vs_core.scene import Scene


@dataclass(frozen=True)
class Task:
    """One canonical task: its value's unit, allowed range and default grid step."""

    name: str
    description: str
    unit: str
    low: float
    high: float
    step: float

    def default_values(self) -> np.ndarray:
        """Default grid (docs/spec.md), without the trivial value 0 of t2."""
        n = int(round((self.high - self.low) / self.step)) + 1
        values = np.round(np.linspace(self.low, self.high, n), 10)
        return values[values != 0.0]

    def check(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        bad = ~np.isfinite(values) | (values < self.low - 1e-9) | (values > self.high + 1e-9)
        if np.any(bad):
            raise ValueError(
                f"task {self.name} value {float(values[bad].ravel()[0]):g} is outside its range "
                f"[{self.low:g}, {self.high:g}] {self.unit}"
            )
        return values


TASKS: dict[str, Task] = {
    "t1": Task("t1", "rotation about the optical axis", "deg", 30.0, 210.0, 10.0),
    "t2": Task("t2", "translation along the optical axis (+ = toward the target)", "m", -1.0, 1.0, 0.1),
    "t3": Task("t3", "rotation about the camera's y axis", "deg", 10.0, 80.0, 5.0),
    "t4": Task("t4", "target rotated about the world y axis through its centre", "deg", 10.0, 80.0, 5.0),
}


def get_task(name: str) -> Task:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; allowed: {', '.join(TASKS)}") from None


def start_pose(task: str, value: np.ndarray, scene: Scene = Scene()) -> np.ndarray:
    """Start camera poses T_wc (..., 4, 4) for task values (...) in the task's unit."""
    spec = get_task(task)
    value = spec.check(value)
    zero = np.zeros(value.shape + (3,))
    if task == "t1":
        return make_pose(axis_rotation("z", np.radians(value)), zero)
    if task == "t2":
        t = zero.copy()
        t[..., 2] = value
        return make_pose(np.broadcast_to(np.eye(3), value.shape + (3, 3)), t)
    if task == "t3":
        return make_pose(axis_rotation("y", np.radians(value)), zero)
    # t4: target rotated by +value about the y axis through c == camera rotated by -value about it.
    R = axis_rotation("y", -np.radians(value))
    c = np.array([0.0, 0.0, scene.goal_depth_m])
    return make_pose(R, c - np.einsum("...ij,j->...i", R, c))

"""Input checks and output limits of a controller node: pure numpy, no ROS."""

from __future__ import annotations

import math

import numpy as np


def check_points(x: np.ndarray, y: np.ndarray, depth: np.ndarray, n_points: int, need_depth: bool) -> str | None:
    """Why a feature message cannot be used, or None when it can.

    x, y (N,) [px] image coordinates, depth (0,) or (N,) [m]; ``n_points`` the goal's point count;
    ``need_depth`` whether the depth mode reads the depth of this message.
    """
    if x.shape != y.shape:
        return f"u has {x.size} values but v has {y.size}"
    if x.size != n_points:
        return f"{x.size} points, the goal has {n_points}"
    if depth.size not in (0, x.size):
        return f"depth has {depth.size} values for {x.size} points"
    if need_depth and depth.size == 0:
        return "no depth, but the depth mode needs it"
    values = x.ravel().tolist() + y.ravel().tolist()
    depths = depth.ravel().tolist()
    if not (all(map(math.isfinite, values)) and all(map(math.isfinite, depths))):
        return "NaN or inf in the points"
    behind = [i for i, d in enumerate(depths) if d <= 0.0]
    if behind:
        return f"point(s) {behind} at or behind the camera (depth <= 0)"
    return None


def saturate(twist: np.ndarray, max_linear: float, max_angular: float) -> tuple[np.ndarray, float]:
    """Scale a twist (6,) [m/s, rad/s] down as a whole so that |v| <= max_linear and |w| <= max_angular.

    Returns (twist, scale) with scale in (0, 1]; the direction of the 6-vector is kept (the twist is
    scaled, never clipped per axis). Limits may be inf.
    """
    twist = np.asarray(twist, dtype=float)
    scale = 1.0
    for part, limit in ((twist[:3], max_linear), (twist[3:], max_angular)):
        if limit == math.inf:  # no norm exceeds it (NaN's comparison is False too)
            continue
        norm = float(np.linalg.norm(part))
        if norm > limit:
            scale = min(scale, limit / norm)
    return (twist * scale if scale < 1.0 else twist), scale

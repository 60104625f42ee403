"""Pinhole camera in pixels and the point-feature interaction matrix.

Pixel coordinates (u, v) are relative to the principal point, u right, v down, in the
camera optical frame (x right, y down, z forward). The image plane is unbounded unless a finite
``Sensor`` bounds it and puts the measured features on its pixel grid (docs/spec.md "Sensor"). A real
camera's image coordinates (x, y) (OpenCV's and sensor_msgs/CameraInfo's, with K = [fx 0 cx;
0 fy cy; 0 0 1]) are core pixels of focal length fx through ``image_to_core``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_core import backends

FOCAL_PX = 780.0
"""Paper section 6: focal length 7.8 mm over 10 um pixels."""

FOCAL_PX_RANGE = (10.0, 1.0e6)
"""Focal lengths [px] a camera has (docs/spec.md "Bounds of the inputs"): 10 px would be a 1 mm lens over
100 um pixels, coarser than any imaging sensor; 1e6 px a 1 m lens over 1 um pixels."""

MAX_IMAGE_PX = 65536
"""Largest image side [px] (the largest sensors are about 20,000 px wide), and the largest distance [px] of a
principal point from the image origin (docs/spec.md "Bounds of the inputs")."""


def check_intrinsics(fx: float, fy: float, cx: float = 0.0, cy: float = 0.0, width: int = 0, height: int = 0) -> None:
    """ValueError naming the first intrinsic that no camera has: fx, fy [px] in ``FOCAL_PX_RANGE``; cx, cy
    [px] within ``MAX_IMAGE_PX`` of the image origin; width, height [px] integers in [0, ``MAX_IMAGE_PX``]
    (0: no image edge, as the simulator's camera). Non-finite values are refused by name too."""
    low, high = FOCAL_PX_RANGE
    for name, value in (("fx", fx), ("fy", fy)):
        if not low <= value <= high:  # also False for NaN
            raise ValueError(f"camera intrinsics: {name} = {value!r} px is outside [{low:g}, {high:g}] px")
    for name, value in (("cx", cx), ("cy", cy)):
        if not abs(value) <= MAX_IMAGE_PX:
            raise ValueError(f"camera intrinsics: {name} = {value!r} px is outside "
                             f"[{-MAX_IMAGE_PX}, {MAX_IMAGE_PX}] px")
    for name, value in (("width", width), ("height", height)):
        if not (0 <= value <= MAX_IMAGE_PX and int(value) == value):
            raise ValueError(f"camera intrinsics: {name} = {value!r} px is not an integer in [0, {MAX_IMAGE_PX}]")


@dataclass(frozen=True)
class Sensor:
    """A finite sensor of ``width_px`` x ``height_px`` square pixels of the camera's pitch, its principal
    point at its centre (docs/spec.md "Sensor").

    In image coordinates pixel centres are at integers (OpenCV's and CameraInfo's convention), pixel
    (col, row) covers x in [col - 0.5, col + 0.5), and the principal point is at ((W - 1) / 2, (H - 1) / 2),
    (511.5, 511.5) for 1024 x 1024 px. In core coordinates (u = x - (W - 1) / 2) the sensor covers
    u in [-W / 2, W / 2) and v in [-H / 2, H / 2). ValueError unless both sides are integers in
    [1, ``MAX_IMAGE_PX``] px."""

    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_IMAGE_PX:
                raise ValueError(f"Sensor.{name} = {value!r} px is not an integer in [1, {MAX_IMAGE_PX}] px")
            object.__setattr__(self, name, int(value))

    @property
    def half_size_px(self) -> np.ndarray:
        """(W / 2, H / 2) (2,) [px]: the sensor's extent on either side of the principal point."""
        return np.array([self.width_px, self.height_px], dtype=float) / 2.0

    def contains(self, f: np.ndarray) -> np.ndarray:
        """Whether each point f (..., N, 2) [px, core] lies on the sensor's area, (..., N) bool (False for NaN)."""
        half = self.half_size_px
        f = np.asarray(f, dtype=float)
        inside = (f >= -half) & (f < half)
        return inside[..., 0] & inside[..., 1]

    def quantise(self, f: np.ndarray) -> np.ndarray:
        """Points f (..., N, 2) [px, core] -> the centres (..., N, 2) [px, core] of the pixels they fall in:
        ``floor(f + half)`` is the column (row) index, clipped to the sensor (a detector reports a pixel of
        it), and its centre is at ``index - (size - 1) / 2``. NaN stays NaN."""
        half = self.half_size_px
        index = np.clip(np.floor(np.asarray(f, dtype=float) + half), 0.0, 2.0 * half - 1.0)
        return index - (half - 0.5)


def project(X_c: np.ndarray, focal_px: float | np.ndarray = FOCAL_PX) -> np.ndarray:
    """Perspective projection of camera-frame points X_c (..., N, 3) [m] -> pixels (..., N, 2).

    Points at z <= 0 project to finite nonsense; callers check depth (see ``halt``).
    """
    X_c = np.asarray(X_c, dtype=float)
    if X_c.ndim < 2 or X_c.shape[-1] != 3:
        raise ValueError(f"X_c must have shape (..., N, 3), got {X_c.shape}")
    focal = np.asarray(focal_px, dtype=float)[..., None, None]
    z = X_c[..., 2:3]
    z = np.where(z == 0.0, np.finfo(float).tiny, z)
    return focal * X_c[..., :2] / z


def image_to_core(xy: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Image coordinates (..., N, 2) [px] -> core features (..., N, 2) [px]: u = x - cx,
    v = (y - cy) fx / fy (relative to the principal point, square pixels of focal length fx)."""
    xy = np.asarray(xy, dtype=float)
    f = np.empty(xy.shape[:-1] + (2,))
    np.subtract(xy[..., 0], cx, out=f[..., 0])
    np.multiply(xy[..., 1] - cy, fx / fy, out=f[..., 1])
    return f


def core_to_image(f: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Core features (..., N, 2) [px] -> image coordinates (..., N, 2) [px], the inverse of ``image_to_core``."""
    f = np.asarray(f, dtype=float)
    return np.stack([f[..., 0] + cx, f[..., 1] * (fy / fx) + cy], -1)


def interaction_matrix(f: np.ndarray, z: np.ndarray, focal_px: float | np.ndarray = FOCAL_PX) -> np.ndarray:
    """Interaction matrix L (..., 2N, 6) of N pixel points, with ``f_dot = L @ (v, w)``.

    f (..., N, 2) [px], z (..., N) [m], focal_px () or (...) [px]; their batch axes broadcast.
    Rows are interleaved (u_0, v_0, u_1, v_1, ...), the order of ``f.reshape(..., 2N)``. The
    camera twist (v, w) is in the camera frame. This is -1 times the paper's eq. 2 (its J maps
    the twist of the points, see docs/spec.md). A zero depth gives inf in its point's rows.
    """
    f = np.asarray(f, dtype=float)
    z = np.asarray(z, dtype=float)
    if f.ndim < 2 or f.shape[-1] != 2:
        raise ValueError(f"f must have shape (..., N, 2), got {f.shape}")
    if z.shape[-1:] != f.shape[-2:-1]:
        raise ValueError(f"z must have shape (..., {f.shape[-2]}) to match f {f.shape}, got {z.shape}")
    lam = np.asarray(focal_px, dtype=float)
    batch = backends.broadcast_shapes(f.shape[:-2], z.shape[:-1], lam.shape)
    xp, rows = backends.run(_interaction_rows, batch, [(f, 2), (z, 1), (lam, 0)])
    return xp.pack(rows)


def _interaction_rows(xp, f: list, z: list, lam) -> list:
    """``interaction_matrix`` on trees (vs_core.backends): N points [u, v], N depths, the focal
    length -> 2N rows of 6."""
    rows = []
    for (u, v), zi in zip(f, z):
        rows.append([-lam / zi, 0.0, u / zi, u * v / lam, -(lam * lam + u * u) / lam, v])
        rows.append([0.0, -lam / zi, v / zi, (lam * lam + v * v) / lam, -u * v / lam, -u])
    return rows

"""Lens distortion as sensor_msgs/CameraInfo carries it (``distortion_model``, ``D``), through OpenCV.

A real lens images a camera point X_c not at the pinhole point K (X/Z, Y/Z, 1) but displaced from
it. ``Distortion.distort`` maps pinhole image coordinates of the camera matrix K (the *rectified*
image: where an ideal lens would image the point) to the coordinates the lens images it at (the
*raw* image), ``Distortion.undistort`` maps back. Image coordinates [px] are OpenCV's and
CameraInfo's (pixel centres at integers). The laws' pinhole model holds in the rectified image, so
a detector undistorts its points with K as the new camera matrix (``P = K`` of
``cv2.undistortPoints``), and the core's features are ``vs_core.camera.image_to_core`` of those.

Models, with ROS's names and OpenCV's coefficient order:

- ``plumb_bob``: (k1, k2, p1, p2, k3), OpenCV's radial-tangential model (cv2.projectPoints,
  cv2.undistortPoints);
- ``rational_polynomial``: (k1, k2, p1, p2, k3, k4, k5, k6), the same with a rational radial term;
- ``equidistant``: (k1, k2, k3, k4), OpenCV's fisheye model (cv2.fisheye.distortPoints,
  cv2.fisheye.undistortPoints).

An empty D is no distortion whatever the model (an uncalibrated driver publishes that, also with an
empty model name); so is a D of zeros. Any other model or coefficient count is refused (ValueError
naming it): a detector must not publish points as undistorted when it cannot undistort them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
"""Distortion model (CameraInfo.distortion_model) -> its number of coefficients (len(D))."""

UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-11)
"""cv2.undistortPoints' iteration: until the undistorted point distorts back to within 1e-11 px of
the observed one (OpenCV's default runs 5 fixed iterations, off by tenths of a pixel in the
corners of a strongly distorted image), at most 200 iterations."""

UNDISTORTED_WITHIN_PX = 1e-9
"""A point whose undistorted position distorts back farther than this from it gets Newton steps."""
NEWTON_STEPS = 8
NEWTON_STEP_PX = 1e-4
"""Finite-difference step [px] of the distortion's Jacobian in those Newton steps."""

FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-14)
"""cv2.fisheye.undistortPoints' Newton iteration on the angle theta: to 1e-14 rad."""

INVALID_FISHEYE = -1e5
"""cv2.fisheye.undistortPoints sets a point it could not undistort far out (-1e6, -1e6)."""


@dataclass(frozen=True)
class Distortion:
    """The lens distortion of a camera: ``model`` (a key of ``MODELS``) and its ``coefficients``
    (CameraInfo's D; empty: none). ValueError for an unknown model, a wrong count or a non-finite
    coefficient."""

    model: str = "plumb_bob"
    coefficients: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        coefficients = tuple(float(c) for c in self.coefficients)
        object.__setattr__(self, "coefficients", coefficients)
        if not coefficients and self.model in ("", *MODELS):
            return
        if self.model not in MODELS:
            raise ValueError(f"distortion model {self.model!r} is not supported; supported: "
                             f"{', '.join(f'{m} ({n} coefficients)' for m, n in MODELS.items())}")
        count = MODELS[self.model]
        if len(coefficients) != count:
            raise ValueError(f"distortion model {self.model} takes {count} coefficients (D), got {len(coefficients)}")
        if not all(math.isfinite(c) for c in coefficients):
            raise ValueError(f"distortion coefficients must be finite, got {list(coefficients)}")

    @property
    def is_identity(self) -> bool:
        """No distortion: no coefficients, or all zero."""
        return not any(self.coefficients)

    @property
    def D(self) -> np.ndarray:
        """The coefficients (n,) as OpenCV takes them."""
        return np.array(self.coefficients, dtype=float)

    def distort(self, xy: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Rectified (pinhole) image coordinates (..., 2) [px] of camera matrix K (3, 3) -> the raw
        image's (..., 2) [px]."""
        xy, K = _points(xy), np.asarray(K, dtype=float)
        if self.is_identity:
            return xy.copy()
        pts = xy.reshape(-1, 1, 2)
        normalised = np.concatenate([(pts[..., :1] - K[0, 2]) / K[0, 0], (pts[..., 1:] - K[1, 2]) / K[1, 1]], -1)
        if self.model == "equidistant":
            out = cv2.fisheye.distortPoints(normalised, K, self.D)
        else:
            rays = np.concatenate([normalised, np.ones(pts.shape[:-1] + (1,))], -1)
            out, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, self.D)
        return out.reshape(xy.shape)

    def undistort(self, xy: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Raw image coordinates (..., 2) [px] -> rectified (pinhole) image coordinates (..., 2) [px]
        of camera matrix K (3, 3): cv2.undistortPoints (cv2.fisheye.undistortPoints) with P = K, and
        Newton steps where it stopped more than UNDISTORTED_WITHIN_PX short; NaN where no rectified
        point distorts back onto the raw one (beyond the lens model's range)."""
        xy, K = _points(xy), np.asarray(K, dtype=float)
        if self.is_identity:
            return xy.copy()
        pts = xy.reshape(-1, 1, 2)
        if self.model == "equidistant":
            out = cv2.fisheye.undistortPoints(pts, K, self.D, R=np.eye(3), P=K, criteria=FISHEYE_CRITERIA)
            out[np.any(out < INVALID_FISHEYE, axis=-1)] = np.nan
        else:
            out = cv2.undistortPoints(pts, K, self.D, R=np.eye(3), P=K, criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
            out = self._polish(out, pts.reshape(-1, 2), K)
        return out.reshape(xy.shape)

    def _polish(self, rectified: np.ndarray, raw: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Newton steps on the points (M, 2) whose undistortion did not converge (OpenCV's fixed-point
        iteration stalls on strong rational lenses); NaN where they do not converge either."""
        miss = np.linalg.norm(self.distort(rectified, K) - raw, axis=-1) > UNDISTORTED_WITHIN_PX
        if not miss.any():
            return rectified
        p, target = rectified[miss], raw[miss]
        for _ in range(NEWTON_STEPS):
            f = self.distort(p, K)
            r = f - target
            left = np.linalg.norm(r, axis=-1) > UNDISTORTED_WITHIN_PX
            if not left.any():
                break
            h = NEWTON_STEP_PX
            jx = (self.distort(p + [h, 0.0], K) - f) / h
            jy = (self.distort(p + [0.0, h], K) - f) / h
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            step = np.stack([jy[:, 1] * r[:, 0] - jy[:, 0] * r[:, 1], jx[:, 0] * r[:, 1] - jx[:, 1] * r[:, 0]], -1)
            p = p - np.where(left[:, None], step / det[:, None], 0.0)
        p[np.linalg.norm(self.distort(p, K) - target, axis=-1) > UNDISTORTED_WITHIN_PX] = np.nan
        out = rectified.copy()
        out[miss] = p
        return out

    def round_trip_error_px(self, K: np.ndarray, width: int, height: int, step_px: float = 8.0) -> float:
        """Largest |distort(undistort(p)) - p| [px] over a grid of the raw image (width x height px,
        every ``step_px``, edges included): 0 up to round-off where the lens model is invertible
        over the image, large (or inf) where it folds (coefficients out of their calibrated range)."""
        xs = np.unique(np.r_[np.arange(-0.5, width - 0.5, step_px), width - 0.5])
        ys = np.unique(np.r_[np.arange(-0.5, height - 0.5, step_px), height - 0.5])
        grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        back = self.distort(self.undistort(grid, K), K)
        error = np.linalg.norm(back - grid, axis=-1)
        return float(np.max(np.where(np.isfinite(error), error, np.inf)))


def _points(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=float)
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"image points must have shape (..., 2), got {xy.shape}")
    return xy


@dataclass(frozen=True, eq=False)
class Lens:
    """A camera matrix K (3, 3) [px] and its lens ``distortion``: raw <-> rectified image coordinates."""

    K: np.ndarray
    distortion: Distortion

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Rectified image coordinates (..., 2) [px] -> raw (``Distortion.distort``)."""
        return self.distortion.distort(xy, self.K)

    def undistort(self, xy: np.ndarray) -> np.ndarray:
        """Raw image coordinates (..., 2) [px] -> rectified (``Distortion.undistort``)."""
        return self.distortion.undistort(xy, self.K)

"""What a finite camera sees of the target: the printed marker rendered as a mono8 image (no ROS).

Frames and conventions are vs_core's (docs/spec.md): the world is the goal camera frame, camera poses
T_wc (4, 4) map camera to world coordinates, camera optical frame x right, y down, z forward. The
target square of ``Scene`` is the marker's outer black border (``vs_core.marker``): its corners
``Scene.target_points`` are the marker's corners 0..3, top-left, top-right, bottom-right, bottom-left.

Image coordinates (x, y) [px] follow OpenCV and sensor_msgs/CameraInfo: the centre of pixel (col, row)
is at x = col, y = row, and pixel (col, row) covers [col - 0.5, col + 0.5] x [row - 0.5, row + 0.5].
A camera point X_c projects to x = fx X/Z + cx, y = fy Y/Z + cy; the core's features are
``vs_core.camera.image_to_core`` of those (``Sensor.to_core``).

Rendering: the sheet (marker and white quiet zone) is a plane textured with one texel per cell.
Each pixel's grey level is the mean of n x n point samples of that texture (n = ``supersampling``;
the exact plane-to-image homography, nearest cell), i.e. a box-filtered, antialiased image of the
ideal print. The samples follow a correlated multi-jittered pattern (Kensler 2013, without the
jitter): one per cell of an n x n grid over the pixel and, within its cell, offset so that all n^2
samples have distinct x and distinct y. An edge along the pixel grid is then located to 1 / (2 n^2)
px instead of the 1 / (2 n) px of a regular grid, which matters because the targets of tasks t1 and
t2 are square to the pixel grid. One cv2.warpPerspective per sample position over the target's
bounding box. Then an optional Gaussian blur (optics) and Gaussian pixel noise (sensor),
reproducible from (seed, iteration); then rounding to 8 bits. Parts of the sheet outside the sensor
or behind the camera are not seen; seen from behind, the sheet is blank paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vs_core.camera import FOCAL_PX, check_intrinsics, core_to_image, image_to_core
from vs_core.geometry import invert_pose
from vs_core.marker import Marker
from vs_core.scene import Scene

IMAGE_NOISE_STREAM = 0x1A6E
"""Third word of the image-noise seed sequence (seed, iteration, IMAGE_NOISE_STREAM): keeps the pixel
noise stream apart from the feature-noise stream of vs_core.noise drawn from the same episode seed."""


@dataclass(frozen=True)
class Sensor:
    """A finite pinhole sensor without distortion: size [px] and intrinsics [px] (CameraInfo's K)."""

    width: int = 1024
    height: int = 1024
    fx: float = FOCAL_PX
    fy: float = FOCAL_PX
    cx: float = 511.5
    cy: float = 511.5

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"Sensor.{name} must be a positive integer [px], got {value!r}")
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Sensor.{name} must be finite [px], got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Sensor.fx and Sensor.fy must be > 0 px, got {self.fx!r}, {self.fy!r}")
        check_intrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    @classmethod
    def centred(cls, width: int = 1024, height: int = 1024, focal_px: float = FOCAL_PX) -> "Sensor":
        """Square pixels, principal point at the image centre ((width - 1) / 2, (height - 1) / 2)."""
        return cls(width, height, focal_px, focal_px, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        """Camera matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, X_c: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., N, 3) [m] -> image coordinates (..., N, 2) [px] (z must be > 0)."""
        X_c = np.asarray(X_c, dtype=float)
        if X_c.ndim < 2 or X_c.shape[-1] != 3:
            raise ValueError(f"X_c must have shape (..., N, 3), got {X_c.shape}")
        z = X_c[..., 2]
        return np.stack([self.fx * X_c[..., 0] / z + self.cx, self.fy * X_c[..., 1] / z + self.cy], -1)

    def to_core(self, xy: np.ndarray) -> np.ndarray:
        """Image coordinates (..., N, 2) [px] -> core features (..., N, 2) (``vs_core.camera.image_to_core``)."""
        return image_to_core(xy, self.fx, self.fy, self.cx, self.cy)

    def from_core(self, f: np.ndarray) -> np.ndarray:
        """Core features (..., N, 2) [px] -> image coordinates (..., N, 2) [px]."""
        return core_to_image(f, self.fx, self.fy, self.cx, self.cy)

    def inside(self, xy: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(..., N) True where image points lie on the sensor, at least ``margin_px`` inside its edges
        (the sensor spans [-0.5, width - 0.5] x [-0.5, height - 0.5])."""
        xy = np.asarray(xy, dtype=float)
        lo = -0.5 + margin_px
        return ((xy[..., 0] >= lo) & (xy[..., 0] <= self.width - 0.5 - margin_px)
                & (xy[..., 1] >= lo) & (xy[..., 1] <= self.height - 0.5 - margin_px))


@dataclass(frozen=True)
class Appearance:
    """Grey levels [0..255] of the print and the scene, and the image degradations.

    blur_sigma_px: standard deviation of a Gaussian blur of the optics [px], 0 = none;
    noise_sigma: standard deviation of additive Gaussian pixel noise [grey levels], 0 = none;
    supersampling: n, for n x n point samples per pixel (antialiasing), 1..16.
    """

    black: float = 25.0
    white: float = 230.0
    background: float = 110.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    supersampling: int = 6

    def __post_init__(self) -> None:
        for name in ("black", "white", "background"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 255.0):
                raise ValueError(f"Appearance.{name} must be a grey level in [0, 255], got {value!r}")
        if not self.white > self.black:
            raise ValueError(f"Appearance.white ({self.white}) must be brighter than black ({self.black})")
        for name in ("blur_sigma_px", "noise_sigma"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"Appearance.{name} must be finite and >= 0, got {value!r}")
        if int(self.supersampling) != self.supersampling or not 1 <= self.supersampling <= 16:
            raise ValueError(f"Appearance.supersampling must be an integer in [1, 16], got {self.supersampling!r}")


def sample_offsets(n: int) -> np.ndarray:
    """Offsets (n^2, 2) [px] of a pixel's point samples from its centre, in (-0.5, 0.5): sample (a, b)
    in cell (a, b) of an n x n grid, at ((a + (b + 0.5) / n) / n, (b + (a + 0.5) / n) / n) - 0.5, so
    that the n^2 samples have n^2 distinct x and n^2 distinct y (correlated multi-jittered sampling
    without jitter). n = 1: the pixel centre."""
    a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b = a.ravel().astype(float), b.ravel().astype(float)
    return np.stack([(a + (b + 0.5) / n) / n - 0.5, (b + (a + 0.5) / n) / n - 0.5], -1)


def _to_u8(values) -> np.ndarray:
    """Grey levels (float) rounded to the nearest integer and saturated to 0..255, as uint8."""
    out = np.rint(values)
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)


class MarkerRenderer:
    """Renders the marker sheet of ``marker`` on ``sensor`` for camera poses T_wc (4, 4).

    The marker's black square is the target square of ``scene`` (side ``scene.target_size_m``,
    centred on the goal's optical axis at ``scene.goal_depth_m``, corners in the target order).
    """

    def __init__(self, sensor: Sensor = Sensor(), marker: Marker = Marker(), scene: Scene = Scene(),
                 appearance: Appearance = Appearance()):
        self.sensor, self.marker, self.scene, self.appearance = sensor, marker, scene, appearance
        a = appearance
        cells = marker.sheet_image().astype(np.float32) / 255.0
        self._front = (a.black + (a.white - a.black) * cells).astype(np.float32)
        self._back = np.full_like(self._front, a.white)
        # Texture coordinates (s, t) [texels], texel centres at integers: the black square spans
        # [q - 0.5, q + cells - 0.5]; world X = origin + s * e_s + t * e_t (A_w (3, 3) = [e_s, e_t, origin]).
        P = scene.target_points
        q, n = marker.quiet_zone_cells, marker.cells
        e_s, e_t = (P[1] - P[0]) / n, (P[3] - P[0]) / n
        self._A_w = np.stack([e_s, e_t, P[0] - (q - 0.5) * (e_s + e_t)], -1)
        self._normal = np.cross(e_s, e_t)  # points away from the side the marker is printed on
        m = marker.sheet_cells - 0.5
        self._sheet_corners = np.array([[-0.5, -0.5, 1.0], [m, -0.5, 1.0], [m, m, 1.0], [-0.5, m, 1.0]])
        self._offsets = sample_offsets(appearance.supersampling)

    def corners(self, T_wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact image coordinates (4, 2) [px] of the marker's corners (the target points) and
        their depths (4,) [m] in the camera at T_wc (coordinates are meaningless where depth <= 0)."""
        T_cw = invert_pose(np.asarray(T_wc, dtype=float))
        X_c = self.scene.target_points @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = X_c[:, 2]
        safe = np.where(z > 0, z, 1.0)
        return self.sensor.project(np.concatenate([X_c[:, :2], safe[:, None]], -1)), z

    def homography(self, T_wc: np.ndarray) -> np.ndarray:
        """H (3, 3) from texture coordinates (s, t, 1) to image (x, y, 1) up to scale, not normalised:
        the third component of H (s, t, 1) is the depth [m] of that sheet point in the camera."""
        T_cw = invert_pose(np.asarray(T_wc, dtype=float))
        A_c = T_cw[:3, :3] @ self._A_w
        A_c[:, 2] += T_cw[:3, 3]
        return self.sensor.K @ A_c

    def render(self, T_wc: np.ndarray, seed: int = 0, iteration: int = 0) -> np.ndarray:
        """The mono8 image (height, width) uint8 seen by a camera at T_wc (4, 4).

        seed, iteration: the pixel noise is a pure function of them (numpy's PCG64 seeded with
        (seed, iteration, IMAGE_NOISE_STREAM)); unused when ``noise_sigma`` is 0.
        """
        s, a = self.sensor, self.appearance
        T_wc = np.asarray(T_wc, dtype=float)
        if T_wc.shape != (4, 4) or not np.all(np.isfinite(T_wc)):
            raise ValueError(f"T_wc must be a finite (4, 4) pose, got shape {T_wc.shape}")
        H = self.homography(T_wc)
        depth = self._sheet_corners @ H[2]
        drawn = self._draw(H, depth, T_wc) if np.any(depth > 0) else None
        if a.noise_sigma == 0:
            image = np.full((s.height, s.width), int(np.rint(a.background)), dtype=np.uint8)
            if drawn is not None:
                (y0, x0), roi = drawn
                image[y0:y0 + roi.shape[0], x0:x0 + roi.shape[1]] = _to_u8(roi)
            return image
        rng = np.random.default_rng([int(seed) & (2**64 - 1), int(iteration), IMAGE_NOISE_STREAM])
        image = rng.standard_normal((s.height, s.width), dtype=np.float32)
        image *= np.float32(a.noise_sigma)
        image += np.float32(a.background)
        if drawn is not None:
            (y0, x0), roi = drawn
            image[y0:y0 + roi.shape[0], x0:x0 + roi.shape[1]] += roi - np.float32(a.background)
        return _to_u8(image)

    def _draw(self, H: np.ndarray, depth: np.ndarray, T_wc: np.ndarray):
        """((row, col) of its top-left pixel, grey levels (h, w) float32) of the part of the image
        where the sheet may be seen (its bounding box with the blur's reach), or None."""
        s, a = self.sensor, self.appearance
        blur_margin = int(math.ceil(4.0 * a.blur_sigma_px)) + 1 if a.blur_sigma_px > 0 else 0
        if np.all(depth > 0):
            xy = (self._sheet_corners @ H.T)[:, :2] / depth[:, None]
            x0, y0 = np.floor(xy.min(0)).astype(int) - 1 - blur_margin
            x1, y1 = np.ceil(xy.max(0)).astype(int) + 2 + blur_margin
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, s.width), min(y1, s.height)
        else:  # the sheet crosses the camera's plane z = 0: what is in front may reach any pixel
            x0, y0, x1, y1 = 0, 0, s.width, s.height
        if x1 <= x0 or y1 <= y0:
            return None
        camera_w = T_wc[:3, 3]
        front = float(np.dot(camera_w - self._A_w[:, 2], self._normal)) < 0.0
        texture = self._front if front else self._back
        size = (x1 - x0, y1 - y0)
        if not np.all(depth > 0):
            # Samples whose ray meets the sheet behind the camera are not seen: depth^-1 is the third
            # component of H^-1 (x, y, 1), affine in the image coordinates (a half-plane).
            w = np.linalg.inv(H)[2]
            cols = np.arange(x0, x1, dtype=np.float64)
            rows = np.arange(y0, y1, dtype=np.float64)[:, None]
        roi = np.zeros((size[1], size[0]), np.float32)
        offsets = self._offsets
        for dx, dy in offsets:
            # ROI coordinates of the sample (dx, dy) of each pixel: i = x - x0 - dx, j = y - y0 - dy.
            S = np.array([[1.0, 0.0, -x0 - dx], [0.0, 1.0, -y0 - dy], [0.0, 0.0, 1.0]])
            sample = cv2.warpPerspective(texture, S @ H, size, flags=cv2.INTER_NEAREST,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=float(a.background))
            if not np.all(depth > 0):
                sample[w[0] * (cols + dx) + w[1] * (rows + dy) + w[2] <= 0] = a.background
            roi += sample
        roi *= np.float32(1.0 / len(offsets))
        if a.blur_sigma_px > 0:
            roi = cv2.GaussianBlur(roi, (0, 0), a.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return (y0, x0), roi

"""What a finite camera sees of the target: the printed marker rendered as a mono8 image (no ROS).

Frames and conventions are vs_core's (docs/spec.md): the world is the goal camera frame, camera poses
T_wc (4, 4) map camera to world coordinates, camera optical frame x right, y down, z forward. The
target square of ``Scene`` is the marker's outer black border (``vs_core.marker``): its corners
``Scene.target_points`` are the marker's corners 0..3, top-left, top-right, bottom-right, bottom-left.

Image coordinates (x, y) [px] follow OpenCV and sensor_msgs/CameraInfo: the centre of pixel (col, row)
is at x = col, y = row, and pixel (col, row) covers [col - 0.5, col + 0.5] x [row - 0.5, row + 0.5].
A camera point X_c projects to x = fx X/Z + cx, y = fy Y/Z + cy (the pinhole, or rectified, image
of K); the core's features are ``vs_core.camera.image_to_core`` of those (``Sensor.to_core``). A
sensor with lens distortion (``vs_core.lens.Distortion``, CameraInfo's model and D) images that
point at ``distortion.distort`` of it: the raw image, which is what ``render`` draws.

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

With lens distortion each sample of the raw image is traced back through the lens: its rectified
position is ``distortion.undistort`` of it (cv2.undistortPoints), the texel the nearest one there
through the inverse homography. cv2.undistortPoints runs once per pixel centre (cached as frames
need them); a sample's offset from its pixel centre is carried by the second-order Taylor expansion
of that map (central differences over the neighbouring centres), within 1e-5 px of the exact
position for the lenses of a calibrated camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vs_core.camera import FOCAL_PX, check_intrinsics, core_to_image, image_to_core
from vs_core.geometry import invert_pose
from vs_core.lens import Distortion, Lens
from vs_core.marker import Marker
from vs_core.scene import Scene

IMAGE_NOISE_STREAM = 0x1A6E
"""Third word of the image-noise seed sequence (seed, iteration, IMAGE_NOISE_STREAM): keeps the pixel
noise stream apart from the feature-noise stream of vs_core.noise drawn from the same episode seed."""

LENS_GRID_PX = 8
"""Spacing [px] of the grid of raw pixels on which a distorted sensor's lens model is checked for
invertibility and which bounds the part of the image a frame's sheet can reach."""
LENS_CELL_SLACK_PX = 0.5
"""How far [px] the rectified image of a grid cell may bulge beyond the box of its corners' (its
curvature over 8 px is hundredths of a pixel for a calibrated lens)."""
MAX_LENS_ROUND_TRIP_PX = 1e-6
"""A lens model whose undistort -> distort round trip misses by more than this anywhere on the
sensor is refused: it folds there (coefficients beyond their calibrated range)."""


@dataclass(frozen=True)
class Sensor:
    """A finite sensor: size [px], intrinsics [px] (CameraInfo's K) and lens distortion (its
    distortion_model and D; none by default)."""

    width: int = 1024
    height: int = 1024
    fx: float = FOCAL_PX
    fy: float = FOCAL_PX
    cx: float = 511.5
    cy: float = 511.5
    distortion: Distortion = Distortion()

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
        """Camera-frame points (..., N, 3) [m] -> pinhole image coordinates of K (..., N, 2) [px] (the
        rectified image; z must be > 0)."""
        X_c = np.asarray(X_c, dtype=float)
        if X_c.ndim < 2 or X_c.shape[-1] != 3:
            raise ValueError(f"X_c must have shape (..., N, 3), got {X_c.shape}")
        z = X_c[..., 2]
        return np.stack([self.fx * X_c[..., 0] / z + self.cx, self.fy * X_c[..., 1] / z + self.cy], -1)

    @property
    def lens(self) -> Lens:
        """K and the distortion: raw <-> rectified image coordinates."""
        return Lens(self.K, self.distortion)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Rectified image coordinates (..., 2) [px] -> the raw image's (..., 2) [px] (a copy without distortion)."""
        return self.distortion.distort(xy, self.K)

    def undistort(self, xy: np.ndarray) -> np.ndarray:
        """Raw image coordinates (..., 2) [px] -> the rectified image's (..., 2) [px]."""
        return self.distortion.undistort(xy, self.K)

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
        self._lens = None if sensor.distortion.is_identity else _LensMap(sensor)

    def corners(self, T_wc: np.ndarray, rectified: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The exact image coordinates (4, 2) [px] of the marker's corners (the target points) in the
        raw image (``rectified``: in the pinhole image of K, where a detector's undistorted corners
        are; the same without distortion) and their depths (4,) [m] in the camera at T_wc
        (coordinates are meaningless where depth <= 0)."""
        T_cw = invert_pose(np.asarray(T_wc, dtype=float))
        X_c = self.scene.target_points @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = X_c[:, 2]
        safe = np.where(z > 0, z, 1.0)
        xy = self.sensor.project(np.concatenate([X_c[:, :2], safe[:, None]], -1))
        if not rectified and not self.sensor.distortion.is_identity:
            xy = self.sensor.distort(xy)
        return xy, z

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
        draw = self._draw if self._lens is None else self._draw_through_lens
        drawn = draw(H, depth, T_wc) if np.any(depth > 0) else None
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

    def _draw_through_lens(self, H: np.ndarray, depth: np.ndarray, T_wc: np.ndarray):
        """``_draw`` for a sensor with lens distortion: every sample of the raw image traced back to
        its rectified position (``_LensMap``), then to the sheet by the inverse homography."""
        s, a = self.sensor, self.appearance
        blur_margin = int(math.ceil(4.0 * a.blur_sigma_px)) + 1 if a.blur_sigma_px > 0 else 0
        if np.all(depth > 0):
            xy = (self._sheet_corners @ H.T)[:, :2] / depth[:, None]
            box = self._lens.reach(xy.min(0), xy.max(0))
            if box is None:
                return None
            x0, y0, x1, y1 = box
            x0, y0 = max(x0 - 1 - blur_margin, 0), max(y0 - 1 - blur_margin, 0)
            x1, y1 = min(x1 + 2 + blur_margin, s.width), min(y1 + 2 + blur_margin, s.height)
        else:
            x0, y0, x1, y1 = 0, 0, s.width, s.height
        if x1 <= x0 or y1 <= y0:
            return None
        front = float(np.dot(T_wc[:3, 3] - self._A_w[:, 2], self._normal)) < 0.0
        texture = self._front if front else self._back
        cells = texture.shape[0]
        H_inv = np.linalg.inv(H)
        roi = np.zeros((y1 - y0, x1 - x0), np.float32)
        lens = self._lens.expansion(x0, y0, x1, y1)
        padded = np.pad(texture, 1, constant_values=a.background)  # texel (-1, -1) .. (cells, cells)
        for dx, dy in self._offsets:
            x, y = lens.at(dx, dy)
            w = H_inv[2, 0] * x + H_inv[2, 1] * y + H_inv[2, 2]  # 1 / depth of the sheet point seen there
            seen = w > 0
            w = np.where(seen, w, 1.0)
            index = []
            for i in (1, 0):  # texel row t, column s
                st = np.rint((H_inv[i, 0] * x + H_inv[i, 1] * y + H_inv[i, 2]) / w)
                np.clip(st, -1, cells, out=st)
                st[~seen] = -1
                index.append(st.astype(np.intp) + 1)
            roi += padded[index[0], index[1]]
        roi *= np.float32(1.0 / len(self._offsets))
        if a.blur_sigma_px > 0:
            roi = cv2.GaussianBlur(roi, (0, 0), a.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return (y0, x0), roi


class _LensMap:
    """The rectified position of every raw pixel centre of ``sensor`` (cv2.undistortPoints, computed
    for the pixels a frame needs and kept), and of any point near one by its second-order Taylor
    expansion. ValueError when the lens model is not invertible over the sensor."""

    def __init__(self, sensor: Sensor):
        self.sensor = sensor
        error = sensor.distortion.round_trip_error_px(sensor.K, sensor.width, sensor.height, LENS_GRID_PX)
        if not error <= MAX_LENS_ROUND_TRIP_PX:
            raise ValueError(f"lens distortion {sensor.distortion.model} {list(sensor.distortion.coefficients)} is not "
                             f"invertible over the {sensor.width} x {sensor.height} px sensor (undistort -> distort "
                             f"misses by {error:.3g} px): coefficients beyond a calibrated lens's range")
        # Coarse grid of raw points over the sensor and their rectified positions: bounds which raw
        # pixels can see a rectified region (``reach``).
        xs = np.r_[np.arange(-0.5, sensor.width - 0.5, LENS_GRID_PX), sensor.width - 0.5]
        ys = np.r_[np.arange(-0.5, sensor.height - 0.5, LENS_GRID_PX), sensor.height - 0.5]
        self._grid_x, self._grid_y = xs, ys
        g = sensor.undistort(np.stack(np.meshgrid(xs, ys), -1))
        corners = np.stack([g[:-1, :-1], g[:-1, 1:], g[1:, :-1], g[1:, 1:]])
        self._cell_lo = corners.min(0) - LENS_CELL_SLACK_PX
        self._cell_hi = corners.max(0) + LENS_CELL_SLACK_PX
        # Rectified x and y of the pixel centres, with a border of one pixel: index [:, row + 1, col + 1].
        self._map = np.zeros((2, sensor.height + 2, sensor.width + 2))
        self._known = np.zeros((sensor.height + 2, sensor.width + 2), bool)

    def reach(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int] | None:
        """(x0, y0, x1, y1): raw pixel columns x0..x1-1 and rows y0..y1-1 that hold every raw point
        whose rectified position lies in the box [lo, hi] (2,) [px]; None when no such point is on
        the sensor. From the cells of the coarse grid whose rectified corners' box, widened by
        LENS_CELL_SLACK_PX, meets [lo, hi]."""
        cells = np.all((self._cell_lo <= hi) & (self._cell_hi >= lo), axis=-1)
        rows, cols = np.nonzero(cells)
        if rows.size == 0:
            return None
        s = self.sensor
        x0, x1 = self._grid_x[cols.min()], self._grid_x[cols.max() + 1]
        y0, y1 = self._grid_y[rows.min()], self._grid_y[rows.max() + 1]
        return (max(int(math.floor(x0 + 0.5)), 0), max(int(math.floor(y0 + 0.5)), 0),
                min(int(math.ceil(x1 + 0.5)), s.width), min(int(math.ceil(y1 + 0.5)), s.height))

    def _centres(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Rectified x and y (2, rows, cols) of the pixel centres of columns x0 - 1..x1 and rows
        y0 - 1..y1 (one pixel around the block)."""
        block = np.s_[y0:y1 + 2, x0:x1 + 2]
        missing = ~self._known[block]
        if missing.any():
            rows, cols = np.nonzero(missing)
            xy = self.sensor.undistort(np.stack([cols + x0 - 1.0, rows + y0 - 1.0], -1))
            self._map[0][block][missing], self._map[1][block][missing] = xy[:, 0], xy[:, 1]
            self._known[block] = True
        return self._map[:, y0:y1 + 2, x0:x1 + 2]

    def expansion(self, x0: int, y0: int, x1: int, y1: int) -> "_Expansion":
        """The Taylor expansion of the rectified position about each pixel centre of the block of
        columns x0..x1-1 and rows y0..y1-1."""
        m = self._centres(x0, y0, x1, y1)
        c = m[:, 1:-1, 1:-1]
        return _Expansion(c, 0.5 * (m[:, 1:-1, 2:] - m[:, 1:-1, :-2]), 0.5 * (m[:, 2:, 1:-1] - m[:, :-2, 1:-1]),
                          0.5 * (m[:, 1:-1, 2:] - 2.0 * c + m[:, 1:-1, :-2]),
                          0.5 * (m[:, 2:, 1:-1] - 2.0 * c + m[:, :-2, 1:-1]),
                          0.25 * (m[:, 2:, 2:] - m[:, 2:, :-2] - m[:, :-2, 2:] + m[:, :-2, :-2]))


@dataclass(frozen=True)
class _Expansion:
    """Second-order Taylor terms (2, rows, cols) of the rectified x and y about pixel centres."""

    c: np.ndarray
    d_x: np.ndarray
    d_y: np.ndarray
    half_d_xx: np.ndarray
    half_d_yy: np.ndarray
    d_xy: np.ndarray

    def at(self, dx: float, dy: float) -> np.ndarray:
        """Rectified x and y (2, rows, cols) [px] of the raw points (col + dx, row + dy) (|dx|, |dy| < 1)."""
        return self.c + dx * self.d_x + dy * self.d_y + (dx * dx) * self.half_d_xx + (dy * dy) * self.half_d_yy \
            + (dx * dy) * self.d_xy

"""Marker detection in one grey image with OpenCV's cv2.aruco (no ROS).

``MarkerDetector.detect`` finds the target marker (``vs_core.marker.Marker``) and returns its four outer
corners in the target's fixed order (marker corners 0..3: top-left, top-right, bottom-right,
bottom-left as printed), in image coordinates [px] of OpenCV's convention (pixel (col, row) centred
at x = col, y = row), refined to sub-pixel accuracy in two stages: ``cv2.cornerSubPix`` inside the
ArUco detector (CORNER_REFINE_SUBPIX), then (refinement ``edges``, the default) a straight line
fitted to each of the marker's four outer edges and the corners taken as the lines' intersections.
cornerSubPix alone is biased on a square's outer (L-shaped) corners, by 0.1 to 0.4 px towards the
inside of the marker on the workbench's renders; the edge lines use every pixel of the border and
remove that bias (tests/test_perception.py records both). The caller turns the corners into core
features with the camera's intrinsics (``vs_core.camera.image_to_core``).

With a ``lens`` (``vs_core.lens.Lens``: camera_info's K, distortion model and D) the corners come
out in the rectified image of K, where the laws' pinhole model holds: the edge points are measured
in the raw image, along the edges as the lens bends them, then undistorted (cv2.undistortPoints,
P = K) before the lines are fitted, so the lines are straight where the edges are; the other
refinements undistort their corners. Without one (or with a zero D) the corners are the raw
image's, computed exactly as for a pinhole camera.

Edge fit: along each side, profiles normal to it (bilinear samples every 0.25 px, up to half a cell
or ``edge_halfwidth_px`` either side, sides' ends within 0.6 cell of a corner left out) locate the
edge as the centroid of the intensity gradient (the edge itself for any symmetric blur of an ideal
step, up to the bilinear sampling: 0.005 px median on the workbench's renders); a
total-least-squares line through those points, two passes. When a pass moves a corner by more than ``max_edge_shift_px``, cornerSubPix's corners are
kept.

It passes on a marker only when it is sure of all four corners; otherwise the detection carries no
corners and a status saying why:

- NO_MARKER: no marker of the dictionary in the image;
- WRONG_ID: markers of the dictionary, none of them the target's id (their ids are reported);
- PARTIAL_VIEW: the target marker touches the image border (a corner closer than
  ``border_margin_px`` to an edge: part of it may be cut off and a corner's refinement window
  would cross the edge), or, with no decodable marker, a marker-like quadrilateral touches the
  border (a marker cut by the edge of the image);
- AMBIGUOUS: the target id is seen more than once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from vs_core.enums import LabelledIntEnum
from vs_core.lens import Lens
from vs_core.marker import BORDER_BITS, Marker

REFINEMENTS = {
    "edges": cv2.aruco.CORNER_REFINE_SUBPIX,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    "none": cv2.aruco.CORNER_REFINE_NONE,
}
"""Corner refinement by name -> OpenCV's CORNER_REFINE_* stage (``edges`` adds the edge-line fit)."""

EDGE_SAMPLE_STEP_PX = 0.25
EDGE_CORNER_GAP_CELLS = 0.6
EDGE_PASSES = 2
OUTLINE_POINTS = 16
"""Points per side at which a distorted marker's outline is traced to bound the pixels it covers."""


class DetectionStatus(LabelledIntEnum):
    """Outcome of one detection (the values of vs_interfaces/DetectorStatus's codes)."""

    OK = 0
    NO_MARKER = 1
    WRONG_ID = 2
    PARTIAL_VIEW = 3
    AMBIGUOUS = 4


@dataclass(frozen=True)
class Detection:
    """corners (4, 2) [px] in the target order when status is OK, else None: in the rectified image
    when detected with a lens, else the image's; image_corners: the same in the image as it came
    (raw); ids of every marker of the dictionary seen (sorted); message: what went wrong, empty when OK."""

    status: DetectionStatus
    corners: np.ndarray | None
    ids: tuple[int, ...] = ()
    message: str = ""
    image_corners: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status == DetectionStatus.OK


@dataclass(frozen=True)
class DetectorConfig:
    """Tuning of the detector.

    refinement: one of ``REFINEMENTS`` (``edges``: cornerSubPix then the edge-line fit; ``subpix``:
    cornerSubPix only; ``contour``, ``apriltag``, ``none``: OpenCV's other refinements);
    refine_window_px: half-size of the cornerSubPix window [px], >= 1 (OpenCV caps it at a fraction
    of a marker cell, ``relativeCornerRefinmentWinSize``); refine_epsilon_px: its stopping
    accuracy [px]; refine_iterations: its maximum iterations; border_margin_px: a corner closer
    than this to an image edge makes the view partial [px], >= 0; min_perimeter_rate: the smallest
    marker perimeter as a fraction of the image's larger side (OpenCV's minMarkerPerimeterRate);
    relative_window: cap of the cornerSubPix window as a fraction of a cell
    (relativeCornerRefinmentWinSize); edge_halfwidth_px: longest reach of an edge profile either
    side of the edge [px]; max_edge_shift_px: largest corner move the edge fit may make [px];
    extra: further cv2.aruco.DetectorParameters attributes by name.
    """

    refinement: str = "edges"
    refine_window_px: int = 5
    refine_epsilon_px: float = 0.01
    refine_iterations: int = 50
    border_margin_px: float = 4.0
    min_perimeter_rate: float = 0.03
    relative_window: float = 0.5
    edge_halfwidth_px: float = 5.0
    max_edge_shift_px: float = 1.5
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.refinement not in REFINEMENTS:
            raise ValueError(f"refinement must be one of {', '.join(REFINEMENTS)}, got {self.refinement!r}")
        if int(self.refine_window_px) != self.refine_window_px or self.refine_window_px < 1:
            raise ValueError(f"refine_window_px must be an integer >= 1, got {self.refine_window_px!r}")
        if not (math.isfinite(self.refine_epsilon_px) and self.refine_epsilon_px > 0):
            raise ValueError(f"refine_epsilon_px must be > 0, got {self.refine_epsilon_px!r}")
        if int(self.refine_iterations) != self.refine_iterations or self.refine_iterations < 1:
            raise ValueError(f"refine_iterations must be an integer >= 1, got {self.refine_iterations!r}")
        if not (math.isfinite(self.border_margin_px) and self.border_margin_px >= 0):
            raise ValueError(f"border_margin_px must be >= 0, got {self.border_margin_px!r}")
        if not (0 < self.min_perimeter_rate < 4):
            raise ValueError(f"min_perimeter_rate must be in (0, 4), got {self.min_perimeter_rate!r}")
        if not (0 < self.relative_window <= 1):
            raise ValueError(f"relative_window must be in (0, 1], got {self.relative_window!r}")
        for name in ("edge_halfwidth_px", "max_edge_shift_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0 px, got {value!r}")


class MarkerDetector:
    """Detects ``marker`` in mono8 images (height, width) uint8."""

    def __init__(self, marker: Marker = Marker(), config: DetectorConfig = DetectorConfig()):
        self.marker, self.config = marker, config
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = REFINEMENTS[config.refinement]
        p.cornerRefinementWinSize = int(config.refine_window_px)
        p.relativeCornerRefinmentWinSize = float(config.relative_window)
        p.cornerRefinementMinAccuracy = float(config.refine_epsilon_px)
        p.cornerRefinementMaxIterations = int(config.refine_iterations)
        p.minMarkerPerimeterRate = float(config.min_perimeter_rate)
        p.markerBorderBits = BORDER_BITS
        # Candidates touching the border are kept so that a cut marker is reported as a partial
        # view; the border check below decides what is passed on.
        p.minDistanceToBorder = 0
        for name, value in config.extra.items():
            setattr(p, name, value)
        self._detector = cv2.aruco.ArucoDetector(marker.aruco_dictionary(), p)

    def detect(self, image: np.ndarray, lens: Lens | None = None) -> Detection:
        """Detect the target marker in ``image`` (height, width) uint8, taken through ``lens`` (None:
        a pinhole camera, or a lens without distortion)."""
        if lens is not None and lens.distortion.is_identity:
            lens = None
        image = np.asarray(image)
        if image.ndim != 2 or image.dtype != np.uint8:
            raise ValueError(f"image must be mono8, shape (height, width) uint8; got {image.shape} {image.dtype}")
        corners, ids, rejected = self._detector.detectMarkers(image)
        seen = [] if ids is None else [int(i) for i in ids.ravel()]
        ids_seen = tuple(sorted(seen))
        height, width = image.shape
        mine = [np.asarray(c, dtype=float).reshape(4, 2) for c, i in zip(corners, seen) if i == self.marker.marker_id]
        if len(mine) > 1:
            return Detection(DetectionStatus.AMBIGUOUS, None, ids_seen,
                             f"marker id {self.marker.marker_id} seen {len(mine)} times")
        if len(mine) == 1:
            c = mine[0]
            if not self._inside(c, width, height):
                return Detection(DetectionStatus.PARTIAL_VIEW, None, ids_seen,
                                 f"marker id {self.marker.marker_id} within {self.config.border_margin_px:g} px "
                                 f"of the image border")
            if self.config.refinement == "edges":
                c = refine_edges(image, c, self.marker.cells, self.config.edge_halfwidth_px,
                                 self.config.max_edge_shift_px, lens)
            elif lens is not None:
                c = lens.undistort(c)
            return Detection(DetectionStatus.OK, c, ids_seen, image_corners=c if lens is None else lens.distort(c))
        if seen:
            return Detection(DetectionStatus.WRONG_ID, None, ids_seen,
                             f"expected marker id {self.marker.marker_id} ({self.marker.dictionary}), "
                             f"saw id(s) {', '.join(map(str, ids_seen))}")
        cut = [c for c in rejected if not self._inside(np.asarray(c, dtype=float).reshape(4, 2), width, height)]
        if cut:
            return Detection(DetectionStatus.PARTIAL_VIEW, None, (),
                             f"{len(cut)} marker-like quadrilateral(s) cut by the image border, none decodable")
        return Detection(DetectionStatus.NO_MARKER, None, (), f"no {self.marker.dictionary} marker in the image")

    def _inside(self, corners: np.ndarray, width: int, height: int) -> bool:
        m = self.config.border_margin_px
        x, y = corners[:, 0], corners[:, 1]
        return bool(np.all((x >= m - 0.5) & (x <= width - 0.5 - m) & (y >= m - 0.5) & (y <= height - 0.5 - m)))


def refine_edges(image: np.ndarray, corners: np.ndarray, cells: int, halfwidth_px: float = 5.0,
                 max_shift_px: float = 1.5, lens: Lens | None = None) -> np.ndarray:
    """Corners (4, 2) [px] of a dark square on a bright surround, from lines fitted to its edges.

    image (height, width) uint8; corners (4, 2) [px] an estimate within a fraction of a cell, in
    order around the square, in the image's coordinates; cells: cells along a side (sets how far
    from the edge a profile may reach without meeting the marker's inner bits: half a cell).
    lens: the camera's K and distortion, when the image is distorted: the result is then in the
    rectified image (the edges are sampled in the image along their bent course, their points
    undistorted, the lines fitted there). Returns ``corners`` (undistorted, with a lens) when a
    side has too few edge points or a corner would move by more than ``max_shift_px``.
    """
    start = np.asarray(corners, dtype=float)
    outline = start
    if lens is not None:
        start = lens.undistort(start)
        w = np.linspace(0.0, 1.0, OUTLINE_POINTS, endpoint=False)[:, None, None]
        outline = lens.distort((start + w * (np.roll(start, -1, axis=0) - start)).reshape(-1, 2))
    # Only the marker's surroundings, as floats, in coordinates relative to their top-left pixel.
    reach = halfwidth_px + max_shift_px + 2.0
    lo = np.maximum(np.floor(outline.min(0) - reach).astype(int), 0)
    hi = np.minimum(np.ceil(outline.max(0) + reach).astype(int) + 1, (image.shape[1], image.shape[0]))
    img = image[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float32)
    c = start - lo

    def to_image(p):  # rectified -> image coordinates, both relative to lo
        return lens.distort(p + lo) - lo

    for _ in range(EDGE_PASSES):
        centre = c.mean(0)
        points = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            length = float(np.linalg.norm(b - a))
            d = (b - a) / length
            n = np.array([d[1], -d[0]])
            if np.dot(n, 0.5 * (a + b) - centre) < 0:
                n = -n  # outward normal: dark inside, bright outside
            cell = length / cells
            h = min(0.45 * cell, halfwidth_px)
            gap = EDGE_CORNER_GAP_CELLS * cell
            count = int(length - 2 * gap)
            if count < 4 or h < 2 * EDGE_SAMPLE_STEP_PX:
                return start  # too small a marker for an edge fit
            t = np.linspace(gap, length - gap, count)
            s = np.arange(-h, h + 1e-9, EDGE_SAMPLE_STEP_PX)
            along = a + t[:, None] * d
            if lens is None:
                normal = n
            else:  # the side as the lens images it, and its normal there
                tangent = to_image(along + 0.5 * d) - to_image(along - 0.5 * d)
                normal = np.stack([tangent[:, 1], -tangent[:, 0]], -1) / np.linalg.norm(tangent, axis=1)[:, None]
                normal *= np.sign(normal @ n)[:, None]
                along = to_image(along)
            xy = along[:, None, :] + s[None, :, None] * (normal if lens is None else normal[:, None, :])
            profile = cv2.remap(img, xy[..., 0].astype(np.float32), xy[..., 1].astype(np.float32),
                                cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            g = np.diff(profile.astype(float), axis=1)
            weight = g.sum(1)  # the step from dark to bright along the profile
            ok = weight > 0.5 * max(float(np.median(weight)), 0.0)
            if np.count_nonzero(ok) < 4:
                return start
            edge = (g[ok] * (0.5 * (s[1:] + s[:-1]))).sum(1) / weight[ok]
            found = along[ok] + edge[:, None] * (normal if lens is None else normal[ok])
            points.append(found if lens is None else lens.undistort(found + lo) - lo)
        lines = []
        for p in points:
            mean = p.mean(0)
            _, _, vt = np.linalg.svd(p - mean, full_matrices=False)
            lines.append((mean, vt[0]))
        new = np.empty((4, 2))
        for i in range(4):
            (m1, d1), (m2, d2) = lines[(i - 1) % 4], lines[i]
            A = np.stack([d1, -d2], 1)
            if abs(np.linalg.det(A)) < 1e-6:
                return start
            new[i] = m1 + np.linalg.solve(A, m2 - m1)[0] * d1
        c = new
    c = c + lo
    if not np.all(np.isfinite(c)) or np.max(np.linalg.norm(c - start, axis=1)) > max_shift_px:
        return start
    return c


def corner_depths(corners: np.ndarray, K: np.ndarray, size_m: float) -> np.ndarray | None:
    """Depth Z (4,) [m] of each corner of a square marker of side ``size_m`` seen at rectified image
    coordinates ``corners`` (4, 2) [px] (target order; ``MarkerDetector.detect``'s, undistorted) by
    a camera with matrix K (3, 3). None when the corners give no valid pose.

    The plane-to-camera homography M ~ [r1 r2 t] from the square's corners (marker frame x right,
    y down, corners 0..3 at (-h, -h), (h, -h), (h, h), (-h, h)) to the normalised image points
    K^-1 (x, y, 1) (cv2.findHomography, exact for four points), scaled so that its first two columns have
    unit norm on average (Zhang's calibration, eq. 2); then z_i = (M (x_i, y_i, 1))_z. Closed form,
    with no degeneracy when the square is seen face-on (where SOLVEPNP_IPPE_SQUARE returns NaN).
    """
    h = size_m / 2.0
    square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    pts = np.asarray(corners, dtype=float).reshape(4, 1, 2)
    m = cv2.undistortPoints(pts, np.asarray(K, dtype=float), None).reshape(4, 2)
    M, _ = cv2.findHomography(square, m, 0)
    if M is None or not np.all(np.isfinite(M)):
        return None
    scale = 0.5 * (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    if not scale > 0:
        return None
    M = M / (scale if M[2, 2] > 0 else -scale)
    z = (np.c_[square, np.ones(4)] @ M.T)[:, 2]
    return z if np.all(np.isfinite(z)) and np.all(z > 0) else None

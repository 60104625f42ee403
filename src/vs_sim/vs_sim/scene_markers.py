"""The scene for people to look at: the target, the camera's frustum, its path and the arm, as line markers
(visualization_msgs/MarkerArray on ``scene_markers``, docs/node-graph.md "The scene markers"). No rclpy here.

Every array is the whole scene of one measurement, in the goal frame (the world of vs_core), so RViz or
Foxglove show it from any single message: live, from a bag, or after a late join. Points are (P, 3) [m].
"""

from __future__ import annotations

import struct

import numpy as np

from vs_core.geometry import transform_points
from vs_core.scene import Scene
from vs_graph import wire
from vs_graph.cdr import TIME
from vs_graph.convert import NS_PER_S

MAX_PATH_POINTS = 512
"""Camera centres kept for the path: when full, every other one is dropped (the first and the latest stay),
so a marker array stays bounded (about 12 kB of path) however long the episode."""
LINE_WIDTH_M = 0.005
TARGET_RGBA = (1.0, 1.0, 1.0, 1.0)
FRUSTUM_RGBA = (0.2, 0.8, 1.0, 1.0)
PATH_RGBA = (1.0, 0.6, 0.1, 1.0)
ARM_RGBA = (0.6, 0.6, 0.6, 1.0)
ARM_WIDTH_M = 0.02
_FRUSTUM_EDGES = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]])
_FRUSTUM_STRUCT = struct.Struct("<48d")


def frustum_points(scene: Scene, T_wc: np.ndarray) -> np.ndarray:
    """The camera's view pyramid (8 edges as a LINE_LIST, (16, 3) [m], goal frame) of the camera at T_wc
    (4, 4): from its centre along the rays through the goal features, out to the goal depth. At the goal it
    ends on the target's corners."""
    rays = np.concatenate([scene.goal_features / scene.focal_px, np.ones((4, 1))], axis=-1) * scene.goal_depth_m
    corners = np.concatenate([np.zeros((1, 3)), rays])
    return transform_points(T_wc[None], corners)[0][_FRUSTUM_EDGES].reshape(-1, 3)


def target_outline(scene: Scene) -> np.ndarray:
    """The target's square, closed, as a LINE_STRIP (5, 3) [m] in the goal frame."""
    corners = scene.target_points
    return np.concatenate([corners, corners[:1]])


class CameraPath:
    """The camera centres of an episode, at most MAX_PATH_POINTS (evenly thinned when full), in one
    preallocated array."""

    def __init__(self):
        self._buf = np.zeros((MAX_PATH_POINTS + 2, 3))
        self._kept = 0
        self._stride = 1
        self._count = 0
        self._latest_kept = True

    def add(self, centre: np.ndarray) -> None:
        """The next measurement's camera centre (3,) [m]; every ``stride``-th one is kept."""
        n = self._kept
        self._buf[n] = centre  # a kept one, or the latest after the kept ones
        self._latest_kept = self._count % self._stride == 0
        if self._latest_kept:
            n += 1
            if n > MAX_PATH_POINTS:
                self._latest_kept = (n - 1) % 2 == 0
                thinned = self._buf[:n:2].copy()
                n = thinned.shape[0]
                self._buf[:n] = thinned
                self._buf[n] = centre
                self._stride *= 2
            self._kept = n
        self._count += 1

    def points(self) -> np.ndarray:
        """(P, 3) [m]: the kept centres, ending with the latest (a view, valid until the next ``add``)."""
        return self._buf[:self._kept + (not self._latest_kept)]


_U32 = struct.Struct("<I")


def _piece(marker: int, piece: int) -> int:
    """The index in ``wire.marker_array_parts`` of marker ``marker``'s ``piece`` (no DELETEALL first): of
    its MARKER_PIECES, the stamp is the second, the point count the fourth, the points the sixth."""
    return 2 + wire.MARKER_PIECES * marker + piece


_STAMPS = [_piece(m, 1) for m in range(4)]
_COUNTS = [_piece(m, 3) for m in range(4)]
_POINTS = [_piece(m, 5) for m in range(4)]


class SceneEncoder:
    """The scene markers of one scene and frame, with what does not move computed once: the target's
    outline, the frustum's corners in the camera frame, and the bytes of the array that stay the same
    from one measurement to the next."""

    def __init__(self, scene: Scene, frame_id: str):
        self.frame_id = frame_id
        self._target = wire.Lines("target", 0, wire.LINE_STRIP, LINE_WIDTH_M, TARGET_RGBA,
                                  target_outline(scene).astype("<f8").tobytes())
        rays = np.concatenate([scene.goal_features / scene.focal_px, np.ones((4, 1))], axis=-1) * scene.goal_depth_m
        self._corners = np.concatenate([np.zeros((1, 3)), rays]).tolist()
        self._parts: dict[bool, list[bytes]] = {}
        """wire.marker_array_parts of the array without and with the arm (stamps and points placeholders)."""

    def _frustum_values(self, T_wc) -> tuple:
        """The 16 points of ``frustum_points`` flattened (48,) [m], for T_wc (4, 4) as an array or its rows:
        the corners moved on Python floats in ``transform_points``' order (the same values)."""
        r0, r1, r2 = (T_wc.tolist() if isinstance(T_wc, np.ndarray) else T_wc)[:3]
        a, b, c, t0 = r0
        d, e, f, t1 = r1
        g, h, i, t2 = r2
        (x0, y0, z0), (x1, y1, z1), (x2, y2, z2), (x3, y3, z3), (x4, y4, z4) = self._corners
        p0 = (((a * x0 + b * y0) + c * z0) + t0, ((d * x0 + e * y0) + f * z0) + t1, ((g * x0 + h * y0) + i * z0) + t2)
        p1 = (((a * x1 + b * y1) + c * z1) + t0, ((d * x1 + e * y1) + f * z1) + t1, ((g * x1 + h * y1) + i * z1) + t2)
        p2 = (((a * x2 + b * y2) + c * z2) + t0, ((d * x2 + e * y2) + f * z2) + t1, ((g * x2 + h * y2) + i * z2) + t2)
        p3 = (((a * x3 + b * y3) + c * z3) + t0, ((d * x3 + e * y3) + f * z3) + t1, ((g * x3 + h * y3) + i * z3) + t2)
        p4 = (((a * x4 + b * y4) + c * z4) + t0, ((d * x4 + e * y4) + f * z4) + t1, ((g * x4 + h * y4) + i * z4) + t2)
        return p0 + p1 + p0 + p2 + p0 + p3 + p0 + p4 + p1 + p2 + p2 + p3 + p3 + p4 + p4 + p1  # _FRUSTUM_EDGES

    def frustum(self, T_wc) -> np.ndarray:
        """``frustum_points`` of the camera at T_wc (4, 4) (an array or its rows), (16, 3) [m]."""
        return np.array(self._frustum_values(T_wc)).reshape(16, 3)

    def encode(self, stamp: int, T_wc, path: CameraPath, arm_points: np.ndarray | None = None,
               first: bool = False) -> bytes:
        """The MarkerArray (CDR bytes) of a measurement of the camera at T_wc (4, 4) (an array or its rows):
        namespaces ``target``, ``frustum``, ``path`` and, on the arm, ``arm`` (the line through the joint
        origins to the camera, ``arm_points`` (L, 3) [m] in the goal frame); ``first``: measurement 0,
        preceded by a DELETEALL (no marker of the last episode stays)."""
        frustum = _FRUSTUM_STRUCT.pack(*self._frustum_values(T_wc))
        path_bytes = path.points().tobytes()
        arm = arm_points is not None
        arm_bytes = np.ascontiguousarray(arm_points, dtype="<f8").reshape(-1, 3).tobytes() if arm else b""
        if first or not path_bytes or (arm and not arm_bytes):  # another layout than the steps' one
            lines = self._lines(frustum, path_bytes, arm_bytes if arm else None)
            return wire.encode_marker_array(stamp, self.frame_id, lines, delete_all_first=first)
        parts = (self._parts.get(arm) or self._layout(arm)).copy()
        target, frustum_at, path_at, arm_at = _STAMPS
        parts[target] = parts[frustum_at] = parts[path_at] = stamp_bytes = TIME.pack(*divmod(int(stamp), NS_PER_S))
        parts[_POINTS[1]] = frustum
        parts[_COUNTS[2]] = _U32.pack(len(path_bytes) // wire.POINT_BYTES)
        parts[_POINTS[2]] = path_bytes
        if arm:
            parts[arm_at] = stamp_bytes
            parts[_COUNTS[3]] = _U32.pack(len(arm_bytes) // wire.POINT_BYTES)
            parts[_POINTS[3]] = arm_bytes
        return b"".join(parts)

    def _layout(self, arm: bool) -> list[bytes]:
        """The pieces of a step's array (after the first, a path with points, an arm with points when ``arm``):
        their sizes and alignment do not depend on the point counts (points take multiples of 8 bytes)."""
        point = bytes(wire.POINT_BYTES)
        lines = self._lines(point * 16, point, point if arm else None)
        self._parts[arm] = parts = wire.marker_array_parts(0, self.frame_id, lines)
        return parts

    def _lines(self, frustum: bytes, path: bytes, arm: bytes | None) -> list[wire.Lines]:
        """The markers of a measurement: the target, the frustum's and the path's points, the arm's (None: no
        arm), each as its bytes."""
        lines = [self._target, wire.Lines("frustum", 0, wire.LINE_LIST, LINE_WIDTH_M, FRUSTUM_RGBA, frustum),
                 wire.Lines("path", 0, wire.LINE_STRIP, LINE_WIDTH_M, PATH_RGBA, path)]
        if arm is not None:
            lines.append(wire.Lines("arm", 0, wire.LINE_STRIP, ARM_WIDTH_M, ARM_RGBA, arm))
        return lines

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
_FRUSTUM_EDGES_FLAT = _FRUSTUM_EDGES.ravel().tolist()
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


class SceneEncoder:
    """The scene markers of one scene and frame, with what does not move computed once: the target's
    outline and the frustum's corners in the camera frame."""

    def __init__(self, scene: Scene, frame_id: str):
        self.frame_id = frame_id
        self._target = wire.Lines("target", 0, wire.LINE_STRIP, LINE_WIDTH_M, TARGET_RGBA, target_outline(scene))
        rays = np.concatenate([scene.goal_features / scene.focal_px, np.ones((4, 1))], axis=-1) * scene.goal_depth_m
        self._corners = np.concatenate([np.zeros((1, 3)), rays]).tolist()

    def frustum(self, T_wc: np.ndarray) -> np.ndarray:
        """``frustum_points`` of the camera at T_wc (4, 4): its corners moved on Python floats in
        ``transform_points``' order (the same values), (16, 3) [m]."""
        r0, r1, r2, _ = T_wc.tolist()
        world = [[(r[0] * x + r[1] * y + r[2] * z) + r[3] for r in (r0, r1, r2)] for x, y, z in self._corners]
        return np.frombuffer(_FRUSTUM_STRUCT.pack(*[c for i in _FRUSTUM_EDGES_FLAT for c in world[i]]), "<f8").reshape(16, 3)

    def encode(self, stamp: int, T_wc: np.ndarray, path: CameraPath, arm_points: np.ndarray | None = None,
               first: bool = False) -> bytes:
        """The MarkerArray (CDR bytes) of a measurement: namespaces ``target``, ``frustum``, ``path`` and, on
        the arm, ``arm`` (the line through the joint origins to the camera, ``arm_points`` (L, 3) [m] in the
        goal frame); ``first``: measurement 0, preceded by a DELETEALL (no marker of the last episode stays)."""
        lines = [self._target,
                 wire.Lines("frustum", 0, wire.LINE_LIST, LINE_WIDTH_M, FRUSTUM_RGBA, self.frustum(T_wc)),
                 wire.Lines("path", 0, wire.LINE_STRIP, LINE_WIDTH_M, PATH_RGBA, path.points())]
        if arm_points is not None:
            lines.append(wire.Lines("arm", 0, wire.LINE_STRIP, ARM_WIDTH_M, ARM_RGBA, arm_points))
        return wire.encode_marker_array(stamp, self.frame_id, lines, delete_all_first=first)


"""Hypothesis strategies for feature messages as the controller node receives them: FeaturePoints CDR bytes
near the simulator's start poses or broken in every field (point counts, NaN/inf, absurd values, depth,
stamps past, future and on another clock), and damaged bytes (random, truncated, another byte order,
huge lengths, a nanosec beyond a second). No rclpy: shared by the unit and node tiers.
"""
from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import strategies as st

from vs_core import tasks
from vs_core.camera import project
from vs_core.scene import Scene, camera_points
from vs_graph import cdr, wire
from vs_graph.convert import Intrinsics

SCENE = Scene()
CAMERA = Intrinsics(SCENE.focal_px, SCENE.focal_px)
TIMEOUT_NS = 250_000_000
"""command_timeout_s [ns] the stamps are drawn around (the controller's default)."""
UINT32 = st.integers(0, 2**32 - 1)


def start_points(task: str, value: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image x, y (4,) [px] and depth (4,) [m] at a task's start pose (noise-free)."""
    X_c = camera_points(tasks.start_pose(task, np.array([value]), SCENE), SCENE.target_points)
    x, y = CAMERA.from_core(project(X_c, SCENE.focal_px)[0])
    return x, y, X_c[0, :, 2]


STARTS = [start_points(*tv) for tv in (("t1", 30.0), ("t3", 20.0), ("t4", 40.0), ("t2", 0.9))]
GOAL = (*CAMERA.from_core(SCENE.goal_features), SCENE.goal_depths)


# --- messages ------------------------------------------------------------------------------------------

def stamps(now_ns: int) -> st.SearchStrategy:
    """Fresh, stale (past), ahead (future), on another clock, and the extremes of builtin_interfaces/Time.

    Drawn as offsets from ``now_ns`` (the draws do not depend on it, as Hypothesis needs)."""
    offsets = st.one_of(st.integers(-TIMEOUT_NS, TIMEOUT_NS), st.integers(-10**11, -TIMEOUT_NS - 1),
                        st.integers(TIMEOUT_NS + 1, 10**11))
    return offsets.map(lambda d: now_ns + d) | st.sampled_from([0, 1, -2**31 * 10**9, (2**31 - 1) * 10**9 + 999_999_999])


@st.composite
def points(draw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u, v, depth: near a start pose or the goal, or with a wrong count, non-finite, absurd or no depth."""
    x, y, z = draw(st.sampled_from(STARTS + [GOAL]))
    jitter = st.floats(-5.0, 5.0)
    x = x + np.array(draw(st.lists(jitter, min_size=4, max_size=4)))
    y = y + np.array(draw(st.lists(jitter, min_size=4, max_size=4)))
    z = z.copy()
    kind = draw(st.sampled_from(["valid", "valid", "count", "non-finite", "absurd", "depth"]))
    if kind == "count":
        n = draw(st.integers(0, 8).filter(lambda n: n != 4))
        x, y, z = (np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n))) for _ in range(3))
    elif kind == "non-finite":
        which = draw(st.sampled_from([x, y, z]))
        which[draw(st.integers(0, 3))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "absurd":
        x = x * draw(st.sampled_from([1e6, 1e12, 1e300, -1e300]))
    elif kind == "depth":
        z = draw(st.sampled_from([np.zeros(0), -z, np.zeros(4), z[:3], np.full(4, 1e-300), np.full(4, 1e300)]))
    return x, y, z


def features_bytes(now_ns: int, episode: st.SearchStrategy = st.sampled_from([0, 1, 2**32 - 1]),
                   iteration: st.SearchStrategy = UINT32) -> st.SearchStrategy:
    """A FeaturePoints as CDR bytes, stamped around ``now_ns``, with any of ``points``."""
    return st.builds(lambda stamp, frame, ep, it, p: wire.encode_features(stamp, frame, ep, it, *p),
                     stamps(now_ns), st.sampled_from(["camera_optical_frame", "", "ü"]), episode, iteration, points())


def u_length_offset(data: bytes) -> int:
    """Byte offset of the u sequence's length in a FeaturePoints message (after the header and the ids)."""
    (n,) = struct.unpack_from("<I", data, 12)  # frame_id's length, after the encapsulation and the stamp
    return cdr.align(16 + n, 4) + 8


@st.composite
def damaged(draw, now_ns: int, **fields) -> bytes:
    """Bytes that are not a FeaturePoints, or one whose fields lie (``fields``: of features_bytes)."""
    valid = draw(features_bytes(now_ns, **fields))
    kind = draw(st.sampled_from(["random", "truncated", "byte order", "huge length", "nanosec"]))
    if kind == "random":
        return draw(st.binary(max_size=200))
    if kind == "truncated":
        return valid[:draw(st.integers(0, len(valid) - 1))]
    if kind == "byte order":
        return draw(st.sampled_from([b"\x00\x00", b"\x00\x02", b"\x00\x03", b"\x01\x01"])) + valid[2:]
    if kind == "huge length":
        at = draw(st.sampled_from([12, u_length_offset(valid)]))  # the frame id's length or u's
        return valid[:at] + struct.pack("<I", draw(st.sampled_from([2**31 - 1, 2**32 - 1, 2**20]))) + valid[at + 4:]
    return valid[:8] + struct.pack("<I", draw(st.integers(10**9, 2**32 - 1))) + valid[12:]

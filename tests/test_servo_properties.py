"""The controller's decision under any input (vs_controllers.servo.Servo, no ROS), property-based: feature
messages valid or not (out of range, NaN/inf, wrong point counts, stamps in the past or the future, on
another clock) and raw CDR bytes (random, truncated, another byte order, huge sequence lengths, a
nanosec beyond a second, repeats of earlier messages) go through the controller node's decode path
(vs_graph.wire.decode_features, then Servo.decide). Every message gets a finite twist or a zero twist
and a status; a twist other than zero answers only a message that is itself fresh (stamped within
command_timeout_s of the clock), so once command_timeout_s has passed after the last valid input,
whatever arrives, the command is zero.
"""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vs_interfaces.msg import ControllerStatus

from vs_controllers.parameters import parameter_values
from vs_controllers.servo import Servo
from vs_core import tasks
from vs_core.camera import project
from vs_core.scene import Scene, camera_points
from vs_graph import cdr, wire
from vs_graph.convert import Intrinsics

pytestmark = pytest.mark.unit

SCENE = Scene()
CAMERA = Intrinsics(SCENE.focal_px, SCENE.focal_px)
RATE_HZ = 32.0
TIMEOUT_NS = 250_000_000
T0_NS = 5_000_000_000
CODES = {v for k, v in vars(ControllerStatus).items() if k.isupper() and isinstance(v, int)}
UINT32 = st.integers(0, 2**32 - 1)


def start_points(task: str, value: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image x, y (4,) [px] and depth (4,) [m] at a task's start pose (noise-free)."""
    X_c = camera_points(tasks.start_pose(task, np.array([value]), SCENE), SCENE.target_points)
    x, y = CAMERA.from_core(project(X_c, SCENE.focal_px)[0])
    return x, y, X_c[0, :, 2]


STARTS = [start_points(*tv) for tv in (("t1", 30.0), ("t3", 20.0), ("t4", 40.0), ("t2", 0.9))]
GOAL = (*CAMERA.from_core(SCENE.goal_features), SCENE.goal_depths)


def ready_servo(method: str, success_px: float) -> Servo:
    servo = Servo(method, parameter_values({"control_rate_hz": RATE_HZ, "command_timeout_s": TIMEOUT_NS / 1e9,
                                            "success_px": success_px}))
    assert servo.set_intrinsics(CAMERA) is None and servo.set_goal(*GOAL) is None
    return servo


# --- messages ------------------------------------------------------------------------------------------

def stamps(now_ns: int) -> st.SearchStrategy:
    """Fresh, stale (past), ahead (future), on another clock, and the extremes of builtin_interfaces/Time."""
    return st.one_of(
        st.integers(now_ns - TIMEOUT_NS, now_ns + TIMEOUT_NS),
        st.integers(now_ns - 10**11, now_ns - TIMEOUT_NS - 1),
        st.integers(now_ns + TIMEOUT_NS + 1, now_ns + 10**11),
        st.sampled_from([0, 1, -2**31 * 10**9, (2**31 - 1) * 10**9 + 999_999_999]),
    )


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


def features_bytes(now_ns: int) -> st.SearchStrategy:
    return st.builds(lambda stamp, frame, episode, iteration, p: wire.encode_features(stamp, frame, episode, iteration, *p),
                     stamps(now_ns), st.sampled_from(["camera_optical_frame", "", "ü"]), st.sampled_from([0, 1, 2**32 - 1]),
                     UINT32, points())


def u_length_offset(data: bytes) -> int:
    """Byte offset of the u sequence's length in a FeaturePoints message (after the header and the ids)."""
    (n,) = struct.unpack_from("<I", data, 12)  # frame_id's length, after the encapsulation and the stamp
    return cdr.align(16 + n, 4) + 8


@st.composite
def damaged(draw, now_ns: int) -> bytes:
    """Bytes that are not a FeaturePoints, or one whose fields lie."""
    valid = draw(features_bytes(now_ns))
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


# --- the property -----------------------------------------------------------------------------------

def answer(servo: Servo, data: bytes, now_ns: int):
    """What the controller node does with ``data`` at ``now_ns``: (decoded Features or None, Decision or
    None for an undecodable message, which the node answers with a zero twist and MALFORMED_INPUT)."""
    try:
        msg = wire.decode_features(data)
    except cdr.DecodeError:
        return None, None
    return msg, servo.decide(msg, now_ns)


def check(servo: Servo, data: bytes, now_ns: int) -> bool:
    """Assert the contract for one message; whether it was valid input (it may move the camera)."""
    msg, decision = answer(servo, data, now_ns)
    if decision is None:
        return False
    twist = decision.twist
    assert twist.shape == (6,) and np.all(np.isfinite(twist)), decision
    assert decision.code in CODES, decision
    fresh = abs(now_ns - msg.stamp) <= TIMEOUT_NS
    if decision.code != ControllerStatus.OK:
        assert not np.any(twist) and decision.message, decision
    else:
        assert fresh, f"OK for a message stamped {(now_ns - msg.stamp) / 1e9:.3f} s from the clock: {decision}"
        assert np.linalg.norm(twist[:3]) <= 0.5 * (1 + 1e-12) and np.linalg.norm(twist[3:]) <= 1.0 * (1 + 1e-12)
    return fresh and decision.code in (ControllerStatus.OK, ControllerStatus.HALTED_SUCCESS, ControllerStatus.LAW_FAILURE)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow and 0/0 on absurd points, caught below
@settings(max_examples=40)
@given(data=st.data(), method=st.sampled_from(["ibvs", "2.5d", "kd", "pcsh"]), success_px=st.sampled_from([0.0, 1.0]))
def test_every_message_gets_a_finite_or_zero_twist_and_only_fresh_valid_input_moves(data, method, success_px):
    servo = ready_servo(method, success_px)
    now, history, last_valid = T0_NS, [], None
    for _ in range(data.draw(st.integers(1, 12), label="messages")):
        now += data.draw(st.sampled_from([0, 1, 31_250_000, TIMEOUT_NS, TIMEOUT_NS + 1, 10**10]), label="advance")
        kind = data.draw(st.sampled_from(["features", "features", "damaged", "repeat"]), label="kind")
        if kind == "repeat" and history:
            raw = data.draw(st.sampled_from(history), label="repeated")
        elif kind == "damaged":
            raw = data.draw(damaged(now), label="damaged")
        else:
            raw = data.draw(features_bytes(now), label="features")
        history.append(raw)
        if check(servo, raw, now):
            last_valid = now
    # Past the timeout after the last valid input, every message seen before moves nothing unless it is
    # fresh by now itself (stamped ahead): the cache of answers never replays an old command.
    late = max(now, last_valid or now) + TIMEOUT_NS + 1
    for raw in history:
        check(servo, raw, late)

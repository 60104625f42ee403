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

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vs_interfaces.msg import ControllerStatus

from feature_strategies import CAMERA, GOAL, TIMEOUT_NS, damaged, features_bytes
from vs_controllers.parameters import parameter_values
from vs_controllers.servo import Servo
from vs_graph import cdr, wire

pytestmark = pytest.mark.unit

RATE_HZ = 32.0
T0_NS = 5_000_000_000
CODES = {v for k, v in vars(ControllerStatus).items() if k.isupper() and isinstance(v, int)}


def ready_servo(method: str, success_px: float) -> Servo:
    servo = Servo(method, parameter_values({"control_rate_hz": RATE_HZ, "command_timeout_s": TIMEOUT_NS / 1e9,
                                            "success_px": success_px}))
    assert servo.set_intrinsics(CAMERA) is None and servo.set_goal(*GOAL) is None
    return servo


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
@settings(max_examples=30)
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

"""Intra-process delivery between the nodes of one process (vs_graph.intra_process, a composed worker's):
local subscribers get every message once, in publish order, the bytes DDS would give them; a subscriber
in another participant puts the topic back on DDS for everyone while it is matched; keep-last depth,
incompatible QoS and MessageInfo callbacks behave as through DDS; a callback's exception reaches the
spin loop instead of the executor; a latched topic goes in-process and a late joiner elsewhere still gets its
last messages, the locals no copy.

Each test: private rclpy contexts on the test's ROS_DOMAIN_ID, the executor stepped with spin_once.
"""
from __future__ import annotations

import contextlib
import time

import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from ros_helpers import DEADLINE_S, private_context
from vs_graph.intra_process import IntraProcess
from vs_graph.runtime import make_executor

pytestmark = pytest.mark.node

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def until(executor, condition, what: str, timeout: float = DEADLINE_S) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        executor.spin_once(timeout_sec=0.01)


def spin_for(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


@contextlib.contextmanager
def two_nodes(domain_id: int, executor_kind: str):
    """Nodes a and b of a private context on one executor of ``executor_kind``, destroyed on exit."""
    with private_context(domain_id) as context:
        a, b = rclpy.create_node("a", context=context), rclpy.create_node("b", context=context)
        executor = make_executor(context, executor_kind)
        for node in (a, b):
            executor.add_node(node)
        try:
            yield a, b, executor
        finally:
            executor.shutdown(timeout_sec=1.0)
            a.destroy_node()
            b.destroy_node()


def text(i: int) -> bytes:
    return serialize_message(String(data=f"message {i}"))


class Pair:
    """Nodes ``a`` (publisher ``pub`` of String on /chatter) and ``b`` (a raw and a typed subscriber) on one
    executor, intra-process delivery installed."""

    def __init__(self, context, executor_kind: str, sub_qos: QoSProfile = RELIABLE, pub_qos: QoSProfile = RELIABLE):
        self.a = rclpy.create_node("a", context=context)
        self.b = rclpy.create_node("b", context=context)
        self.pub = self.a.create_publisher(String, "chatter", pub_qos)
        self.raw, self.typed = [], []
        self.b.create_subscription(String, "chatter", self.raw.append, sub_qos, raw=True)
        self.b.create_subscription(String, "chatter", self.typed.append, sub_qos)
        self.executor = make_executor(context, executor_kind)
        for node in (self.a, self.b):
            self.executor.add_node(node)
        self.intra = IntraProcess.install([self.a, self.b], self.executor)
        until(self.executor, lambda: self.pub.get_subscription_count() == 2, "the local subscriptions to match")

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.a.destroy_node()
        self.b.destroy_node()


@pytest.fixture(params=["events", "single"])
def pair(request, ros_domain_id):
    with private_context(ros_domain_id) as context:
        p = Pair(context, request.param)
        yield p
        p.close()


def test_local_subscribers_get_each_message_once_in_order_without_dds(pair):
    sent = [text(i) for i in range(6)]
    for data in sent[:3]:
        pair.pub.publish(data)
    pair.pub.publish(String(data="message 3"))  # a message object is serialised once for them
    for data in sent[4:]:
        pair.pub.publish(data)
    until(pair.executor, lambda: len(pair.raw) == 6 and len(pair.typed) == 6, "six messages each")
    spin_for(pair.executor, 0.3)
    assert pair.raw == sent  # the CDR bytes, once each, in order
    assert [m.data for m in pair.typed] == [f"message {i}" for i in range(6)]
    assert len({id(m) for m in pair.typed}) == 6  # each its own object
    assert pair.intra.delivered == 12  # none of them went through DDS


def test_a_subscriber_in_another_participant_puts_the_topic_back_on_dds_while_it_is_matched(pair, ros_domain_id):
    with private_context(ros_domain_id) as other:
        outside = rclpy.create_node("outside", context=other)
        got = []
        sub = outside.create_subscription(String, "chatter", got.append, RELIABLE, raw=True)
        their = make_executor(other, "single")
        their.add_node(outside)
        until(pair.executor, lambda: pair.pub.get_subscription_count() == 3, "the outside subscription to match")
        sent = [text(i) for i in range(5)]
        for data in sent:
            pair.pub.publish(data)
        deadline = time.monotonic() + DEADLINE_S
        while (len(got) < 5 or len(pair.raw) < 5 or len(pair.typed) < 5) and time.monotonic() < deadline:
            pair.executor.spin_once(timeout_sec=0.01)
            their.spin_once(timeout_sec=0.01)
        spin_for(pair.executor, 0.3)
        their.spin_once(timeout_sec=0.3)
        assert got == sent and pair.raw == sent  # through DDS, once each: never both ways
        assert [m.data for m in pair.typed] == [f"message {i}" for i in range(5)]
        assert pair.intra.delivered == 0
        outside.destroy_subscription(sub)
        until(pair.executor, lambda: pair.pub.get_subscription_count() == 2, "the outside subscription to go")
        pair.pub.publish(text(5))
        until(pair.executor, lambda: len(pair.raw) == 6, "the next message")
        spin_for(pair.executor, 0.3)
        assert pair.raw == sent + [text(5)] and len(pair.typed) == 6
        assert pair.intra.delivered == 2  # back in-process
        their.shutdown(timeout_sec=1.0)
        outside.destroy_node()


def test_keep_last_depth_drops_the_oldest_as_dds_would(ros_domain_id):
    with private_context(ros_domain_id) as context:
        shallow = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        p = Pair(context, "events", sub_qos=shallow)
        try:
            for i in range(5):  # all queued before the executor runs: a keep-last 2 reader keeps the last two
                p.pub.publish(text(i))
            until(p.executor, lambda: len(p.raw) == 2, "two messages")
            spin_for(p.executor, 0.3)
            assert p.raw == [text(3), text(4)]
            assert [m.data for m in p.typed] == ["message 3", "message 4"]
        finally:
            p.close()


def test_incompatible_and_message_info_routes_stay_on_dds(ros_domain_id):
    with two_nodes(ros_domain_id, "single") as (a, b, executor):
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        loose = a.create_publisher(String, "loose", best_effort)
        b.create_subscription(String, "loose", lambda m: None, RELIABLE)  # a reliable reader never matches it
        with_info = a.create_publisher(String, "with_info", RELIABLE)
        b.create_subscription(String, "with_info", lambda m, info: None, RELIABLE)
        routed = a.create_publisher(String, "routed", RELIABLE)
        b.create_subscription(String, "routed", lambda m: None, RELIABLE)
        IntraProcess.install([a, b], executor)
        assert [("publish" in p.__dict__) for p in (loose, with_info, routed)] == [False, False, True]


@pytest.mark.parametrize("executor_kind", ["events", "single"])
def test_an_exception_in_a_local_callback_reaches_the_spin_loop_not_the_executor(ros_domain_id, executor_kind):
    with two_nodes(ros_domain_id, executor_kind) as (a, b, executor):
        pub = a.create_publisher(String, "chatter", RELIABLE)
        seen = []

        def callback(data):
            seen.append(deserialize_message(data, String).data)
            if len(seen) == 2:
                raise ValueError("the node's bug")

        b.create_subscription(String, "chatter", callback, RELIABLE, raw=True)
        intra = IntraProcess.install([a, b], executor)
        until(executor, lambda: pub.get_subscription_count() == 1, "the subscription to match")
        for i in range(4):
            pub.publish(text(i))
        executor.spin_until_future_complete(intra.failed, timeout_sec=DEADLINE_S)
        assert intra.failed.done() and isinstance(intra.error, ValueError)
        assert any("/chatter" in note for note in intra.error.__notes__)
        pub.publish(text(4))
        spin_for(executor, 0.3)
        assert seen == ["message 0", "message 1"]  # nothing after the failure


@pytest.mark.parametrize("executor_kind", ["events", "single"])
def test_a_chain_of_local_messages_that_never_ends_leaves_timers_their_turn(ros_domain_id, executor_kind):
    with two_nodes(ros_domain_id, executor_kind) as (a, b, executor):
        ping, pong = a.create_publisher(String, "ping", RELIABLE), b.create_publisher(String, "pong", RELIABLE)
        bounces, ticks = [], []
        b.create_subscription(String, "ping", lambda data: pong.publish(data), RELIABLE, raw=True)
        a.create_subscription(String, "pong", lambda data: (bounces.append(1), ping.publish(data)), RELIABLE, raw=True)
        a.create_timer(0.05, lambda: ticks.append(len(bounces)))
        intra = IntraProcess.install([a, b], executor)
        until(executor, lambda: ping.get_subscription_count() == 1 and pong.get_subscription_count() == 1, "matching")
        ping.publish(text(0))
        until(executor, lambda: len(ticks) >= 3, "three timer ticks")
        assert ticks[0] > 0 and ticks[-1] > ticks[0]  # the chain ran between the ticks, in-process
        assert intra.delivered >= len(bounces) * 2 - 1


def test_a_latched_topic_goes_in_process_and_a_late_joiner_elsewhere_still_gets_its_last_messages(ros_domain_id):
    latched_qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with private_context(ros_domain_id) as context, private_context(ros_domain_id) as other:
        p = Pair(context, "events", sub_qos=latched_qos, pub_qos=latched_qos)
        try:
            sent = [text(i) for i in range(4)]
            for i, data in enumerate(sent[:3]):
                p.pub.publish(data)
                until(p.executor, lambda: len(p.raw) == i + 1 and len(p.typed) == i + 1, "a message in-process")
            assert p.intra.delivered == 6
            outside = rclpy.create_node("outside", context=other)  # joins late: the publisher is idle
            got = []
            outside.create_subscription(String, "chatter", got.append, latched_qos, raw=True)
            their = make_executor(other, "single")
            their.add_node(outside)
            deadline = time.monotonic() + DEADLINE_S
            while len(got) < 2 and time.monotonic() < deadline:  # the catch-up timer gives it the last two
                p.executor.spin_once(timeout_sec=0.01)
                their.spin_once(timeout_sec=0.01)
            assert got == sent[1:3]
            p.pub.publish(sent[3])  # through DDS now, to everyone once
            deadline = time.monotonic() + DEADLINE_S
            while (len(got) < 3 or len(p.raw) < 4 or len(p.typed) < 4) and time.monotonic() < deadline:
                p.executor.spin_once(timeout_sec=0.01)
                their.spin_once(timeout_sec=0.01)
            spin_for(p.executor, 0.3)
            assert got == sent[1:] and p.raw == sent  # the locals skipped the echoes of what they had
            assert [m.data for m in p.typed] == [f"message {i}" for i in range(4)]
            assert p.intra.delivered == 6
            their.shutdown(timeout_sec=1.0)
            outside.destroy_node()
        finally:
            p.close()

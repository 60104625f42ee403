"""Intra-process delivery between the nodes of one process: a message whose every subscriber is a node of
this process goes straight to their callbacks, without DDS (rclcpp's ``use_intra_process_comms``, which
rclpy lacks).

A publish through DDS costs the publisher the writer's and reader's histories and the executor a take per
subscription (about 35 us of CPU per delivery inside one process, benchmarks/README.md); a lockstep step of
a composed worker has ten. ``IntraProcess.install(nodes)`` wraps each volatile publisher of ``nodes`` that
a subscription of ``nodes`` would match (same topic and type, compatible QoS): at each publish, when the
publisher's matched-subscription count equals the number of those local subscriptions, the message is put
on their queues, else it is published through DDS as before. So the two paths never both deliver one
message: a subscriber in another process (``ros2 topic echo``, a recorder) puts the topic back on DDS for
as long as it is matched, for every subscriber. Publishers with durability other than volatile (latched
topics, whose late joiners DDS serves from its history) always use DDS.

The queued messages are delivered by the executor's own loop: the first message queued posts a task
(``executor.create_task``; the EventsExecutor of these wheels supports no guard condition) that delivers
them in the order they were published (the order the EventsExecutor would take them), at most a
subscription's keep-last depth of them, and those their callbacks publish, up to MESSAGES_PER_TASK: then
the next task, so that timers and DDS events interleave with a lockstep chain that never ends. A raw
subscription gets the serialized bytes (the CDR bytes DDS would hand it); any other gets a message
deserialized from them, its own copy. An exception in a subscriber's callback must not leave a task (the
EventsExecutor crashes the process on one): it is kept in ``error``, ``failed`` is done, and the spin loop
that waits on ``failed`` raises it (``vs_graph.runtime.run_nodes``).

Limits: subscriptions are matched when installed (a subscription created later is reached through DDS: the
counts then disagree); subscription callbacks that take a MessageInfo are left to DDS.
"""

from __future__ import annotations

from collections import deque
from typing import Iterable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSCompatibility, qos_check_compatible
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from rclpy.task import Future


MESSAGES_PER_TASK = 64
"""Messages one delivery task takes at most (a lockstep step of a composed worker is eight) before the
executor's timers and DDS events get their turn."""


class _Route:
    """The messages queued for one local subscription (at most its keep-last depth)."""

    __slots__ = ("subscription", "queue", "deliver")

    def __init__(self, subscription: Subscription):
        self.subscription = subscription
        qos = subscription.qos_profile
        self.queue: deque = deque(maxlen=qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 else None)
        callback, msg_type = subscription.callback, subscription.msg_type
        self.deliver = callback if subscription.raw else (lambda data: callback(deserialize_message(data, msg_type)))


def _matches(publisher, subscription: Subscription) -> bool:
    if subscription.topic_name != publisher.topic_name or subscription.msg_type is not publisher.msg_type:
        return False
    if subscription._callback_type is not Subscription.CallbackType.MessageOnly:
        return False
    compatibility, _ = qos_check_compatible(publisher.qos_profile, subscription.qos_profile)
    return compatibility != QoSCompatibility.ERROR


class IntraProcess:
    """The intra-process delivery of a set of nodes of one context and executor (see the module)."""

    def __init__(self, executor):
        self._executor = executor
        self._pending: deque[_Route] = deque()  # one entry per message queued, in publish order
        self._scheduled = False
        self.delivered = 0
        """Messages delivered in-process so far (the rest went through DDS)."""
        self.error: BaseException | None = None
        """The exception a subscriber's callback raised (then ``failed`` is done and nothing more is delivered)."""
        self.failed = Future()

    @classmethod
    def install(cls, nodes: Iterable, executor) -> "IntraProcess":
        """Wrap the publishers of ``nodes`` (all on ``executor``) that local subscriptions would match."""
        nodes = list(nodes)
        self = cls(executor)
        subscriptions = [s for node in nodes for s in node.subscriptions]
        for node in nodes:
            for publisher in node.publishers:
                if publisher.qos_profile.durability != DurabilityPolicy.VOLATILE:
                    continue
                routes = [_Route(s) for s in subscriptions if _matches(publisher, s)]
                if routes:
                    publisher.publish = self._publisher(publisher, routes)
        return self

    def _publisher(self, publisher, routes: list[_Route]):
        dds_publish, count, local = publisher.publish, publisher.get_subscription_count, len(routes)
        msg_type, pending = publisher.msg_type, self._pending

        def publish(msg) -> None:
            if count() != local:
                dds_publish(msg)
                return
            if isinstance(msg, bytes):
                data = msg
            elif isinstance(msg, msg_type):
                data = serialize_message(msg)
            else:
                raise TypeError(f"Expected {msg_type}, got {type(msg)}")
            for route in routes:
                route.queue.append(data)
                pending.append(route)
            if not self._scheduled:
                self._scheduled = True
                self._executor.create_task(self._deliver)

        return publish

    def _deliver(self) -> None:
        """The task: queued messages in order, also those their callbacks publish, up to
        MESSAGES_PER_TASK; then the executor's other events get their turn."""
        pending = self._pending
        if self.error is not None:
            pending.clear()
            return
        try:
            for _ in range(MESSAGES_PER_TASK):
                if not pending:
                    break
                route = pending.popleft()
                if route.queue:  # else dropped by the subscription's keep-last depth
                    self.delivered += 1
                    route.deliver(route.queue.popleft())
        except Exception as exc:  # noqa: BLE001 - handed to the spin loop, see the module
            exc.add_note(f"in the callback of {route.subscription.topic_name} (intra-process delivery)")
            self.error = exc
            self.failed.set_result(None)
            return
        if pending:
            self._executor.create_task(self._deliver)
        else:
            self._scheduled = False

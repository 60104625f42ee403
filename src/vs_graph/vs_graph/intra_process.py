"""Intra-process delivery between the nodes of one process: a message whose every subscriber is a node of
this process goes straight to their callbacks, without DDS (rclcpp's ``use_intra_process_comms``, which
rclpy lacks).

A publish through DDS costs the publisher the writer's and reader's histories and the executor a take per
subscription (about 35 us of CPU per delivery inside one process, benchmarks/README.md); a lockstep step of
a composed worker has ten. ``IntraProcess.install(nodes, executor)`` wraps each publisher of ``nodes`` that
a subscription of ``nodes`` would match (same topic and type, compatible QoS): at each publish, when the
publisher's matched-subscription count equals the number of those local subscriptions, the message is put
on their queues, else it is published through DDS as before. So the two paths never both deliver one
message: a subscriber in another process (``ros2 topic echo``, a recorder) puts the topic back on DDS for
as long as it is matched, for every subscriber.

Latched (transient-local) publishers keep the last messages delivered in-process (their keep-last depth),
which their DDS history lacks: when a subscriber elsewhere has matched (seen at the next publish, or by a
steady-time timer every CATCH_UP_PERIOD_S when the publisher is idle), they are published through DDS for
it, and the local subscriptions skip the copies DDS then echoes to them. A late joiner thus gets a latched
topic's last messages, up to CATCH_UP_PERIOD_S later than from DDS alone.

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
counts then disagree); subscription callbacks that take a MessageInfo are left to DDS; when a topic switches
between the two paths, a message still in flight through DDS may arrive after a later one delivered
in-process (in lockstep none is in flight: each step waits for the last one's messages).
"""

from __future__ import annotations

from collections import deque
from typing import Iterable

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSCompatibility, qos_check_compatible
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from rclpy.task import Future


CATCH_UP_PERIOD_S = 0.25
"""How often (steady time) a latched topic delivered in-process is checked for subscribers elsewhere."""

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


class _Latched:
    """A latched (not volatile) publisher's messages delivered in-process that its DDS history lacks, for
    subscribers elsewhere that match later; the local subscriptions skip these when DDS echoes them."""

    def __init__(self, publisher, routes: list[_Route]):
        qos = publisher.qos_profile
        depth = qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 else None
        self.history: deque[bytes] = deque(maxlen=depth)
        self.dds_publish, self.count, self.local = publisher.publish, publisher.get_subscription_count, len(routes)
        self.echoes = []
        for route in routes:
            echoes: deque[bytes] = deque(maxlen=depth)
            self.echoes.append(echoes)
            route.subscription.callback = _skipping(route.subscription, echoes)

    def catch_up(self) -> None:
        """Publish through DDS the messages only the local subscribers have (a subscriber elsewhere matched)."""
        for data in self.history:
            for echoes in self.echoes:
                echoes.append(data)
            self.dds_publish(data)
        self.history.clear()


def _skipping(subscription: Subscription, echoes: deque):
    """``subscription``'s callback for what DDS delivers, skipping the messages in ``echoes`` (which it got
    in-process before)."""
    callback, raw = subscription.callback, subscription.raw

    def skipping(msg) -> None:
        if echoes:
            data = msg if raw else serialize_message(msg)
            if data in echoes:
                echoes.remove(data)
                return
        callback(msg)

    return skipping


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
        self._latched: list[_Latched] = []

    @classmethod
    def install(cls, nodes: Iterable, executor) -> "IntraProcess":
        """Wrap the publishers of ``nodes`` (all on ``executor``) that local subscriptions would match."""
        nodes = list(nodes)
        self = cls(executor)
        subscriptions = [s for node in nodes for s in node.subscriptions]
        wired = [(p, routes) for node in nodes for p in node.publishers
                 if (routes := [_Route(s) for s in subscriptions if _matches(p, s)])]
        for publisher, routes in wired:  # the routes hold the callbacks as they were: wrap them only now
            latched = None
            if publisher.qos_profile.durability != DurabilityPolicy.VOLATILE:
                latched = _Latched(publisher, routes)
                self._latched.append(latched)
            publisher.publish = self._publisher(publisher, routes, latched)
        if self._latched:
            nodes[0].create_timer(CATCH_UP_PERIOD_S, self._catch_up, clock=Clock(clock_type=ClockType.STEADY_TIME))
        return self

    def _publisher(self, publisher, routes: list[_Route], latched: "_Latched | None"):
        dds_publish, count, local = publisher.publish, publisher.get_subscription_count, len(routes)
        msg_type, pending = publisher.msg_type, self._pending

        def publish(msg) -> None:
            if count() != local:
                if latched is not None and latched.history:
                    latched.catch_up()
                dds_publish(msg)
                return
            if isinstance(msg, bytes):
                data = msg
            elif isinstance(msg, msg_type):
                data = serialize_message(msg)
            else:
                raise TypeError(f"Expected {msg_type}, got {type(msg)}")
            if latched is not None:
                latched.history.append(data)
            for route in routes:
                route.queue.append(data)
                pending.append(route)
            if not self._scheduled:
                self._scheduled = True
                self._executor.create_task(self._deliver)

        return publish

    def _catch_up(self) -> None:
        for latched in self._latched:
            if latched.history and latched.count() != latched.local:
                latched.catch_up()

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

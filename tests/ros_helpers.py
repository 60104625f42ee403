"""Helpers of the in-process node tests: a private context, a stepped executor, message builders."""
from __future__ import annotations

import contextlib
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from vs_graph.convert import fill_points, to_stamp

DEADLINE_S = 10.0


@contextlib.contextmanager
def private_context(domain_id: int):
    """An initialised rclpy Context of its own on ``domain_id``, shut down on exit."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


class Stepper:
    """A SingleThreadedExecutor over some nodes, stepped with spin_once until a condition holds."""

    def __init__(self, context: Context, *nodes):
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes = list(nodes)
        for node in nodes:
            self.executor.add_node(node)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def until(self, condition, timeout: float = DEADLINE_S, what: str = "condition") -> None:
        """Spin until condition() is true; AssertionError after ``timeout`` seconds of spinning."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        """Spin for a while (to show that nothing more arrives)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()


def features_msg(msg_type, x, y, depth=None, *, episode=0, iteration=0, stamp_ns=0, frame="camera_optical_frame"):
    """A FeaturePoints (or any type with the same fields) from arrays."""
    msg = msg_type(episode=episode, iteration=iteration)
    msg.header.stamp = to_stamp(stamp_ns)
    msg.header.frame_id = frame
    return fill_points(msg, np.asarray(x, float), np.asarray(y, float), None if depth is None else np.asarray(depth, float))

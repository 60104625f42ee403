"""The process around a node: init, a stepped executor loop, a clean shutdown on SIGINT/SIGTERM.

``EventsExecutor.spin()`` is broken in the PyPI wheels (busy loop, ignores shutdown), so every node
steps ``spin_once`` in a loop that also watches the context and, when started by the orchestrator,
its parent process (``VS_PARENT_PID``): a node never outlives the orchestrator that started it.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from vs_graph.params import ParameterError

DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PARENT_PID_ENV = "VS_PARENT_PID"
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
EXECUTOR_ENV = "VS_EXECUTOR"
SPIN_TIMEOUT_S = 0.1
PARENT_CHECK_PERIOD_S = 0.5


def discovery_profile() -> str:
    """Path of the Fast DDS profile with quick discovery announcements (fastdds_discovery.xml)."""
    from importlib import resources

    return str(resources.files("vs_graph").joinpath("fastdds_discovery.xml"))


def make_executor(context: Context, kind: str | None = None):
    """``events`` (default: rclpy's EventsExecutor, stepped) or ``single`` (SingleThreadedExecutor)."""
    kind = kind or os.environ.get(EXECUTOR_ENV, "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"{EXECUTOR_ENV}={kind!r}: allowed events, single")


class ParentWatch:
    """True from ``gone()`` once the process whose pid is in VS_PARENT_PID is no longer our parent."""

    def __init__(self, pid: int | None):
        self.pid = pid
        self._next = 0.0

    @classmethod
    def from_env(cls) -> "ParentWatch":
        value = os.environ.get(PARENT_PID_ENV, "")
        return cls(int(value) if value.isdigit() else None)

    def gone(self) -> bool:
        if self.pid is None:
            return False
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + PARENT_CHECK_PERIOD_S
        return os.getppid() != self.pid


def _profiler(name: str):
    """With VS_PROFILE_DIR set, profile the node (cProfile) and return what writes <dir>/<name>-<pid>.prof."""
    where = os.environ.get("VS_PROFILE_DIR")
    if not where:
        return None
    import cProfile

    prof = cProfile.Profile()
    prof.enable()

    def dump():
        prof.disable()
        os.makedirs(where, exist_ok=True)
        prof.dump_stats(os.path.join(where, f"{name}-{os.getpid()}.prof"))

    return dump


def run_node(make_node: Callable[[Context], object], args: list[str] | None = None, name: str = "node") -> int:
    """Run the node ``make_node(context)`` until SIGINT, SIGTERM, shutdown or the parent's exit.

    Returns the process exit code: 0 after a clean shutdown, 2 when a parameter is invalid (the
    message names it). The node's ``close()`` (if any) runs before it is destroyed. SIGINT and
    SIGTERM only set a flag that the loop sees after the current callback (rclpy's own handlers
    raise KeyboardInterrupt inside whatever callback runs, which the executor then logs as fatal).
    DDS discovery stays on this host unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise (export
    SUBNET to reach a camera or an arm on another machine).
    """
    os.environ.setdefault(DISCOVERY_RANGE_ENV, "LOCALHOST")
    stop = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)}
    context = Context()
    rclpy.init(args=sys.argv if args is None else args, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    code = 0
    try:
        node = make_node(context)
        executor = make_executor(context)
        executor.add_node(node)
        watch = ParentWatch.from_env()
        profile = _profiler(name)
        while not stop and context.ok() and not watch.gone():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        if profile is not None:
            profile()
    except ParameterError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code

"""The process around a node: init, a stepped executor loop, a clean shutdown on SIGINT/SIGTERM.

``EventsExecutor.spin()`` is broken in the PyPI wheels (busy loop, ignores shutdown), so every node
spins in slices of SPIN_TIMEOUT_S (``spin_until_future_complete`` of a future never done: the executor's
own C++ loop dispatches the callbacks, a third less CPU per message than a Python loop of ``spin_once``,
benchmarks/README.md) between which it watches the context, the stop signals and, when started by the
orchestrator, its parent process (``VS_PARENT_PID``): a node never outlives the orchestrator that started it.

Bad input at start-up (an argument, a ``--params-file``, a parameter) ends the process with exit code
2 and one line on stderr naming it; an internal error with its traceback and exit code 3.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Sequence

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from vs_graph.intra_process import IntraProcess
from vs_graph.params import ParameterError

DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PARENT_PID_ENV = "VS_PARENT_PID"
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
EXECUTOR_ENV = "VS_EXECUTOR"
INTRA_PROCESS_ENV = "VS_INTRA_PROCESS"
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


EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
_RCL_NOISE = re.compile(r"^(failed to initialize rcl|Failed to parse ROS arguments): |, at /\S+:\d+|\. Error: error not set|"
                        r" Error: Expected lexeme type.*?(?=, at |$)")
"""What rcl's argument errors add to their message: a prefix, source locations, lexer internals."""


class ArgumentError(ValueError):
    """A command-line argument or a --params-file that the node cannot start with; the message names it."""


def params_files(argv: list[str]) -> list[str]:
    """The paths given to ``--params-file`` in the ``--ros-args`` sections of ``argv`` (rcl's grammar:
    a section runs from ``--ros-args`` to ``--`` or the end)."""
    paths, in_ros = [], False
    for i, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg == "--params-file" and i + 1 < len(argv):
            paths.append(argv[i + 1])
    return paths


def check_params_file(path: str) -> None:
    """ArgumentError naming ``path`` unless it is a file that can be read and parsed as YAML (what rcl
    needs; it reports the rest: a structure that is not ``node: {ros__parameters: ...}``). A FIFO or a
    device (``<(...)`` in a shell) is left to rcl to read, once."""
    where = Path(path)
    if not where.exists():
        raise ArgumentError(f"--params-file {path}: no such file")
    if where.is_dir():
        raise ArgumentError(f"--params-file {path}: is a directory, not a parameter file")
    if not where.is_file():
        return
    try:
        yaml.safe_load(where.read_text())
    except OSError as exc:
        raise ArgumentError(f"--params-file {path}: cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ArgumentError(f"--params-file {path}: not a text file (not UTF-8)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise ArgumentError(f"--params-file {path}: not YAML{line}: {getattr(exc, 'problem', None) or exc}") from None


def _rcl_argument_error(exc: Exception) -> ArgumentError:
    """rcl's error for an argument it could not parse, as one line without its source locations."""
    if isinstance(exc, _rclpy.UnknownROSArgsError):  # its text: the list of them, "['--x', '--y']"
        unknown = re.findall(r"'([^']*)'", str(exc)) or [str(exc)]
        return ArgumentError(f"unknown ROS argument(s) {' '.join(unknown)}: allowed after --ros-args are -p name:=value, "
                             "--params-file FILE, -r from:=to, --log-level LEVEL, -e ENCLAVE")
    text = " ".join(_RCL_NOISE.sub("", str(exc)).split())
    return ArgumentError(text)


def start_context(argv: list[str]) -> Context:
    """An initialised Context for the command line ``argv`` (program name first, as sys.argv); ArgumentError
    naming what is wrong when an argument or a params file is, before or as rcl parses them."""
    for path in params_files(argv):
        check_params_file(path)
    try:
        extra = remove_ros_args(argv)[1:]  # parses them as rclpy.init does, without its log line on an error
    except (_rclpy.RCLError, _rclpy.UnknownROSArgsError) as exc:
        raise _rcl_argument_error(exc) from None
    if extra:
        raise ArgumentError(f"unexpected argument(s) {' '.join(extra)}: a node takes only ROS arguments "
                            "(--ros-args -p name:=value, --params-file FILE, -r from:=to)")
    context = Context()
    try:
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except (_rclpy.RCLError, _rclpy.UnknownROSArgsError) as exc:
        raise _rcl_argument_error(exc) from None
    return context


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

    ``args``: the command line, program name first (None: sys.argv). Returns the process exit code: 0
    after a clean shutdown; 2 when an argument, a params file or a parameter is invalid (one line on
    stderr names it and its bound); 3 after an internal error (its traceback). The node's ``close()``
    (if any) runs before it is destroyed. SIGINT and SIGTERM only set a flag that the loop sees within
    SPIN_TIMEOUT_S (rclpy's own handlers raise KeyboardInterrupt inside whatever callback runs,
    which the executor then logs as fatal).
    DDS discovery stays on this host unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise (export
    SUBNET to reach a camera or an arm on another machine).
    """
    return run_nodes([make_node], args, name)


def run_nodes(factories: Sequence[Callable[[Context], object]], args: list[str] | None = None,
              name: str = "node") -> int:
    """``run_node`` for several nodes of one process (composition): each ``factory(context)`` in order,
    all on one executor of one context. An exception in any node's callback ends the process (exit 3,
    rclpy's log line names the node); every node built is closed and destroyed, in reverse order."""
    os.environ.setdefault(DISCOVERY_RANGE_ENV, "LOCALHOST")
    stop = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)}
    context = None
    nodes = []
    executor = None
    code = 0
    try:
        context = start_context(list(sys.argv if args is None else args))
        for factory in factories:
            nodes.append(factory(context))
        executor = make_executor(context)
        for node in nodes:
            executor.add_node(node)
        intra = None
        if len(nodes) > 1 and os.environ.get(INTRA_PROCESS_ENV, "1") != "0":
            intra = IntraProcess.install(nodes, executor)
        watch = ParentWatch.from_env()
        profile = _profiler(name)
        failed = Future() if intra is None else intra.failed  # else never done: the executor's own loop runs
        while not stop and context.ok() and not watch.gone():  # the callbacks; this one checks the stop conditions
            executor.spin_until_future_complete(failed, timeout_sec=SPIN_TIMEOUT_S)
            if intra is not None and intra.error is not None:
                raise intra.error
        if profile is not None:
            profile()
    except (ArgumentError, ParameterError) as exc:
        print(f"{name}: {' '.join(str(exc).split())}", file=sys.stderr)
        code = EXIT_BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - a node's bug: its traceback, and an exit code that says so
        traceback.print_exc()
        print(f"{name}: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = EXIT_INTERNAL
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in reversed(nodes):
            node.destroy_node()
        if context is not None:
            rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code

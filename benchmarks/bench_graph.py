"""Lockstep control steps per second through the node graph, and controller latency.

1. graph: the graph engine (``vs_orchestrator.graph``) with one worker, i.e. sim_node, metrics_node
   and a controller node in three processes on one ROS domain, in lockstep (the simulator waits for
   the twist and for the metrics' verdict of every step), and composed (``GraphOptions.compose``: the
   same nodes in one process on one executor). One episode of STEPS control steps per method (halt
   thresholds out of reach) after a warm-up episode; steps/s = STEPS / the episode's wall time (the
   simulator accepted it -> EpisodeResult); CPU ms per step = CPU time of the worker's node processes
   over that time / STEPS (the orchestrator, which only waits for the result, not counted).
   workers: the first method in both modes with one and two workers (two graph engine runs at once,
   each with one worker, as `--workers 2` runs them: total steps/s = the sum of their timed episodes'
   rates; "overlap" is how much of the two timed episodes ran together), composed with its nodes' messages
   through DDS (VS_INTRA_PROCESS=0: no vs_graph.intra_process delivery), and composed on
   SingleThreadedExecutor (VS_EXECUTOR=single) instead of the EventsExecutor.
2. loop: sim_node (lockstep, not waiting for a metrics node) and a controller node in two processes:
   the control loop alone; steps/s between measurements 10 and STEPS.
3. floor: the messaging alone. This process and an echo process (rclpy, EventsExecutor, raw CDR, the
   STREAM QoS) bounce one small message: round trips per second and the CPU time per round trip of
   both processes. A lockstep step is at least one such round trip (features out, twist back) and
   costs one per further message delivered. "inside one process": the same between two nodes of this
   process on one EventsExecutor (the composed worker's case).
4. latency: a ControllerNode in this process, spun in slices as its executable
   does (vs_graph.runtime.run_nodes), fed at RATE_HZ over best-effort QoS by a stand-in camera in another process; the time from
   the feature message's callback to the twist published (``ControllerNode.latencies``); median, p99.
   ``law`` is the vs_core law call alone on the same input (batch of one), for comparison.

Run: `make bench` or `python benchmarks/bench_graph.py [--quick]` after `source scripts/ros-env.sh`.
Record the printed tables in benchmarks/README.md.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import argparse
import math
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

METHODS = ("ibvs", "pcsh", "2.5d", "kd")
TASK = ("t3", 20.0)
NOISE_PX = 0.5
RATE_HZ = 100.0
READY_S = 300.0
"""How long a worker waits for the others' warm-up episodes [s]."""


def graph_rate(method: str, steps: int, bags: bool, workdir: Path, compose: bool = False,
               workers: int = 1) -> tuple[float, float, float]:
    """(total steps/s, CPU ms per step, overlap) of ``workers`` graph workers at once, each a run of the
    graph engine of its own (as ``--workers`` runs one per process) with a warm-up episode and then a
    timed one of ``steps`` steps; overlap: the time all timed episodes ran together over the time any
    ran (1.0 for one worker)."""
    import threading

    windows = [{} for _ in range(workers)]
    errors = []
    warmed_up = threading.Barrier(workers, timeout=READY_S)

    def run(i):
        try:
            windows[i] = _timed_episode(method, steps, bags, workdir / f"w{i}", compose, warmed_up)
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    rate = sum(steps / (w["t1"] - w["t0"]) for w in windows)
    cpu_ms = sum(w["cpu1"] - w["cpu0"] for w in windows) / (steps * workers) * 1e3
    together = min(w["t1"] for w in windows) - max(w["t0"] for w in windows)
    either = max(w["t1"] for w in windows) - min(w["t0"] for w in windows)
    return rate, cpu_ms, max(together, 0.0) / either


def _timed_episode(method: str, steps: int, bags: bool, workdir: Path, compose: bool, warmed_up) -> dict:
    """Wall time and CPU time of the node processes (t0, cpu0 -> t1, cpu1) over the second of two
    episodes of one graph worker, from the simulator's acceptance to the EpisodeResult; the second
    starts once every worker passed the barrier ``warmed_up`` (its first episode done)."""
    from vs_core.halt import HaltCriteria
    from vs_orchestrator import graph
    from vs_orchestrator.config import Episode

    criteria = HaltCriteria(success_px=1e-12, steady_px=1e-15, max_iterations=steps)
    procs, window = [], {}

    def cpu() -> float:
        return sum(_cpu_s(p.pid) for p in procs if p.alive)

    def on_event(worker, event, details):
        if event == "started":
            procs[:] = details["processes"].values()
        elif event == "running" and details["index"] == 1:
            window.update(t0=time.perf_counter(), cpu0=cpu())
        elif event == "episode" and details["index"] == 1:
            window.update(t1=time.perf_counter(), cpu1=cpu())
        elif event == "episode":
            warmed_up.wait()

    options = graph.GraphOptions(workers=1, compose=compose, bag_dir=(workdir / "bags") if bags else None,
                                 log_dir=workdir / "logs", on_event=on_event)
    episodes = [Episode(method, *TASK, NOISE_PX, "true", trial) for trial in range(2)]
    rows = graph.run_episodes(episodes, 0, criteria=criteria, options=options)
    assert [r["iterations"] for r in rows] == [steps, steps], rows
    return window


def simulator_args() -> list[str]:
    """``-p name:=value`` of vs_controllers.parameters.SIMULATOR_PARAMETERS (a controller in the simulator's loop)."""
    from vs_controllers.parameters import SIMULATOR_PARAMETERS

    def text(value):
        if isinstance(value, bool):
            return str(value).lower()
        return ".inf" if value == math.inf else str(value)

    return [arg for name, value in SIMULATOR_PARAMETERS.items() for arg in ("-p", f"{name}:={text(value)}")]


def loop_rate(method: str, steps: int, workdir: Path) -> float:
    """sim_node + controller only; this process starts the episode and times the measurements."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from vs_interfaces.msg import FeaturePoints
    from vs_interfaces.srv import StartEpisode

    from vs_graph import contract
    from vs_orchestrator import graph

    domains, locks = graph.claim_domains(1)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domains[0]), "VS_PARENT_PID": str(os.getpid())}
    procs = [graph.NodeProcess("sim", [str(graph.executable("vs_sim", "sim_node")), "--ros-args", "-p", "lockstep:=true",
                                       "-p", "rate_hz:=32.0"], env, workdir / "loop-sim.log").start(),
             graph.NodeProcess("controller", [str(graph.controller_executable(method)), "--ros-args",
                                              *simulator_args(), "-p", "use_sim_time:=true", "-p",
                                              "control_rate_hz:=32.0", "-p", "success_px:=0.0"],
                               env, workdir / "loop-controller.log").start()]
    context = Context()
    rclpy.init(context=context, domain_id=domains[0], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("bench_loop", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        times = {}
        node.create_subscription(FeaturePoints, contract.FEATURES,
                                 lambda m: times.setdefault((m.episode, m.iteration), time.perf_counter()), contract.STREAM)
        client = node.create_client(StartEpisode, contract.START_EPISODE)
        deadline = time.monotonic() + 60
        while not (client.service_is_ready() and node.count_publishers(contract.CMD_TWIST)) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(1.0)  # let discovery settle
        for episode in (0, 1):
            future = client.call_async(StartEpisode.Request(
                episode=episode, method=method, task=TASK[0], value=TASK[1], noise_px=NOISE_PX, depth_mode="true",
                seed=episode, max_iterations=steps))
            executor.spin_until_future_complete(future, timeout_sec=10)
            assert future.result().accepted, future.result().message
            while (episode, steps) not in times and time.monotonic() < deadline + 120:
                executor.spin_once(timeout_sec=0.1)
        return (steps - 10) / (times[(1, steps)] - times[(1, 10)])
    finally:
        graph.stop_all(procs)
        rclpy.try_shutdown(context=context)
        for fh in locks:
            fh.close()


def echo(seconds: float) -> None:
    """--echo mode: answer every message on ``ping`` with the same bytes on ``pong``."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from std_msgs.msg import UInt8MultiArray

    from vs_graph import contract

    rclpy.init()
    node = rclpy.create_node("bench_echo")
    pub = node.create_publisher(UInt8MultiArray, "pong", contract.STREAM)
    node.create_subscription(UInt8MultiArray, "ping", pub.publish, contract.STREAM, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    never = Future()
    while time.monotonic() < end and rclpy.ok():  # as vs_graph.runtime.run_nodes spins a node
        executor.spin_until_future_complete(never, timeout_sec=0.1)
    rclpy.try_shutdown()


class _Bounce:
    """``rounds`` round trips in a row: each pong publishes the next ping, in the executor's own loop
    (spun as vs_graph.runtime.run_nodes spins the nodes)."""

    def __init__(self, pub):
        self.pub, self.left, self.done = pub, 0, None

    def __call__(self, executor, payload: bytes, rounds: int) -> None:
        from rclpy.task import Future

        self.payload, self.left, self.done = payload, rounds, Future()
        self.pub.publish(payload)
        executor.spin_until_future_complete(self.done, timeout_sec=60.0)
        if not self.done.done():
            raise RuntimeError(f"ping-pong stalled with {self.left} round trips to go")

    def on_pong(self, _msg) -> None:
        self.left -= 1
        if self.left > 0:
            self.pub.publish(self.payload)
        elif not self.done.done():
            self.done.set_result(True)


def floor(rounds: int) -> tuple[float, float]:
    """(round trips per second, CPU ms per round trip of both processes) of a raw ping-pong."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import UInt8MultiArray

    from vs_graph import contract
    from vs_orchestrator import graph

    domains, locks = graph.claim_domains(1)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domains[0])}
    peer = subprocess.Popen([sys.executable, __file__, "--echo", "120"], env=env, start_new_session=True)
    context = Context()
    rclpy.init(context=context, domain_id=domains[0], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("bench_ping", context=context)
        pub = node.create_publisher(UInt8MultiArray, "ping", contract.STREAM)
        bounce = _Bounce(pub)
        node.create_subscription(UInt8MultiArray, "pong", bounce.on_pong, contract.STREAM, raw=True)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        payload = serialize_message(UInt8MultiArray(data=bytes(160)))  # about a FeaturePoints message
        deadline = time.monotonic() + 60
        while not (pub.get_subscription_count() and node.count_publishers("pong")) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)

        bounce(executor, payload, 500)  # warm-up
        cpu0, peer0, t0 = time.process_time(), _cpu_s(peer.pid), time.perf_counter()
        bounce(executor, payload, rounds)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0 + _cpu_s(peer.pid) - peer0
        return rounds / wall, cpu / rounds * 1e3
    finally:
        peer.kill()
        peer.wait()
        rclpy.try_shutdown(context=context)
        for fh in locks:
            fh.close()


def floor_inside(rounds: int) -> tuple[float, float]:
    """(round trips per second, CPU ms per round trip) of the ping-pong between two nodes of this process
    on one EventsExecutor (one context: the DDS participant they share delivers within the process)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import UInt8MultiArray

    from vs_graph import contract
    from vs_orchestrator import graph

    domains, locks = graph.claim_domains(1)
    context = Context()
    rclpy.init(context=context, domain_id=domains[0], signal_handler_options=SignalHandlerOptions.NO)
    try:
        ping = rclpy.create_node("bench_ping", context=context)
        echo_node = rclpy.create_node("bench_echo", context=context)
        pong_pub = echo_node.create_publisher(UInt8MultiArray, "pong", contract.STREAM)
        echo_node.create_subscription(UInt8MultiArray, "ping", pong_pub.publish, contract.STREAM, raw=True)
        pub = ping.create_publisher(UInt8MultiArray, "ping", contract.STREAM)
        bounce = _Bounce(pub)
        ping.create_subscription(UInt8MultiArray, "pong", bounce.on_pong, contract.STREAM, raw=True)
        executor = EventsExecutor(context=context)
        executor.add_node(ping)
        executor.add_node(echo_node)
        payload = serialize_message(UInt8MultiArray(data=bytes(160)))
        deadline = time.monotonic() + 60
        while not (pub.get_subscription_count() and pong_pub.get_subscription_count()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)

        bounce(executor, payload, 500)
        cpu0, t0 = time.process_time(), time.perf_counter()
        bounce(executor, payload, rounds)
        return rounds / (time.perf_counter() - t0), (time.process_time() - cpu0) / rounds * 1e3
    finally:
        rclpy.try_shutdown(context=context)
        for fh in locks:
            fh.close()


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def camera_standin(rate_hz: float, seconds: float) -> None:
    """--camera mode: publish noisy features of the start pose at rate_hz on best-effort QoS."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from vs_interfaces.msg import FeaturePoints

    from vs_core import tasks
    from vs_core.camera import project
    from vs_core.scene import Scene, camera_points
    from vs_graph import contract
    from vs_graph.convert import fill_points, to_stamp

    scene = Scene()
    X_c = camera_points(tasks.start_pose(TASK[0], np.array([TASK[1]])), scene.target_points)[0]
    f = project(X_c, scene.focal_px)
    rng = np.random.default_rng(0)
    rclpy.init()
    node = rclpy.create_node("bench_camera")
    pub = node.create_publisher(FeaturePoints, contract.FEATURES, contract.SENSOR)
    k = [0]

    def tick():
        msg = FeaturePoints(episode=0, iteration=k[0])
        msg.header.stamp = to_stamp(node.get_clock().now().nanoseconds)
        g = f + NOISE_PX * rng.standard_normal(f.shape)
        pub.publish(fill_points(msg, g[:, 0], g[:, 1], X_c[:, 2]))
        k[0] += 1

    node.create_timer(1.0 / rate_hz, tick)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    rclpy.try_shutdown()


def latency(method: str, seconds: float) -> tuple[float, float, int]:
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future
    from sensor_msgs.msg import CameraInfo
    from vs_interfaces.msg import FeaturePoints

    from vs_controllers.controller_node import ControllerNode
    from vs_core.scene import Scene
    from vs_graph import contract
    from vs_graph.convert import Intrinsics, fill_points
    from vs_graph.runtime import SPIN_TIMEOUT_S
    from vs_orchestrator import graph

    domains, locks = graph.claim_domains(1)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domains[0]), "VS_PARENT_PID": str(os.getpid())}
    camera = subprocess.Popen([sys.executable, __file__, "--camera", str(seconds + 3.0)], env=env, start_new_session=True)
    context = Context()
    rclpy.init(context=context, domain_id=domains[0], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = ControllerNode(method, context=context, parameter_overrides=[
            Parameter("start_enabled", value=True), Parameter("camera_info_qos", value="latched"),
            Parameter("control_rate_hz", value=RATE_HZ), Parameter("max_linear_speed", value=math.inf),
            Parameter("max_angular_speed", value=math.inf), Parameter("success_px", value=0.0)])
        io = rclpy.create_node("bench_io", context=context)
        scene = Scene()
        cam = Intrinsics(scene.focal_px, scene.focal_px)
        io.create_publisher(CameraInfo, contract.CAMERA_INFO, contract.LATCHED).publish(cam.to_msg("camera_optical_frame"))
        goal = FeaturePoints()
        io.create_publisher(FeaturePoints, contract.GOAL_FEATURES, contract.LATCHED).publish(
            fill_points(goal, *cam.from_core(scene.goal_features), scene.goal_depths))
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        executor.add_node(io)
        start = time.monotonic()
        while time.monotonic() < start + 2.0:  # discovery and warm-up
            executor.spin_once(timeout_sec=0.05)
        node.latencies.clear()
        end = time.monotonic() + seconds
        never = Future()
        while time.monotonic() < end:
            executor.spin_until_future_complete(never, timeout_sec=SPIN_TIMEOUT_S)
        lat = np.array(node.latencies) * 1e3
        return float(np.median(lat)), float(np.percentile(lat, 99)), lat.size
    finally:
        camera.send_signal(signal.SIGINT)
        try:
            camera.wait(5)
        except subprocess.TimeoutExpired:
            camera.kill()
        rclpy.try_shutdown(context=context)
        for fh in locks:
            fh.close()


def law_time(method: str, repeats: int = 500) -> float:
    from vs_core import control, engine, gains, tasks
    from vs_core.camera import project
    from vs_core.scene import Scene, camera_points

    scene = Scene()
    law = control.make_law(method, engine.scene_goal(scene), gains.load_gains(method))
    X_c = camera_points(tasks.start_pose(TASK[0], np.array([TASK[1]])), scene.target_points)
    f, z = project(X_c, scene.focal_px), X_c[..., 2]
    state = law.initial_state((1,))
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        law(f, z, state)
        t.append(time.perf_counter() - t0)
    return float(np.median(t)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps, shorter latency runs")
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument("--camera", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--echo", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.camera is not None:
        camera_standin(RATE_HZ, args.camera)
        return
    if args.echo is not None:
        echo(args.echo)
        return
    steps = 300 if args.quick else 2000
    seconds = 3.0 if args.quick else 10.0
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; task {TASK[0]} {TASK[1]:g}, "
          f"noise {NOISE_PX} px, {steps} lockstep steps per episode, latency at {RATE_HZ:g} Hz for {seconds:g} s")
    from vs_graph.runtime import EXECUTOR_ENV, INTRA_PROCESS_ENV

    rounds = 2000 if args.quick else 10000
    rate, cpu = floor(rounds)
    print(f"floor: raw ping-pong between two processes: {rate:,.0f} round trips/s, {cpu:.3f} ms CPU per round trip")
    rate, cpu = floor_inside(rounds)
    print(f"floor: raw ping-pong inside one process (two nodes, one EventsExecutor): {rate:,.0f} round trips/s, "
          f"{cpu:.3f} ms CPU per round trip")
    with tempfile.TemporaryDirectory(prefix="vs-bench-graph-") as tmp:
        workdir = Path(tmp)
        method = args.methods[0]
        print(f"\n{method}, bags on: {'mode':<36} {'workers':>7} {'steps/s':>8} {'CPU ms/step':>11} {'overlap':>7}")
        modes = [("process per node", False, 1, "events", "1"), ("composed", True, 1, "events", "1"),
                 ("composed, DDS between its nodes", True, 1, "events", "0"),
                 ("composed, SingleThreadedExecutor", True, 1, "single", "1"),
                 ("process per node", False, 2, "events", "1"), ("composed", True, 2, "events", "1")]
        for name, compose, workers, executor, intra in modes:
            os.environ[EXECUTOR_ENV], os.environ[INTRA_PROCESS_ENV] = executor, intra
            try:
                total, cpu_ms, overlap = graph_rate(method, steps, True, workdir, compose, workers)
            finally:
                os.environ.pop(EXECUTOR_ENV)
                os.environ.pop(INTRA_PROCESS_ENV)
            print(f"{'':<18}{name:<36} {workers:>7} {total:>8,.0f} {cpu_ms:>11.3f} {overlap:>7.2f}", flush=True)
        print(f"\n{'method':<6} {'graph steps/s':>13} {'  no bags':>9} {'composed':>9} {'loop steps/s':>12} "
              f"{'latency ms':>10} {'p99 ms':>7} {'samples':>7} {'law ms':>7}")
        for method in args.methods:
            with_bags = graph_rate(method, steps, True, workdir)[0]
            no_bags = graph_rate(method, steps, False, workdir)[0]
            composed = graph_rate(method, steps, True, workdir, compose=True)[0]
            loop = loop_rate(method, steps, workdir)
            median, p99, n = latency(method, seconds)
            print(f"{method:<6} {with_bags:>13,.0f} {no_bags:>9,.0f} {composed:>9,.0f} {loop:>12,.0f} {median:>10.3f} "
                  f"{p99:>7.3f} {n:>7} {law_time(method):>7.3f}", flush=True)


if __name__ == "__main__":
    main()

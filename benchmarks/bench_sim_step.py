"""CPU time [ms] sim_node spends per lockstep step, in-process, without the rest of the graph.

One SimNode (lockstep, waiting for the metrics' progress, IBVS task t3 20 deg, noise 0.5 px) in a
private rclpy context; each step feeds it the twist and the progress of its pending measurement as CDR
bytes, straight into its raw-subscription callbacks, so the time is the node's own: decoding both,
integrating the twist, measuring, encoding and publishing measurement k + 1 (features, true features,
clock, pose, scene markers; nobody subscribes). The twist is a constant small one (a servo's size).
Run: `python benchmarks/bench_sim_step.py [--steps N] [--repeats R]`; record the printed line in
benchmarks/README.md with the machine's load.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from vs_interfaces.srv import StartEpisode

from vs_graph import wire
from vs_sim.sim_node import SimNode

TWIST = (0.001, -0.002, 0.0005, 0.0003, -0.0004, 0.0002)


def run(steps: int) -> float:
    """CPU ms per step over ``steps`` lockstep steps of one episode."""
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    try:
        sim = SimNode(context=context, parameter_overrides=[
            Parameter("lockstep", value=True), Parameter("wait_for_metrics", value=True),
            Parameter("rate_hz", value=1.0)])
        request = StartEpisode.Request(episode=1, method="ibvs", task="t3", value=20.0, noise_px=0.5, depth_mode="true",
                                       trial=0, base_seed=0, seed=12345, max_iterations=steps + 1)
        assert sim._on_start(request, StartEpisode.Response()).accepted
        ep = sim.episode
        start = time.process_time()
        for _ in range(steps):
            k, stamp = ep.k, ep.stamp
            sim._on_twist(wire.encode_twist_stamped(stamp, "camera", TWIST))
            sim._on_progress(wire.encode_progress(stamp, 1, k, "running", 1.0))
        cpu = time.process_time() - start
        assert ep.k == steps and ep.running, (ep.k, ep.running)
        sim.destroy_node()
        return cpu / steps * 1e3
    finally:
        rclpy.try_shutdown(context=context)


def feed_ms(n: int = 20_000) -> float:
    """CPU ms of encoding one step's twist and progress (part of the figure, not of the node)."""
    start = time.process_time()
    for k in range(n):
        wire.encode_twist_stamped(k, "camera", TWIST)
        wire.encode_progress(k, 1, k, "running", 1.0)
    return (time.process_time() - start) / n * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    times = [run(args.steps) for _ in range(args.repeats)]
    print(f"sim_node lockstep step: {min(times):.3f} ms CPU (min of {args.repeats} x {args.steps} steps; "
          f"all {', '.join(f'{t:.3f}' for t in times)}; includes encoding the fed twist and progress, "
          f"{feed_ms():.3f} ms; load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()

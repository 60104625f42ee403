"""CPU time of a controller's decision per feature message (vs_controllers.servo.Servo.decide), no ROS.

For each method: one closed-loop episode of task t3 20 deg with 0.5 px of noise and true depth (the free
camera moved by each answer, as in lockstep), its feature messages recorded, then replayed to a fresh
run REPEATS times; the figure is CPU seconds (time.process_time) per message, the best of ROUNDS rounds.
Graph settings: the simulator's parameters, no speed limits (the graph engine's), success_px 0 (every
message steps the law). The node adds decoding and publishing to this (bench_graph.py's latency); ``--node``
measures that too: the CPU of ControllerNode._on_features per message (decode, decide, encode, rclpy's publish
to topics nobody subscribes to), in process on a private context, the same messages as CDR bytes.

    python benchmarks/bench_controller.py [--methods ibvs pcsh 2.5d kd] [--steps 300] [--node]
"""

from __future__ import annotations

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # vs_controllers may load rclpy

import argparse
import math
import time

import numpy as np

from vs_controllers.parameters import SIMULATOR_PARAMETERS, parameter_values
from vs_controllers.servo import Servo
from vs_core import tasks
from vs_core.engine import measure, move
from vs_core.scene import Scene
from vs_graph.convert import Intrinsics
from vs_graph.wire import Features

RATE_HZ = 32.0
NOISE_PX = 0.5
REPEATS = 4
ROUNDS = 5


def ready_servo(method: str, scene: Scene, camera: Intrinsics) -> Servo:
    params = parameter_values({**SIMULATOR_PARAMETERS, "control_rate_hz": RATE_HZ, "success_px": 0.0,
                               "max_linear_speed": math.inf, "max_angular_speed": math.inf})
    servo = Servo(method, params)
    servo.set_intrinsics(camera)
    servo.set_goal(*camera.from_core(scene.goal_features), scene.goal_depths)
    return servo


def episode_messages(method: str, steps: int, seed: int = 0) -> list[Features]:
    """The feature messages (image coordinates, true depths) of one closed-loop episode."""
    scene = Scene()
    camera = Intrinsics(scene.focal_px, scene.focal_px)
    servo = ready_servo(method, scene, camera)
    rng = np.random.default_rng(seed)
    T_wc = tasks.start_pose("t3", np.array([20.0]), scene)
    messages = []
    for k in range(steps):
        m = measure(scene, T_wc, NOISE_PX * rng.standard_normal((1,) + scene.goal_features.shape))
        x, y = camera.from_core(m.f_measured[0])
        msg = Features(k * int(1e9 / RATE_HZ), "camera_optical_frame", 0, k, x, y, m.z_true[0].copy())
        messages.append(msg)
        T_wc = move(T_wc, servo.decide(msg, msg.stamp).twist[None], 1.0 / RATE_HZ)
    return messages


def decide_cpu_ms(method: str, steps: int) -> float:
    """Best CPU time [ms] per Servo.decide over ROUNDS rounds of REPEATS replays of one episode."""
    scene = Scene()
    camera = Intrinsics(scene.focal_px, scene.focal_px)
    messages = episode_messages(method, steps)
    best = math.inf
    for _ in range(ROUNDS):
        servo = ready_servo(method, scene, camera)
        start = time.process_time()
        for episode in range(REPEATS):
            for msg in messages:
                servo.decide(Features(msg.stamp, msg.frame_id, episode, msg.iteration, msg.u, msg.v, msg.depth),
                             msg.stamp)
        best = min(best, (time.process_time() - start) / (REPEATS * len(messages)))
    return best * 1e3


def on_features_cpu_ms(method: str, steps: int) -> float:
    """Best CPU time [ms] per ControllerNode._on_features over ROUNDS rounds of REPEATS replays of one episode."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from vs_controllers.controller_node import ControllerNode
    from vs_graph import wire

    scene = Scene()
    camera = Intrinsics(scene.focal_px, scene.focal_px)
    messages = episode_messages(method, steps)
    context = Context()
    rclpy.init(context=context)
    overrides = {**SIMULATOR_PARAMETERS, "control_rate_hz": RATE_HZ, "success_px": 0.0, "use_sim_time": True,
                 "max_linear_speed": math.inf, "max_angular_speed": math.inf}  # sim time 0: no message is stale
    try:
        node = ControllerNode(method, context=context,
                              parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        node.servo.set_intrinsics(camera)
        node.servo.set_goal(*camera.from_core(scene.goal_features), scene.goal_depths)
        best = math.inf
        for r in range(ROUNDS):
            data = [wire.encode_features(m.stamp, m.frame_id, r * REPEATS + episode, m.iteration, m.u, m.v, m.depth)
                    for episode in range(REPEATS) for m in messages]
            start = time.process_time()
            for d in data:
                node._on_features(d)
            best = min(best, (time.process_time() - start) / len(data))
        codes = {answer.code for answer in node.servo._answers.values()}
        if codes != {0}:
            raise RuntimeError(f"the node answered with codes {codes}, not only OK: not the servo's path")
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return best * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="*", default=["ibvs", "pcsh", "2.5d", "kd"])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--node", action="store_true", help="ControllerNode._on_features instead of Servo.decide")
    args = ap.parse_args()
    what, measure_ms = ("ControllerNode._on_features", on_features_cpu_ms) if args.node else ("Servo.decide", decide_cpu_ms)
    print(f"{what}, task t3 20 deg, noise {NOISE_PX} px, true depth, {args.steps} messages x {REPEATS}, "
          f"best of {ROUNDS}: CPU ms per message")
    for method in args.methods:
        print(f"{method:>6} {measure_ms(method, args.steps):8.4f}", flush=True)


if __name__ == "__main__":
    main()

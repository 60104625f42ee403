"""CPU time of a controller's decision per feature message (vs_controllers.servo.Servo.decide), no ROS.

For each method: one closed-loop episode of task t3 20 deg with 0.5 px of noise and true depth (the free
camera moved by each answer, as in lockstep), its feature messages recorded, then replayed to a fresh
run REPEATS times; the figure is CPU seconds (time.process_time) per message, the best of ROUNDS rounds.
Graph settings: the simulator's parameters, no speed limits (the graph engine's), success_px 0 (every
message steps the law). The node adds decoding and publishing to this (bench_graph.py's latency).

    python benchmarks/bench_controller.py [--methods ibvs pcsh 2.5d kd] [--steps 300]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="*", default=["ibvs", "pcsh", "2.5d", "kd"])
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    print(f"Servo.decide, task t3 20 deg, noise {NOISE_PX} px, true depth, {args.steps} messages x {REPEATS}, "
          f"best of {ROUNDS}: CPU ms per message")
    for method in args.methods:
        print(f"{method:>6} {decide_cpu_ms(method, args.steps):8.4f}", flush=True)


if __name__ == "__main__":
    main()

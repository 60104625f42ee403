"""CPU time of the metrics node per lockstep step: its callbacks on one measurement's messages.

A ``MetricsNode`` (private context, no executor) is handed one episode's messages as the composed graph
delivers them (features_true, camera_pose, scene_markers, features, then cmd_twist and the controller's
status), as the raw bytes the simulator and the controller publish (vs_graph.wire), by calling its
subscription callbacks directly: what is measured is the node's own work (the join, the halt criteria,
its episode_progress publish, the bag writes with ``--bag``), not rclpy's deliveries. Every step's bytes
are built before the clock starts. "CPU" is ``time.process_time`` per step, best of ``--repeats`` episodes.
Run: ``python benchmarks/bench_metrics_step.py [--steps N] [--repeats R] [--bag]``; record the figures in
benchmarks/README.md ("The metrics node per step").
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402


def episode(steps: int, seed: int, markers: bool):
    """(EpisodeInfo, goal FeaturePoints, CameraInfo, [(callback name, kind, bytes), ...] per step)."""
    from vs_interfaces.msg import ControllerStatus, EpisodeInfo, FeaturePoints

    from vs_core.geometry import axis_rotation
    from vs_core.scene import Scene
    from vs_graph import wire
    from vs_graph.convert import Intrinsics, fill_points, period_ns, quaternion_from_matrix, to_stamp

    rng = np.random.default_rng(seed)
    scene = Scene()
    goal_f, goal_z = scene.goal_features, scene.goal_depths
    t0, dt = 1_000_000_000, period_ns(32.0)
    info = EpisodeInfo(episode=seed, method="ibvs", task="t3", value=20.0, noise_px=0.5, depth_mode="true",
                       max_iterations=steps - 1, success_px=1e-12, steady_px=1e-15, rate_hz=32.0, lockstep=True,
                       platform="free", scene_markers=markers)
    info.header.stamp = to_stamp(t0)
    goal_msg = fill_points(FeaturePoints(), goal_f[:, 0], goal_f[:, 1], goal_z)
    camera = Intrinsics(780.0, 780.0).to_msg("camera_optical_frame")
    lines = [wire.Lines("path", 0, wire.LINE_STRIP, 0.01, (1.0, 0.0, 0.0, 1.0), rng.normal(size=(64, 3)))]
    out = []
    for k in range(steps):
        stamp = t0 + k * dt
        decay = np.exp(-k / (steps / 5.0))
        f = goal_f + decay * rng.normal(0, 40, goal_f.shape)
        meas = f + rng.normal(0, 0.5, f.shape)
        q = quaternion_from_matrix(axis_rotation("z", 0.3 * decay))
        step = [("_on_points", "features_true", wire.encode_features(stamp, "camera", seed, k, f[:, 0], f[:, 1],
                                                                    goal_z)),
                ("_on_stamped", "pose", wire.encode_pose(stamp, "goal", (0.0, 0.1 * decay, -0.2 * decay), q))]
        if markers:
            step.append(("_on_stamped", "markers", wire.encode_marker_array(stamp, "goal", lines)))
        step += [("_on_measured", None, wire.encode_features(stamp, "camera", seed, k, meas[:, 0], meas[:, 1])),
                 ("_on_stamped", "twist", wire.encode_twist_stamped(stamp, "camera", rng.normal(0, 0.1, 6))),
                 ("_on_stamped", "status", wire.encode_status(stamp, "camera", ControllerStatus.OK, 0, "ibvs", seed,
                                                               k, 1.0, ""))]
        out.append(step)
    return info, goal_msg, camera, out


def run(steps: int, repeats: int, bag: bool, markers: bool) -> float:
    """Best CPU seconds per step over ``repeats`` episodes."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from vs_metrics.metrics_node import MetricsNode

    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    best = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        node = MetricsNode(context=context, parameter_overrides=[Parameter("record", value=bag),
                                                                  Parameter("bag_dir", value=tmp)])
        try:
            for r in range(repeats):
                info, goal, camera, messages = episode(steps, r, markers)
                node._on_goal(goal)
                node._on_camera_info(camera)
                node._on_episode(info)
                calls = [[(getattr(node, name), kind, data) for name, kind, data in step] for step in messages]
                t0 = time.process_time()
                for step in calls:
                    for callback, kind, data in step:
                        if kind is None:
                            callback(data)
                        else:
                            callback(kind, data)
                cpu = time.process_time() - t0
                assert node.results and node.results[-1].episode == r, "the episode did not end"
                assert node.results[-1].iterations == steps - 1, node.results[-1]
                best = min(best, cpu / steps)
        finally:
            node.destroy_node()
            rclpy.shutdown(context=context)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--bag", action="store_true", help="record each episode's bag (GraphOptions.bag_dir)")
    parser.add_argument("--no-markers", action="store_true", help="without scene_markers")
    args = parser.parse_args()
    cpu = run(args.steps, args.repeats, args.bag, not args.no_markers)
    print(f"metrics node: {cpu * 1e3:.3f} ms CPU per step (bag {'on' if args.bag else 'off'}, "
          f"markers {'off' if args.no_markers else 'on'}, {args.steps} steps, best of {args.repeats}; "
          f"load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()

"""Perception on one core: marker detection latency per image, rendering, the Image message round
trip, and the image loop's steps per second.

Detection latency is what detector_node spends on one frame (``DetectorStatus.processing_ms``):
sensor_msgs/Image -> grey array (image_conversion), cv2.aruco detection with cornerSubPix, the edge
fit, the corner depths and the features, for rendered frames of 200 poses (the target anywhere on
the sensor, 0.5 to 2.4 m away), at 640 x 480 and 1024 x 1024 (focal length 780 px for both). The
image loop runs whole lockstep episodes in one process (vs_orchestrator.image_loop: simulator,
camera, detector, controller and metrics nodes in one executor), so its steps/s include rendering,
DDS transport of the 1 MB images and every node's work; the library loop is render -> detect ->
control law -> integrate with no ROS at all.

The process is pinned to one CPU and OpenCV to one thread. Per-frame figures are CPU time of the
thread (time.thread_time: what a frame costs one core, whatever else the machine runs), with the
wall-clock median beside them; loop figures are steps per wall-clock second and per CPU second of
the whole process (every thread, DDS's included). Run: `make bench` or
`python benchmarks/bench_perception.py [--quick]` (in `source scripts/ros-env.sh`). Record the
printed tables in benchmarks/README.md.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import argparse
import time

import cv2
import numpy as np

from vs_core import control, engine, gains, tasks
from vs_core.geometry import make_pose, se3_exp, so3_exp
from vs_core.scene import Scene
from vs_graph.image_conversion import array_to_image, image_to_mono8
from vs_perception.detect import DetectorConfig, MarkerDetector, corner_depths
from vs_sim.render import Appearance, MarkerRenderer, Sensor

CAMERA_HZ = 30.0
SIZES = ((640, 480), (1024, 1024))
NOISY = Appearance(noise_sigma=4.0, blur_sigma_px=0.8)


def pin_to_one_core() -> str:
    cpu = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)
    return f"cpu {cpu}, cv2 threads {cv2.getNumThreads()}"


def poses_on(sensor: Sensor, n: int, seed: int = 3) -> list[np.ndarray]:
    """n poses whose target lies on ``sensor`` (12 px from its border at least)."""
    renderer = MarkerRenderer(sensor=sensor)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        w = np.r_[rng.normal(scale=np.radians(20), size=2), rng.uniform(-np.pi, np.pi)]
        t = np.r_[rng.uniform(-0.15, 0.15, size=2), rng.uniform(-1.0, 0.9)]
        T = make_pose(so3_exp(w), t)
        xy, z = renderer.corners(T)
        if np.all(z > 0) and np.all(sensor.inside(xy, 12.0)):
            out.append(T)
    return out


def quantiles(samples: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    """(CPU median, CPU p99, CPU max, wall median) [ms] of (cpu, wall) samples [s]."""
    a = np.asarray(samples) * 1e3
    cpu, wall = a[:, 0], a[:, 1]
    return float(np.median(cpu)), float(np.percentile(cpu, 99)), float(np.max(cpu)), float(np.median(wall))


def timed(f, repeat: int = 1) -> list[tuple[float, float]]:
    """(thread CPU time, wall time) [s] of each of ``repeat`` calls of f."""
    out = []
    for _ in range(repeat):
        c, t = time.thread_time(), time.perf_counter()
        f()
        out.append((time.thread_time() - c, time.perf_counter() - t))
    return out


def node_work(detector: MarkerDetector, msg, K: np.ndarray, sensor: Sensor):
    """What detector_node does with one Image (but publishing)."""
    grey = image_to_mono8(msg)
    det = detector.detect(grey)
    if det.ok:
        corner_depths(det.corners, K, 0.1)
        sensor.to_core(det.corners)
    return det


def bench_detection(n: int) -> list[str]:
    rows = ["| image | images | refinement | detect: CPU median | p99 | max | node's work: CPU median | p99 | "
            "wall median | 30 Hz budget used (p99) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for width, height in SIZES:
        sensor = Sensor.centred(width, height)
        poses = poses_on(sensor, n)
        for appearance, label in ((Appearance(), "clean"), (NOISY, "noise 4 + blur 0.8")):
            renderer = MarkerRenderer(sensor=sensor, appearance=appearance)
            images = [renderer.render(T, seed=1, iteration=k) for k, T in enumerate(poses)]
            msgs = [array_to_image(im, "mono8") for im in images]
            for refinement in ("edges", "subpix"):
                detector = MarkerDetector(config=DetectorConfig(refinement=refinement))
                for im in images[:5]:
                    detector.detect(im)  # warm-up
                detect = [t for im in images for t in timed(lambda im=im: detector.detect(im))]
                work = [t for m in msgs for t in timed(lambda m=m: node_work(detector, m, sensor.K, sensor))]
                med, p99, worst, _ = quantiles(detect)
                wmed, wp99, _, wall = quantiles(work)
                rows.append(f"| {width} x {height}, {label} | {len(images)} | {refinement} | {med:.2f} ms | {p99:.2f} ms | "
                            f"{worst:.2f} ms | {wmed:.2f} ms | {wp99:.2f} ms | {wall:.2f} ms | "
                            f"{wp99 * CAMERA_HZ / 10:.0f} % |")
    return rows


def bench_render_and_transport(n: int) -> list[str]:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image

    rows = ["| image | render clean: CPU median / p99 | render noisy: CPU median / p99 | Image msg encode + "
            "serialise + deserialise + decode: CPU median / p99 |", "|---|---|---|---|"]
    for width, height in SIZES:
        sensor = Sensor.centred(width, height)
        poses = poses_on(sensor, n)
        clean, noisy = MarkerRenderer(sensor=sensor), MarkerRenderer(sensor=sensor, appearance=NOISY)
        rc = quantiles([t for T in poses for t in timed(lambda T=T: clean.render(T))])
        rn = quantiles([t for k, T in enumerate(poses) for t in timed(lambda T=T, k=k: noisy.render(T, 1, k))])
        image = clean.render(poses[0])

        def round_trip():
            msg = array_to_image(image, "mono8")
            image_to_mono8(deserialize_message(serialize_message(msg), Image))

        round_trip()
        rt = quantiles(timed(round_trip, n))
        rows.append(f"| {width} x {height} | {rc[0]:.2f} / {rc[1]:.2f} ms | {rn[0]:.2f} / {rn[1]:.2f} ms | "
                    f"{rt[0]:.2f} / {rt[1]:.2f} ms |")
    return rows


def library_loop(width: int, height: int, method: str, task: str, value: float, steps: int) -> tuple[float, float]:
    """Steps/s of render -> detect -> law -> integrate, no ROS (what the nodes do, minus transport)."""
    sensor = Sensor.centred(width, height)
    renderer, detector = MarkerRenderer(sensor=sensor), MarkerDetector()
    scene = Scene()
    law = control.make_law(method, engine.scene_goal(scene), gains.load_gains(method))
    T = tasks.start_pose(task, np.array([value]))
    state = law.initial_state((1,))
    start, cpu = time.perf_counter(), time.process_time()
    for k in range(steps):
        det = detector.detect(renderer.render(T[0], iteration=k))
        if not det.ok:
            raise RuntimeError(f"{method} {task} {value}: marker lost at step {k}")
        f = sensor.to_core(det.corners)[None]
        z = corner_depths(det.corners, sensor.K, scene.target_size_m)[None]
        out = law(f, z, state)
        state = out.state
        T = T @ se3_exp(out.twist)
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def bench_loops(quick: bool) -> list[str]:
    from vs_orchestrator.image_loop import UNSATURATED, ImageEpisode, run_episode

    os.environ.setdefault("ROS_DOMAIN_ID", "99")
    rows = ["| loop | image | episode | iterations | steps per wall s | steps per CPU s |", "|---|---|---|---|---|---|"]
    cases = [("ibvs", "t1", 30.0), ("pcsh", "t2", -0.5)]
    for width, height in SIZES:
        for method, task, value in cases:
            wall, cpu = library_loop(width, height, method, task, value, 20 if quick else 60)
            rows.append(f"| library (render, detect, law; no ROS) | {width} x {height} | {method} {task} {value:g} | "
                        f"{20 if quick else 60} | {wall:.0f} | {cpu:.0f} |")
    for width, height in SIZES:
        for method, task, value in cases:
            for kind in ("single", "events"):
                ep = ImageEpisode(method, task, value, width=width, height=height, controller=UNSATURATED)
                cpu = time.process_time()
                result = run_episode(ep, executor_kind=kind)
                cpu = time.process_time() - cpu  # set-up included: an upper bound per step
                rows.append(f"| nodes in one process, lockstep ({kind} executor) | {width} x {height} | "
                            f"{method} {task} {value:g} | {result.row['iterations']} | {result.steps_per_s:.0f} | "
                            f">= {(result.row['iterations'] + 1) / cpu:.0f} |")
            if quick:
                break
    for method, task, value in cases[:1]:
        ep = ImageEpisode(method, task, value, features="sim", controller=UNSATURATED)
        cpu = time.process_time()
        result = run_episode(ep)
        cpu = time.process_time() - cpu
        rows.append(f"| the same nodes on the simulator's features (no camera, no detector) | - | "
                    f"{method} {task} {value:g} | {result.row['iterations']} | {result.steps_per_s:.0f} | "
                    f">= {(result.row['iterations'] + 1) / cpu:.0f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer images and episodes")
    args = parser.parse_args()
    where = pin_to_one_core()
    n = 40 if args.quick else 200
    print(f"# bench_perception ({where}; OpenCV {cv2.__version__}; numpy {np.__version__})\n")
    print("Detection latency per image [ms] (node's work = Image -> grey, detect, refine, depth, features):\n")
    print("\n".join(bench_detection(n)))
    print("\nRendering (camera_node) and the Image message round trip [ms]:\n")
    print("\n".join(bench_render_and_transport(n)))
    print("\nImage loop [steps/s]:\n")
    print("\n".join(bench_loops(args.quick)))


if __name__ == "__main__":
    main()

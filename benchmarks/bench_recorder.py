"""What the recorder's chunk cadence costs: ``vs_metrics.bag.EpisodeBag`` writing one episode's messages
with a chunk closed and flushed every N measurements, against one chunk per episode (no flush) and
rosbags' own MCAP writer (the recorder before it flushed). And why ``vs_metrics.bag.McapStorage`` packs
each message's MCAP records itself: the same bag through mcap's own Writer (tests/mcap_reference.py,
the recorder before; the same bytes, tests/test_bag_writer.py), and the metrics node's call, one
``write_measurement`` of a measurement's messages (restamped with its first stamp, as the node stamps
them).

The messages are those of a ``bagsynth.write_stream`` episode (features, features_true, camera_pose,
controller status, cmd_twist, episode_progress per measurement, as the metrics node records them),
written in their order with ``end_measurement()`` after each measurement's six
(``bagsynth.measurements_of``, ``bagsynth.record_like_the_metrics_node``). "write" is CPU time per
measurement (``time.process_time``, best of ``--repeats``), "size" the .mcap file, "read" the CPU time
of ``vs-bag``'s streaming read and join of the bag (``EpisodeStream``), per measurement. Run:
``make bench`` or ``python benchmarks/bench_recorder.py [--steps N]``; record the table in
benchmarks/README.md ("The recorder").
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def record(groups, path: Path, every: int) -> float:
    """CPU seconds to record ``groups`` with a chunk every ``every`` measurements."""
    from bagsynth import record_like_the_metrics_node
    from vs_metrics import bag as recorder

    recorder.MEASUREMENTS_PER_CHUNK = every
    t0 = time.process_time()
    record_like_the_metrics_node(groups, path)
    return time.process_time() - t0


def record_measurements(groups, path: Path, bag_class) -> float:
    """CPU seconds to record ``groups`` by one ``write_measurement`` each (a chunk every 8 measurements)
    with ``bag_class``: EpisodeBag, or the reference on mcap's Writer."""
    from mcap_reference import ReferenceBag
    from vs_metrics import bag as recorder

    recorder.MEASUREMENTS_PER_CHUNK = 8
    restamped = [(group[0][2], [(topic, msgtype, data) for topic, msgtype, _, data in group]) for group in groups]
    t0 = time.process_time()
    bag = ReferenceBag(path, 8) if bag_class is ReferenceBag else bag_class(path)
    for stamp, messages in restamped:
        bag.write_measurement(stamp, messages)
    bag.close()
    return time.process_time() - t0


def record_with_rosbags(groups, path: Path) -> float:
    """CPU seconds to write ``groups`` with rosbags' own MCAP writer (the recorder before: 1 MiB
    chunks, nothing on disk before the first)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from vs_graph.typestore import project_typestore

    t0 = time.process_time()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections = {}
    for group in groups:
        for topic, msgtype, stamp, data in group:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=project_typestore())
            writer.write(connections[topic], stamp, data)
    writer.close()
    return time.process_time() - t0


def read(path: Path) -> float:
    from vs_bag.read import find_bags
    from vs_bag.steps import EpisodeStream

    t0 = time.process_time()
    for _ in EpisodeStream(find_bags(path)[0]):
        pass
    return time.process_time() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="measurements of the episode")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the synthetic-bag writer is test code
    from bagsynth import measurements_of, write_stream

    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        src = tmp / "src"
        messages = write_stream(src, episodes=1, steps=args.steps)
        groups = measurements_of(src)
        n = len(groups)
        print(f"load average {os.getloadavg()[0]:.2f}; {n} measurements, {messages} messages")
        print("| chunk every | write [us/measurement] | size [bytes/measurement] | read [us/measurement] |")
        print("|---|---|---|---|")
        from mcap_reference import ReferenceBag
        from vs_metrics.bag import EpisodeBag

        for every in (1, 4, 8, 16, 64, 10**9, None, "ours", "mcap"):
            path = tmp / f"every{every}"
            writes, reads = [], []
            for _ in range(args.repeats):
                shutil.rmtree(path, ignore_errors=True)
                if every in ("ours", "mcap"):
                    writes.append(record_measurements(groups, path, EpisodeBag if every == "ours" else ReferenceBag))
                else:
                    writes.append(record_with_rosbags(groups, path) if every is None else record(groups, path, every))
                reads.append(read(path))
            size = next(path.glob("*.mcap")).stat().st_size
            label = {10**9: "episode (no flush)", None: "rosbags' writer (before)",
                     "ours": "8 measurements, write_measurement (the node)",
                     "mcap": "8 measurements, write_measurement on mcap's Writer"}.get(every, f"{every} measurements")
            print(f"| {label} | {min(writes) / n * 1e6:.1f} | {size / n:.0f} | {min(reads) / n * 1e6:.1f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

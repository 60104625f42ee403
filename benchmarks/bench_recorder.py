"""What the recorder's chunk cadence costs: ``vs_metrics.bag.EpisodeBag`` writing one episode's messages
with a chunk closed and flushed every N measurements, against one chunk per episode (no flush).

The messages are those of a ``bagsynth.write_stream`` episode (features, features_true, camera_pose,
controller status, cmd_twist, episode_progress per measurement, as the metrics node records them),
written in their order with ``end_measurement()`` after each measurement's six. "write" is CPU time per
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


def episode_messages(tmp: Path, steps: int) -> list[list[tuple[str, str, int, bytes]]]:
    """One episode's messages grouped by measurement: [(topic, type, log_ns, cdr)] per measurement
    (the first group also holds the episode's description)."""
    from mcap.reader import make_reader

    from bagsynth import write_stream

    src = tmp / "src"
    write_stream(src, episodes=1, steps=steps)
    groups: list[list] = [[]]
    with next(src.glob("*.mcap")).open("rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            if channel.topic == "/features" and groups[-1] and any(t == "/features" for t, *_ in groups[-1]):
                groups.append([])
            groups[-1].append((channel.topic, schema.name, message.log_time, message.data))
    return groups


def record(path: Path, groups, every: int) -> float:
    """CPU seconds to record ``groups`` with a chunk every ``every`` measurements."""
    from vs_metrics import bag as recorder

    recorder.MEASUREMENTS_PER_CHUNK = every
    t0 = time.process_time()
    bag = recorder.EpisodeBag(path)
    for group in groups:
        for topic, msgtype, stamp, data in group:
            bag.write(topic, msgtype, stamp, data)
        bag.end_measurement()
    bag.close()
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
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        groups = episode_messages(tmp, args.steps)
        n = len(groups)
        print(f"load average {os.getloadavg()[0]:.2f}; {n} measurements, {sum(map(len, groups))} messages")
        print("| chunk every | write [us/measurement] | size [bytes/measurement] | read [us/measurement] |")
        print("|---|---|---|---|")
        for every in (1, 4, 8, 16, 64, 10**9):
            path = tmp / f"every{every}"
            writes, reads = [], []
            for _ in range(args.repeats):
                shutil.rmtree(path, ignore_errors=True)
                writes.append(record(path, groups, every))
                reads.append(read(path))
            size = next(path.glob("*.mcap")).stat().st_size
            label = "episode (no flush)" if every == 10**9 else f"{every} measurements"
            print(f"| {label} | {min(writes) / n * 1e6:.1f} | {size / n:.0f} | {min(reads) / n * 1e6:.1f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Decode throughput and peak memory of ``vs-bag export`` on a generated bag of at least 100 MB.

The bag (rosbag2, MCAP storage, rosbags' writer: 1 MiB uncompressed chunks) holds the node graph's
topics of ``--episodes`` episodes of ``--steps`` measurements each (``bagsynth.write_stream``: features,
features_true, camera_pose, controller status, cmd_twist, episode_progress per measurement; episode
info, goal, camera info and result per episode). Each measurement runs in a fresh process, so its
peak RSS (``ru_maxrss``) is that of the command alone:

- ``export`` to Parquet and to CSV: the whole command (read, decode, join, write);
- ``read``: the same streaming read and join without writing (``EpisodeStream``), to separate the
  decoding from the table writer;
- ``rosbags``: rosbags' own reader and per-message deserialiser on the same file, as the reference.

Throughput: messages of the bag per second, and bag bytes on disk per second (MB = 10^6 bytes), by
wall time and by the process's CPU time (user + system; the figure that does not depend on what
else the machine runs).
Target (issue 6): >= 50 MB/s and < 200 MB peak. Run: ``make bench`` or
``python benchmarks/bench_bag.py [--quick] [--keep DIR]``; record the table in benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

CHILD = r"""
import json, resource, sys, time
mode, bag, out = sys.argv[1], sys.argv[2], sys.argv[3]
use0 = resource.getrusage(resource.RUSAGE_SELF)
cpu0 = use0.ru_utime + use0.ru_stime
t0 = time.perf_counter()
if mode == "export":
    from vs_bag.cli import main
    code = main(["export", bag, "--out", out])
    assert code == 0, code
elif mode == "read":
    from vs_bag.read import find_bags
    from vs_bag.steps import EpisodeStream, Steps
    rows = 0
    for b in find_bags(bag):
        for ev in EpisodeStream(b):
            if isinstance(ev, Steps):
                rows += len(ev)
elif mode == "rosbags":
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
elapsed = time.perf_counter() - t0
use = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"elapsed_s": elapsed, "cpu_s": use.ru_utime + use.ru_stime - cpu0, "peak_rss_mb": use.ru_maxrss / 1024}))
"""


def measure(mode: str, bag: Path, out: Path) -> dict:
    """Run one measurement in a fresh interpreter; its wall time (after start-up) and peak RSS."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, mode, str(bag), str(out)], capture_output=True, text=True)
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{mode} failed:\n{proc.stderr}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["process_s"] = total
    return result


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--steps", type=int, default=6000, help="measurements per episode")
    p.add_argument("--quick", action="store_true", help="a 10 MB bag, for a smoke run")
    p.add_argument("--keep", help="write the bag here (and keep it) instead of a temporary directory")
    p.add_argument("--no-rosbags", action="store_true", help="skip the (slow) rosbags reference")
    args = p.parse_args()
    if args.quick:
        args.episodes, args.steps = 4, 3000

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the synthetic-bag writer is test code
    from bagsynth import write_stream

    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_bag_"))
    tmp.mkdir(parents=True, exist_ok=True)
    bag = tmp / "large_bag"
    try:
        if bag.exists():
            shutil.rmtree(bag)
        t0 = time.perf_counter()
        messages = write_stream(bag, args.episodes, args.steps)
        gen_s = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(f"bag: {size / 1e6:.1f} MB, {messages} messages, {args.episodes} episodes x {args.steps} steps "
              f"(written in {gen_s:.1f} s)")
        load = os.getloadavg()[0]
        rows = []
        runs = [("export", "parquet"), ("export", "csv"), ("read", "")] + ([] if args.no_rosbags else [("rosbags", "")])
        for mode, kind in runs:
            out = tmp / f"steps.{kind or 'none'}"
            r = measure(mode, bag, out)
            label = f"{mode} {kind}".strip()
            rows.append((label, r))
            print(f"{label:<16} {r['elapsed_s']:7.2f} s  {messages / r['elapsed_s'] / 1e3:8.0f} k msg/s  "
                  f"{size / 1e6 / r['elapsed_s']:7.1f} MB/s  ({size / 1e6 / r['cpu_s']:.1f} MB per CPU-s)  "
                  f"peak RSS {r['peak_rss_mb']:6.1f} MB  (process incl. start-up {r['process_s']:.2f} s)")
            if out.exists():
                out.unlink()
        print()
        print(f"load average before the runs: {load:.2f} (2 cores: above ~1 the wall times include waiting)")
        print("| run | wall [s] | CPU [s] | messages/s | MB/s | MB per CPU-s | peak RSS [MB] |")
        print("|---|---|---|---|---|---|---|")
        for label, r in rows:
            print(f"| {label} | {r['elapsed_s']:.2f} | {r['cpu_s']:.2f} | {messages / r['elapsed_s']:,.0f} | "
                  f"{size / 1e6 / r['elapsed_s']:.1f} | {size / 1e6 / r['cpu_s']:.1f} | {r['peak_rss_mb']:.0f} |")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Wall time of the main job and of the paper's grid, end to end, as `make run` runs them.

Runs `vs-orchestrate sweep --config CONFIG --out TMP --no-progress` (a fresh directory, every core)
for configs/quick.yaml and configs/paper.yaml, and prints a Markdown table: episodes, the sweep alone,
the ablations, the figures, the whole command (sweep, ablations, figures, report), its CPU time over
all processes (what an idle machine divides by its cores) and the 1-minute load average after it. Run:
`make bench` or `python benchmarks/bench_sweep.py [--quick] [--keep DIR]`. Record the table in
benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUDGET_S = {"quick": 120.0, "paper": 600.0}


def run(config: str, out: Path) -> dict:
    start, cpu0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-m", "vs_orchestrator.cli", "sweep", "--config", str(REPO / config),
                           "--out", str(out), "--no-progress"], capture_output=True, text=True)
    total = time.perf_counter() - start
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    if proc.returncode:
        raise SystemExit(f"{config} failed ({proc.returncode}):\n{proc.stderr}")
    text = proc.stdout

    def seconds(pattern: str) -> float:
        m = re.search(pattern, text)
        return float(m.group(1)) if m else float("nan")

    return {
        "episodes": int(re.search(r"^(\d+) episodes ->", text, re.M).group(1)),
        "sweep": seconds(r"run now in ([\d.]+) s"),
        "ablations": seconds(r"ablations: \d+ in ([\d.]+) s"),
        "figures": seconds(r"figures: \d+ in ([\d.]+) s"),
        "n_figures": int(re.search(r"figures: (\d+) in", text).group(1)),
        "total": total,
        "cpu": cpu,
        "load": os.getloadavg()[0],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="only the quick config")
    p.add_argument("--keep", help="write the outputs under this directory instead of a temporary one")
    args = p.parse_args()
    names = ["quick"] if args.quick else ["quick", "paper"]
    print(f"{os.cpu_count()} cores, {sys.version.split()[0]}")
    print("| config | episodes | sweep [s] | ablations [s] | figures [s] (count) | whole command [s] | CPU [s] | "
          "load after | budget [s] |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep or tmp)
        failed = False
        for name in names:
            r = run(f"configs/{name}.yaml", root / name)
            ok = r["total"] <= BUDGET_S[name]
            failed |= not ok
            print(f"| {name} | {r['episodes']} | {r['sweep']:.1f} | {r['ablations']:.1f} | {r['figures']:.1f} "
                  f"({r['n_figures']}) | {r['total']:.1f} | {r['cpu']:.0f} | {r['load']:.1f} | "
                  f"{BUDGET_S[name]:.0f}{'' if ok else ' EXCEEDED'} |", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Helpers of the vs-bag tests: the installed command run as a user runs it."""
from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VS_BAG = ROOT / ".venv" / "bin" / "vs-bag"


def run_vs_bag(*argv, env=None, timeout: float = 300) -> subprocess.CompletedProcess:
    """``vs-bag ARGV`` in a fresh process (exit code, stdout, stderr as text)."""
    return subprocess.run([str(VS_BAG), *map(str, argv)], capture_output=True, text=True, timeout=timeout, env=env)

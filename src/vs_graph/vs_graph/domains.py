"""ROS domains held by a lock file each, so that graph runs and test sessions on one host never share one.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` every process of the host on a domain sees every other:
two graph runs, or two test sessions, on the same ``ROS_DOMAIN_ID`` would answer each other's messages.
Each claimant takes a free domain by an exclusive ``flock`` on ``LOCK_DIR/<domain>.lock``; the lock goes
when its file is closed or its process dies. No rclpy here (the test session's conftest imports it).
"""

from __future__ import annotations

import fcntl
import tempfile
from collections.abc import Iterable
from pathlib import Path

GRAPH_DOMAINS = (*range(215, 233), *range(101, 0, -1))
"""Claimed by the graph engine, in order: 215-232 first (above the ephemeral port range), then 101 down."""
TEST_DOMAINS = tuple(range(1, 101))
"""Claimed by the tests' ``ros_domain_id`` fixture, from 1 up (the graph engine takes these last)."""
LOCK_DIR = (Path("/tmp") if Path("/tmp").is_dir() else Path(tempfile.gettempdir())) / "vs-graph-domains"
"""Host-wide, as a domain is: not under TMPDIR, which a process may set for itself alone."""


class DomainsBusy(RuntimeError):
    """Fewer free domains than asked for."""


def claim(n: int, candidates: Iterable[int]) -> tuple[list[int], list]:
    """The first ``n`` free domains of ``candidates`` and their lock files (close them to release)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = tuple(candidates)
    domains, locks = [], []
    for domain in candidates:
        fh = open(LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        domains.append(domain)
        locks.append(fh)
        if len(domains) == n:
            return domains, locks
    for fh in locks:
        fh.close()
    raise DomainsBusy(f"no {n} free ROS domains among {len(candidates)} (other graph runs or test sessions hold them)")

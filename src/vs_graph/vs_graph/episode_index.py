"""Episode and measurement index of a camera frame, from its stamp (no ROS).

An Image carries no episode or iteration, but the simulator announces each episode on ``episode``
(vs_interfaces/EpisodeInfo: the stamp of measurement 0, the measurement rate, lockstep or not). In
lockstep it stamps measurement k exactly stamp_0 + k / rate_hz (docs/node-graph.md "Lockstep"), so
a frame's index is ``round((stamp - stamp_0) * rate_hz)``, whatever was dropped or resent. At a
fixed rate the stamps are wall-clock times, so frames stamped from stamp_0 on are numbered in
arrival order: after a lost frame that is no longer the simulator's index, and only the stamp says
which measurement a frame is (the metrics node pairs by stamp). Without an announcement (a real
camera), frames are episode 0, numbered in arrival order from 0.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


class EpisodeIndex:
    """Maps frame stamps [ns] to (episode, iteration)."""

    def __init__(self) -> None:
        self.episode = 0
        self.seed: int | None = None
        self._stamp0_ns: int | None = None
        self._period_ns: int | None = None
        self._count = 0

    def start(self, episode: int, stamp0_ns: int, rate_hz: float, lockstep: bool, seed: int | None = None) -> None:
        """A new episode whose measurement 0 has stamp ``stamp0_ns``, ``rate_hz`` measurements per second
        (<= 0: unknown), stamped exactly k / rate_hz apart when ``lockstep``, with noise stream ``seed``."""
        self.episode = int(episode)
        self.seed = seed
        self._stamp0_ns = int(stamp0_ns)
        self._period_ns = int(round(NS_PER_S / rate_hz)) if lockstep and rate_hz > 0 else None
        self._count = 0

    def index(self, stamp_ns: int) -> tuple[int, int] | None:
        """(episode, iteration) of the frame stamped ``stamp_ns``; None for a frame stamped before the
        episode's measurement 0 (a late frame of an earlier episode)."""
        if self._stamp0_ns is not None and stamp_ns < self._stamp0_ns:
            return None
        if self._period_ns is not None:
            return self.episode, int(round((stamp_ns - self._stamp0_ns) / self._period_ns))
        count = self._count
        self._count += 1
        return self.episode, count

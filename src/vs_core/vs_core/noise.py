"""Measurement noise with one reproducible random stream per episode (docs/spec.md "Noise").

Each episode has a 64-bit stream seed derived from what identifies it (``episode_seed``).
Its draw at iteration k is a pure function of (seed, k), from a counter-based generator
(the SplitMix64 output function over a counter, Steele et al. 2014, then Box-Muller), so
an episode's noise never depends on the other episodes in its batch, on batch order or on
how many draws happened before: batch engine, node and replay all see the same noise.
"""

from __future__ import annotations

import hashlib

import numpy as np

MAX_NOISE_PX = 100.0
"""Largest noise standard deviation [px] (docs/spec.md "Bounds of the inputs"): about twice the target's
image at the goal (56 px), where the features no longer say anything about the pose."""

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def check_noise_px(noise_px) -> np.ndarray:
    """``noise_px`` (any shape) [px] as a float array; ValueError naming the first value outside
    [0, ``MAX_NOISE_PX``] (NaN and inf included)."""
    noise_px = np.asarray(noise_px, dtype=float)
    bad = ~((noise_px >= 0.0) & (noise_px <= MAX_NOISE_PX))
    if bad.any():
        raise ValueError(f"noise_px = {float(noise_px[bad].flat[0])!r} px is outside [0, {MAX_NOISE_PX:g}] px")
    return noise_px


def episode_seed(base_seed: int, method: str, task: str, value: float, noise_px: float, depth_mode: str, trial: int) -> int:
    """Stream seed (uint64 as int) of one episode, from its identifying fields."""
    key = f"{int(base_seed)}|{method}|{task}|{float(value)!r}|{float(noise_px)!r}|{depth_mode}|{int(trial)}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")


def _mix(x: np.ndarray) -> np.ndarray:
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def standard_normal(seeds: np.ndarray, iteration: np.ndarray | int, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal draws (B, *shape) for streams ``seeds`` (B,) at ``iteration`` (B,) or scalar.

    Draws of one (seed, iteration) are the same whatever else is in the batch.
    """
    seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
    iteration = np.broadcast_to(np.asarray(iteration, dtype=np.uint64), seeds.shape)
    n = int(np.prod(shape))
    n_pairs = (n + 1) // 2
    key = _mix(seeds)
    counter = iteration[:, None] * np.uint64(2 * n_pairs) + np.arange(2 * n_pairs, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        bits = _mix(key[:, None] + (counter + np.uint64(1)) * _GAMMA)
    uniform = (bits >> np.uint64(11)).astype(float) * 2.0**-53
    u1 = 1.0 - uniform[:, :n_pairs]
    u2 = uniform[:, n_pairs:]
    radius = np.sqrt(-2.0 * np.log(u1))
    z = np.concatenate([radius * np.cos(2.0 * np.pi * u2), radius * np.sin(2.0 * np.pi * u2)], axis=1)
    return z[:, :n].reshape((seeds.shape[0],) + tuple(shape))

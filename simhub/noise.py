"""Counter-based random numbers: every draw is a pure function of (seed, episode, step, fish, channel).

No generator state is carried, so environment b of a batch draws exactly what a single
environment with the same seed draws, a fish's noise does not change when others join, and
a recorded run can regenerate the noise of any step. The mixer is SplitMix64's finaliser.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = 0x9E3779B97F4A7C15
_MIX_1 = 0xBF58476D1CE4E5B9
_MIX_2 = 0x94D049BB133111EB
_STEP_SALT = 0xD1B54A32D192ED03
_LANE_SALT = 0x8CB92BA72F3D8DD7

RESET_STEP = 2**63
"""The step key used for draws at episode start (never a real step index)."""
EPISODE_LANE = 2**32
"""The fish key used for per-environment draws (the episode's radius)."""


def mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on a uint64 array (wrapping arithmetic)."""
    z = np.asarray(z, dtype=np.uint64)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX_1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX_2)
    return z ^ (z >> np.uint64(31))


def step_keys(seeds: np.ndarray, episodes: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """One uint64 key per environment for this (seed, episode, step)."""
    seeds = np.asarray(seeds, dtype=np.uint64)
    k = mix64(mix64(seeds + np.uint64(_GOLDEN)) ^ (np.asarray(episodes, dtype=np.uint64) * np.uint64(_GOLDEN)))
    return mix64(k ^ (np.asarray(steps, dtype=np.uint64) * np.uint64(_STEP_SALT) + np.uint64(_GOLDEN)))


def lane_keys(fish_ids: np.ndarray, channels: tuple[int, ...]) -> np.ndarray:
    """One uint64 key per (fish, channel), shape (N, C)."""
    ids = np.asarray(fish_ids, dtype=np.uint64)[:, None]
    ch = np.asarray(channels, dtype=np.uint64)[None, :]
    return mix64(ids * np.uint64(_LANE_SALT) + ch * np.uint64(_GOLDEN) + np.uint64(1))


def uniforms(step_key: np.ndarray, lane_key: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) draws of shape (B, N, C) from (B,) step keys and (N, C) lane keys."""
    h = mix64(step_key[:, None, None] ^ lane_key[None, :, :])
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53)


def box_muller(u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two independent standard normals from two uniform [0, 1) arrays."""
    radius = np.sqrt(-2.0 * np.log1p(-u1))
    angle = 2.0 * np.pi * u2
    return radius * np.cos(angle), radius * np.sin(angle)

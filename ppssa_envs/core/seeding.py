"""Per-episode random numbers: every episode's draws are a function of its seed alone.

That is what makes common random numbers free: the same episode seed is the same episode in any
batch, under any ordering, through the PettingZoo env and through the batch core.
"""

from __future__ import annotations

import numpy as np

from ppssa_envs.core.validation import SEED_MAX, check_seed

__all__ = ["episode_uniforms", "derived_seed"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def episode_uniforms(seeds: np.ndarray, count: int) -> np.ndarray:
    """``count`` uniforms in [0, 1) per seed, ``(len(seeds), count)``, by SplitMix64.

    SplitMix64 (Steele, Lea & Flood 2014; the seeder of Java's SplittableRandom and of xoshiro)
    is a counter-based generator: draw ``j`` of seed ``s`` is a fixed mix of ``s + (j+1)·γ``, so a
    batch of episodes is drawn in a few vectorised integer operations, each episode from its own
    seed only.
    """
    with np.errstate(over="ignore"):  # the arithmetic is meant to wrap modulo 2**64
        counter = np.arange(1, count + 1, dtype=np.uint64)
        x = seeds.astype(np.uint64)[:, None] + counter * _GOLDEN
        x = (x ^ (x >> np.uint64(30))) * _MIX1
        x = (x ^ (x >> np.uint64(27))) * _MIX2
        x = x ^ (x >> np.uint64(31))
    return (x >> np.uint64(11)).astype(np.float64) * 2.0**-53


def derived_seed(seed: int, scale: int = 1, offset: int = 0) -> int:
    """The seed ``seed * scale + offset`` taken modulo ``2**63``: always a valid seed (in
    ``[0, SEED_MAX]``), whatever seed in that range the user gave.

    Plain arithmetic on a large ``--seed`` leaves the range (and the error then names a seed the
    user never typed); the modulus keeps it in. Where the arithmetic stays in range the result is
    the plain one, so derived seeds of the seeds used so far are unchanged. With an odd ``scale``
    the map is a bijection of the range: distinct seeds derive distinct seeds.
    """
    check_seed("seed", seed, allow_none=False)
    return (int(seed) * int(scale) + int(offset)) % (SEED_MAX + 1)

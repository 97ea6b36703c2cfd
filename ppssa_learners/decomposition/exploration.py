"""Exploration by "a random change in the optimal architecture" (paper §III)."""

from __future__ import annotations

import numpy as np

__all__ = ["random_change"]


def random_change(ordering: tuple[int, ...], n_behaviors: int, rng: np.random.Generator) -> tuple[int, ...]:
    """The paper's exploration, "a random change in the optimal architecture".

    Swaps two randomly chosen layers; when ``m < n`` it may instead (with the probability that a
    uniformly drawn second behaviour is one not in ``T``) put an unused behaviour in a random
    layer. Always returns a different ordering when one exists.
    """
    layers = list(ordering)
    m = len(layers)
    if m == 1 and n_behaviors == 1:
        return tuple(layers)
    unused = [b for b in range(n_behaviors) if b not in layers]
    layer = int(rng.integers(m))
    # choose the "other" element uniformly among the other m-1 layers and the unused behaviours
    other = int(rng.integers(m - 1 + len(unused)))
    if other < m - 1:
        partner = other if other < layer else other + 1
        layers[layer], layers[partner] = layers[partner], layers[layer]
    else:
        layers[layer] = unused[other - (m - 1)]
    return tuple(layers)

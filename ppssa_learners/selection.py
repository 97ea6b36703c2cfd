"""Greedy architecture selection for ZO and FO: score candidate orderings, take the best.

The scores are the paper's value decompositions of ``V_T`` (4):

* ZO literal (11): ``Σ_i V[i, T(i)] · P(L_i)``, ``P(L_i)`` the observed layer frequencies.
* ZO weighted: ``Σ_s p(s) · V[c, T(c)]``, ``c`` the layer that would control under ``T`` in the
  observed activation pattern ``s``.
* FO literal (22): ``Σ_i (V[T(i), 0] + Σ_{q > i} V[T(i), T(q)]) · P(L_i)`` — the paper's
  unweighted sum over every lower behaviour.
* FO weighted: ``Σ_s p(s) · V[T(c), T(q)]`` with ``c`` the controlling and ``q`` the next active
  layer under ``T`` in pattern ``s`` (``V[·, 0]`` when none is next).

Here FO tables are ``(n, n + 1)``: column 0 is "nobody else active" (``V_i0``, (19)), column
``j + 1`` is ``V_{i>j}`` (16).

Selection enumerates every ordering (fine for the lifting task's 120); ties go to the lowest
ordering index, so selection is deterministic.
"""

from __future__ import annotations

import numpy as np

from ppssa_envs.orderings import all_orderings
from ppssa_envs.ppssa import arbitrate

__all__ = [
    "zo_literal_scores",
    "zo_weighted_scores",
    "fo_literal_scores",
    "fo_weighted_scores",
    "best_ordering",
]


def _layers_under(orderings: np.ndarray, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controlling and next active layer of every ordering (K, m) in every pattern (U, n)."""
    active = np.broadcast_to(patterns, (orderings.shape[0],) + patterns.shape)
    return arbitrate(active, orderings)  # (K, U) each


def zo_literal_scores(values: np.ndarray, layer_probs: np.ndarray, orderings: np.ndarray) -> np.ndarray:
    """(11) for every ordering: ``values`` (m, n), ``layer_probs`` (m,), ``orderings`` (K, m)."""
    m = orderings.shape[1]
    return (values[np.arange(m), orderings] * layer_probs).sum(axis=1)


def zo_weighted_scores(values: np.ndarray, patterns: np.ndarray, probs: np.ndarray,
                       orderings: np.ndarray) -> np.ndarray:
    """Σ_s p(s) V[c(T, s), T(c)]; patterns in which no layer of T is active contribute 0."""
    ctrl, _ = _layers_under(orderings, patterns)
    behavior = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    contribution = np.where(ctrl >= 0, values[np.maximum(ctrl, 0), behavior], 0.0)
    return contribution @ probs


def fo_literal_scores(values: np.ndarray, layer_probs: np.ndarray, orderings: np.ndarray) -> np.ndarray:
    """(22) for every ordering: ``values`` (n, n+1), ``layer_probs`` (m,), ``orderings`` (K, m)."""
    upper = orderings[:, :, None]  # T(i)
    lower = orderings[:, None, :] + 1  # column of T(q)
    pair = values[upper, lower]  # (K, m, m): V[T(i), T(q)]
    m = orderings.shape[1]
    below = np.triu(np.ones((m, m), dtype=bool), k=1)  # q > i
    per_layer = values[orderings, 0] + (pair * below).sum(axis=2)
    return (per_layer * layer_probs).sum(axis=1)


def fo_weighted_scores(values: np.ndarray, patterns: np.ndarray, probs: np.ndarray,
                       orderings: np.ndarray) -> np.ndarray:
    """Σ_s p(s) V[T(c), T(q)] (column 0 when nobody is next active)."""
    ctrl, nxt = _layers_under(orderings, patterns)
    top = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    column = np.where(nxt >= 0, np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
    contribution = np.where(ctrl >= 0, values[top, column], 0.0)
    return contribution @ probs


def best_ordering(scores: np.ndarray, n_behaviors: int, n_layers: int) -> tuple[int, ...]:
    """The ordering with the highest score (the lowest index among ties)."""
    return tuple(int(x) for x in all_orderings(n_behaviors, n_layers)[int(np.argmax(scores))])

"""The selection rules of the ZO and FO learners: the decomposed value of candidate orderings.

The paper's decompositions of ``V_T`` (4), each a function of the learner's table and of what it
has seen of the activation patterns (``docs/design.md`` §5 says which reading is the default and
why):

* ZO, (11): ``Σ_i V[i, T(i)] · P(L_i controls)``;
* FO, (22): ``Σ_i (V[T(i), 0] + Σ_{q > i} V[T(i), T(q)]) · P(L_i controls)``.

``P(L_i controls)`` sits inside ``argmax_T``, so it depends on the candidate ``T``. Three readings:

* ``"conditional"`` (the default): ``P(L_i controls | T)``, estimated from the observed activation
  patterns (every behaviour's predicate is recorded at every step, whatever ordering ran), each
  arbitrated under ``T``: ``Σ_s p(s) · term(c(T, s))`` with ``c`` the layer that would control.
  FO keeps (22)'s printed unweighted sum over the lower behaviours. For ZO there is no inner sum,
  so ``"weighted"`` is the same rule.
* ``"pooled"``: ``P(L_i)`` as one frequency per layer, pooled over every ordering tried
  (independent of ``T``).
* ``"weighted"`` (FO): the inner sum of (18) weighted too, by how often each lower behaviour is
  the next active one: ``Σ_s p(s) V[T(c), T(q)]`` with ``q`` the next active layer under ``T``.

FO tables are ``(n, n + 1)``: column 0 is "nobody else active" (``V_i0``, (19)), column ``j + 1``
is ``V_{i>j}`` (16). ZO tables are ``(m, n)``.
"""

from __future__ import annotations

import math

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate

__all__ = [
    "READINGS",
    "zo_pooled_scores",
    "zo_conditional_scores",
    "fo_pooled_scores",
    "fo_conditional_scores",
    "fo_weighted_scores",
    "layers_under",
    "best_index",
]

#: the readings of ``P(L_i controls)`` the learners accept (``selection=``)
READINGS = ("conditional", "pooled", "weighted")
_MAX_ENUMERATION = 1_000_000


def layers_under(orderings: np.ndarray, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controlling and next active layer of every ordering (K, m) in every pattern (U, n)."""
    patterns = np.asarray(patterns, dtype=bool)
    if _is_enumeration(orderings, patterns.shape[1]):
        return _enumerated_layers(patterns.shape[1], orderings.shape[1], patterns)
    active = np.broadcast_to(patterns, (orderings.shape[0],) + patterns.shape)
    return arbitrate(active, orderings)  # (K, U) each


def _is_enumeration(orderings: np.ndarray, n: int) -> bool:
    """Whether ``orderings`` is every ordering of its length in index order."""
    if orderings.ndim != 2 or not 1 <= orderings.shape[1] <= n:
        return False
    total = math.perm(n, orderings.shape[1])
    if orderings.shape[0] != total or total > _MAX_ENUMERATION:
        return False
    reference = all_orderings(n, orderings.shape[1])
    return orderings is reference or np.array_equal(orderings, reference)


def _enumerated_layers(n: int, m: int, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arbitrate` of every ordering of ``m`` out of ``n`` (index order) in every pattern.

    Walks the prefix tree of the lexicographic enumeration: the orderings that share a prefix
    share what it decided (controlling / next active layer so far) in every pattern, so each
    layer costs one pass over the prefixes of that length instead of one over all orderings.
    Returns int8 arrays ``(n!/(n-m)!, U)``, equal to arbitrate()'s.
    """
    active_t = np.ascontiguousarray(patterns.T)  # (n, U)
    n_patterns = active_t.shape[1]
    ctrl = np.full((1, n_patterns), -1, dtype=np.int8)
    nxt = np.full((1, n_patterns), -1, dtype=np.int8)
    remaining = np.arange(n)[None, :]  # behaviours not yet placed, per prefix, ascending
    for layer in range(m):
        prefixes, r = remaining.shape
        act = active_t[remaining]  # (P, r, U): the child's new behaviour in each pattern
        c, q = ctrl[:, None, :], nxt[:, None, :]
        unset = c < 0
        here = np.int8(layer)
        new_ctrl = np.where(act & unset, here, c)
        new_next = np.where(act & ~unset & (q < 0), here, q)
        ctrl = new_ctrl.reshape(prefixes * r, n_patterns)
        nxt = new_next.reshape(prefixes * r, n_patterns)
        if layer + 1 < m:
            keep = np.nonzero(~np.eye(r, dtype=bool))[1].reshape(r, r - 1)  # child t drops t
            remaining = remaining[:, keep].reshape(prefixes * r, r - 1)
    return ctrl, nxt


def zo_pooled_scores(values: np.ndarray, layer_probs: np.ndarray, orderings: np.ndarray) -> np.ndarray:
    """(11) with the pooled frequencies ``P(L_i)``: ``values`` (m, n), ``layer_probs`` (m,), ``orderings`` (K, m)."""
    m = orderings.shape[1]
    return (values[np.arange(m), orderings] * layer_probs).sum(axis=1)


def zo_conditional_scores(values: np.ndarray, patterns: np.ndarray, probs: np.ndarray,
                       orderings: np.ndarray) -> np.ndarray:
    """(11) with ``P(L_i controls | T)``: Σ_s p(s) V[c(T, s), T(c)]; patterns in which no layer of T is active contribute 0."""
    ctrl, _ = layers_under(orderings, patterns)
    behavior = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    contribution = np.where(ctrl >= 0, values[np.maximum(ctrl, 0), behavior], 0.0)
    return contribution @ probs


def fo_pooled_scores(values: np.ndarray, layer_probs: np.ndarray, orderings: np.ndarray) -> np.ndarray:
    """(22) with the pooled frequencies ``P(L_i)``: ``values`` (n, n+1), ``layer_probs`` (m,), ``orderings`` (K, m)."""
    return (_fo_layer_values(values, orderings) * layer_probs).sum(axis=1)


def _fo_layer_values(values: np.ndarray, orderings: np.ndarray) -> np.ndarray:
    """(18) per layer: ``V[T(i), 0] + Σ_{q > i} V[T(i), T(q)]``, shape (K, m)."""
    upper = orderings[:, :, None]  # T(i)
    lower = orderings[:, None, :] + 1  # column of T(q)
    pair = values[upper, lower]  # (K, m, m): V[T(i), T(q)]
    m = orderings.shape[1]
    below = np.triu(np.ones((m, m), dtype=bool), k=1)  # q > i
    return values[orderings, 0] + (pair * below).sum(axis=2)


def fo_conditional_scores(values: np.ndarray, patterns: np.ndarray, probs: np.ndarray,
                          orderings: np.ndarray) -> np.ndarray:
    """(22) with ``P(L_i controls | T)``: ``Σ_s p(s) (V[T(c), 0] + Σ_{q > c} V[T(c), T(q)])``,
    ``c`` the layer that controls under ``T`` in pattern ``s``; the sum over lower layers is the
    paper's unweighted one. Patterns in which no layer of T is active contribute 0."""
    ctrl, _ = layers_under(orderings, patterns)
    per_layer = _fo_layer_values(values, orderings)  # (K, m)
    contribution = np.where(ctrl >= 0, np.take_along_axis(per_layer, np.maximum(ctrl, 0).astype(np.int64), axis=1), 0.0)
    return contribution @ probs


def fo_weighted_scores(values: np.ndarray, patterns: np.ndarray, probs: np.ndarray,
                       orderings: np.ndarray) -> np.ndarray:
    """(22) fully weighted: Σ_s p(s) V[T(c), T(q)] (column 0 when nobody is next active), i.e. the
    sum of (18) weighted by how often each lower behaviour is the next active one."""
    ctrl, nxt = layers_under(orderings, patterns)
    top = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    column = np.where(nxt >= 0, np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
    contribution = np.where(ctrl >= 0, values[top, column], 0.0)
    return contribution @ probs


def best_index(scores: np.ndarray, priority: np.ndarray | None = None) -> int:
    """Index of the highest score; exact ties go to the lowest ``priority`` (``None``: the lowest
    index).

    With a uniformly random permutation as ``priority`` (drawn once per learner), ties are broken
    uniformly at random and never by index: with zero-initialised tables dozens of orderings tie
    early, and index order would favour whatever the behaviour numbering happens to be.
    """
    scores = np.asarray(scores)
    best = int(np.argmax(scores))
    if priority is None:
        return best
    ties = np.flatnonzero(scores == scores[best])
    return best if ties.size == 1 else int(ties[np.argmin(priority[ties])])

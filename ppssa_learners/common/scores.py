"""The selection rules of ZO, FO and the trace learner: the decomposed value of candidate orderings.

The one vocabulary of the rules lives here: the option ``selection=`` (:data:`SELECTIONS`), the
tables (:data:`TABLES`) and the tie rules (:data:`TIES`).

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

import numpy as np

from ppssa_envs.core.ppssa import arbitrate_patterns

__all__ = [
    "SELECTIONS",
    "READINGS",
    "TABLES",
    "TIES",
    "check_selection",
    "zo_pooled_scores",
    "zo_conditional_scores",
    "fo_pooled_scores",
    "fo_conditional_scores",
    "fo_weighted_scores",
    "layers_under",
    "LINEAR_RULES",
    "linear_rule",
    "score_weights",
    "direct_scores",
    "best_index",
]

#: The one vocabulary of the selection rules, shared by ZO, FO and the trace learner: the option
#: ``selection=`` takes one of these readings of ``P(L_i controls)`` (the module docstring).
SELECTIONS = ("conditional", "pooled", "weighted")
#: the former name of :data:`SELECTIONS`
READINGS = SELECTIONS
#: the decomposition tables: ``"zo"`` ``V[layer, behaviour]`` (m, n), (11); ``"fo"``
#: ``V[upper, 0 | lower + 1]`` (n, n + 1), (22)
TABLES = ("zo", "fo")
#: how a learner breaks exact ties between scores (``ties=``): ``"random"``, uniformly by a
#: permutation drawn once per learner (:func:`best_index`), or ``"lowest"``, the lowest index
TIES = ("random", "lowest")

#: :func:`ppssa_envs.core.ppssa.arbitrate_patterns`: every candidate ordering (K, m) arbitrated
#: in every pattern (U, n), the controlling and next active layers (K, U)
layers_under = arbitrate_patterns


def check_selection(selection: str, supported: tuple[str, ...] = SELECTIONS, who: str = "this learner") -> str:
    """``selection`` if it is one of :data:`SELECTIONS` that ``who`` supports, else a ``ValueError``
    naming the value and the members."""
    if not isinstance(selection, str) or selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    if selection not in supported:
        raise ValueError(f"selection={selection!r} is not supported by {who}; it takes one of {supported}")
    return selection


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


#: the rules :func:`score_weights` writes as linear maps (``"<table>_<selection>"``; ZO's weighted
#: reading is its conditional one)
LINEAR_RULES = ("fo_conditional", "fo_weighted", "zo_conditional")


def linear_rule(table: str, selection: str) -> str:
    """The :data:`LINEAR_RULES` member of ``table`` under ``selection`` (ZO: weighted = conditional)."""
    rule = "zo_conditional" if table == "zo" and selection != "pooled" else f"{table}_{selection}"
    if rule not in LINEAR_RULES:
        raise ValueError(f"table={table!r} with selection={selection!r} has no linear form; "
                         f"one of {LINEAR_RULES} is needed")
    return rule


def _linear_form(rule: str) -> str:
    if rule not in LINEAR_RULES:
        raise ValueError(f"rule must be one of {LINEAR_RULES}, got {rule!r}")
    return "zo" if rule == "zo_conditional" else rule[3:]


def score_weights(orderings: np.ndarray, patterns: np.ndarray, probs: np.ndarray, n: int,
                  rule: str) -> np.ndarray:
    """The pattern rules as linear maps of the table: ``W`` with ``score(T_k) = W[k] · V.ravel()``,
    (K, n·(n+1)) for an FO table ``V`` (n, n+1), (K, m·n) for a ZO table (m, n). For fixed
    pattern statistics ``(patterns, probs)`` every pattern rule is linear in the table, so scoring
    every candidate under a drawn table (the trace learner's Thompson sampling) is one product.

    ``rule`` (one of :data:`LINEAR_RULES`): ``"fo_conditional"``: (22) with ``P(L_i controls | T)``
    = the probability, over the patterns seen, that layer ``i`` is the highest active layer of
    ``T``; every lower behaviour ``j`` adds ``V_{T(i)>j}`` unweighted, as printed.
    ``"fo_weighted"``: ``Σ_s p(s) V[T(c_s), T(q_s)]`` (column 0 when nobody is next active).
    ``"zo_conditional"``: (11) with ``P(L_i controls | T)``, ``Σ_i P(L_i | T) V[i, T(i)]``.
    """
    form = _linear_form(rule)
    k, m = orderings.shape
    width = n + 1
    w = np.zeros((k, m * n if form == "zo" else n * width))
    rows = np.arange(k)
    if patterns.shape[0] == 0:
        return w
    ctrl, nxt = arbitrate_patterns(orderings, patterns)  # (K, U)
    if form in ("conditional", "zo"):
        layer_p = np.stack([(ctrl == i).astype(float) @ probs for i in range(m)], axis=1)  # (K, m)
        for i in range(m):
            if form == "zo":
                w[rows, i * n + orderings[:, i]] += layer_p[:, i]
                continue
            upper = orderings[:, i] * width
            w[rows, upper] += layer_p[:, i]
            for q in range(i + 1, m):
                w[rows, upper + orderings[:, q] + 1] += layer_p[:, i]
        return w
    top = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    column = np.where(nxt >= 0, np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
    entry = np.where(ctrl >= 0, top * width + column, -1)  # (K, U)
    for u in range(patterns.shape[0]):
        ok = entry[:, u] >= 0
        w[rows[ok], entry[ok, u]] += probs[u]
    return w


def direct_scores(orderings: np.ndarray, patterns: np.ndarray, probs: np.ndarray, table: np.ndarray,
                  rule: str) -> np.ndarray:
    """``score_weights(...) @ table.ravel()`` without building ``W``: for a batch of orderings
    (local search), ``O(K·U·n)``."""
    form = _linear_form(rule)
    k, m = orderings.shape
    if patterns.shape[0] == 0:
        return np.zeros(k)
    ctrl, nxt = arbitrate_patterns(orderings, patterns)  # (K, U)
    if form in ("conditional", "zo"):
        flat = (np.arange(k)[:, None] * m + ctrl)[ctrl >= 0]
        weights = np.broadcast_to(probs, ctrl.shape)[ctrl >= 0]
        layer_p = np.bincount(flat, weights=weights, minlength=k * m).reshape(k, m)
        if form == "zo":
            return (table[np.arange(m), orderings] * layer_p).sum(axis=1)
        pair = table[orderings[:, :, None], orderings[:, None, :] + 1]  # (K, m, m): V[T(i), T(q)]
        per_layer = table[orderings, 0] + np.triu(pair, k=1).sum(axis=2)
        return (per_layer * layer_p).sum(axis=1)
    top = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
    column = np.where(nxt >= 0, np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
    return np.where(ctrl >= 0, table[top, column], 0.0) @ probs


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

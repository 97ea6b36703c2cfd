"""Maximising a selection rule over the ``n!/(n-m)!`` orderings: :func:`select`.

* ``"enumerate"``: score every ordering, take the best (exact ties by the caller's random
  priority over the orderings). ``"auto"`` uses it whenever there are at most :data:`ENUMERATION_LIMIT`
  (8! = 40320) orderings.
* ``"assignment"`` (ZO pooled, exact, any ``n``): (11) with pooled ``P(L_i)`` is a sum of
  per-(layer, behaviour) terms, a rectangular linear assignment problem, solved by
  :func:`scipy.optimize.linear_sum_assignment` in ``O(n^3)``.
* ``"dp"`` (exact where the rule splits into per-layer terms that depend on the placed set, not
  its order; :mod:`ppssa_learners.common.objectives` says which do): dynamic programming over the set
  of placed behaviours, :func:`ppssa_envs.core.subset_dp.subset_dp`. Feasible to ``n =``
  :data:`~ppssa_learners.common.objectives.DP_MAX_BEHAVIORS` (16).
* ``"local"`` (any rule, heuristic, any ``n``): best-improvement local search over swaps of two
  layers, moves of one behaviour to another layer and (``m < n``) replacement by an unused
  behaviour, from the best of several starts (the previous greedy ordering when given, the
  assignment solution of a linear surrogate, a beam search over placed sets).

``"auto"``: enumerate when small, else assignment (ZO pooled), else DP when feasible, else local.
``"exact"``: assignment or DP (or enumeration when neither fits but the orderings do).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.subset_dp import dp_states
from ppssa_learners.common.objectives import DP_MAX_BEHAVIORS, DP_MAX_STATES, Objective, ZOPooled
from ppssa_learners.common.scores import best_index

__all__ = ["ENUMERATION_LIMIT", "TRACE_ENUMERATION_LIMIT", "SEARCHES", "Selection", "resolve_search", "select", "neighbours"]

#: ``"auto"`` enumerates every ordering up to this many (8! = 40320): :func:`select` scores each
#: candidate once per call with the rule's own vectorised scores
ENUMERATION_LIMIT = 40_320
#: the trace learner's ``search="auto"`` enumerates up to this many (7! = 5040), lower because it
#: keeps a ``(K, n·(n+1))`` weight matrix of every candidate, rebuilt from the patterns whenever
#: a new one is seen, and rescores all of them under a posterior draw every episode (at 8! the
#: rebuild costs seconds, local search milliseconds)
TRACE_ENUMERATION_LIMIT = 5040
#: what ``select(method=...)`` and the learners' ``search=`` accept
SEARCHES = ("auto", "enumerate", "exact", "assignment", "dp", "local")
#: orderings :func:`select` may enumerate when asked to
_MAX_ENUMERATION = 1_000_000


@lru_cache(maxsize=64)
def _position_moves(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Swaps and insertions of an ``m``-layer ordering as position permutations.

    Returns ``(perm (K, m), up (K,))``: the neighbour is ``T[perm[k]]``; ``up[k]`` is the new
    position of the one behaviour that jumps above others (-1 when none does).
    """
    perms, up = [], []
    base = list(range(m))
    for a in range(m):
        for b in range(a + 1, m):  # swap a < b: T(b) moves up to a
            p = base.copy()
            p[a], p[b] = p[b], p[a]
            perms.append(p)
            up.append(a)
    for a in range(m):
        for b in range(m):
            if abs(a - b) <= 1:  # a == b is no move, |a-b| == 1 is a swap
                continue
            p = base.copy()
            p.insert(b, p.pop(a))  # the behaviour at a moves to b
            perms.append(p)
            up.append(b if b < a else -1)
    perm = np.array(perms, dtype=np.int64).reshape(-1, m)
    result = perm, np.array(up, dtype=np.int64)
    for array in result:
        array.setflags(write=False)
    return result


def neighbours(ordering: Sequence[int], n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The local-search neighbourhood of ``ordering``: every swap of two layers, every move of one
    behaviour to another layer and (``m < n``) every replacement of a layer's behaviour by an
    unused one.

    Returns ``(orderings (K, m), extra (K,), lowest (K,))``: ``extra`` is the behaviour that moves
    above others in the neighbour (``n`` when none does), ``lowest`` the highest layer (smallest
    index) the move touches: layers above it are the same as in ``ordering``.
    """
    ordering = np.asarray(ordering, dtype=np.int64)
    m = ordering.size
    perm, up = _position_moves(m)
    moved = ordering[perm]
    extra = np.where(up >= 0, moved[np.arange(perm.shape[0]), np.maximum(up, 0)], n)
    lowest = _first_touched(m)
    unused = np.setdiff1d(np.arange(n), ordering)
    if unused.size:
        layer = np.repeat(np.arange(m), unused.size)
        who = np.tile(unused, m)
        replaced = np.repeat(ordering[None, :], layer.size, axis=0)
        replaced[np.arange(layer.size), layer] = who
        moved = np.concatenate([moved, replaced])
        extra = np.concatenate([extra, who])
        lowest = np.concatenate([lowest, layer])
    return moved, extra, lowest


@lru_cache(maxsize=64)
def _first_touched(m: int) -> np.ndarray:
    perm, _ = _position_moves(m)
    changed = perm != np.arange(m)
    lowest = np.where(changed.any(axis=1), changed.argmax(axis=1), m)
    lowest.setflags(write=False)
    return lowest


@dataclass(frozen=True)
class Selection:
    """What :func:`select` found: the ordering, its score, the method used, whether it is exact."""

    ordering: tuple[int, ...]
    score: float
    method: str
    exact: bool


def resolve_search(objective: Objective, method: str = "auto") -> str:
    """The concrete method (``enumerate``/``assignment``/``dp``/``local``) that ``method`` means
    for ``objective``; a ``ValueError`` when it cannot run at this size."""
    if method not in SEARCHES:
        raise ValueError(f"search must be one of {SEARCHES}, got {method!r}")
    count = objective.n_orderings
    is_zo_pooled = isinstance(objective, ZOPooled)
    if method == "auto":
        if count <= ENUMERATION_LIMIT:
            return "enumerate"
        if is_zo_pooled:
            return "assignment"
        return "dp" if objective.dp_feasible() else "local"
    if method == "exact":
        if is_zo_pooled:
            return "assignment"
        if objective.dp_feasible():
            return "dp"
        method = "enumerate"
    if method == "enumerate" and count > _MAX_ENUMERATION:
        raise ValueError(
            f"n={objective.n_behaviors}, m={objective.n_layers} has {count} orderings, too many to "
            f"enumerate (at most {_MAX_ENUMERATION}), and no exact DP fits (n <= {DP_MAX_BEHAVIORS} "
            f"and <= {DP_MAX_STATES} placed sets); use search='local' (or 'auto')"
        )
    if method == "assignment" and not is_zo_pooled:
        raise ValueError("search='assignment' is the method of the ZO pooled rule (11); use 'dp' or 'local'")
    if method == "dp" and not (is_zo_pooled or objective.dp_feasible()):
        raise ValueError(
            f"the DP over placed sets does not fit n={objective.n_behaviors}, m={objective.n_layers} "
            f"({dp_states(objective.n_behaviors, objective.n_layers)} sets; limits: n <= {DP_MAX_BEHAVIORS} "
            f"for the pattern rules, <= {DP_MAX_STATES} sets, and m = n for FO conditional); use search='local'"
        )
    return method


def select(objective: Objective, method: str = "auto", start: Sequence[int] | None = None, *,
           beam_width: int = 32, max_rounds: int = 500, priority: np.ndarray | None = None) -> Selection:
    """The ordering that maximises ``objective`` (exactly, or by local search; see the module).

    Args:
        method: one of :data:`SEARCHES` (see :func:`resolve_search`).
        start: an ordering to start local search from as well (e.g. the previous greedy one).
        beam_width: width of the beam search that makes a local-search start (0: no beam; then
            the starts are ``start`` and the cheap ones).
        max_rounds: cap on local-search improvements.
        priority: breaks exact ties of the enumeration (a permutation of the ordering indices; the
            lowest priority wins; None: the lowest index), see :func:`~ppssa_learners.common.scores.best_index`.
    """
    concrete = resolve_search(objective, method)
    n, m = objective.n_behaviors, objective.n_layers
    if concrete == "enumerate":
        orderings = all_orderings(n, m)
        scores = objective.scores(orderings)
        best = best_index(scores, priority)
        return Selection(tuple(int(x) for x in orderings[best]), float(scores[best]), concrete, True)
    if concrete == "assignment":
        result = objective.assignment()
        return Selection(result[0], result[1], concrete, True)
    if concrete == "dp":
        ordering, _ = objective.dp()
        # the reported score is the rule's own evaluation (the DP's sum can differ by rounding)
        return Selection(ordering, float(objective.scores(np.array([ordering]))[0]), concrete, True)
    return _local_search(objective, start, beam_width, max_rounds)


def _local_search(objective: Objective, start, beam_width: int, max_rounds: int) -> Selection:
    n, m = objective.n_behaviors, objective.n_layers
    starts = [np.asarray(s, dtype=np.int64) for s in objective.starts(beam_width)]
    if start is not None:
        start = np.asarray(start, dtype=np.int64)
        if start.shape == (m,) and len(set(start.tolist())) == m and ((start >= 0) & (start < n)).all():
            starts.append(start)
    if not starts:
        starts.append(np.arange(m))
    candidates = np.unique(np.array(starts, dtype=np.int64), axis=0)
    scores = objective.scores(candidates)
    best: tuple[np.ndarray, float] | None = None
    for index in np.argsort(-scores, kind="stable")[:max(objective.polish, 1)]:
        current, value = _improve(objective, candidates[index], float(scores[index]), max_rounds)
        if best is None or value > best[1]:
            best = (current, value)
    return Selection(tuple(int(x) for x in best[0]), best[1], "local", False)


def _improve(objective: Objective, current: np.ndarray, value: float, max_rounds: int) -> tuple[np.ndarray, float]:
    """Best-improvement local search over :func:`neighbours` from ``current``."""
    n = objective.n_behaviors
    for _ in range(max_rounds):
        moved, extra, lowest = neighbours(current, n)
        if moved.shape[0] == 0:
            break
        values = objective.neighbour_scores(current, moved, extra, lowest)
        k = int(np.argmax(values))
        tolerance = 1e-10 * max(1.0, abs(value))
        if values[k] <= value + tolerance:
            break
        current = moved[k]
        value = float(objective.scores(current[None, :])[0])  # re-anchor on the exact score
    return current, value

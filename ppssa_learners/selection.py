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

Maximising a score over the ``n!/(n-m)!`` orderings (:func:`select`, ``docs/synthetic.md``):

* ``"enumerate"``: score every ordering, take the best; ties go to the lowest ordering index.
  ``"auto"`` uses it whenever there are at most :data:`ENUMERATION_LIMIT` (8! = 40320) orderings,
  so for ``n <= 8`` the result is the one the original enumeration gave, bit for bit.
* ``"assignment"`` (ZO literal, exact, any ``n``): (11) is a sum of per-(layer, behaviour) terms,
  i.e. a rectangular linear assignment problem, solved by
  :func:`scipy.optimize.linear_sum_assignment` in ``O(n^3)``.
* ``"dp"`` (FO literal and both weighted rules, exact): dynamic programming over the *set* of
  behaviours already placed, :func:`subset_dp`, ``O(2^n · n)`` states × moves. It is exact
  because each rule splits into per-layer terms that depend on the placed set, not its order:

  - ZO weighted: placing ``j`` below the set ``S`` earns ``V[|S|, j] · P(s ∩ S = ∅, j ∈ s)``;
  - FO weighted: ``c`` controls with ``j`` next exactly when ``c`` is the only behaviour of the
    set ``S`` above ``j`` that is active and ``j`` is active, so placing ``j`` earns
    ``Σ_{c∈S} V[c, j+1] · P(s ∩ S = {c}, j ∈ s)``, and the final set ``F`` adds
    ``Σ_{c∈F} V[c, 0] · P(s ∩ F = {c})``;
  - FO literal (22), placed bottom-up: ``c`` in layer ``i`` above the set ``U`` earns
    ``P(L_i) · (V[c, 0] + Σ_{j∈U} V[c, j+1])``.

  The pattern probabilities come from one subset-sum (zeta) transform of the observed pattern
  distribution, ``Z[X, j] = Σ_{s ⊆ X, j ∈ s} p(s)``: ``P(s ∩ S = ∅, j ∈ s) = Z[~S, j]`` and
  ``P(s ∩ S = {c}, j ∈ s) = Z[~S ∪ {c}, j] - Z[~S, j]``. Feasible to ``n =``
  :data:`DP_MAX_BEHAVIORS` (16) (tens of milliseconds there).
* ``"local"`` (any rule, heuristic, any ``n``): best-improvement local search over swaps of two
  layers, moves of one behaviour to another layer, and (``m < n``) replacement by an unused
  behaviour, from the best of several starts (the previous greedy ordering when given, the
  assignment solution of a linear surrogate, a beam search over placed sets with exact
  incremental gains). For the weighted rules a neighbour is scored from the base ordering's first
  three active behaviours per pattern (a move changes the first two active layers only through
  them and the one behaviour it moves up), ``O(1)`` per pattern and neighbour.

``"auto"``: enumerate when small, else assignment (ZO literal), else DP when feasible, else local.
``"exact"``: assignment or DP (or enumeration when neither fits but the orderings do).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ppssa_envs.orderings import all_orderings
from ppssa_envs.ppssa import arbitrate

__all__ = [
    "zo_literal_scores",
    "zo_weighted_scores",
    "fo_literal_scores",
    "fo_weighted_scores",
    "best_ordering",
    "ENUMERATION_LIMIT",
    "DP_MAX_BEHAVIORS",
    "DP_MAX_STATES",
    "SEARCHES",
    "Objective",
    "make_objective",
    "Selection",
    "resolve_search",
    "select",
    "subset_dp",
    "neighbours",
]

#: ``"auto"`` enumerates every ordering up to this many (8! = 40320): bit-identical to the
#: original selection there.
ENUMERATION_LIMIT = 40_320
#: the weighted rules' DP needs a ``(2^n, n)`` table of pattern probabilities
DP_MAX_BEHAVIORS = 16
#: the most placed-set states (subsets of size <= m) a DP may visit
DP_MAX_STATES = 2**16
#: what ``select(method=...)`` and the learners' ``search=`` accept
SEARCHES = ("auto", "enumerate", "exact", "assignment", "dp", "local")
#: orderings :func:`select` may enumerate when asked to
_MAX_ENUMERATION = 1_000_000


# =========================================================================== scores (the rules)
def _layers_under(orderings: np.ndarray, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


# =========================================================================== subset DP
def _popcount(x: np.ndarray) -> np.ndarray:
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(x).astype(np.int64)
    x = x.astype(np.uint64)
    count = np.zeros(x.shape, dtype=np.int64)
    while x.any():
        count += (x & np.uint64(1)).astype(np.int64)
        x = x >> np.uint64(1)
    return count


def _lowest_bit_index(x: np.ndarray) -> np.ndarray:
    low = x & -x
    return (np.frexp(low.astype(np.float64))[1] - 1).astype(np.int64)


def members(subsets: np.ndarray, n: int) -> np.ndarray:
    """``(L, n)`` bool: which behaviours each bitmask subset holds."""
    return ((np.asarray(subsets, dtype=np.int64)[:, None] >> np.arange(n)) & 1).astype(bool)


def dp_states(n: int, m: int) -> int:
    """Number of placed sets a DP over orderings of ``m`` out of ``n`` visits."""
    return sum(math.comb(n, k) for k in range(m + 1))


def _levels(n: int, m: int) -> list[np.ndarray]:
    """The subsets of {0..n-1} of size 0..m as ascending int64 bitmasks, by size."""
    if n <= 20:
        every = np.arange(1 << n, dtype=np.int64)
        size = _popcount(every)
        order = np.argsort(size, kind="stable")
        bounds = np.searchsorted(size[order], np.arange(m + 2))
        return [every[order[bounds[k]:bounds[k + 1]]] for k in range(m + 1)]
    from itertools import combinations

    levels = []
    for k in range(m + 1):
        sets = [sum(1 << b for b in combo) for combo in combinations(range(n), k)]
        levels.append(np.sort(np.array(sets, dtype=np.int64)))
    return levels


GainFn = Callable[[int, np.ndarray, "np.ndarray | None", "np.ndarray | None"], np.ndarray]


def subset_dp(n: int, m: int, gains: GainFn,
              terminal: Callable[[np.ndarray, "np.ndarray | None", "np.ndarray | None"], np.ndarray] | None = None,
              ) -> tuple[tuple[int, ...], float]:
    """Exact ``max_T Σ_k gains(k, S_k)[T(k)] + terminal(S_m)`` over orderings of ``m`` out of ``n``.

    ``S_k`` is the set of the behaviours placed before the ``k``-th one. An objective fits when
    each placement's gain depends only on that set (not on its order): then the best value of a
    set does not depend on how it was reached, and a forward pass over the sets of size
    ``0, 1, ..., m`` finds the optimum (``O(Σ_k C(n, k) · n)`` work).

    Args:
        gains: ``gains(k, subsets, parent, added)`` for every subset of size ``k`` (int64 bitmasks,
            ascending) returns ``(len(subsets), n)``: the gain of placing each behaviour next
            (entries of behaviours in the set are ignored). It is called for ``k = 0, 1, ..., m-1``
            in order; ``parent[i]`` is the index, among the subsets of size ``k - 1``, of
            ``subsets[i]`` without its lowest behaviour ``added[i]`` (both None for ``k = 0``), so
            a caller can carry per-subset state from one size to the next.
        terminal: ``terminal(subsets, parent, added)`` for the sets of size ``m``: a final term.

    Returns:
        ``(ordering, value)``; among equal values the reconstruction prefers larger behaviour
        indices in lower layers (all ties: ``(0, 1, ..., m-1)``).
    """
    plan = _dp_plan(n, m) if n <= _PLAN_CACHE_MAX_N else _make_dp_plan(n, m)
    levels = plan.levels
    value = np.zeros(1)
    choices: list[np.ndarray] = []
    parent = added = None
    for k in range(m):
        subsets = levels[k]
        gain = np.asarray(gains(k, subsets, parent, added), dtype=np.float64)
        if gain.shape != (subsets.size, n):
            raise ValueError(f"gains(k={k}) returned shape {gain.shape}, expected {(subsets.size, n)}")
        step = plan.steps[k]
        # candidates of each set T of size k+1 (columns: j = n-1 ... 0): best(T - j) + gain(T - j, j)
        cand = value[step.prev] + gain.ravel()[step.flat] + step.mask
        choice = (n - 1 - cand.argmax(axis=1)).astype(np.int16)  # ties: the largest j placed last
        value = cand.max(axis=1)
        choices.append(choice)
        parent, added = step.parent, step.added
    total = value if terminal is None else value + np.asarray(terminal(levels[m], parent, added), dtype=np.float64)
    best = int(np.argmax(total))
    chosen = int(levels[m][best])
    ordering = [0] * m
    for k in range(m, 0, -1):
        j = int(choices[k - 1][plan.locate(k, np.array([chosen]))[0]])
        ordering[k - 1] = j
        chosen ^= 1 << j
    return tuple(ordering), float(total[best])


_PLAN_CACHE_MAX_N = 16


@dataclass(frozen=True)
class _Step:
    prev: np.ndarray  # (L', n) index of T - j among the sets of size k (0 where j not in T)
    flat: np.ndarray  # (L', n) prev * n + j: where gain(T - j, j) sits in the flat gain table
    mask: np.ndarray  # (L', n) 0 where j in T, -inf elsewhere
    parent: np.ndarray  # (L',) index of T minus its lowest behaviour
    added: np.ndarray  # (L',) that behaviour


@dataclass(frozen=True)
class _Plan:
    levels: list
    steps: list
    where: np.ndarray | None

    def locate(self, k: int, sets: np.ndarray) -> np.ndarray:
        if self.where is not None:
            return self.where[sets]
        return np.minimum(np.searchsorted(self.levels[k], sets), self.levels[k].size - 1)


def _make_dp_plan(n: int, m: int) -> _Plan:
    """The instance-independent index structure of :func:`subset_dp` (columns j = n-1 ... 0)."""
    levels = _levels(n, m)
    where = None
    if n <= 20:
        where = np.zeros(1 << n, dtype=np.int64)
        for level in levels:
            where[level] = np.arange(level.size)
    plan = _Plan(levels, [], where)
    columns = np.arange(n - 1, -1, -1)
    bits = np.left_shift(np.int64(1), columns.astype(np.int64))
    for k in range(m):
        nxt = levels[k + 1]
        inside = ((nxt[:, None] >> columns) & 1).astype(bool)
        prev = plan.locate(k, np.where(inside, nxt[:, None] ^ bits, 0))
        added = _lowest_bit_index(nxt)
        parent = plan.locate(k, nxt ^ (np.int64(1) << added))
        plan.steps.append(_Step(prev=prev, flat=prev * n + columns, mask=np.where(inside, 0.0, -np.inf),
                                parent=parent, added=added))
    for level in levels:
        level.setflags(write=False)
    return plan


@lru_cache(maxsize=4)
def _dp_plan(n: int, m: int) -> _Plan:
    return _make_dp_plan(n, m)


def _subset_sums(table: np.ndarray, n: int) -> np.ndarray:
    """Zeta transform over the first axis (length 2^n): ``out[X] = Σ_{s ⊆ X} table[s]``."""
    out = np.array(table, dtype=np.float64, copy=True)
    rest = out.shape[1:]
    for b in range(n):
        view = out.reshape((-1, 2, 1 << b) + rest)
        view[:, 1] += view[:, 0]
    return out


def _with_each_bit(table: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """``out[X] = Σ_{c ∉ X} weights[c] * table[X ∪ {c}]`` (``weights`` (n,) or (n, ...))."""
    out = np.zeros_like(table)
    rest = table.shape[1:]
    for c in range(n):
        src = table.reshape((-1, 2, 1 << c) + rest)
        dst = out.reshape((-1, 2, 1 << c) + rest)
        dst[:, 0] += weights[c] * src[:, 1]
    return out


# =========================================================================== local search moves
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


def _set_beam(n: int, m: int, gains: Callable[[int, np.ndarray], np.ndarray], width: int) -> list[np.ndarray]:
    """Beam search over placed sets: ``gains(k, sets)`` (W, n) must depend on the set only (as in
    :func:`subset_dp`); equal sets keep their best prefix; the ``width`` best prefixes go on."""
    prefix = np.zeros((1, 0), dtype=np.int64)
    sets = np.zeros(1, dtype=np.int64)
    partial = np.zeros(1)
    for k in range(m):
        child = partial[:, None] + gains(k, sets)
        child[members(sets, n)] = -np.inf
        w, j = _top_children(child, sets, width)
        prefix = np.concatenate([prefix[w], j[:, None]], axis=1)
        sets = sets[w] | (np.int64(1) << j)
        partial = child[w, j]
    return list(prefix)


# =========================================================================== objectives
class Objective:
    """One selection rule bound to its tables: ``scores(orderings)`` and what the searches need.

    Make one with :func:`make_objective`. Subclasses: ZO/FO × literal/weighted.
    """

    kind = ""
    form = ""
    polish = 1  #: local search runs from this many of the best starts

    def __init__(self, values: np.ndarray, n_behaviors: int, n_layers: int) -> None:
        self.values = np.asarray(values, dtype=np.float64)
        self.n_behaviors, self.n_layers = int(n_behaviors), int(n_layers)

    @property
    def rule(self) -> str:
        return f"{self.kind}_{self.form}"

    @property
    def n_orderings(self) -> int:
        return math.perm(self.n_behaviors, self.n_layers)

    def scores(self, orderings: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def dp_feasible(self) -> bool:
        return dp_states(self.n_behaviors, self.n_layers) <= DP_MAX_STATES

    def dp(self) -> tuple[tuple[int, ...], float]:
        raise NotImplementedError

    def neighbour_scores(self, base: np.ndarray, orderings: np.ndarray, extra: np.ndarray,
                         lowest: np.ndarray) -> np.ndarray:
        """Scores of the :func:`neighbours` of ``base`` (default: :meth:`scores`)."""
        return self.scores(orderings)

    def starts(self, beam_width: int) -> list[np.ndarray]:
        """Starting orderings for local search."""
        return [np.arange(self.n_layers)]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n={self.n_behaviors}, m={self.n_layers})"


def _assignment(cost: np.ndarray) -> np.ndarray | None:
    """Columns of the maximum-weight assignment of every row of ``cost`` (m, n), or None
    without scipy."""
    try:
        from scipy.optimize import linear_sum_assignment
    except ImportError:  # pragma: no cover - scipy is installed where the project is tested
        return None
    rows, cols = linear_sum_assignment(cost, maximize=True)
    return cols[np.argsort(rows)]


class _Literal(Objective):
    form = "literal"
    polish = 8  # scoring is cheap: local search from this many of the best starts

    def __init__(self, values, n_behaviors, n_layers, layer_probs) -> None:
        super().__init__(values, n_behaviors, n_layers)
        self.layer_probs = np.asarray(layer_probs, dtype=np.float64)


class ZOLiteral(_Literal):
    """(11): ``Σ_i V[i, T(i)] P(L_i)``, a linear assignment."""

    kind = "zo"

    def scores(self, orderings):
        return zo_literal_scores(self.values, self.layer_probs, np.asarray(orderings))

    def cost(self) -> np.ndarray:
        return self.values * self.layer_probs[:, None]  # (m, n)

    def assignment(self) -> tuple[tuple[int, ...], float] | None:
        cols = _assignment(self.cost())
        if cols is None:
            return None
        ordering = tuple(int(c) for c in cols)
        return ordering, float(self.scores(np.array([ordering]))[0])

    def dp(self):
        cost = self.cost()
        return subset_dp(self.n_behaviors, self.n_layers,
                         lambda k, subsets, parent, added: np.broadcast_to(cost[k], (subsets.size, cost.shape[1])))

    def starts(self, beam_width):
        result = self.assignment()
        return [np.array(result[0])] if result is not None else super().starts(beam_width)


class FOLiteral(_Literal):
    """(22): pairs above-below weighted by the upper layer's frequency; DP over the set below."""

    kind = "fo"

    def scores(self, orderings):
        return fo_literal_scores(self.values, self.layer_probs, np.asarray(orderings))

    def _gains_above(self, k: int, sets: np.ndarray, values: np.ndarray | None = None) -> np.ndarray:
        """Placement ``k`` is layer ``m-1-k``, above the set ``U``: P_i (V[c, 0] + Σ_{j∈U} V[c, j+1])."""
        values = self.values if values is None else values
        below = members(sets, self.n_behaviors).astype(np.float64) @ values[:, 1:].T
        return self.layer_probs[self.n_layers - 1 - k] * (values[:, 0] + below)

    def dp(self):
        # placed bottom-up; behaviours relabelled n-1-j so that ties still read (0, 1, ..., m-1)
        n = self.n_behaviors
        flip = np.arange(n)[::-1]
        values = self.values[flip][:, np.concatenate([[0], flip + 1])]
        placed, value = subset_dp(n, self.n_layers,
                                  lambda k, subsets, parent, added: self._gains_above(k, subsets, values))
        return tuple(int(flip[j]) for j in reversed(placed)), value

    def starts(self, beam_width):
        n, m = self.n_behaviors, self.n_layers
        # the DP's exact gains, placed bottom-up, in a beam (cheap here: no patterns)
        starts = [np.arange(m)]
        if beam_width > 0:
            starts += [b[::-1].copy() for b in _set_beam(n, m, self._gains_above, beam_width * 8)]
        # and a linear surrogate: c in layer i earns P_i (V[c, 0] + (m-1-i) × c's mean pair value)
        pair = self.values[:, 1:].copy()
        np.fill_diagonal(pair, 0.0)
        mean_pair = pair.sum(axis=1) / max(n - 1, 1)
        cost = self.layer_probs[:, None] * (self.values[None, :, 0]
                                            + (m - 1 - np.arange(m))[:, None] * mean_pair[None, :])
        cols = _assignment(cost)
        if cols is not None:
            starts.append(cols)
        return starts


class _Weighted(Objective):
    form = "weighted"

    def __init__(self, values, n_behaviors, n_layers, patterns, probs) -> None:
        super().__init__(values, n_behaviors, n_layers)
        self.patterns = np.asarray(patterns, dtype=bool).reshape(-1, self.n_behaviors)
        self.probs = np.asarray(probs, dtype=np.float64)
        if self.probs.shape != (self.patterns.shape[0],):
            raise ValueError(f"probs has shape {self.probs.shape}, expected ({self.patterns.shape[0]},)")

    def dp_feasible(self) -> bool:
        return self.n_behaviors <= DP_MAX_BEHAVIORS and super().dp_feasible()

    def _zeta(self) -> np.ndarray:
        """``Z[X, j] = Σ_{s ⊆ X, j ∈ s} p(s)`` and, in column ``n``, ``Σ_{s ⊆ X} p(s)``."""
        n = self.n_behaviors
        table = np.zeros((1 << n, n + 1))
        keys = self.patterns.astype(np.int64) @ np.left_shift(np.int64(1), np.arange(n, dtype=np.int64))
        np.add.at(table, keys, np.concatenate([self.patterns * self.probs[:, None], self.probs[:, None]], axis=1))
        return _subset_sums(table, n)

    # ---- neighbour scoring: a move changes a pattern's first two active layers only through the
    # ---- base ordering's first three active behaviours and the one behaviour it moves up
    def _base(self, base: np.ndarray) -> dict[str, np.ndarray]:
        """Per-pattern facts about ``base``, sorted by the layer from which a move can matter."""
        n, m = self.n_behaviors, base.size
        pos = np.full(n, m, dtype=np.int64)
        pos[base] = np.arange(m)
        ranked = np.where(self.patterns, pos, m)  # (U, n) layer of each active behaviour
        k = min(3, n)
        top = np.argsort(ranked, axis=1, kind="stable")[:, :k]
        layer = np.take_along_axis(ranked, top, axis=1)
        top = np.where(layer < m, top, n)
        if k < 3:
            top = np.concatenate([top, np.full((top.shape[0], 3 - k), n)], axis=1)
            layer = np.concatenate([layer, np.full((layer.shape[0], 3 - k), m)], axis=1)
        key = layer[:, 0] if self.kind == "zo" else layer[:, 1]  # moves from this layer down matter
        contribution = self._contribution(base[None, :], layer[None, :, 0], layer[None, :, 1])[0]
        order = np.argsort(-key, kind="stable")
        padded = np.concatenate([self.patterns, np.zeros((self.patterns.shape[0], 1), dtype=bool)], axis=1)
        in_top = np.zeros((self.patterns.shape[0], n + 1), dtype=bool)
        in_top[np.arange(top.shape[0])[:, None], top] = True
        in_top[:, n] = False
        return {
            "key": key[order], "top": top[order], "probs": self.probs[order],
            "on": np.ascontiguousarray(padded[order].T), "in_top": np.ascontiguousarray(in_top[order].T),
            "contribution": contribution[order], "total": float(contribution @ self.probs),
        }

    def _contribution(self, orderings: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """Each pattern's term ``(K, U)`` given the first / second active layer (m: none)."""
        raise NotImplementedError

    def neighbour_scores(self, base, orderings, extra, lowest):
        base = np.asarray(base, dtype=np.int64)
        facts = self._base(base)
        k_count, m = orderings.shape
        n = self.n_behaviors
        dtype = np.int8 if m < 127 else np.int16
        newpos = np.full((k_count, n + 1), m, dtype=dtype)
        newpos[np.arange(k_count)[:, None], orderings] = np.arange(m, dtype=dtype)
        extra_pos = newpos[np.arange(k_count), extra]
        # patterns whose key layer is above a move's first touched layer keep their term
        affected = np.searchsorted(-facts["key"], -lowest, side="right")  # count with key >= lowest
        scores = np.empty(k_count)
        for low in np.unique(lowest):
            rows = np.flatnonzero(lowest == low)
            u = int(affected[rows[0]])
            if u == 0:
                scores[rows] = facts["total"]
                continue
            top = facts["top"][:u]
            pos = newpos[rows]
            p0, p1, p2 = pos[:, top[:, 0]], pos[:, top[:, 1]], pos[:, top[:, 2]]
            ex = extra[rows]
            on = facts["on"][ex, :u] & ~facts["in_top"][ex, :u]
            p3 = np.where(on, extra_pos[rows][:, None], dtype(m))
            lo1, hi1 = np.minimum(p0, p1), np.maximum(p0, p1)
            lo2, hi2 = np.minimum(p2, p3), np.maximum(p2, p3)
            first = np.minimum(lo1, lo2)
            second = np.minimum(np.maximum(lo1, lo2), np.minimum(hi1, hi2))
            new = self._contribution(orderings[rows], first, second)
            probs = facts["probs"][:u]
            scores[rows] = facts["total"] - facts["contribution"][:u] @ probs + new @ probs
        return scores

    def starts(self, beam_width):
        return self.beam(beam_width) if beam_width > 0 else []


class ZOWeighted(_Weighted):
    """``Σ_s p(s) V[c, T(c)]`` over the observed patterns."""

    kind = "zo"

    def scores(self, orderings):
        return zo_weighted_scores(self.values, self.patterns, self.probs, np.asarray(orderings))

    def dp(self):
        n, m = self.n_behaviors, self.n_layers
        rest = self._zeta()[::-1, :n]  # row S: Z[~S, j] = P(s ∩ S = ∅, j ∈ s)
        return subset_dp(n, m, lambda k, subsets, parent, added: self.values[k] * rest[subsets])

    def _contribution(self, orderings, first, second):
        m, n = orderings.shape[1], self.n_behaviors
        padded = np.concatenate([orderings, np.full((orderings.shape[0], 1), n)], axis=1)
        behavior = np.take_along_axis(padded, first.astype(np.int64), axis=1)
        table = np.zeros((m + 1, n + 1))
        table[:m, :n] = self.values
        return table[first, behavior]

    def beam(self, width: int) -> list[np.ndarray]:
        """Beam search over placed sets with exact gains; equal sets keep their best prefix."""
        n, m = self.n_behaviors, self.n_layers
        bits = self.patterns.astype(np.float64)
        prefix = np.zeros((1, 0), dtype=np.int64)
        sets = np.zeros(1, dtype=np.int64)
        alive = np.ones((1, bits.shape[0]), dtype=bool)
        partial = np.zeros(1)
        for k in range(m):
            mass = (alive * self.probs) @ bits  # (W, n): P(no placed active, j active)
            child = partial[:, None] + self.values[k][None, :] * mass
            taken = members(sets, n)
            child[taken] = -np.inf
            left = (alive * self.probs).sum(axis=1, keepdims=True) - mass  # alive mass after j
            future = self.values[k + 1:].max() if k + 1 < m else 0.0
            rank = child + np.maximum(future, 0.0) * left
            w, j = _top_children(rank, sets, width)
            prefix = np.concatenate([prefix[w], j[:, None]], axis=1)
            sets = sets[w] | (np.int64(1) << j)
            alive = alive[w] & ~self.patterns[:, j].T
            partial = child[w, j]
        return list(prefix)


class FOWeighted(_Weighted):
    """``Σ_s p(s) V[T(c), T(q) + 1 or 0]`` over the observed patterns."""

    kind = "fo"

    def scores(self, orderings):
        return fo_weighted_scores(self.values, self.patterns, self.probs, np.asarray(orderings))

    def dp(self):
        n, m, values = self.n_behaviors, self.n_layers, self.values
        zeta = self._zeta()
        z, z0 = zeta[:, :n], zeta[:, n]
        with_pair = _with_each_bit(z, values[:, 1:], n)  # Σ_{c∉X} V[c, j+1] Z[X ∪ c, j]
        with_none = _with_each_bit(z0, values[:, 0], n)  # Σ_{c∉X} V[c, 0] Z0[X ∪ c]
        # every set S at once: its complement ~S is the reversed index, 2^n - 1 - S
        held = members(np.arange(1 << n), n).astype(np.float64)
        gain_all = with_pair[::-1] - z[::-1] * (held @ values[:, 1:])
        end_all = with_none[::-1] - z0[::-1] * (held @ values[:, 0])

        def gains(k, subsets, parent, added):
            return gain_all[subsets]

        def terminal(subsets, parent, added):
            return end_all[subsets]

        return subset_dp(n, m, gains, terminal)

    def _contribution(self, orderings, first, second):
        n = self.n_behaviors
        padded = np.concatenate([orderings, np.full((orderings.shape[0], 1), n)], axis=1)
        top = np.take_along_axis(padded, first.astype(np.int64), axis=1)
        below = np.take_along_axis(padded, second.astype(np.int64), axis=1)
        table = np.zeros((n + 1, n + 2))
        table[:n, :n + 1] = self.values
        table[:n, n + 1] = self.values[:, 0]  # nobody next (below == n) reads V[c, 0]
        return table[top, below + 1]

    def beam(self, width: int) -> list[np.ndarray]:
        """Beam search over placed sets with exact gains, ranked by the value of the prefix as
        an ordering of its own (its sole actives read ``V[c, 0]``)."""
        n, m, values = self.n_behaviors, self.n_layers, self.values
        bits = self.patterns.astype(np.float64)
        probs = self.probs
        prefix = np.zeros((1, 0), dtype=np.int64)
        sets = np.zeros(1, dtype=np.int64)
        state = np.full((1, bits.shape[0]), -1, dtype=np.int64)  # -1 none, c sole active, -2 done
        partial = np.zeros(1)
        for k in range(m):
            w_count = sets.size
            onehot = np.zeros((w_count, n, bits.shape[0]))
            sole = state >= 0
            rows, cols = np.nonzero(sole)
            onehot[rows, state[rows, cols], cols] = probs[cols]
            # (W, c, j): P(c sole active above, j active); one 2-d product (a stacked one is slow)
            pair_mass = (onehot.reshape(w_count * n, -1) @ bits).reshape(w_count, n, n)
            gain = (pair_mass * values[None, :, 1:]).sum(axis=1)  # (W, j)
            sole_mass = onehot.sum(axis=2)  # (W, c)
            none_mass = ((state == -1) * probs) @ bits  # (W, j): nobody above, j active
            child = partial[:, None] + gain
            ending = (sole_mass @ values[:, 0])[:, None] - np.einsum("wcj,c->wj", pair_mass, values[:, 0]) \
                + none_mass * values[:, 0][None, :]
            rank = child + ending
            taken = members(sets, n)
            child[taken] = -np.inf
            rank[taken] = -np.inf
            w, j = _top_children(rank, sets, width, child)
            on = self.patterns[:, j].T  # (W', U)
            old = state[w]
            state = np.where(on & (old == -1), j[:, None], np.where(on & (old >= 0), -2, old))
            prefix = np.concatenate([prefix[w], j[:, None]], axis=1)
            sets = sets[w] | (np.int64(1) << j)
            partial = child[w, j]
        return list(prefix)


def _top_children(rank: np.ndarray, sets: np.ndarray, width: int,
                  dominance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``width`` best (parent, behaviour) children by ``rank``, one per resulting set (the one
    with the best ``dominance`` value, default ``rank``: equal sets have equal futures)."""
    dominance = rank if dominance is None else dominance
    w, j = np.nonzero(np.isfinite(rank))
    child_sets = sets[w] | (np.int64(1) << j)
    order = np.lexsort((-dominance[w, j], child_sets))
    _, first = np.unique(child_sets[order], return_index=True)
    keep = order[first]
    best = keep[np.argsort(-rank[w[keep], j[keep]], kind="stable")[:width]]
    return w[best], j[best]


def make_objective(kind: str, form: str, values: np.ndarray, n_behaviors: int, n_layers: int, *,
                   layer_probs: np.ndarray | None = None, patterns: np.ndarray | None = None,
                   probs: np.ndarray | None = None) -> Objective:
    """The objective of rule ``kind`` (``"zo"``/``"fo"``) in ``form`` (``"literal"``/``"weighted"``).

    Literal forms need ``layer_probs`` (m,); weighted forms ``patterns`` (U, n) bool and ``probs``
    (U,). ZO values are ``(m, n)``, FO values ``(n, n + 1)``.
    """
    values = np.asarray(values, dtype=np.float64)
    expected = (n_layers, n_behaviors) if kind == "zo" else (n_behaviors, n_behaviors + 1)
    if kind not in ("zo", "fo") or form not in ("literal", "weighted"):
        raise ValueError(f"unknown rule {kind!r}/{form!r}: kind is 'zo' or 'fo', form 'literal' or 'weighted'")
    if values.shape != expected:
        raise ValueError(f"{kind.upper()} values must have shape {expected}, got {values.shape}")
    if form == "literal":
        if layer_probs is None or np.shape(layer_probs) != (n_layers,):
            raise ValueError(f"the literal rule needs layer_probs of shape ({n_layers},)")
        return (ZOLiteral if kind == "zo" else FOLiteral)(values, n_behaviors, n_layers, layer_probs)
    if patterns is None or probs is None:
        raise ValueError("the weighted rule needs patterns and probs")
    return (ZOWeighted if kind == "zo" else FOWeighted)(values, n_behaviors, n_layers, patterns, probs)


# =========================================================================== select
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
    is_zo_literal = isinstance(objective, ZOLiteral)
    if method == "auto":
        if count <= ENUMERATION_LIMIT:
            return "enumerate"
        if is_zo_literal:
            return "assignment"
        return "dp" if objective.dp_feasible() else "local"
    if method == "exact":
        if is_zo_literal:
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
    if method == "assignment" and not is_zo_literal:
        raise ValueError("search='assignment' is the ZO literal rule's method (11); use 'dp' or 'local'")
    if method == "dp" and not (is_zo_literal or objective.dp_feasible()):
        raise ValueError(
            f"the DP over placed sets does not fit n={objective.n_behaviors}, m={objective.n_layers} "
            f"({dp_states(objective.n_behaviors, objective.n_layers)} sets; limits: n <= {DP_MAX_BEHAVIORS} "
            f"for the weighted rules, <= {DP_MAX_STATES} sets); use search='local'"
        )
    return method


def select(objective: Objective, method: str = "auto", start: Sequence[int] | None = None, *,
           beam_width: int = 32, max_rounds: int = 500) -> Selection:
    """The ordering that maximises ``objective`` (exactly, or by local search; see the module).

    Args:
        method: one of :data:`SEARCHES` (see :func:`resolve_search`).
        start: an ordering to start local search from as well (e.g. the previous greedy one).
        beam_width: width of the beam search that makes a local-search start (0: no beam; then
            the starts are ``start`` and the cheap ones).
        max_rounds: cap on local-search improvements.
    """
    concrete = resolve_search(objective, method)
    n, m = objective.n_behaviors, objective.n_layers
    if concrete == "enumerate":
        orderings = all_orderings(n, m)
        scores = objective.scores(orderings)
        best = int(np.argmax(scores))
        return Selection(tuple(int(x) for x in orderings[best]), float(scores[best]), concrete, True)
    if concrete == "assignment":
        result = objective.assignment()
        if result is None:
            if objective.dp_feasible():
                warnings.warn("scipy is not installed: the ZO assignment falls back to the subset DP",
                              RuntimeWarning, stacklevel=2)
                ordering, _ = objective.dp()
                return Selection(ordering, float(objective.scores(np.array([ordering]))[0]), "dp", True)
            raise ImportError("the ZO literal selection for large n needs scipy (pip install scipy)")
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

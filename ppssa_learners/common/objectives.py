"""Selection rules bound to a learner's tables, with what the searches need to maximise them.

An :class:`Objective` is one rule of :mod:`ppssa_learners.common.scores` (ZO or FO, under one reading of
``P(L_i controls)``) bound to the current tables: ``scores(orderings)`` for any candidates, plus
an exact method where one exists (:meth:`~Objective.dp`, the ZO pooled rule's linear
assignment) and starting points for local search. :func:`ppssa_learners.common.search.select` picks
the method. Make one with :func:`make_objective`.

Why the DP is exact for each rule (``docs/synthetic.md``):

* ZO conditional: placing ``j`` below the set ``S`` earns ``V[|S|, j] · P(s ∩ S = ∅, j ∈ s)``;
* FO weighted: ``c`` controls with ``j`` next exactly when ``c`` is the only behaviour of the
  set ``S`` above ``j`` that is active and ``j`` is active, so placing ``j`` earns
  ``Σ_{c∈S} V[c, j+1] · P(s ∩ S = {c}, j ∈ s)``, and the final set ``F`` adds
  ``Σ_{c∈F} V[c, 0] · P(s ∩ F = {c})``;
* FO pooled (22), placed bottom-up: ``c`` in layer ``i`` above the set ``U`` earns
  ``P(L_i) · (V[c, 0] + Σ_{j∈U} V[c, j+1])``;
* FO conditional, ``m = n`` only: see :class:`FOConditional`.

The pattern probabilities come from one subset-sum (zeta) transform of the observed pattern
distribution, ``Z[X, j] = Σ_{s ⊆ X, j ∈ s} p(s)``: ``P(s ∩ S = ∅, j ∈ s) = Z[~S, j]`` and
``P(s ∩ S = {c}, j ∈ s) = Z[~S ∪ {c}, j] - Z[~S, j]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ppssa_envs.core.subset_dp import dp_states, members, subset_dp, subset_sums, with_each_bit
from ppssa_learners.common.scores import (SELECTIONS, TABLES, _fo_layer_values, fo_conditional_scores, fo_pooled_scores,
                                   fo_weighted_scores, zo_conditional_scores, zo_pooled_scores)

__all__ = ["Objective", "ZOPooled", "ZOConditional", "FOPooled", "FOConditional", "FOWeighted",
           "make_objective", "DP_MAX_BEHAVIORS", "DP_MAX_STATES"]

#: the pattern rules' DP needs a ``(2^n, n)`` table of pattern probabilities
DP_MAX_BEHAVIORS = 16
#: the most placed-set states (subsets of size <= m) a DP may visit
DP_MAX_STATES = 2**16


class Objective:
    """One selection rule bound to its tables: ``scores(orderings)`` and what the searches need.

    Make one with :func:`make_objective`. Subclasses: ZO/FO under each reading.
    """

    kind = ""
    selection = ""
    polish = 1  #: local search runs from this many of the best starts

    def __init__(self, values: np.ndarray, n_behaviors: int, n_layers: int) -> None:
        self.values = np.asarray(values, dtype=np.float64)
        self.n_behaviors, self.n_layers = int(n_behaviors), int(n_layers)

    @property
    def rule(self) -> str:
        return f"{self.kind}_{self.selection}"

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


def _assignment(cost: np.ndarray) -> np.ndarray:
    """Columns of the maximum-weight assignment of every row of ``cost`` (m, n)."""
    from scipy.optimize import linear_sum_assignment  # imported when needed: it takes a second to load

    rows, cols = linear_sum_assignment(cost, maximize=True)
    return cols[np.argsort(rows)]


class _Pooled(Objective):
    selection = "pooled"
    polish = 8  # scoring is cheap: local search from this many of the best starts

    def __init__(self, values, n_behaviors, n_layers, layer_probs) -> None:
        super().__init__(values, n_behaviors, n_layers)
        self.layer_probs = np.asarray(layer_probs, dtype=np.float64)


class ZOPooled(_Pooled):
    """(11): ``Σ_i V[i, T(i)] P(L_i)``, a linear assignment."""

    kind = "zo"

    def scores(self, orderings):
        return zo_pooled_scores(self.values, self.layer_probs, np.asarray(orderings))

    def cost(self) -> np.ndarray:
        return self.values * self.layer_probs[:, None]  # (m, n)

    def assignment(self) -> tuple[tuple[int, ...], float]:
        cols = _assignment(self.cost())
        ordering = tuple(int(c) for c in cols)
        return ordering, float(self.scores(np.array([ordering]))[0])

    def dp(self):
        cost = self.cost()
        return subset_dp(self.n_behaviors, self.n_layers,
                         lambda k, subsets, parent, added: np.broadcast_to(cost[k], (subsets.size, cost.shape[1])))

    def starts(self, beam_width):
        return [np.array(self.assignment()[0])]


class FOPooled(_Pooled):
    """(22): pairs above-below weighted by the upper layer's frequency; DP over the set below."""

    kind = "fo"

    def scores(self, orderings):
        return fo_pooled_scores(self.values, self.layer_probs, np.asarray(orderings))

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
        starts.append(_assignment(cost))
        return starts


class _PatternRule(Objective):
    """A rule that reads the observed activation patterns (conditional and weighted forms)."""

    selection = "weighted"
    #: a pattern's term changes only under a move that touches this active layer (0: the first,
    #: the controlling one; 1: the second, the next active one) or one above it
    key_layer = 0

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
        return subset_sums(table, n)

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
        key = layer[:, self.key_layer]  # moves from this layer down matter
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


class ZOConditional(_PatternRule):
    """(11) with ``P(L_i controls | T)``: ``Σ_s p(s) V[c, T(c)]`` over the observed patterns."""

    kind = "zo"
    selection = "conditional"

    def scores(self, orderings):
        return zo_conditional_scores(self.values, self.patterns, self.probs, np.asarray(orderings))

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


class FOWeighted(_PatternRule):
    """``Σ_s p(s) V[T(c), T(q) + 1 or 0]`` over the observed patterns."""

    kind = "fo"
    key_layer = 1

    def scores(self, orderings):
        return fo_weighted_scores(self.values, self.patterns, self.probs, np.asarray(orderings))

    def dp(self):
        n, m, values = self.n_behaviors, self.n_layers, self.values
        zeta = self._zeta()
        z, z0 = zeta[:, :n], zeta[:, n]
        with_pair = with_each_bit(z, values[:, 1:], n)  # Σ_{c∉X} V[c, j+1] Z[X ∪ c, j]
        with_none = with_each_bit(z0, values[:, 0], n)  # Σ_{c∉X} V[c, 0] Z0[X ∪ c]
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



class FOConditional(_PatternRule):
    """(22) with ``P(L_i controls | T)`` and the printed unweighted sum over lower behaviours.

    Exact DP only when every behaviour is placed (``m = n``): placed bottom-up, behaviour ``c``
    above the set ``U`` controls exactly when it is active and nobody above it is, i.e. in the
    patterns ``s ⊆ U ∪ {c}``, so it earns ``Z[U ∪ {c}, c] · (V[c, 0] + Σ_{j∈U} V[c, j+1])``.
    With ``m < n`` the behaviours left out change who is "above", and local search is used.
    """

    selection = "conditional"
    kind = "fo"

    def scores(self, orderings):
        return fo_conditional_scores(self.values, self.patterns, self.probs, np.asarray(orderings))

    def dp_feasible(self) -> bool:
        return self.n_layers == self.n_behaviors and super().dp_feasible()

    def _gains_above(self, zeta: np.ndarray, values: np.ndarray, sets: np.ndarray) -> np.ndarray:
        n = self.n_behaviors
        bits = np.left_shift(np.int64(1), np.arange(n, dtype=np.int64))
        controls = zeta[sets[:, None] | bits[None, :], np.arange(n)]  # (L, n): P(c controls)
        below = members(sets, n).astype(np.float64) @ values[:, 1:].T
        return controls * (values[:, 0] + below)

    def dp(self):
        n = self.n_behaviors
        # placed bottom-up; behaviours relabelled n-1-j so that ties still read (0, 1, ..., m-1)
        flip = np.arange(n)[::-1]
        values = self.values[flip][:, np.concatenate([[0], flip + 1])]
        zeta = self._zeta()[:, :n]
        index = np.arange(1 << n)
        flipped = np.zeros(1 << n, dtype=np.int64)  # bitmask of the relabelled set
        for j in range(n):
            flipped |= ((index >> j) & 1) << (n - 1 - j)
        zeta = zeta[flipped][:, flip]
        placed, value = subset_dp(n, self.n_layers,
                                  lambda k, subsets, parent, added: self._gains_above(zeta, values, subsets))
        return tuple(int(flip[j]) for j in reversed(placed)), value

    def _contribution(self, orderings, first, second):
        per_layer = np.concatenate([_fo_layer_values(self.values, orderings),
                                    np.zeros((orderings.shape[0], 1))], axis=1)  # layer m: none
        return np.take_along_axis(per_layer, first.astype(np.int64), axis=1)

    def neighbour_scores(self, base, orderings, extra, lowest):
        # a swap or a move keeps the set below every layer above the ones it touches, hence their
        # terms; replacing a behaviour by an unused one (m < n) changes the set below every layer
        if self.n_layers < self.n_behaviors:
            return self.scores(orderings)
        return super().neighbour_scores(base, orderings, extra, lowest)

    def starts(self, beam_width):
        # the fully weighted rule's beam over the same tables and patterns: a good first guess
        return FOWeighted(self.values, self.n_behaviors, self.n_layers, self.patterns, self.probs).starts(beam_width)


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


def make_objective(kind: str, selection: str, values: np.ndarray, n_behaviors: int, n_layers: int, *,
                   layer_probs: np.ndarray | None = None, patterns: np.ndarray | None = None,
                   probs: np.ndarray | None = None) -> Objective:
    """The objective of table ``kind`` (one of :data:`~ppssa_learners.common.scores.TABLES`) under
    the reading ``selection`` (one of :data:`~ppssa_learners.common.scores.SELECTIONS`).

    ``"pooled"`` needs ``layer_probs`` (m,); ``"conditional"`` and ``"weighted"`` need ``patterns``
    (U, n) bool and ``probs`` (U,). ZO values are ``(m, n)``, FO values ``(n, n + 1)``.
    """
    values = np.asarray(values, dtype=np.float64)
    if kind not in TABLES or selection not in SELECTIONS:
        raise ValueError(f"unknown rule {kind!r}/{selection!r}: kind is one of {TABLES}, selection one of {SELECTIONS}")
    expected = (n_layers, n_behaviors) if kind == "zo" else (n_behaviors, n_behaviors + 1)
    if values.shape != expected:
        raise ValueError(f"{kind.upper()} values must have shape {expected}, got {values.shape}")
    if selection == "pooled":
        if layer_probs is None or np.shape(layer_probs) != (n_layers,):
            raise ValueError(f"the pooled reading needs layer_probs of shape ({n_layers},)")
        return (ZOPooled if kind == "zo" else FOPooled)(values, n_behaviors, n_layers, layer_probs)
    if patterns is None or probs is None:
        raise ValueError(f"the {selection} reading needs patterns and probs")
    if kind == "zo":  # ZO has no inner sum: its conditional and weighted readings coincide
        return ZOConditional(values, n_behaviors, n_layers, patterns, probs)
    return (FOConditional if selection == "conditional" else FOWeighted)(values, n_behaviors, n_layers, patterns, probs)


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

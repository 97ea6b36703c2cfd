"""Many learners of one class acting as one: how :func:`~ppssa_learners.common.loop.run_learning`
runs ``R`` learning runs at once.

A learner class that can act on many runs at once says so with :meth:`Learner.batch_key` (runs
with equal keys can share one :class:`LearnerBatch`) and :meth:`Learner.make_batch`. A batch keeps
the runs' tables as ``(G, ...)`` arrays, proposes, learns and selects for all ``G`` runs with
array operations, and writes every run's state back into its learner object when the loop ends
(:meth:`LearnerBatch.finish`), so that ``LearningResult.learners`` are what the run-by-run loop
would have left. Results are **bit for bit** those of the run-by-run path for the same seeds
(``tests/test_batched_learners.py`` checks every proposal, greedy ordering and final table): each
run still draws from its own generator in the same order, and every floating-point reduction is
done by the same numpy/BLAS call on the same operands as the run-by-run code (where a call's
rounding could depend on its operands' layout, the batch calls it once per run).

:class:`EnumeratedRule` is the selection at the heart of the batches of the decomposition
learners: every ordering (up to :data:`~ppssa_learners.common.search.ENUMERATION_LIMIT`) scored
under a pattern rule of :mod:`ppssa_learners.common.scores` from index tables built once, over all
``2^n`` activation patterns, instead of arbitrating every ordering in every pattern per episode.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate_patterns

__all__ = ["LearnerBatch", "EnumeratedRule", "batch_groups", "best_indices", "MAX_BATCH_BEHAVIORS",
           "MAX_INDEX_ENTRIES", "enumerated_rule"]

#: the index tables cover all ``2^n`` patterns: batches are made up to this many behaviours
MAX_BATCH_BEHAVIORS = 10
#: and up to this many (ordering, pattern) entries (8! orderings x 2^8 patterns fit)
MAX_INDEX_ENTRIES = 2**24
#: index entries a batch keeps of its runs' seen patterns (and the most kept as intp)
_CACHED_ENTRIES = 2**23


class LearnerBatch(ABC):
    """``G`` learners (equal :meth:`~ppssa_learners.common.base.Learner.batch_key`) acting at once.

    ``propose()`` and ``greedy()`` return ``(G, m)`` int arrays (row ``g`` is what
    ``learners[g].propose()`` / ``.greedy()`` would return); ``learn(orderings, rewards,
    episodes, rows)`` takes row ``rows[g]`` of the :class:`~ppssa_envs.core.task.EpisodeBatch`
    ``episodes`` as run ``g``'s episode; ``finish()`` writes every run's state into its learner.
    """

    def __init__(self, learners: Sequence[Any]) -> None:
        self.learners = list(learners)
        self.size = len(self.learners)

    @abstractmethod
    def propose(self) -> np.ndarray: ...

    @abstractmethod
    def learn(self, orderings: np.ndarray, rewards: np.ndarray, episodes: Any, rows: np.ndarray) -> None: ...

    @abstractmethod
    def greedy(self) -> np.ndarray: ...

    @abstractmethod
    def finish(self) -> None: ...


def batch_groups(learners: Sequence[Any]) -> tuple[list[tuple[np.ndarray, LearnerBatch]], list[int]]:
    """The learners split into batches (rows, batch) of equal :meth:`batch_key` and the indices of
    those run one by one (no key, or the same object given twice)."""
    keyed: dict[Any, list[int]] = {}
    singles: list[int] = []
    counts: dict[int, int] = {}
    for learner in learners:
        counts[id(learner)] = counts.get(id(learner), 0) + 1
    for r, learner in enumerate(learners):
        batch_key = getattr(learner, "batch_key", None)  # a duck-typed learner acts alone
        key = batch_key() if counts[id(learner)] == 1 and callable(batch_key) else None
        if key is None:
            singles.append(r)
        else:
            keyed.setdefault(key, []).append(r)
    groups = []
    for rows in keyed.values():
        members = [learners[r] for r in rows]
        groups.append((np.array(rows, dtype=np.int64), type(members[0]).make_batch(members)))
    return groups, singles


def best_indices(scores: np.ndarray, priority: np.ndarray | None) -> np.ndarray:
    """:func:`~ppssa_learners.common.scores.best_index` of every row of ``scores`` (G, K):
    the highest score, exact ties to the lowest ``priority[g]`` (None: the lowest index)."""
    if priority is None:
        return np.argmax(scores, axis=1)
    top = scores == scores.max(axis=1, keepdims=True)
    return np.argmin(np.where(top, priority, np.iinfo(priority.dtype).max), axis=1)


@lru_cache(maxsize=16)
def _tables(n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ordering ``(K, m)`` and its controlling / next active layer in every one of the
    ``2^n`` patterns (K, 2^n), as :func:`~ppssa_envs.core.ppssa.arbitrate_patterns` gives them."""
    orderings = all_orderings(n, m)
    keys = np.arange(1 << n, dtype=np.int64)
    bits = ((keys[:, None] >> np.arange(n)) & 1).astype(bool)
    ctrl, nxt = arbitrate_patterns(orderings, bits)
    # layers -1 .. m - 1 as int8 (m <= MAX_BATCH_BEHAVIORS): 10 MB each at 8! orderings, not 80
    ctrl, nxt = np.asarray(ctrl, dtype=np.int8), np.asarray(nxt, dtype=np.int8)
    for array in (ctrl, nxt):
        array.setflags(write=False)
    return orderings, ctrl, nxt


class EnumeratedRule:
    """Every ordering scored under one rule of :mod:`ppssa_learners.common.scores`, for ``G``
    tables at once, equal bit for bit to the rule's function on one table.

    ``rule``: ``"zo_conditional"``, ``"fo_conditional"``, ``"fo_weighted"`` (each pattern's term
    read from the table, or from FO's per-layer values (18), through an index table ``(K, 2^n)``
    built once; the sum over the patterns seen, ``Σ_s p(s) term``, is the same matrix-vector
    product per run as :func:`~ppssa_learners.common.scores.zo_conditional_scores` & co. make),
    ``"zo_pooled"``, ``"fo_pooled"`` (no patterns: array operations over all runs).
    """

    def __init__(self, rule: str, n: int, m: int) -> None:
        self.rule, self.n, self.m = rule, n, m
        self.orderings, ctrl, nxt = _tables(n, m)
        ctrl, nxt = ctrl.astype(np.int64), nxt.astype(np.int64)
        k = self.orderings.shape[0]
        self.n_orderings = k
        width = n + 1
        rows = np.arange(k)[:, None]
        safe = np.maximum(ctrl, 0)
        if rule == "zo_conditional":  # term V[c, T(c)]; sentinel: a 0 appended to the table
            index = safe * n + self.orderings[rows, safe]
            self.sentinel = m * n
        elif rule == "fo_conditional":  # term per_layer[k, c]
            index = rows * m + safe
            self.sentinel = k * m
        elif rule == "fo_weighted":  # term V[T(c), T(q) + 1 or 0]
            column = np.where(nxt >= 0, self.orderings[rows, np.maximum(nxt, 0)] + 1, 0)
            index = self.orderings[rows, safe] * width + column
            self.sentinel = n * width
        elif rule in ("zo_pooled", "fo_pooled"):
            index = None
        else:
            raise ValueError(f"no enumerated form of rule {rule!r}")
        # intp: take() reads it without a conversion per call (int32 for the largest tables)
        dtype = np.intp if k << n <= _CACHED_ENTRIES else np.int32
        self.index = None if index is None else np.where(ctrl >= 0, index, self.sentinel).astype(dtype)
        if rule.startswith("fo"):
            self._upper = self.orderings[:, :, None]
            self._lower = self.orderings[:, None, :] + 1
            self._below = np.triu(np.ones((m, m), dtype=bool), k=1)

    def _fo_layer_values(self, tables: np.ndarray) -> np.ndarray:
        """:func:`~ppssa_learners.common.scores._fo_layer_values` of every table (G, n, n+1): (G, K, m)."""
        pair = tables[:, self._upper, self._lower]  # (G, K, m, m)
        return tables[:, self.orderings, 0] + (pair * self._below).sum(axis=3)

    def scores(self, tables: np.ndarray, seen: np.ndarray | None = None, probs: np.ndarray | None = None,
               layer_probs: np.ndarray | None = None, cache: dict | None = None) -> np.ndarray:
        """Scores (G, K) of every ordering under ``tables`` (G, *table shape).

        Pattern rules: ``seen`` (G, 2^n) bool, the patterns each run has seen, ``probs`` (G, 2^n)
        their probabilities (the run's counts over its total). Pooled rules: ``layer_probs`` (G, m).
        ``cache``: a dict the caller keeps, where the index tables of each run's seen patterns are
        kept while it sees no new pattern.
        """
        g_count = tables.shape[0]
        if self.rule == "zo_pooled":
            picked = tables[:, np.arange(self.m), self.orderings]  # (G, K, m)
            return (picked * layer_probs[:, None, :]).sum(axis=2)
        if self.rule == "fo_pooled":
            return (self._fo_layer_values(tables) * layer_probs[:, None, :]).sum(axis=2)
        if self.rule == "fo_conditional":
            flat = self._fo_layer_values(tables).reshape(g_count, -1)
        else:
            flat = tables.reshape(g_count, -1)
        flat = np.concatenate([flat, np.zeros((g_count, 1))], axis=1)
        out = np.zeros((g_count, self.n_orderings))
        counts = seen.sum(axis=1).tolist()
        for g in range(g_count):
            if counts[g] == 0:
                continue  # no pattern seen: every score is 0, as the rule's function gives
            keys, columns = self._seen_columns(cache, g, seen[g], counts[g])
            out[g] = flat[g].take(columns) @ probs[g].take(keys)
        return out

    def _seen_columns(self, cache: dict | None, g: int, seen: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The seen pattern keys (sorted, as :class:`ActivationStats` keeps them) and the index
        table's columns for them (K, U), cached while the run sees no new pattern (patterns are
        only ever added, so their number identifies the set)."""
        cached = None if cache is None else cache.get(g)
        if cached is not None and cached[0] == count:
            return cached[1], cached[2]
        keys = np.flatnonzero(seen)
        columns = np.ascontiguousarray(self.index[:, keys])
        if cache is not None:
            held = cache.get("entries", 0) - (0 if cached is None else cached[2].size)
            if held + columns.size <= _CACHED_ENTRIES:  # else recomputed per call (8! orderings)
                cache[g] = (count, keys, columns)
                cache["entries"] = held + columns.size
            elif cached is not None:
                del cache[g]
                cache["entries"] = held
        return keys, columns


@lru_cache(maxsize=16)
def enumerated_rule(rule: str, n: int, m: int) -> EnumeratedRule:
    """The :class:`EnumeratedRule` of ``rule`` at ``n`` behaviours in ``m`` layers (built once)."""
    return EnumeratedRule(rule, n, m)

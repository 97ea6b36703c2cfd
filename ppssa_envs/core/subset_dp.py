"""Exact optimisation over orderings by dynamic programming over the *set* of placed behaviours.

An objective over the orderings of ``m`` out of ``n`` behaviours fits :func:`subset_dp` when each
placement's gain depends only on the set of behaviours placed before it, not on their order: the
best value of a set then does not depend on how it was reached, and one forward pass over the
sets of size ``0 .. m`` finds the optimum in ``O(Σ_k C(n, k) · n)`` work. The selection rules of
the learners (``docs/synthetic.md``) and the synthetic task's exact optimum both use it; it knows
nothing of either.

:func:`subset_sums` and :func:`with_each_bit` are the subset (zeta) transforms those objectives
build their gains from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["subset_dp", "dp_states", "members", "subset_sums", "with_each_bit", "GainFn"]


def _popcount(x: np.ndarray) -> np.ndarray:
    return np.bitwise_count(x).astype(np.int64)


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


def subset_sums(table: np.ndarray, n: int) -> np.ndarray:
    """Zeta transform over the first axis (length 2^n): ``out[X] = Σ_{s ⊆ X} table[s]``."""
    out = np.array(table, dtype=np.float64, copy=True)
    rest = out.shape[1:]
    for b in range(n):
        view = out.reshape((-1, 2, 1 << b) + rest)
        view[:, 1] += view[:, 0]
    return out


def with_each_bit(table: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """``out[X] = Σ_{c ∉ X} weights[c] * table[X ∪ {c}]`` (``weights`` (n,) or (n, ...))."""
    out = np.zeros_like(table)
    rest = table.shape[1:]
    for c in range(n):
        src = table.reshape((-1, 2, 1 << c) + rest)
        dst = out.reshape((-1, 2, 1 << c) + rest)
        dst[:, 0] += weights[c] * src[:, 1]
    return out


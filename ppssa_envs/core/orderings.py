"""Orderings (architectures) of a purely parallel subsumption architecture.

An *ordering* ``T`` is a sequence of ``m <= n`` distinct behaviour indices, ``T[0]`` the highest
layer (paper (2)-(3); the paper counts layers from 1, this code from 0). Replicating a behaviour
in two layers is pointless in a PPSSA (the lower copy is always suppressed), so the orderings
are the ``n!/(n-m)!`` partial permutations of ``m`` out of ``n`` behaviours.

Every ordering has an index in ``range(n_orderings(n, m))``: its rank in lexicographic order of
the partial permutations (``encode`` / ``decode``). ``all_orderings(n, m)`` lists them in that
order, so ``all_orderings(n, m)[encode(T, n)] == T``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from itertools import permutations

import numpy as np

from ppssa_envs.core.validation import check_int, is_integer

__all__ = [
    "n_orderings",
    "validate_ordering",
    "encode",
    "encode_array",
    "decode",
    "all_orderings",
]


def _check_sizes(n_behaviors: int, n_layers: int) -> None:
    check_int("n_behaviors", n_behaviors, 1)
    if not is_integer(n_layers) or not 1 <= n_layers <= n_behaviors:
        raise ValueError(f"n_layers must be an integer in [1, n_behaviors={n_behaviors}], got {n_layers!r}")


def n_orderings(n_behaviors: int, n_layers: int | None = None) -> int:
    """Number of orderings of ``n_layers`` distinct behaviours out of ``n_behaviors``: n!/(n-m)!."""
    n_layers = n_behaviors if n_layers is None else n_layers
    _check_sizes(n_behaviors, n_layers)
    return math.perm(n_behaviors, n_layers)


def validate_ordering(
    ordering: Sequence[int] | np.ndarray,
    n_behaviors: int,
    n_layers: int | None = None,
    names: Sequence[str] | None = None,
) -> tuple[int, ...]:
    """Check an ordering and return it as a tuple of ints, top layer first.

    Entries may be behaviour indices or, when ``names`` is given, behaviour names.
    Raises ``ValueError`` naming the bad value: unknown names, indices out of ``[0, n)``,
    repeated behaviours, a wrong number of layers, or an empty ordering.
    """
    # The common case, a valid tuple of plain ints (what the learners pass), returns without
    # building lists; anything else, and every invalid ordering, takes the checks below.
    if type(ordering) is tuple and all(type(b) is int for b in ordering):
        m = len(ordering)
        if (0 < m <= n_behaviors and (n_layers is None or m == n_layers) and len(set(ordering)) == m
                and min(ordering) >= 0 and max(ordering) < n_behaviors):
            return ordering
    if isinstance(ordering, (str, bytes)):
        raise ValueError(f"an ordering is a sequence of behaviours, got the string {ordering!r}")
    try:
        items = list(ordering)
    except TypeError:
        raise ValueError(f"an ordering is a sequence of behaviour indices, got {ordering!r}") from None
    if not items:
        raise ValueError("an ordering needs at least one layer, got an empty sequence")
    if len(items) > n_behaviors:
        raise ValueError(
            f"ordering {tuple(items)!r} has {len(items)} layers but there are only "
            f"{n_behaviors} behaviours (m <= n)"
        )
    if n_layers is not None and len(items) != n_layers:
        raise ValueError(f"ordering {tuple(items)!r} has {len(items)} layers, expected {n_layers}")
    result = []
    for item in items:
        if isinstance(item, str):
            if names is None or item not in names:
                known = ", ".join(names) if names is not None else "none (pass indices)"
                raise ValueError(f"unknown behaviour name {item!r}; known behaviours: {known}")
            result.append(list(names).index(item))
            continue
        if not is_integer(item):  # 2.0 is refused too: an index is never a float (no coercion)
            raise ValueError(f"behaviour index {item!r} in ordering {tuple(items)!r} is not an integer")
        if not 0 <= int(item) < n_behaviors:
            raise ValueError(
                f"behaviour index {int(item)} in ordering {tuple(items)!r} is out of range "
                f"[0, {n_behaviors})"
            )
        result.append(int(item))
    if len(set(result)) != len(result):
        repeated = sorted({b for b in result if result.count(b) > 1})
        label = [names[b] for b in repeated] if names is not None else repeated
        raise ValueError(
            f"ordering {tuple(result)!r} repeats behaviour(s) {label}: every layer must hold a "
            "different behaviour (a replicated behaviour is always suppressed in a PPSSA)"
        )
    return tuple(result)


def encode(ordering: Sequence[int], n_behaviors: int) -> int:
    """Index of ``ordering`` among all orderings of its length, in lexicographic order."""
    ordering = validate_ordering(ordering, n_behaviors)
    m = len(ordering)
    remaining = list(range(n_behaviors))
    index = 0
    for layer, behavior in enumerate(ordering):
        position = remaining.index(behavior)
        # each choice at this layer is followed by perm(n-layer-1, m-layer-1) completions
        index += position * math.perm(n_behaviors - layer - 1, m - layer - 1)
        remaining.pop(position)
    return index


def encode_array(orderings: np.ndarray | Sequence[Sequence[int]], n_behaviors: int) -> np.ndarray:
    """:func:`encode` of every row of an ``(N, m)`` integer array, as an ``(N,)`` int64 array.

    Raises ``ValueError`` naming the first bad row: indices out of ``[0, n)``, repeats, a
    non-integer array, or more layers than behaviours.
    """
    check_int("n_behaviors", n_behaviors, 1)
    rows = np.asarray(orderings)
    if rows.ndim != 2 or (rows.size and not np.issubdtype(rows.dtype, np.integer)):
        raise ValueError(f"expected an (N, m) integer array of orderings, got shape {rows.shape} "
                         f"and dtype {rows.dtype}")
    n_rows, m = rows.shape
    if n_rows == 0:
        return np.zeros(0, dtype=np.int64)
    bad = (rows < 0) | (rows >= n_behaviors)
    repeats = np.zeros(n_rows, dtype=bool)
    if m > 1:
        ranked = np.sort(rows, axis=1)
        repeats = (ranked[:, 1:] == ranked[:, :-1]).any(axis=1)
    if m > n_behaviors or bad.any() or repeats.any():
        first = int(np.flatnonzero(bad.any(axis=1) | repeats)[0]) if m <= n_behaviors else 0
        validate_ordering(tuple(int(b) for b in rows[first]), n_behaviors)  # raises, naming the row
    rows = rows.astype(np.int64, copy=False)
    index = np.zeros(n_rows, dtype=np.int64)
    for layer in range(m):
        # position among the behaviours not used above: the index less the smaller ones used above
        below_used = (rows[:, :layer] < rows[:, layer:layer + 1]).sum(axis=1)
        index += (rows[:, layer] - below_used) * math.perm(n_behaviors - layer - 1, m - layer - 1)
    return index


def decode(index: int, n_behaviors: int, n_layers: int | None = None) -> tuple[int, ...]:
    """The ordering with the given lexicographic index (inverse of :func:`encode`)."""
    n_layers = n_behaviors if n_layers is None else n_layers
    total = n_orderings(n_behaviors, n_layers)
    if not is_integer(index) or not 0 <= index < total:
        raise ValueError(
            f"ordering index {index!r} is out of range [0, {total}) for n={n_behaviors}, m={n_layers}"
        )
    index = int(index)
    remaining = list(range(n_behaviors))
    ordering = []
    for layer in range(n_layers):
        block = math.perm(n_behaviors - layer - 1, n_layers - layer - 1)
        position, index = divmod(index, block)
        ordering.append(remaining.pop(position))
    return tuple(ordering)


@lru_cache(maxsize=32)
def _all_orderings(n_behaviors: int, n_layers: int) -> np.ndarray:
    table = np.array(list(permutations(range(n_behaviors), n_layers)), dtype=np.int64)
    table.setflags(write=False)
    return table


def all_orderings(n_behaviors: int, n_layers: int | None = None) -> np.ndarray:
    """Every ordering as a read-only ``(n!/(n-m)!, m)`` int array, in index order.

    Refuses sizes above one million orderings: enumerate those with a generator instead.
    """
    n_layers = n_behaviors if n_layers is None else n_layers
    total = n_orderings(n_behaviors, n_layers)
    if total > 1_000_000:
        raise ValueError(
            f"n={n_behaviors}, m={n_layers} has {total} orderings; refusing to enumerate more "
            "than 1,000,000"
        )
    return _all_orderings(int(n_behaviors), int(n_layers))

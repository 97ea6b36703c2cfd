"""The learning rate (36) and the stochastic-approximation update (13)/(23)/(24) of ZO and FO.

``V_e <- (1 - α) V_e + α r`` for each record credited to table entry ``e``; conditions (14) on α
hold for the running-mean schedule (``"count"``); the paper's (36) decays geometrically, so its
sum is finite (see ``docs/design.md`` §5 for what that implies).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["SCHEDULES", "credited_cells", "ordering_cells", "learning_rate", "update_values"]

#: "paper": α = α0 · decay^episode (36), the same α for every record of the episode;
#: "constant": α = α0; "count": α = 1 / (visits of the entry), i.e. the running sample mean;
#: "per_episode": (36), but each entry is updated once per episode, with the mean reward of the
#: records it got in that episode (one observation per entry per episode).
SCHEDULES = ("paper", "constant", "count", "per_episode")


def credited_cells(orderings: np.ndarray, n: int, kind: str) -> np.ndarray:
    """The flat table entry a record credits under each ordering of ``orderings`` (G, m), -1
    where no layer controls: ZO (13) ``V[i, T(i)]``, read at ``[g, controlling + 1]`` (G, m + 1);
    FO ``V[T(i), T(q) + 1]`` (24), or ``V[T(i), 0]`` (23) when no layer below is active, read at
    ``[g, controlling + 1, next active + 1]`` (G, m + 1, m + 1)."""
    orderings = np.asarray(orderings, dtype=np.int64)
    g_count, m = orderings.shape
    if kind == "zo":
        return np.concatenate([np.full((g_count, 1), -1), np.arange(m) * n + orderings], axis=1)
    column = np.concatenate([np.zeros((g_count, 1), dtype=np.int64), orderings + 1], axis=1)
    table = np.full((g_count, m + 1, m + 1), -1, dtype=np.int64)
    table[:, 1:, :] = orderings[:, :, None] * (n + 1) + column[:, None, :]
    return table


@lru_cache(maxsize=4096)
def ordering_cells(ordering: tuple[int, ...], n: int, kind: str) -> np.ndarray:
    """:func:`credited_cells` of one ordering (a tuple), read-only and kept: every learner of a
    run that credits the same ordering, episode after episode, reads the same map."""
    cells = credited_cells(np.array([ordering]), n, kind)[0]
    cells.setflags(write=False)
    return cells


def learning_rate(alpha0: float, decay: float, episode: int, schedule: str) -> float:
    """α for an episode (0-based index): (36) for ``"paper"`` and ``"per_episode"``, α0 for
    ``"constant"`` (``"count"`` ignores it)."""
    if schedule in ("paper", "per_episode"):
        return alpha0 * decay**episode
    return alpha0


def update_values(values: np.ndarray, visits: np.ndarray, entries: np.ndarray, rewards: np.ndarray,
                  alpha: float, schedule: str) -> None:
    """Apply ``V_e <- (1 - α) V_e + α r`` for each record ``(entries[q], rewards[q])`` in order.

    In place on the flat arrays ``values`` / ``visits``. Equal (to rounding) to looping over the
    records one by one: with one α per episode, ``c`` updates of an entry give
    ``(1-α)^c V + Σ_q α (1-α)^(c-1-q) r_q``; with ``"count"`` the entry becomes the mean of every
    reward it has received.

    The batched learners (:mod:`ppssa_learners.decomposition.batched`) call it on all runs' tables
    laid end to end (each run's entries offset by its table): one stable sort groups the records by
    (run, entry) in time order, so every ``np.add.reduceat`` segment holds, in the same order, what
    the run's own call sums, and every other operation is elementwise, so each run's table comes
    out bit for bit as from its own call. (The sort keys are narrowed where they fit: a stable
    sort's order depends on the keys only.)
    """
    if entries.size == 0:
        return
    keys = entries.astype(np.int16 if values.size <= np.iinfo(np.int16).max else np.int32)
    order = np.argsort(keys, kind="stable")  # records grouped by entry, in time order
    e_sorted, r_sorted = entries[order], rewards[order]
    start = np.flatnonzero(np.concatenate([[True], e_sorted[1:] != e_sorted[:-1]]))
    unique = e_sorted[start]
    count = np.diff(np.append(start, e_sorted.size))
    if schedule == "per_episode":
        means = np.add.reduceat(r_sorted, start) / count
        values[unique] = (1.0 - alpha) * values[unique] + alpha * means
        visits[unique] += 1
        return
    if schedule == "count":
        sums = np.add.reduceat(r_sorted, start)
        n_old = visits[unique]
        values[unique] = (values[unique] * n_old + sums) / (n_old + count)
    else:
        remaining = np.repeat(start + count, count) - 1 - np.arange(e_sorted.size)  # later updates of the entry
        powers = (1.0 - alpha) ** np.arange(int(count.max()) + 1)  # (1 - α)^k, k = 0 .. the most updates
        weighted = alpha * powers[remaining] * r_sorted
        values[unique] = powers[count] * values[unique] + np.add.reduceat(weighted, start)
    visits[unique] += count

"""The learning rate (36) and the stochastic-approximation update (13)/(23)/(24) of ZO and FO.

``V_e <- (1 - α) V_e + α r`` for each record credited to table entry ``e``; conditions (14) on α
hold for the running-mean schedule (``"count"``); the paper's (36) decays geometrically, so its
sum is finite (see ``docs/design.md`` §5 for what that implies).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SCHEDULES", "learning_rate", "update_values"]

#: "paper": α = α0 · decay^episode (36), the same α for every record of the episode;
#: "constant": α = α0; "count": α = 1 / (visits of the entry), i.e. the running sample mean;
#: "per_episode": (36), but each entry is updated once per episode, with the mean reward of the
#: records it got in that episode (one observation per entry per episode).
SCHEDULES = ("paper", "constant", "count", "per_episode")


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
    """
    if entries.size == 0:
        return
    order = np.argsort(entries, kind="stable")  # records grouped by entry, in time order
    e_sorted, r_sorted = entries[order], rewards[order]
    unique, start, count = np.unique(e_sorted, return_index=True, return_counts=True)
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
        position = np.arange(e_sorted.size) - np.repeat(start, count)  # index within its entry
        remaining = np.repeat(count, count) - 1 - position  # later updates of the same entry
        weighted = alpha * (1.0 - alpha) ** remaining * r_sorted
        values[unique] = (1.0 - alpha) ** count * values[unique] + np.add.reduceat(weighted, start)
    visits[unique] += count

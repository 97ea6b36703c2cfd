"""What ZO and FO share: the learning rate (36), the stochastic-approximation update (13)/(23)/(24),
activation statistics for the selection rules, and exploration by a random change."""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.ppssa import activation_patterns, arbitrate
from ppssa_learners.base import check_rate

__all__ = ["SCHEDULES", "learning_rate", "update_values", "ActivationStats", "random_change", "check_trace"]

#: "paper": α = α0 · decay^episode (36), the same α for every record of the episode;
#: "constant": α = α0; "count": α = 1 / (visits of the entry), i.e. the running sample mean.
SCHEDULES = ("paper", "constant", "count")


def learning_rate(alpha0: float, decay: float, episode: int, schedule: str) -> float:
    """α for an episode (0-based index): (36) for ``"paper"``, α0 for ``"constant"``."""
    if schedule == "paper":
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


class ActivationStats:
    """Counts of what the traces showed, for the selection rules.

    * ``layer_counts[i]``: records in which layer ``i`` controlled — the paper's literal
      ``P(L_i is cont.)`` is their frequency (it ignores that it depends on ``T``);
    * ``pattern_counts``: how often each activation pattern over all ``n`` behaviours occurred
      (every predicate is evaluated on every step, whatever ``T``), from which the weighted rules
      estimate, for any candidate ``T``, how often each layer would control and which behaviour
      would be next active.
    """

    def __init__(self, n_behaviors: int, n_layers: int) -> None:
        self.n_behaviors, self.n_layers = n_behaviors, n_layers
        self.layer_counts = np.zeros(n_layers, dtype=np.int64)
        self.pattern_keys = np.zeros(0, dtype=np.int64)  # sorted pattern integers seen
        self.pattern_counts = np.zeros(0, dtype=np.int64)

    def add(self, active: np.ndarray, controlling: np.ndarray) -> None:
        ctrl = controlling[controlling >= 0]
        self.layer_counts += np.bincount(ctrl, minlength=self.n_layers)
        keys, counts = np.unique(activation_patterns(active.reshape(-1, self.n_behaviors)), return_counts=True)
        merged = np.union1d(self.pattern_keys, keys)
        total = np.zeros(merged.size, dtype=np.int64)
        total[np.searchsorted(merged, self.pattern_keys)] += self.pattern_counts
        total[np.searchsorted(merged, keys)] += counts
        self.pattern_keys, self.pattern_counts = merged, total

    def layer_probabilities(self) -> np.ndarray:
        """Observed frequency of each layer controlling; uniform before any record."""
        total = self.layer_counts.sum()
        if total == 0:
            return np.full(self.n_layers, 1.0 / self.n_layers)
        return self.layer_counts / total

    def patterns(self) -> tuple[np.ndarray, np.ndarray]:
        """``(active (U, n) bool, probability (U,))`` of the patterns seen so far."""
        bits = ((self.pattern_keys[:, None] >> np.arange(self.n_behaviors)) & 1).astype(bool)
        total = self.pattern_counts.sum()
        probs = self.pattern_counts / total if total else self.pattern_counts.astype(float)
        return bits, probs

    def state(self) -> dict[str, np.ndarray]:
        return {"layer_counts": self.layer_counts.copy(), "pattern_keys": self.pattern_keys.copy(),
                "pattern_counts": self.pattern_counts.copy()}

    def load(self, state: dict[str, Any]) -> None:
        self.layer_counts = np.array(state["layer_counts"], dtype=np.int64)
        self.pattern_keys = np.array(state["pattern_keys"], dtype=np.int64)
        self.pattern_counts = np.array(state["pattern_counts"], dtype=np.int64)


def random_change(ordering: tuple[int, ...], n_behaviors: int, rng: np.random.Generator) -> tuple[int, ...]:
    """The paper's exploration, "a random change in the optimal architecture".

    Swaps two randomly chosen layers; when ``m < n`` it may instead (with the probability that a
    uniformly drawn second behaviour is one not in ``T``) put an unused behaviour in a random
    layer. Always returns a different ordering when one exists.
    """
    layers = list(ordering)
    m = len(layers)
    if m == 1 and n_behaviors == 1:
        return tuple(layers)
    unused = [b for b in range(n_behaviors) if b not in layers]
    layer = int(rng.integers(m))
    # choose the "other" element uniformly among the other m-1 layers and the unused behaviours
    other = int(rng.integers(m - 1 + len(unused)))
    if other < m - 1:
        partner = other if other < layer else other + 1
        layers[layer], layers[partner] = layers[partner], layers[layer]
    else:
        layers[layer] = unused[other - (m - 1)]
    return tuple(layers)


def check_trace(info: dict[str, Any], ordering: tuple[int, ...], n_behaviors: int) -> dict[str, np.ndarray]:
    """The trace from ``info``, checked against the ordering it claims to come from."""
    if not isinstance(info, dict) or "trace" not in info:
        raise ValueError("this learner needs info['trace'] (run the meta-env with record_trace=True)")
    trace = info["trace"]
    try:
        active = np.asarray(trace["active"], dtype=bool)
        controlling = np.asarray(trace["controlling"], dtype=np.int64)
        next_active = np.asarray(trace["next_active"], dtype=np.int64)
        reward = np.asarray(trace["reward"], dtype=np.float64)
    except KeyError as missing:
        raise ValueError(f"info['trace'] lacks {missing}; it needs active, controlling, next_active, reward") from None
    if active.ndim != 3 or active.shape[2] != n_behaviors:
        raise ValueError(f"trace['active'] must be (steps, robots, {n_behaviors}), got shape {active.shape}")
    steps_robots = active.shape[:2]
    for name, array in (("controlling", controlling), ("next_active", next_active), ("reward", reward)):
        if array.shape != steps_robots:
            raise ValueError(f"trace[{name!r}] has shape {array.shape}, expected {steps_robots}")
    if not np.isfinite(reward).all():
        raise ValueError("trace['reward'] contains NaN or infinite values")
    m = len(ordering)
    if (controlling < -1).any() or (controlling >= m).any() or (next_active < -1).any() or (next_active >= m).any():
        raise ValueError(f"trace layers must be in [-1, {m}) for an ordering of {m} layers")
    # The trace must be the one this ordering produces: the controlling layer is the highest
    # layer whose behaviour is active.
    layer_active = active[..., list(ordering)]
    expected_ctrl, expected_next = arbitrate(layer_active, np.arange(m))
    if not np.array_equal(expected_ctrl, controlling):
        raise ValueError(
            f"info['trace'] does not match ordering {ordering}: its controlling layers are not the "
            "highest active layers of that ordering"
        )
    if not np.array_equal(expected_next, next_active):
        raise ValueError(
            f"info['trace'] does not match ordering {ordering}: its next active layers are not the "
            "highest active layers below the controlling one"
        )
    lost = np.asarray(trace.get("lost_reward", np.zeros(0)), dtype=np.float64)
    if lost.ndim != 1 or not np.isfinite(lost).all():
        raise ValueError(f"trace['lost_reward'] must be a 1-d array of finite rewards, got shape {lost.shape}")
    if lost.size and active.shape[0] == 0:
        raise ValueError("trace['lost_reward'] has lost steps but the trace has no step that ran")
    return {"active": active, "controlling": controlling, "next_active": next_active, "reward": reward,
            "lost_reward": lost}

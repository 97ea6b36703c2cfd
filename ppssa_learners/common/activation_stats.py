"""What the traces showed of the activation patterns: the input of the selection rules."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import activation_patterns
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import check_array

__all__ = ["ActivationStats", "DENSE_PATTERNS", "count_patterns", "episode_counts"]

#: up to this many behaviours, patterns are counted in a table of all 2^n of them (no sort)
DENSE_PATTERNS = 12


def count_patterns(codes: np.ndarray, n_behaviors: int, with_record: bool = False) -> tuple[np.ndarray, ...]:
    """The distinct pattern keys among ``codes`` (sorted, int64) and how often each occurs: what
    ``np.unique(codes, return_counts=True)`` gives; with ``with_record``, also the index of a
    record of each key (any one of its records; ``np.unique``'s first beyond
    :data:`DENSE_PATTERNS` behaviours)."""
    codes = np.asarray(codes, dtype=np.int64).reshape(-1)
    if n_behaviors > DENSE_PATTERNS:
        return np.unique(codes, return_index=with_record, return_counts=True)
    table = np.bincount(codes, minlength=1 << n_behaviors)
    keys = np.flatnonzero(table).astype(np.int64)
    if not with_record:
        return keys, table[keys]
    record = np.empty(table.size, dtype=np.intp)
    record[codes] = np.arange(codes.size)
    return keys, record[keys], table[keys]


def episode_counts(trace: Trace, n_layers: int, repeat_lost: bool = True,
                   with_record: bool = False) -> tuple[np.ndarray, ...]:
    """What :meth:`ActivationStats.add` counts of one episode's records, ``(layer counts, pattern
    keys, pattern counts)``, with the steps lost after an early end counted as repeats of the
    slip step's records (``repeat_lost``: how the decompositions credit them, ``"per_step"``);
    with ``with_record``, also a record of each key (:func:`count_patterns`)."""
    n = trace.active.shape[-1]
    flat_ctrl = trace.controlling.reshape(-1)
    codes = activation_patterns(trace.active.reshape(-1, n))
    counted = count_patterns(codes, n, with_record)
    keys, counts = counted[0], counted[-1]
    layers = np.bincount(flat_ctrl[flat_ctrl >= 0], minlength=n_layers)
    lost, robots = trace.lost_reward.size, trace.controlling.shape[1]
    if repeat_lost and lost and codes.size:  # each lost step: the slip step's records once more
        last_ctrl = flat_ctrl[-robots:]
        layers = layers + lost * np.bincount(last_ctrl[last_ctrl >= 0], minlength=n_layers)
        counts = counts + lost * np.bincount(np.searchsorted(keys, codes[-robots:]), minlength=keys.size)
    return (layers, keys, counts, counted[1]) if with_record else (layers, keys, counts)


class ActivationStats:
    """Counts of what the traces showed, for the selection rules.

    * ``layer_counts[i]``: records in which layer ``i`` controlled — the pooled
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
        keys, counts = count_patterns(activation_patterns(active.reshape(-1, self.n_behaviors)), self.n_behaviors)
        self.add_counts(np.bincount(ctrl, minlength=self.n_layers), keys, counts)

    def add_counts(self, layer_counts: np.ndarray, keys: np.ndarray, counts: np.ndarray) -> None:
        """Add records already counted: ``layer_counts`` (m,) and ``counts`` of the sorted, distinct
        pattern ``keys`` (what :meth:`add` counts from a trace; a learner that has them adds them)."""
        self.layer_counts += layer_counts
        known = self.pattern_keys
        at = np.searchsorted(known, keys)
        if at.size == 0 or (at[-1] < known.size and np.array_equal(known[at], keys)):  # no new pattern
            total = self.pattern_counts.copy()
            total[at] += counts
            self.pattern_counts = total
            return
        merged = np.union1d(known, keys)
        total = np.zeros(merged.size, dtype=np.int64)
        total[np.searchsorted(merged, known)] += self.pattern_counts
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
        """Adopt ``state`` (from :meth:`state`), validated: counts non-negative, layer counts one
        per layer, pattern keys sorted, distinct and within the ``2^n`` patterns."""
        if not isinstance(state, Mapping) or not {"layer_counts", "pattern_keys", "pattern_counts"} <= set(state):
            raise ValueError(f"state['stats'] is not activation statistics (layer_counts, pattern_keys, "
                             f"pattern_counts), got {state!r}")
        # integers only: 1.5 patterns or True counts are refused, not truncated
        layer_counts = check_array("state['stats']['layer_counts']", state["layer_counts"], np.int64)
        keys = check_array("state['stats']['pattern_keys']", state["pattern_keys"], np.int64)
        counts = check_array("state['stats']['pattern_counts']", state["pattern_counts"], np.int64)
        if layer_counts.shape != (self.n_layers,) or (layer_counts < 0).any():
            raise ValueError(f"state['stats']['layer_counts'] must be {self.n_layers} counts >= 0, got {layer_counts}")
        if keys.ndim != 1 or counts.shape != keys.shape or (counts < 0).any():
            raise ValueError("state['stats'] pattern_keys and pattern_counts must be equal-length, counts >= 0")
        if keys.size and (keys.min() < 0 or keys.max() >= 2**self.n_behaviors or (np.diff(keys) <= 0).any()):
            raise ValueError(f"state['stats']['pattern_keys'] must be sorted distinct patterns in [0, 2^{self.n_behaviors})")
        self.layer_counts, self.pattern_keys, self.pattern_counts = layer_counts, keys, counts

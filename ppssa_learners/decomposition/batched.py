"""The ZO / FO learners and the semi-bandits over their tables, many runs at once
(:class:`~ppssa_learners.common.batch.LearnerBatch`).

:class:`DecompositionBatch` holds ``G`` runs of one learner class with equal options: the tables
``(G, *shape)``, the visits, the activation statistics as dense ``(G, 2^n)`` pattern counts, and
selects by scoring every ordering (:class:`~ppssa_learners.common.batch.EnumeratedRule`). It is
made only where the learner selects by enumeration (``search="enumerate"``, or ``"auto"`` up to
:data:`~ppssa_learners.common.search.ENUMERATION_LIMIT` orderings); the exact and local searches
stay run by run.

Bit for bit the run-by-run learners' results (``tests/test_batched_learners.py``):

* credit, (13)/(23)/(24) through :func:`~ppssa_learners.decomposition.updates.update_values`:
  every run's records in the same order (time, then robot, the lost steps after the slip step),
  grouped per (run, entry) by one stable sort, so each entry's records are summed by the same
  ``np.add.reduceat`` segment as the run's own sort gives; the learning rate is the same scalar
  (the runs of a batch share their options and episode count);
* selection: per run the same ``(K, U) @ (U,)`` product of pattern terms and probabilities;
* exploration, posterior draws: each run's own generator, called as the learner calls it.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import activation_patterns
from ppssa_learners.common.batch import LearnerBatch, best_indices, enumerated_rule
from ppssa_learners.decomposition.exploration import random_change
from ppssa_learners.decomposition.updates import credited_cells, learning_rate, update_values

__all__ = ["DecompositionBatch", "rule_of"]


def rule_of(kind: str, selection: str) -> str:
    """The :class:`EnumeratedRule` name of table ``kind`` under ``selection`` (as
    :func:`~ppssa_learners.common.objectives.make_objective` picks the objective)."""
    if selection == "pooled":
        return f"{kind}_pooled"
    if kind == "zo":
        return "zo_conditional"
    return "fo_conditional" if selection == "conditional" else "fo_weighted"


class DecompositionBatch(LearnerBatch):
    """``G`` ZO / FO learners (or semi-bandits over their tables) of one class and options."""

    def __init__(self, learners) -> None:
        super().__init__(learners)
        first = learners[0]
        self.kind, self.n, self.m = first.kind, first.n_behaviors, first.n_layers
        self.semi = hasattr(first, "proposal_values")  # a SemiBandit: its own propose()
        self.rule = enumerated_rule(rule_of(self.kind, first.selection), self.n, self.m)
        self.orderings = self.rule.orderings
        self.shape = first._table_shape()
        self.values = np.stack([learner.values for learner in learners]).astype(np.float64)
        self.visits = np.stack([learner.visits for learner in learners]).astype(np.int64)
        patterns = 1 << self.n
        self.pattern_counts = np.zeros((self.size, patterns), dtype=np.int64)
        self.seen = np.zeros((self.size, patterns), dtype=bool)
        for g, learner in enumerate(learners):
            self.pattern_counts[g, learner.stats.pattern_keys] = learner.stats.pattern_counts
            self.seen[g, learner.stats.pattern_keys] = True
        self.layer_counts = np.stack([learner.stats.layer_counts for learner in learners]).astype(np.int64)
        self.episodes = first.episodes
        self.options = {"alpha0": first.alpha0, "decay": first.decay, "schedule": first.schedule,
                        "explore": first.explore, "lost_steps": first.lost_steps}
        self.priority = None if first.ties == "lowest" else np.stack([learner.tie_priority() for learner in learners])
        if self.semi:
            self.reward_count = np.array([learner.reward_count for learner in learners], dtype=np.int64)
            self.reward_mean = np.array([learner.reward_mean for learner in learners], dtype=np.float64)
            self.reward_m2 = np.array([learner.reward_m2 for learner in learners], dtype=np.float64)
        self._greedy: np.ndarray | None = None
        self._cache: dict = {}

    # ------------------------------------------------------------------ selection
    def select(self, tables: np.ndarray) -> np.ndarray:
        """The best ordering (G, m) of every run under ``tables`` (G, *shape), ties as the learner
        breaks them (:meth:`DecompositionLearner._select` by enumeration)."""
        if self.rule.rule.endswith("pooled"):
            total = self.layer_counts.sum(axis=1, keepdims=True)
            layer_probs = np.where(total == 0, 1.0 / self.m, self.layer_counts / np.maximum(total, 1))
            scores = self.rule.scores(tables, layer_probs=layer_probs)
        else:
            total = self.pattern_counts.sum(axis=1, keepdims=True)
            with np.errstate(invalid="ignore", divide="ignore"):  # no record yet: probabilities 0
                probs = np.where(total == 0, 0.0, self.pattern_counts / total)
            scores = self.rule.scores(tables, self.seen, probs, cache=self._cache)
        return self.orderings[best_indices(scores, self.priority)]

    def greedy(self) -> np.ndarray:
        if self._greedy is None:
            self._greedy = self.select(self.shrunk_means() if self.semi else self.values)
        return self._greedy

    def propose(self) -> np.ndarray:
        if self.semi:
            return self.select(self.proposal_values())
        best = self.greedy()
        explore = self.options["explore"]
        if explore <= 0:
            return best.copy()
        out = best.copy()
        for g, learner in enumerate(self.learners):
            if learner.rng.random() < explore:
                out[g] = random_change(tuple(int(x) for x in best[g]), self.n, learner.rng)
        return out

    # ------------------------------------------------------------------ semi-bandit statistics
    def reward_std(self) -> np.ndarray:
        """:attr:`SemiBandit.reward_std` of every run (G,)."""
        ok = (self.reward_count >= 2) & (self.reward_m2 > 0.0)
        return np.where(ok, np.sqrt(self.reward_m2 / np.maximum(self.reward_count, 1)), 1.0)

    def shrunk_means(self) -> np.ndarray:
        mean = self.reward_mean.reshape((-1,) + (1,) * len(self.shape))
        return (mean + self.values * self.visits) / (self.visits + 1)

    def proposal_values(self) -> np.ndarray:
        first = self.learners[0]
        column = (-1,) + (1,) * len(self.shape)
        std = self.reward_std()
        if hasattr(first, "c"):  # CUCB: U = μ̃ + c σ̂ sqrt(2 ln N / (n + 1))
            log_n = np.array([math.log(max(int(count), 1)) for count in self.reward_count])
            scale = (first.c * std).reshape(column)
            return self.shrunk_means() + scale * np.sqrt(2.0 * log_n.reshape(column) / (self.visits + 1))
        # CTS: θ ~ N(μ̃, σ̂² / (n + 1)), one standard normal per cell from each run's generator
        draws = np.stack([learner.rng.standard_normal(self.shape) for learner in self.learners])
        return self.shrunk_means() + std.reshape(column) * draws / np.sqrt(self.visits + 1)

    # ------------------------------------------------------------------ learning
    def _entries(self, orderings: np.ndarray, controlling: np.ndarray, next_active: np.ndarray) -> np.ndarray:
        """Flat table entry credited by every record (G, H, robots), -1 none: the learners'
        ``_entries`` under each run's ordering, read from a per-run table of the ``(controlling,
        next active)`` layer pairs."""
        g_count, m = orderings.shape[0], self.m
        table = credited_cells(orderings, self.n, self.kind)  # (G, m + 1) or (G, m + 1, m + 1)
        index = controlling + 1 if self.kind == "zo" else (controlling + 1) * (m + 1) + (next_active + 1)
        width = table[0].size
        return table.reshape(-1)[index + (np.arange(g_count) * width)[:, None, None]]

    def learn(self, orderings: np.ndarray, rewards: np.ndarray, episodes: Any, rows: np.ndarray) -> None:
        rewards = np.asarray(rewards, dtype=np.float64)
        if not np.isfinite(rewards).all():
            bad = rewards[~np.isfinite(rewards)][0]
            raise ValueError(f"reward must be a finite number, got {bad!r}")
        shared = _records(episodes)
        rows = _as_slice(rows)  # a block of consecutive runs (the usual case) is read as views, not copies
        steps, ran, slip, lost = shared.steps[rows], shared.ran[rows], shared.slip[rows], shared.lost[rows]
        controlling, next_active = shared.controlling[rows], shared.next_active[rows]  # (G, H, robots)
        patterns, raw_reward = shared.patterns[rows], shared.raw_reward[rows]
        g_count, horizon, robots = controlling.shape
        g_rows = np.arange(g_count)
        entries = self._entries(orderings, controlling, next_active)
        mode = self.options["lost_steps"]
        has_lost = shared.has_lost
        per_step = mode == "per_step" and has_lost
        record_reward = raw_reward
        if mode == "lump" and has_lost:
            record_reward = raw_reward.copy()
            for g in np.flatnonzero(steps < horizon):  # the slip step's records get the whole lost rest
                record_reward[g, slip[g]] += lost[g, steps[g]:].sum()
        counted = None if per_step else np.broadcast_to(ran[:, :, None], entries.shape)  # records kept
        credited = entries >= 0 if counted is None else counted & (entries >= 0)
        size = self.values[0].size
        flat_entries = (entries + (g_rows * size)[:, None, None])[credited]
        flat_rewards = record_reward[credited]
        alpha = learning_rate(self.options["alpha0"], self.options["decay"], self.episodes, self.options["schedule"])
        update_values(self.values.reshape(-1), self.visits.reshape(-1), flat_entries, flat_rewards, alpha,
                      self.options["schedule"])
        # activation statistics: ActivationStats.add over the same records, as counts per run
        hit = controlling >= 0 if counted is None else counted & (controlling >= 0)
        layer_keys = (controlling + (g_rows * self.m)[:, None, None])[hit]
        self.layer_counts += np.bincount(layer_keys, minlength=g_count * self.m).reshape(g_count, self.m)
        width = self.pattern_counts.shape[1]
        keys = patterns + (g_rows * width)[:, None, None]
        keys = keys.ravel() if counted is None else keys[counted]
        self.pattern_counts += np.bincount(keys, minlength=g_count * width).reshape(g_count, width)
        self.seen |= self.pattern_counts > 0
        if self.semi:
            if has_lost or bool(ran.all()):
                self._add_rewards(raw_reward.reshape(g_count, -1))
            else:  # episodes of different lengths and no lost steps: run by run
                for g in range(g_count):
                    self._add_rewards(raw_reward[g, :steps[g]].reshape(1, -1), rows=np.array([g]))
        self.episodes += 1
        self._greedy = None

    def _add_rewards(self, records: np.ndarray, rows: np.ndarray | None = None) -> None:
        """:meth:`SemiBandit._add_rewards` of the runs ``rows`` (default all): every step record,
        lost steps included (``(runs, H·robots)``, in the run's order), merged by Chan et al.'s
        parallel variance with the same operations in the same order."""
        rows = slice(None) if rows is None else rows
        count = records.shape[1]
        if count == 0:
            return
        mean = records.mean(axis=1)
        m2 = ((records - mean[:, None]) ** 2).sum(axis=1)
        old_count = self.reward_count[rows]
        total = old_count + count
        delta = mean - self.reward_mean[rows]
        self.reward_m2[rows] = self.reward_m2[rows] + (m2 + delta * delta * old_count * count / total)
        self.reward_mean[rows] = self.reward_mean[rows] + delta * count / total
        self.reward_count[rows] = total

    # ------------------------------------------------------------------ state
    def finish(self) -> None:
        forget_records()
        greedy = self._greedy
        for g, learner in enumerate(self.learners):
            learner.values = self.values[g].copy()
            learner.visits = self.visits[g].copy()
            keys = np.flatnonzero(self.seen[g])
            learner.stats.pattern_keys = keys.astype(np.int64)
            learner.stats.pattern_counts = self.pattern_counts[g, keys].copy()
            learner.stats.layer_counts = self.layer_counts[g].copy()
            learner.episodes = self.episodes
            if self.semi:
                learner.reward_count = int(self.reward_count[g])
                learner.reward_mean = float(self.reward_mean[g])
                learner.reward_m2 = float(self.reward_m2[g])
            if greedy is not None:
                learner._greedy_cache = learner._greedy_last = tuple(int(x) for x in greedy[g])
                learner.last_selection = "enumerate"
            else:
                learner._greedy_cache = None


def _as_slice(rows: np.ndarray) -> np.ndarray | slice:
    """``rows`` as a slice when they are consecutive and ascending, else as given."""
    rows = np.asarray(rows)
    if rows.ndim == 1 and rows.size and rows[-1] - rows[0] == rows.size - 1 and (np.diff(rows) == 1).all():
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


#: multiplying 8 bytes of 0/1 (as one little-endian uint64) by this gathers byte ``j``'s bit into
#: bit ``56 + j``: no two partial products meet in the top byte, and those below it are distinct
#: powers of two (no carry)
_GATHER_BITS = np.uint64(sum(1 << (56 - 7 * j) for j in range(8)))


def _pattern_keys(active: np.ndarray) -> np.ndarray:
    """:func:`~ppssa_envs.core.ppssa.activation_patterns` of ``(..., n)`` activations: int64 keys
    (bit ``j`` set when behaviour ``j`` is active)."""
    n = active.shape[-1]
    if n > 8 or sys.byteorder != "little":
        return activation_patterns(active)
    padded = np.zeros(active.shape[:-1] + (8,), dtype=np.uint8)
    padded[..., :n] = active
    return ((padded.view(np.uint64)[..., 0] * _GATHER_BITS) >> np.uint64(56)).astype(np.int64)


class _Records:
    """What every batch reads of one episode batch, computed once for all of its rows: the steps
    that ran, and each step's controlling / next active layers, pattern key and per-robot reward,
    with the steps lost after an early end filled in as the learners fill them (the slip step's
    layers and pattern, the lost reward)."""

    def __init__(self, episodes: Any) -> None:
        if episodes.active is None:
            raise ValueError("this learner needs info['trace'] (run the meta-env with record_trace=True)")
        controlling = np.asarray(episodes.controlling, dtype=np.int64)  # (B, H, robots)
        b_count, horizon, robots = controlling.shape
        self.steps = np.asarray(episodes.n_steps, dtype=np.int64)
        self.has_lost = episodes.lost_reward is not None
        self.lost = (np.zeros((b_count, horizon)) if not self.has_lost
                     else np.asarray(episodes.lost_reward, dtype=np.float64))
        self.ran = np.arange(horizon)[None, :] < self.steps[:, None]
        self.slip = np.maximum(self.steps - 1, 0)  # the last step that ran
        self.controlling = controlling
        self.next_active = np.asarray(episodes.next_active, dtype=np.int64)
        self.patterns = _pattern_keys(np.asarray(episodes.active))
        step_reward = np.asarray(episodes.reward, dtype=np.float64)
        if self.ran.all():
            self.raw_reward = step_reward
            return
        # the records of the steps lost after an early end repeat the slip step's (lost steps
        # "per_step"), with the lost reward, as DecompositionLearner.learn concatenates them;
        # only the episodes that ended early are rewritten (about half of lifting's)
        short = np.flatnonzero(self.steps < horizon)
        lost_steps = ~self.ran[short][:, :, None]  # (S, H, 1)
        slip = self.slip[short]
        for name in ("controlling", "next_active", "patterns"):
            array = getattr(self, name).copy()  # never the episode batch's own arrays
            rows = array[short]
            array[short] = np.where(lost_steps, rows[np.arange(short.size), slip][:, None, :], rows)
            setattr(self, name, array)
        self.raw_reward = step_reward.copy()
        self.raw_reward[short] = np.where(lost_steps, self.lost[short][:, :, None], step_reward[short])


_last_records: list = [None, None]  # (episode batch, its _Records): shared by the batches of one episode


def _records(episodes: Any) -> _Records:
    if _last_records[0] is not episodes:
        _last_records[:] = [episodes, _Records(episodes)]
    return _last_records[1]


#: the shared records of an episode batch, for the batches of other learners that read the trace
shared_records = _records


def forget_records() -> None:
    """Drop the last episode batch's shared records (the loop calls it when it ends)."""
    _last_records[:] = [None, None]

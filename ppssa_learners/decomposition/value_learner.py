"""The common machinery of the ZO and FO learners (paper §II.B-C).

A :class:`DecompositionLearner` keeps a table of values credited from the trace (ZO: per layer
and behaviour; FO: per pair of behaviours), the activation statistics its selection rule reads
(:class:`~ppssa_learners.common.activation_stats.ActivationStats`), and selects the greedy ordering by
maximising its rule (:mod:`ppssa_learners.common.scores`) over the orderings (:mod:`ppssa_learners.common.search`).
A subclass says only which table entry each record credits (:meth:`_entries`) and its table's
shape; ``kind`` names its rule.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import check_choice, check_int, check_number
from ppssa_learners.common.activation_stats import ActivationStats, episode_counts
from ppssa_learners.common.base import Learner
from ppssa_learners.decomposition.exploration import random_change
from ppssa_learners.common.objectives import Objective, make_objective
from ppssa_learners.common.scores import SELECTIONS, TIES, best_index
from ppssa_learners.common.search import ENUMERATION_LIMIT, SEARCHES, resolve_search, select
from ppssa_learners.decomposition.updates import SCHEDULES, learning_rate, update_values

__all__ = ["DecompositionLearner", "TIES", "LOST_STEPS"]

# TIES (:mod:`ppssa_learners.common.scores`): exact ties between candidate orderings uniformly at
# random (default: a random priority over the orderings, drawn once per learner from its seed), or
# the lowest ordering index (the project's first reading, kept to measure what it did)
#: how the steps lost after an early end are credited: one record per lost step (default), the
#: whole lost rest as one lump added to the slip step's record, or not at all
LOST_STEPS = ("per_step", "lump", "none")
#: local search (large n) also restarts from a beam search every REFRESH-th episode
REFRESH = 10


class DecompositionLearner(Learner):
    """A learner that decomposes ``V_T`` into a table of values credited from the trace.

    Args:
        alpha0: initial learning rate α0 (paper: 0.1).
        decay: per-episode decay of α, (36) (paper: 0.99).
        schedule: ``"paper"`` (36), ``"constant"``, ``"count"`` (running sample means) or
            ``"per_episode"`` (36) with one update per entry per episode, see
            :data:`~ppssa_learners.decomposition.updates.SCHEDULES`.
        explore: probability that ``propose()`` returns a random change of the greedy ordering
            instead of the greedy ordering itself (default 0.2; ``docs/design.md`` §5).
        selection: the reading of ``P(L_i controls)`` in (11)/(22): ``"conditional"`` (default,
            the paper's: estimated per candidate ``T`` from the observed activation patterns),
            ``"pooled"`` (one frequency per layer, over every ordering tried) or ``"weighted"``
            (FO: the inner sum of (18) weighted too); see :mod:`ppssa_learners.common.scores`.
        initial_value: initial value of every table entry (default 0).
        ties: ``"random"`` (default) or ``"lowest"``, see :data:`TIES`.
        lost_steps: ``"per_step"`` (default), ``"lump"`` or ``"none"``, see :data:`LOST_STEPS`.
        search: how ``greedy()`` maximises the rule over the ``n!/(n-m)!`` orderings: ``"auto"``
            (default: enumeration up to 8! orderings, then the exact assignment or DP where it
            fits, local search beyond), ``"enumerate"``, ``"exact"``, ``"assignment"``, ``"dp"`` or
            ``"local"``; see :mod:`ppssa_learners.common.search`. Without enumeration, ties are broken
            by solving for a random relabelling of the behaviours (so no behaviour numbering is
            favoured); local search starts from the previous greedy ordering (and, the first
            time and every :data:`REFRESH`-th episode, from a beam search too).
    """

    uses_trace = True
    kind: str = ""  #: the rule: "zo" or "fo"

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 alpha0: float = 0.1, decay: float = 0.99, schedule: str = "paper", explore: float = 0.2,
                 selection: str = "conditional", initial_value: float = 0.0, ties: str = "random",
                 lost_steps: str = "per_step", search: str = "auto") -> None:
        super().__init__(n_behaviors, n_layers, seed)
        self.alpha0 = check_number("alpha0", alpha0, 0, 1, low_open=True)
        self.decay = check_number("decay", decay, 0, 1, low_open=True)
        self.schedule = check_choice("schedule", schedule, SCHEDULES)
        self.explore = check_number("explore", explore, 0, 1)
        self.selection = check_choice("selection", selection, SELECTIONS)
        self.initial_value = check_number("initial_value", initial_value)
        self.ties = check_choice("ties", ties, TIES)
        self.lost_steps = check_choice("lost_steps", lost_steps, LOST_STEPS)
        self.search = check_choice("search", search, SEARCHES)
        # drawn once, so that greedy() never consumes the generator: calling it more or less
        # often does not change the proposals ("lowest" draws nothing: the first reading, unchanged)
        self.tie_seed = int(self.rng.integers(2**63)) if self.ties == "random" else 0
        self._priority: np.ndarray | None = None
        self.values = np.full(self._table_shape(), self.initial_value)
        self.visits = np.zeros(self._table_shape(), dtype=np.int64)
        self.stats = ActivationStats(self.n_behaviors, self.n_layers)
        self._greedy_cache: tuple[int, ...] | None = None
        self._greedy_last: tuple[int, ...] | None = None  # warm start of local search
        self.last_selection: str | None = None  # the method the last greedy() computation used

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def _table_shape(self) -> tuple[int, int]: ...

    @abstractmethod
    def _entries(self, ordering: tuple[int, ...], trace: Trace) -> np.ndarray:
        """Flat table index credited by each record (-1: none), shape (steps, robots)."""

    # ------------------------------------------------------------------ the rule
    def objective(self, relabel: np.ndarray | None = None) -> Objective:
        """The selection rule with the current tables (:func:`~ppssa_learners.common.objectives.make_objective`).

        ``relabel``: a permutation ``p`` of the behaviours; the objective is then stated for the
        relabelled behaviours (relabelled behaviour ``k`` is behaviour ``p[k]``).
        """
        values = self.values
        patterns, probs = self.stats.patterns()
        if relabel is not None:
            columns = np.concatenate([[0], relabel + 1])
            values = values[:, relabel] if self.kind == "zo" else values[relabel][:, columns]
            patterns = patterns[:, relabel]
        return make_objective(self.kind, self.selection, values, self.n_behaviors, self.n_layers,
                              layer_probs=self.stats.layer_probabilities(), patterns=patterns, probs=probs)

    def scores(self, orderings: np.ndarray | None = None) -> np.ndarray:
        """The decomposed value of each candidate ordering (all of them by default)."""
        candidates = all_orderings(self.n_behaviors, self.n_layers) if orderings is None else np.atleast_2d(orderings)
        return self.objective().scores(candidates)

    # ------------------------------------------------------------------ Learner
    @property
    def alpha(self) -> float:
        """The learning rate the next episode's updates will use (``"count"`` ignores it: 1/visits)."""
        return learning_rate(self.alpha0, self.decay, self.episodes, self.schedule)

    def greedy(self) -> tuple[int, ...]:
        if self._greedy_cache is None:
            self._greedy_cache = self._select()
            self._greedy_last = self._greedy_cache
        return self._greedy_cache

    def tie_priority(self) -> np.ndarray | None:
        """The random priority over the ordering indices that breaks exact ties (None: by index)."""
        if self.ties == "lowest":
            return None
        if self._priority is None:
            self._priority = np.random.default_rng(self.tie_seed).permutation(self.n_orderings)
        return self._priority

    def tie_relabelling(self) -> np.ndarray | None:
        """The random relabelling of the behaviours the exact and local searches solve for."""
        return None if self.ties == "lowest" else np.random.default_rng([self.tie_seed, 1]).permutation(self.n_behaviors)

    def _select(self) -> tuple[int, ...]:
        if self.search == "enumerate" or (self.search == "auto" and self.n_orderings <= ENUMERATION_LIMIT):
            self.last_selection = "enumerate"
            orderings = all_orderings(self.n_behaviors, self.n_layers)
            return tuple(int(x) for x in orderings[best_index(self.scores(orderings), self.tie_priority())])
        # exact methods and local search break ties by their own fixed rule; solving for a random
        # relabelling of the behaviours makes that rule favour no behaviour numbering
        relabel = self.tie_relabelling()
        objective = self.objective(relabel)
        method = resolve_search(objective, self.search)
        start = self._greedy_last
        if start is not None and relabel is not None:
            start = tuple(int(x) for x in np.argsort(relabel)[list(start)])
        # local search also starts from a fresh beam search the first time and every REFRESH-th episode
        cold = self._greedy_last is None or self.episodes % REFRESH == 0
        chosen = select(objective, method, start=start, beam_width=32 if cold else 0).ordering
        self.last_selection = method
        return chosen if relabel is None else tuple(int(relabel[k]) for k in chosen)

    def propose(self) -> tuple[int, ...]:
        best = self.greedy()
        if self.explore > 0 and self.rng.random() < self.explore:
            return random_change(best, self.n_behaviors, self.rng)
        return best

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        self._credit(ordering, self.episode_trace(ordering, info))

    def _credit(self, ordering: tuple[int, ...], trace: Trace, counted: tuple | None = None) -> None:
        """The update (13)/(23)/(24) and the activation statistics of one checked episode;
        ``counted``: the episode's :func:`~ppssa_learners.common.activation_stats.episode_counts`
        under this learner's ``lost_steps``, where the caller has them already."""
        step_entries = self._entries(ordering, trace)  # (steps, robots)
        entries = step_entries.ravel()  # records in time order, then robot
        rewards = trace.reward.ravel()
        lost = trace.lost_reward
        if lost.size and self.lost_steps == "per_step":
            # Each step lost after the object slipped is a record of its own, credited to what
            # controlled each robot when it slipped: the per-step expectations (6)/(16)/(19) then
            # stay on the reward's scale, and their decomposition still sums to V_T (4) over the
            # fixed horizon. The lost steps count in the statistics as repeats of the slip step.
            entries = np.concatenate([entries, np.tile(step_entries[-1], lost.size)])
            rewards = np.concatenate([rewards, np.repeat(lost, step_entries.shape[1])])
        elif lost.size and self.lost_steps == "lump":
            rewards = rewards.copy()
            rewards[-step_entries.shape[1]:] += lost.sum()  # the slip step's records, one per robot
        credited = entries >= 0
        update_values(self.values.reshape(-1), self.visits.reshape(-1), entries[credited],
                      rewards[credited], self.alpha, self.schedule)
        if counted is None:
            counted = episode_counts(trace, self.n_layers, repeat_lost=self.lost_steps == "per_step")
        self.stats.add_counts(*counted)
        self.episodes += 1
        self._greedy_cache = None

    # ------------------------------------------------------------------ many runs at once
    #: a concrete class that sets this in its own body acts as a
    #: :class:`~ppssa_learners.decomposition.batched.DecompositionBatch` (a subclass must opt in
    #: itself: the batch does what this class's learn / propose / greedy do, not an override's)
    batched_form = False
    batch_methods = ("propose", "greedy", "learn", "_credit", "_select", "scores", "objective", "_entries", "tie_priority",
                     "check_episode", "episode_trace", "reward_std", "shrunk_means", "proposal_values",
                     "_add_rewards", "_table")

    def batch_key(self) -> Any:
        """Learners of one class, sizes, options and episode count act as one batch, where the
        selection enumerates (:mod:`ppssa_learners.decomposition.batched`); else ``None``."""
        from ppssa_learners.common.batch import MAX_BATCH_BEHAVIORS, MAX_INDEX_ENTRIES

        if not self.may_batch():
            return None
        enumerates = self.search == "enumerate" or (self.search == "auto" and self.n_orderings <= ENUMERATION_LIMIT)
        if (not enumerates or self.n_orderings > ENUMERATION_LIMIT or self.n_behaviors > MAX_BATCH_BEHAVIORS
                or self.n_orderings * 2**self.n_behaviors > MAX_INDEX_ENTRIES):
            return None
        return (type(self), self.n_behaviors, self.n_layers, self.episodes, self.alpha0, self.decay, self.schedule,
                self.explore, self.selection, self.ties, self.lost_steps, getattr(self, "c", None))

    @classmethod
    def make_batch(cls, learners):
        from ppssa_learners.decomposition.batched import DecompositionBatch

        return DecompositionBatch(learners)

    # ------------------------------------------------------------------ state
    def options(self) -> dict[str, Any]:
        return {"alpha0": self.alpha0, "decay": self.decay, "schedule": self.schedule,
                "explore": self.explore, "selection": self.selection,
                "initial_value": self.initial_value, "ties": self.ties,
                "lost_steps": self.lost_steps, "search": self.search}

    def _arrays(self) -> dict[str, Any]:
        return {"values": self.values, "visits": self.visits}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state["stats"] = self.stats.state()
        state["options"] = self.options()
        state["tie_seed"] = self.tie_seed
        state["greedy_last"] = None if self._greedy_last is None else list(self._greedy_last)
        state["values"], state["visits"] = self.values.copy(), self.visits.copy()
        return state

    def _load(self, state) -> None:
        options = self._checked_options(state, ("stats", "tie_seed", "greedy_last"))
        super()._load(state)
        for key, value in options.items():
            setattr(self, key, value)
        self.stats.load(state["stats"])
        self.tie_seed, self._priority = check_int("state['tie_seed']", state["tie_seed"], 0), None
        self._greedy_cache = None
        last = state["greedy_last"]
        self._greedy_last = None if last is None else self.check_ordering(last)

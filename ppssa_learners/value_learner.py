"""The common machinery of the ZO and FO learners (paper §II.B-C)."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np

from ppssa_envs.orderings import all_orderings
from ppssa_learners.base import Learner, check_probability, check_rate
from ppssa_learners.credit import SCHEDULES, ActivationStats, check_trace, learning_rate, random_change, update_values
from ppssa_learners.selection import ENUMERATION_LIMIT, SEARCHES, Objective, best_ordering, resolve_search, select

__all__ = ["DecompositionLearner"]

SELECTIONS = ("literal", "weighted")
#: local search (large n) also restarts from a beam search every REFRESH-th episode
REFRESH = 10


class DecompositionLearner(Learner):
    """A learner that decomposes ``V_T`` into a table of values credited from the trace.

    Args:
        alpha0: initial learning rate α0 (paper: 0.1).
        decay: per-episode decay of α, (36) (paper: 0.99).
        schedule: ``"paper"`` (36), ``"constant"`` or ``"count"`` (sample means), see
            :data:`~ppssa_learners.credit.SCHEDULES`.
        explore: probability that ``propose()`` returns a random change of the greedy ordering
            instead of the greedy ordering itself (default 0.2, see the docs for why).
        selection: ``"literal"`` (the paper's rule with observed layer frequencies, default) or
            ``"weighted"`` (probabilities from the activation statistics), DESIGN §5.
        initial_value: initial value of every table entry (default 0).
        search: how ``greedy()`` maximises the selection rule over the ``n!/(n-m)!`` orderings:
            ``"auto"`` (default: enumeration up to 8! orderings — the original behaviour, bit for
            bit — then the exact assignment (ZO literal) or DP over placed sets where it fits,
            local search beyond), ``"enumerate"``, ``"exact"`` (assignment/DP, never local search),
            ``"assignment"``, ``"dp"`` or ``"local"``; see :mod:`ppssa_learners.selection`. Local
            search starts from the previous greedy ordering (and, the first time and every
            :data:`REFRESH`-th episode, from a beam search too).
    """

    uses_trace = True
    table_shape: tuple[int, int]

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 alpha0: float = 0.1, decay: float = 0.99, schedule: str = "paper", explore: float = 0.2,
                 selection: str = "literal", initial_value: float = 0.0, search: str = "auto") -> None:
        super().__init__(n_behaviors, n_layers, seed)
        self.alpha0 = check_rate("alpha0", alpha0)
        self.decay = check_rate("decay", decay)
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
        self.schedule = schedule
        self.explore = check_probability("explore", explore)
        if selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
        self.selection = selection
        if not np.isfinite(initial_value):
            raise ValueError(f"initial_value must be finite, got {initial_value!r}")
        self.initial_value = float(initial_value)
        if search not in SEARCHES:
            raise ValueError(f"search must be one of {SEARCHES}, got {search!r}")
        self.search = search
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
    def _entries(self, ordering: tuple[int, ...], trace: dict[str, np.ndarray]) -> np.ndarray:
        """Flat table index credited by each record (-1: none), shape (steps, robots)."""

    @abstractmethod
    def scores(self, orderings: np.ndarray | None = None) -> np.ndarray:
        """The decomposed value of each candidate ordering (all of them by default)."""

    def objective(self) -> Objective:
        """The selection rule with the current tables, for :func:`~ppssa_learners.selection.select`
        (a subclass without one selects by enumeration only)."""
        raise NotImplementedError(f"{type(self).__name__} defines no selection objective")

    # ------------------------------------------------------------------ Learner
    @property
    def alpha(self) -> float:
        """The learning rate the next episode's updates will use (``"count"`` ignores it: 1/visits)."""
        return learning_rate(self.alpha0, self.decay, self.episodes, self.schedule)

    def greedy(self) -> tuple[int, ...]:
        if self._greedy_cache is None:
            if self.search == "enumerate" or (self.search == "auto" and self.n_orderings <= ENUMERATION_LIMIT):
                method, objective = "enumerate", None
            else:
                objective = self.objective()
                method = resolve_search(objective, self.search)
            if method == "enumerate":  # the original selection: every score, lowest index on ties
                self._greedy_cache = best_ordering(self.scores(), self.n_behaviors, self.n_layers)
            else:
                # local search starts from the previous greedy ordering; every REFRESH-th episode
                # (and the first time) also from a fresh beam search
                cold = self._greedy_last is None or self.episodes % REFRESH == 0
                self._greedy_cache = select(objective, method, start=self._greedy_last,
                                            beam_width=32 if cold else 0).ordering
            self.last_selection = method
            self._greedy_last = self._greedy_cache
        return self._greedy_cache

    def propose(self) -> tuple[int, ...]:
        best = self.greedy()
        if self.explore > 0 and self.rng.random() < self.explore:
            return random_change(best, self.n_behaviors, self.rng)
        return best

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        trace = check_trace(info, ordering, self.n_behaviors)
        step_entries = self._entries(ordering, trace)  # (steps, robots)
        entries = step_entries.ravel()  # records in time order, then robot
        rewards = trace["reward"].ravel()
        lost = trace["lost_reward"]
        if lost.size:
            # Each step lost after the object slipped is a record of its own, credited to what
            # controlled each robot when it slipped: the per-step expectations (6)/(16)/(19) then
            # stay on the reward's scale, and their decomposition still sums to V_T (4) over the
            # fixed horizon.
            entries = np.concatenate([entries, np.tile(step_entries[-1], lost.size)])
            rewards = np.concatenate([rewards, np.repeat(lost, step_entries.shape[1])])
        credited = entries >= 0
        update_values(self.values.reshape(-1), self.visits.reshape(-1), entries[credited],
                      rewards[credited], self.alpha, self.schedule)
        active, controlling = trace["active"], trace["controlling"]
        if lost.size:  # the lost steps count where they were credited: as repeats of the slip step
            active = np.concatenate([active, np.repeat(active[-1:], lost.size, axis=0)])
            controlling = np.concatenate([controlling, np.repeat(controlling[-1:], lost.size, axis=0)])
        self.stats.add(active, controlling)
        self.episodes += 1
        self._greedy_cache = None

    def _candidates(self, orderings: np.ndarray | None) -> np.ndarray:
        return all_orderings(self.n_behaviors, self.n_layers) if orderings is None else np.atleast_2d(orderings)

    def _arrays(self) -> dict[str, Any]:
        return {"values": self.values, "visits": self.visits}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state["stats"] = self.stats.state()
        state["options"] = {"alpha0": self.alpha0, "decay": self.decay, "schedule": self.schedule,
                            "explore": self.explore, "selection": self.selection,
                            "initial_value": self.initial_value, "search": self.search}
        state["greedy_last"] = None if self._greedy_last is None else list(self._greedy_last)
        state["values"], state["visits"] = self.values.copy(), self.visits.copy()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.stats.load(state["stats"])
        options = state.get("options", {})
        type(self)(self.n_behaviors, self.n_layers, **options)  # the same validation as __init__
        for key, value in options.items():
            setattr(self, key, value)
        self._greedy_cache = None
        last = state.get("greedy_last")
        self._greedy_last = None if last is None else tuple(int(x) for x in last)

"""Plain multi-armed bandits over the orderings: the fair non-deep reference (``docs/baselines.md``).

Every ordering is one arm (``n!/(n-m)!`` arms, 120 for the lifting task; an arm's index is
:func:`ppssa_envs.encode` of its ordering). A bandit sees only the episode reward — the team's
mean per-step reward, which for the lifting task lies roughly in ``[-1.7, 0.85]`` (typical
standard deviation of one ordering's reward from episode to episode: 0.05-0.9, median 0.24) —
never the per-step trace that ZO and FO use (``uses_trace = False``).

Registered learners (``ppssa_learners.make(name, n_behaviors=5, seed=0, **options)``):

* ``"random"``: uniform random orderings (pure exploration).
* ``"egreedy"``: ε-greedy on the sample means, ``epsilon = 0.1`` by default (with probability ε
  a uniformly random arm, otherwise the best sample mean among the arms played so far; before
  any arm is played, a random arm).
* ``"ucb1"``: UCB1 (Auer et al. 2002): every arm once first, in a seeded random order, then
  ``argmax mean + c·sqrt(2 ln t / n_arm)`` with ``t`` the number of rewards seen. The textbook
  bonus assumes rewards in ``[0, 1]``; rewards here span about 2.5, so the theory's scale would
  be ``c ≈ 2.5``, which re-plays every bad ordering many times within 1000 episodes. The default
  ``c = 0.5`` is about twice the median per-ordering standard deviation of the reward: the usual
  practical tuning of UCB1 to the reward's noise.
* ``"thompson"``: Gaussian Thompson sampling. Each arm's value has a Normal prior
  ``N(prior_mean, prior_std²)`` (default ``N(0, 1)``: covers the reward range) and rewards are
  modelled as ``N(value, noise_std²)`` with known ``noise_std`` (default 0.3, a little above the
  median per-ordering standard deviation). The posterior after ``n`` rewards with sum ``S`` has
  precision ``1/prior_std² + n/noise_std²`` and mean
  ``(prior_mean/prior_std² + S/noise_std²) / precision``; each episode samples every arm's value
  from its posterior and plays the argmax.

``greedy()`` of every bandit is the best sample mean among the arms played so far (before any
arm is played: the tie rule over all arms).

**Ties** (``ties=``, all bandits): ``"random"`` (default) picks by a seeded random priority over
the arms, drawn once when the learner is created (so ties are broken uniformly at random but
deterministically, and ``greedy()`` never consumes the learner's generator: calling it more or
less often does not change the proposals), as the ZO/FO learners do; ``"lowest"`` picks the
lowest arm index (kept to measure what index order did).

``"random-search"`` (:class:`RandomOrderingSearch`) is random search without an arm table: a
uniformly random ordering every episode, the greedy ordering the best single episode seen; it
works for any ``n``.

Bandits need one arm per ordering: beyond :data:`MAX_ARMS` orderings they refuse with a
``ValueError`` (use ZO or FO, which scale with the number of behaviours).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings, encode, encode_array
from ppssa_envs.core.validation import check_number, is_integer
from ppssa_learners.common.base import Learner
from ppssa_learners.common.batch import LearnerBatch, best_indices
from ppssa_learners.common.registry import register
from ppssa_learners.common.scores import TIES

__all__ = ["MAX_ARMS", "TIES", "OrderingBandit", "BanditBatch", "RandomSearch", "EpsilonGreedy", "UCB1", "GaussianThompson",
           "RandomOrderingSearch"]

#: the most orderings a bandit accepts (one arm each); 8!/(8-8)! = 40320 fits, 9! does not
MAX_ARMS = 50_000


class OrderingBandit(Learner):
    """Sample means per arm, tie-breaking and state; subclasses choose the arm to play.

    Args:
        n_behaviors, n_layers, seed: see :class:`~ppssa_learners.common.base.Learner`.
        ties: ``"lowest"`` or ``"random"`` (see the module docstring).
    """

    uses_trace = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 ties: str = "random") -> None:
        super().__init__(n_behaviors, n_layers, seed)
        if self.n_orderings > MAX_ARMS:
            raise ValueError(
                f"a bandit over orderings needs one arm per ordering: n!/(n-m)! = {self.n_orderings} for "
                f"n={self.n_behaviors}, m={self.n_layers} exceeds the limit of {MAX_ARMS}; use 'zo' or 'fo'"
            )
        if ties not in TIES:
            raise ValueError(f"ties must be one of {TIES}, got {ties!r}")
        self.ties = ties
        self.orderings = all_orderings(self.n_behaviors, self.n_layers)
        k = self.n_orderings
        self.counts = np.zeros(k, dtype=np.int64)
        self.sums = np.zeros(k)
        # rank of every arm among ties: lower wins
        self.priority = (np.arange(k, dtype=np.int64) if ties == "lowest"
                         else self.rng.permutation(k).astype(np.int64))

    # ------------------------------------------------------------------ statistics
    def means(self) -> np.ndarray:
        """Sample mean reward of every arm (NaN for arms never played)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts > 0, self.sums / np.maximum(self.counts, 1), np.nan)

    def best_arm(self, scores: np.ndarray, allowed: np.ndarray | None = None) -> int:
        """The arm with the highest score (among ``allowed``), ties broken by the tie rule."""
        scores = np.asarray(scores, dtype=np.float64)
        if allowed is not None:
            scores = np.where(allowed, scores, -np.inf)
        top = scores == scores.max()
        if allowed is not None:
            top &= allowed
        candidates = np.flatnonzero(top)
        return int(candidates[np.argmin(self.priority[candidates])])

    def ordering_of(self, arm: int) -> tuple[int, ...]:
        return tuple(int(b) for b in self.orderings[arm])

    # ------------------------------------------------------------------ Learner
    def greedy(self) -> tuple[int, ...]:
        played = self.counts > 0
        if not played.any():
            return self.ordering_of(self.best_arm(np.zeros(self.n_orderings)))
        return self.ordering_of(self.best_arm(np.where(played, self.means(), -np.inf), played))

    def propose(self) -> tuple[int, ...]:
        return self.ordering_of(self._choose())

    def _choose(self) -> int:
        raise NotImplementedError

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any] | None = None) -> None:
        ordering = self.check_episode(ordering, reward, info)
        arm = encode(ordering, self.n_behaviors)
        self.counts[arm] += 1
        self.sums[arm] += float(reward)
        self.episodes += 1

    # ------------------------------------------------------------------ many runs at once
    #: a concrete class that sets this in its own body acts as a :class:`BanditBatch` (a subclass
    #: must opt in itself: the batch does what this class's methods do, not an override's)
    batched_form = False
    batch_methods = ("propose", "greedy", "learn", "_choose", "best_arm", "means", "ordering_of", "scores",
                     "posterior", "check_episode")

    def batch_key(self) -> Any:
        """Bandits of one class, size, options and episode count act as one :class:`BanditBatch`."""
        if not self.may_batch():
            return None
        return (type(self), self.n_behaviors, self.n_layers, self.episodes, tuple(sorted(self.options().items())))

    @classmethod
    def make_batch(cls, learners):
        return BanditBatch(learners)

    # ------------------------------------------------------------------ state
    def options(self) -> dict[str, Any]:
        return {"ties": self.ties}

    def _arrays(self) -> dict[str, Any]:
        return {"counts": self.counts, "sums": self.sums, "priority": self.priority}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        for key, value in self._arrays().items():
            state[key] = value.copy() if isinstance(value, np.ndarray) else value
        state["options"] = self.options()
        return state

    def _load(self, state) -> None:
        if "options" not in state:
            raise ValueError("the learner state lacks ['options']")
        options = state["options"]
        if not isinstance(options, dict):
            raise ValueError(f"state['options'] must be a dict of the bandit's options, got {options!r}")
        super()._load(state)
        self._check_option_names(options)
        try:
            self._set_options(**options)
        except TypeError as error:
            raise ValueError(f"state['options'] is not this bandit's: {error}") from None
        for key in ("priority", "initial_order"):  # permutations of the arms
            order = getattr(self, key, None)
            if order is not None and not np.array_equal(np.sort(order), np.arange(self.n_orderings)):
                raise ValueError(f"state[{key!r}] must be a permutation of the {self.n_orderings} arms")

    def _set_options(self, ties: str = "random", **others: Any) -> None:
        if ties not in TIES:
            raise ValueError(f"ties must be one of {TIES}, got {ties!r}")
        self.ties = ties
        if others:
            raise ValueError(f"unknown options for {self.name!r}: {sorted(others)}")

    def __repr__(self) -> str:
        options = ", ".join(f"{k}={v!r}" for k, v in self.options().items())
        return f"{type(self).__name__}(n_behaviors={self.n_behaviors}, n_layers={self.n_layers}, seed={self.seed}, {options})"


@register("random", group="bandit", description="uniformly random orderings, greedy = best sample mean")
class RandomSearch(OrderingBandit):
    """Uniformly random orderings; greedy = the best sample mean so far."""

    name = "random"
    batched_form = True  # BanditBatch

    def _choose(self) -> int:
        return int(self.rng.integers(self.n_orderings))


@register("egreedy", group="bandit", description="ε-greedy on sample means, ε = 0.1")
class EpsilonGreedy(OrderingBandit):
    """ε-greedy on the sample means (``epsilon`` in [0, 1], default 0.1).

    Every proposal draws one uniform number ``u``; ``u < epsilon`` (or no arm played yet) plays
    a uniformly random arm (a second draw), otherwise the best sample mean among played arms.
    """

    name = "egreedy"
    batched_form = True  # BanditBatch

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 epsilon: float = 0.1, ties: str = "random") -> None:
        super().__init__(n_behaviors, n_layers, seed, ties=ties)
        self.epsilon = check_number("epsilon", epsilon, 0, 1)

    def _choose(self) -> int:
        explore = self.rng.random() < self.epsilon
        played = self.counts > 0
        if explore or not played.any():
            return int(self.rng.integers(self.n_orderings))
        return self.best_arm(np.where(played, self.means(), -np.inf), played)

    def options(self) -> dict[str, Any]:
        return {"epsilon": self.epsilon, **super().options()}

    def _set_options(self, epsilon: float = 0.1, **others: Any) -> None:
        self.epsilon = check_number("epsilon", epsilon, 0, 1)
        super()._set_options(**others)


@register("ucb1", group="bandit", description="UCB1, c = 0.5")
class UCB1(OrderingBandit):
    """UCB1: each arm once (seeded random order), then ``mean + c·sqrt(2 ln t / n)``.

    ``c >= 0`` (default 0.5, see the module docstring for the reward scale). ``t`` is the total
    number of rewards learned, ``n`` the arm's count.
    """

    name = "ucb1"
    batched_form = True  # BanditBatch

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 c: float = 0.5, ties: str = "random") -> None:
        super().__init__(n_behaviors, n_layers, seed, ties=ties)
        self.c = check_number("c", c, 0)
        self.initial_order = self.rng.permutation(self.n_orderings).astype(np.int64)

    def scores(self) -> np.ndarray:
        """The UCB index of every arm (``+inf`` for arms never played)."""
        t = max(int(self.counts.sum()), 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            bonus = self.c * np.sqrt(2.0 * math.log(t) / self.counts)
            return np.where(self.counts > 0, self.means() + bonus, np.inf)

    def _choose(self) -> int:
        unplayed = self.counts[self.initial_order] == 0
        if unplayed.any():
            return int(self.initial_order[np.argmax(unplayed)])
        return self.best_arm(self.scores())

    def options(self) -> dict[str, Any]:
        return {"c": self.c, **super().options()}

    def _set_options(self, c: float = 0.5, **others: Any) -> None:
        self.c = check_number("c", c, 0)
        super()._set_options(**others)

    def _arrays(self) -> dict[str, Any]:
        return {**super()._arrays(), "initial_order": self.initial_order}


@register("thompson", group="bandit", description="Gaussian Thompson sampling, prior N(0, 1), noise 0.3")
class GaussianThompson(OrderingBandit):
    """Gaussian Thompson sampling with a Normal prior and known noise (see the module docstring).

    Options: ``prior_mean`` (finite, default 0), ``prior_std`` (> 0, default 1), ``noise_std``
    (> 0, default 0.3).
    """

    name = "thompson"
    batched_form = True  # BanditBatch

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 prior_mean: float = 0.0, prior_std: float = 1.0, noise_std: float = 0.3,
                 ties: str = "random") -> None:
        super().__init__(n_behaviors, n_layers, seed, ties=ties)
        self._check(prior_mean, prior_std, noise_std)

    def _check(self, prior_mean: float, prior_std: float, noise_std: float) -> None:
        self.prior_mean = check_number("prior_mean", prior_mean)
        self.prior_std = check_number("prior_std", prior_std, 0, low_open=True)
        self.noise_std = check_number("noise_std", noise_std, 0, low_open=True)

    def posterior(self) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and standard deviation of every arm's value."""
        precision = 1.0 / self.prior_std**2 + self.counts / self.noise_std**2
        mean = (self.prior_mean / self.prior_std**2 + self.sums / self.noise_std**2) / precision
        return mean, 1.0 / np.sqrt(precision)

    def _choose(self) -> int:
        mean, std = self.posterior()
        return self.best_arm(mean + std * self.rng.standard_normal(self.n_orderings))

    def options(self) -> dict[str, Any]:
        return {"prior_mean": self.prior_mean, "prior_std": self.prior_std, "noise_std": self.noise_std,
                **super().options()}

    def _set_options(self, prior_mean: float = 0.0, prior_std: float = 1.0, noise_std: float = 0.3,
                     **others: Any) -> None:
        self._check(prior_mean, prior_std, noise_std)
        super()._set_options(**others)


@register("random-search", group="bandit",
          description="random search without an arm table (any n): greedy = best single episode")
class RandomOrderingSearch(Learner):
    """Random search over orderings: a uniformly random ordering every episode; the greedy
    ordering is the one with the best episode reward seen (works for any n: no arm table)."""

    name = "random-search"

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None) -> None:
        super().__init__(n_behaviors, n_layers, seed)
        self.best: tuple[int, ...] = tuple(range(self.n_layers))
        self.best_reward = -np.inf

    def propose(self) -> tuple[int, ...]:
        return tuple(int(x) for x in self.rng.permutation(self.n_behaviors)[:self.n_layers])

    def greedy(self) -> tuple[int, ...]:
        return self.best

    def learn(self, ordering, reward, info=None) -> None:
        ordering = self.check_episode(ordering, reward, info)
        if reward > self.best_reward:
            self.best, self.best_reward = ordering, float(reward)
        self.episodes += 1

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "best": list(self.best),
                "best_reward": None if self.best_reward == -np.inf else self.best_reward}

    def _load(self, state) -> None:
        missing = [k for k in ("best", "best_reward") if k not in state]
        if missing:
            raise ValueError(f"the learner state lacks {missing}")
        super()._load(state)
        best, reward = state["best"], state["best_reward"]
        if not isinstance(best, (list, tuple)) or not all(is_integer(b) for b in best):
            raise ValueError(f"state['best'] must be a list of behaviour indices, got {best!r}")
        self.best = self.check_ordering(best)
        if reward is None and self.episodes:
            raise ValueError("state['best_reward'] is None (no episode yet) but state['episodes'] is not 0")
        self.best_reward = -np.inf if reward is None else check_number("state['best_reward']", reward)


class BanditBatch(LearnerBatch):
    """``G`` bandits of one class and options (:class:`OrderingBandit`), many runs at once
    (:mod:`ppssa_learners.common.batch`): arm tables ``(G, arms)``, every choice by one array
    operation over all runs, each run's draws from its own generator in the learner's order; bit
    for bit the bandits' own ``propose / learn / greedy`` (``tests/test_batched_learners.py``)."""

    def __init__(self, learners) -> None:
        super().__init__(learners)
        first = learners[0]
        self.kind = type(first)
        self.n, self.arms = first.n_behaviors, first.n_orderings
        self.orderings = first.orderings
        self.counts = np.stack([learner.counts for learner in learners]).astype(np.int64)
        self.sums = np.stack([learner.sums for learner in learners]).astype(np.float64)
        self.priority = np.stack([learner.priority for learner in learners]).astype(np.int64)
        self.episodes = first.episodes
        self._proposed: np.ndarray | None = None

    def best_arms(self, scores: np.ndarray, allowed: np.ndarray | None = None,
                  rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """:meth:`OrderingBandit.best_arm` of the runs ``rows`` (default all), scores one row each."""
        scores, priority = np.asarray(scores, dtype=np.float64), self.priority[rows]
        if allowed is None:
            return best_indices(scores, priority)
        scores = np.where(allowed, scores, -np.inf)
        top = (scores == scores.max(axis=1, keepdims=True)) & allowed  # an allowed arm, even at -inf
        return np.argmin(np.where(top, priority, np.iinfo(priority.dtype).max), axis=1)

    def means(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts > 0, self.sums / np.maximum(self.counts, 1), np.nan)

    def greedy_arms(self) -> np.ndarray:
        played = self.counts > 0
        best = self.best_arms(np.where(played, self.means(), -np.inf), played)
        never = ~played.any(axis=1)
        if never.any():  # before any arm is played: the tie rule over all arms
            best[never] = np.argmin(self.priority[never], axis=1)
        return best

    def greedy(self) -> np.ndarray:
        return self.orderings[self.greedy_arms()]

    def propose(self) -> np.ndarray:
        first = self.learners[0]
        if self.kind is RandomSearch:
            arms = np.array([learner.rng.integers(self.arms) for learner in self.learners], dtype=np.int64)
        elif self.kind is EpsilonGreedy:
            played = self.counts > 0
            best = self.best_arms(np.where(played, self.means(), -np.inf), played)
            arms = best.copy()
            any_played = played.any(axis=1)
            for g, learner in enumerate(self.learners):
                explore = learner.rng.random() < first.epsilon
                if explore or not any_played[g]:
                    arms[g] = learner.rng.integers(self.arms)
        elif self.kind is UCB1:
            arms = np.zeros(self.size, dtype=np.int64)
            order = np.stack([learner.initial_order for learner in self.learners])
            unplayed = np.take_along_axis(self.counts, order, axis=1) == 0
            pending = unplayed.any(axis=1)
            arms[pending] = order[pending, np.argmax(unplayed[pending], axis=1)]
            if not pending.all():
                rest = ~pending
                counts, sums = self.counts[rest], self.sums[rest]
                t = np.maximum(counts.sum(axis=1), 1)
                log_t = np.array([math.log(int(x)) for x in t]).reshape(-1, 1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    bonus = first.c * np.sqrt(2.0 * log_t / counts)
                    means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
                    scores = np.where(counts > 0, means + bonus, np.inf)
                arms[rest] = self.best_arms(scores, rows=rest)
        elif self.kind is GaussianThompson:
            precision = 1.0 / first.prior_std**2 + self.counts / first.noise_std**2
            mean = (first.prior_mean / first.prior_std**2 + self.sums / first.noise_std**2) / precision
            std = 1.0 / np.sqrt(precision)
            draws = np.stack([learner.rng.standard_normal(self.arms) for learner in self.learners])
            arms = self.best_arms(mean + std * draws)
        else:  # pragma: no cover - batch_key admits only the classes above
            raise TypeError(f"no batched form of {self.kind.__name__}")
        self._proposed = arms
        return self.orderings[arms]

    def learn(self, orderings: np.ndarray, rewards: np.ndarray, episodes: Any, rows: np.ndarray) -> None:
        rewards = np.asarray(rewards, dtype=np.float64)
        if not np.isfinite(rewards).all():
            raise ValueError(f"reward must be a finite number, got {rewards[~np.isfinite(rewards)][0]!r}")
        arms = self._proposed
        if arms is None or not np.array_equal(self.orderings[arms], orderings):
            arms = encode_array(orderings, self.n)
        g_rows = np.arange(self.size)
        self.counts[g_rows, arms] += 1
        self.sums[g_rows, arms] += rewards
        self.episodes += 1
        self._proposed = None

    def finish(self) -> None:
        for g, learner in enumerate(self.learners):
            learner.counts = self.counts[g].copy()
            learner.sums = self.sums[g].copy()
            learner.episodes = self.episodes

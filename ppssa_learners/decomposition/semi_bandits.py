"""Combinatorial semi-bandits from the literature that read the same trace as ZO and FO
(``docs/semi_bandits.md``).

The trace learners (``zo``, ``fo``, ``trace``) see every step: which layer controlled, which was
next active, every behaviour's activation, and the step's reward. The fair yardstick for them is
a learner from the literature that sees exactly that feedback. A combinatorial semi-bandit has
*base arms* whose outcomes it observes, *super-arms* (here the orderings) that trigger some base
arms, and an *oracle* that finds the best super-arm for given base-arm values. Here:

* the base arms are the cells of the ZO table ``(layer i, behaviour j)`` — triggered by a step
  in which layer ``i`` controls with ``T(i) = j`` — or of the FO table ``(controlling behaviour c,
  next active behaviour q or nobody)``; each triggered cell observes the step's reward
  (:meth:`ZeroOrderLearner._entries` / :meth:`FirstOrderLearner._entries` say which cell a step
  triggers, and the learners below credit exactly as they do, lost steps included);
* the value of an ordering for given cell values is the expected reward under the observed
  activation patterns, ``Σ_s p(s) V[cell(T, s)]`` (``selection="conditional"`` for ZO, the
  weighted reading ``"weighted"`` for FO: the exact expectation of FO's model, not (22)'s
  unweighted sum); it is linear, with non-negative weights, in the cell values, so it is
  monotone as CUCB needs. The triggering probabilities are the empirical pattern distribution
  (every behaviour's predicate is recorded on every step whatever ordering ran, so it is
  observed for every ordering at once);
* the oracle is the project's exact search over orderings
  (:func:`ppssa_learners.common.search.select`, as ZO and FO use it): by default enumeration
  up to 6! orderings, then the DP over placed sets of :func:`ppssa_envs.core.subset_dp.subset_dp`
  (exact for these rules) up to ``n = 16``, local search beyond.

Learners (``ppssa_learners.make(name, n_behaviors=5, seed=0)``; group ``"semi-bandit"``):

* ``"cucb-zo"``, ``"cucb-fo"``: CUCB (Chen, Wang & Yuan, "Combinatorial multi-armed bandit:
  general framework, results and applications", ICML 2013; with probabilistically triggered
  arms: Chen, Wang, Yuan & Wang, JMLR 2016). Each episode the oracle is run on the upper
  confidence indices ``U_e = μ̃_e + c · σ̂ · sqrt(2 ln N / (n_e + 1))``.
* ``"cts-zo"``, ``"cts-fo"``: combinatorial Thompson sampling (Wang & Chen, "Thompson sampling
  for combinatorial semi-bandits", ICML 2018), Gaussian posteriors: each episode every cell
  draws ``θ_e ~ N(μ̃_e, σ̂² / (n_e + 1))`` and the oracle is run on the draws.
* ``"cascade-klucb"``: CascadeKL-UCB (Kveton, Szepesvári, Wen & Ashkan, "Cascading bandits:
  learning to rank in the cascade model", ICML 2015), :class:`CascadeKLUCB`: where it applies
  and where not is said there.

Notation: ``n_e`` is the number of records credited to cell ``e``, ``S_e`` their sum, ``N`` the
number of step records seen (every step of every robot, lost steps included), ``r̄`` and
``σ̂`` their mean and standard deviation, and ``μ̃_e = (r̄ + S_e) / (n_e + 1)`` the cell's mean
with one pseudo-record at ``r̄`` (so a cell never credited is worth the mean step reward, not
an arbitrary 0). ``greedy()`` is the oracle on ``μ̃``.

**Invariance to the reward's origin and unit.** Under ``r -> a r + b`` (``a > 0``) every
``μ̃_e``, ``U_e`` and ``θ_e`` (with the same normal draws) maps to ``a · (.) + b``, because
``r̄`` and ``σ̂`` do. The ordering's value for cell values ``a V + b`` is ``a · value + b · P(some
layer of T controls)``; with ``m = n`` layers that probability is the same for every ordering
(some behaviour is active), so the oracle's argmax, hence every proposal, is unchanged: bit for
bit where the oracle enumerates (``n <= 6``), up to how rounding breaks exact ties where it runs
the DP. With ``m < n`` a shift favours orderings whose layers are active
more often, as it changes the task's own ranking only through the idle steps: that is the one
case where these learners are not shift-invariant. ``σ̂ = 0`` (every record so far equal) uses
a unit of 1, which changes nothing either: all ``μ̃`` are then equal. Textbook CUCB assumes
rewards in ``[0, 1]`` and a bonus ``sqrt(3 ln t / (2 n))``; scaling it by ``σ̂`` is what makes
it unit-free. Step records of one episode are not independent and ``σ̂`` mixes the spread between
cells with the noise within them: the indices are heuristically, not provably, calibrated.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Any, Iterator

import numpy as np

from ppssa_envs.core.subset_dp import dp_states
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import check_choice, check_int, check_number, is_integer
from ppssa_learners.common.base import Learner
from ppssa_learners.common.batch import LearnerBatch
from ppssa_learners.common.objectives import DP_MAX_BEHAVIORS, DP_MAX_STATES
from ppssa_learners.common.registry import register
from ppssa_learners.decomposition.first_order import FirstOrderLearner
from ppssa_learners.decomposition.value_learner import TIES, DecompositionLearner
from ppssa_learners.decomposition.zero_order import ZeroOrderLearner

#: the oracle enumerates the orderings up to this many (6! = 720), then uses the exact DP
ENUMERATED_ORDERINGS = 720

__all__ = ["ENUMERATED_ORDERINGS", "SemiBandit", "CUCBZeroOrder", "CUCBFirstOrder", "CTSZeroOrder", "CTSFirstOrder", "CascadeKLUCB",
           "CascadeBatch"]


class SemiBandit(DecompositionLearner):
    """A combinatorial semi-bandit over a ZO or FO table (module docstring); subclasses set the
    table (by inheriting :class:`ZeroOrderLearner` or :class:`FirstOrderLearner`) and
    :meth:`proposal_values`.

    Args:
        n_behaviors, n_layers, seed: see :class:`~ppssa_learners.common.base.Learner`.
        ties: ``"random"`` (default) or ``"lowest"``: exact ties of the oracle, as in ZO/FO.
        lost_steps: how steps lost after an early end are credited, as in ZO/FO.
        search: the oracle's method, one of ZO/FO's (:data:`~ppssa_learners.common.search.SEARCHES`);
            default None: enumeration up to :data:`ENUMERATED_ORDERINGS` orderings (``n <= 6``),
            then ``"exact"`` (the DP over placed sets) where it fits (``n <= 16``), else
            ``"auto"`` (local search). The oracle runs for every proposal; the DP is exact and
            much faster than enumerating from ``n = 7`` on (``docs/semi_bandits.md``), but it breaks exact ties
            by sums whose rounding changes under a shift of the reward, so that runs on shifted
            worlds are the same in distribution, not bit for bit (enumeration compares the
            tied orderings' scores exactly: bit for bit).
    """

    uses_trace = True
    #: the reading of ``P(L_i controls)`` the oracle uses: the exact expectation of the table's model
    reading = "conditional"

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 ties: str = "random", lost_steps: str = "per_step", search: str | None = None) -> None:
        _check_sizes(n_behaviors, n_layers)
        if search is None:
            search = _default_search(n_behaviors, n_layers)
        # sample means ("count"), no ε-exploration: the indices / posterior draws explore
        super().__init__(n_behaviors, n_layers, seed, schedule="count", explore=0.0, selection=self.reading,
                         ties=ties, lost_steps=lost_steps, search=search)
        self.reward_count = 0  # N: step records seen
        self.reward_mean = 0.0  # r̄
        self.reward_m2 = 0.0  # Σ (r - r̄)², merged batch by batch (Chan et al.'s parallel variance)

    # ------------------------------------------------------------------ statistics
    @property
    def reward_std(self) -> float:
        """``σ̂``, the standard deviation of every step record seen (1 while it is 0: see the
        module docstring)."""
        if self.reward_count < 2 or self.reward_m2 <= 0.0:
            return 1.0
        return math.sqrt(self.reward_m2 / self.reward_count)

    def shrunk_means(self) -> np.ndarray:
        """``μ̃_e = (r̄ + S_e) / (n_e + 1)`` of every cell (the table's shape)."""
        return (self.reward_mean + self.values * self.visits) / (self.visits + 1)

    def proposal_values(self) -> np.ndarray:
        """The cell values the oracle maximises for the next proposal (UCB indices or draws)."""
        raise NotImplementedError

    def _add_rewards(self, trace: Trace) -> None:
        rewards = np.concatenate([trace.reward.ravel(), np.repeat(trace.lost_reward, trace.n_robots)])
        if rewards.size == 0:
            return
        count, mean = rewards.size, float(rewards.mean())
        m2 = float(((rewards - mean) ** 2).sum())
        total = self.reward_count + count
        delta = mean - self.reward_mean
        self.reward_m2 += m2 + delta * delta * self.reward_count * count / total
        self.reward_mean += delta * count / total
        self.reward_count = total

    # ------------------------------------------------------------------ Learner
    @contextmanager
    def _table(self, values: np.ndarray) -> Iterator[None]:
        """The oracle (ZO/FO's own selection) run on ``values`` instead of the sample means."""
        saved = self.values
        self.values = values
        try:
            yield
        finally:
            self.values = saved

    def greedy(self) -> tuple[int, ...]:
        if self._greedy_cache is None:
            with self._table(self.shrunk_means()):
                self._greedy_cache = self._select()
            self._greedy_last = self._greedy_cache
        return self._greedy_cache

    def propose(self) -> tuple[int, ...]:
        values = self.proposal_values()
        with self._table(values):
            return self._select()

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        trace = self.episode_trace(ordering, info)  # read once, for the cells and the rewards
        self.learn_trace(ordering, trace)

    def learn_trace(self, ordering: tuple[int, ...], trace: Trace, counted: tuple | None = None) -> None:
        """:meth:`learn` of an episode already checked (:meth:`check_episode`) and its trace read
        (:meth:`episode_trace`), its activation statistics ``counted`` where the caller has them
        (``(layer counts, pattern keys, pattern counts)``, lost steps counted as repeats of the
        slip step's records, as :meth:`ActivationStats.add` counts them here): how trace-eb feeds
        the two tables it keeps, which read the same trace."""
        self._credit(ordering, trace, counted)  # the cells, as ZO/FO credit them
        self._add_rewards(trace)

    # ------------------------------------------------------------------ state
    def options(self) -> dict[str, Any]:
        return {"ties": self.ties, "lost_steps": self.lost_steps, "search": self.search}

    def _arrays(self) -> dict[str, Any]:
        return {**super()._arrays(), "reward_count": self.reward_count, "reward_mean": self.reward_mean,
                "reward_m2": self.reward_m2}

    def _load(self, state) -> None:
        super()._load(state)
        self.reward_count = check_int("state['reward_count']", self.reward_count, 0)
        self.reward_mean = check_number("state['reward_mean']", self.reward_mean)
        self.reward_m2 = check_number("state['reward_m2']", self.reward_m2, 0.0)


class _CUCB(SemiBandit):
    """CUCB: the oracle on ``U_e = μ̃_e + c σ̂ sqrt(2 ln N / (n_e + 1))`` (module docstring).

    ``c >= 0`` (default 1) scales the confidence radius; ``c = 0`` is the greedy plug-in.
    """

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 c: float = 1.0, ties: str = "random", lost_steps: str = "per_step",
                 search: str | None = None) -> None:
        super().__init__(n_behaviors, n_layers, seed, ties=ties, lost_steps=lost_steps, search=search)
        self.c = check_number("c", c, 0.0)

    def proposal_values(self) -> np.ndarray:
        log_n = math.log(max(self.reward_count, 1))
        return self.shrunk_means() + self.c * self.reward_std * np.sqrt(2.0 * log_n / (self.visits + 1))

    def options(self) -> dict[str, Any]:
        return {"c": self.c, **super().options()}


class _CTS(SemiBandit):
    """Combinatorial Thompson sampling: the oracle on draws ``θ_e ~ N(μ̃_e, σ̂² / (n_e + 1))``
    (module docstring), one standard normal per cell and proposal from the learner's generator."""

    def proposal_values(self) -> np.ndarray:
        draws = self.rng.standard_normal(self.values.shape)
        return self.shrunk_means() + self.reward_std * draws / np.sqrt(self.visits + 1)


@register("cucb-zo", group="semi-bandit",
          description="CUCB (Chen, Wang & Yuan 2013) on the ZO cells (layer, behaviour), exact oracle")
class CUCBZeroOrder(_CUCB, ZeroOrderLearner):
    """CUCB over the ZO table's cells ``(layer, behaviour)`` (module docstring)."""

    name = "cucb-zo"
    batched_form = True  # ppssa_learners.decomposition.batched


@register("cucb-fo", group="semi-bandit",
          description="CUCB (Chen, Wang & Yuan 2013) on the FO cells (controlling, next active), exact oracle")
class CUCBFirstOrder(_CUCB, FirstOrderLearner):
    """CUCB over the FO table's cells ``(controlling, next active or nobody)`` (module docstring)."""

    name = "cucb-fo"
    batched_form = True  # ppssa_learners.decomposition.batched
    reading = "weighted"


@register("cts-zo", group="semi-bandit",
          description="combinatorial Thompson sampling (Wang & Chen 2018) on the ZO cells, Gaussian posteriors")
class CTSZeroOrder(_CTS, ZeroOrderLearner):
    """Combinatorial Thompson sampling over the ZO table's cells (module docstring)."""

    name = "cts-zo"
    batched_form = True  # ppssa_learners.decomposition.batched


@register("cts-fo", group="semi-bandit",
          description="combinatorial Thompson sampling (Wang & Chen 2018) on the FO cells, Gaussian posteriors")
class CTSFirstOrder(_CTS, FirstOrderLearner):
    """Combinatorial Thompson sampling over the FO table's cells (module docstring)."""

    name = "cts-fo"
    batched_form = True  # ppssa_learners.decomposition.batched
    reading = "weighted"


@register("cascade-klucb", group="semi-bandit",
          description="CascadeKL-UCB (Kveton et al. 2015): layers by KL-UCB of activation; for cascade rewards only")
class CascadeKLUCB(Learner):
    """CascadeKL-UCB (Kveton, Szepesvári, Wen & Ashkan, ICML 2015) on the layers' activations.

    **The cascade model** is a PPSSA in which a step earns 1 when some layer of ``T`` is active and
    0 otherwise (an item "attracts" = a behaviour is active; the click is the controlling layer),
    with independent activations. An ordering's value is then ``1 - Π_{j ∈ T} (1 - w_j)``,
    ``w_j`` = ``P(behaviour j active)``: it depends on the *set* of the ``m`` behaviours only, and
    the best set is the ``m`` most often active. Cascade feedback is what arbitration shows:
    the layers above the controlling one were inactive, the controlling one active, the layers
    below it unobserved (all ``m`` inactive when none controls). Each episode the learner puts the
    ``m`` behaviours with the highest KL-UCB indices in its layers, highest on top:
    ``U_j = max{q ∈ [ŵ_j, 1] : n_j · kl(ŵ_j, q) <= ln t + 3 ln ln t}`` (``t`` = steps seen, ``n_j``
    = observations of ``j``, ``kl`` the Bernoulli relative entropy; an unobserved behaviour has
    ``U_j = 1``). ``greedy()`` orders by ``ŵ_j`` (unobserved: 0).

    **Where it applies**: subset selection, ``m < n``, in a world whose step reward is 1 when a
    layer is active (a cascade world). It reads activations only, never the reward: it is
    invariant to every transform of the reward, and with ``m = n`` (every ordering has the same
    cascade value) it is a fixed heuristic, "the most often active behaviour on top". It is
    registered so that the suite shows what the cascade assumption costs where it does not hold.
    It also ignores that the trace shows every behaviour's activation on every step (it uses only
    the cascade part of the feedback, as the paper's model gives it).
    """

    name = "cascade-klucb"
    uses_trace = True
    batched_form = True  # CascadeBatch (a subclass acts alone unless it opts in itself)
    batch_methods = ("propose", "greedy", "learn", "indices", "attraction", "_top", "check_episode", "episode_trace")

    def batch_key(self) -> Any:
        """Learners of one size, tie rule and step count act as one :class:`CascadeBatch`."""
        if not self.may_batch():
            return None
        return (type(self), self.n_behaviors, self.n_layers, self.ties, self.episodes)

    @classmethod
    def make_batch(cls, learners):
        return CascadeBatch(learners)

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 ties: str = "random") -> None:
        _check_sizes(n_behaviors, n_layers)
        super().__init__(n_behaviors, n_layers, seed)
        self.ties = check_choice("ties", ties, TIES)
        # a fixed random priority breaks exact ties without favouring a behaviour numbering
        self.priority = (np.arange(self.n_behaviors, dtype=np.int64) if ties == "lowest"
                         else self.rng.permutation(self.n_behaviors).astype(np.int64))
        self.observations = np.zeros(self.n_behaviors, dtype=np.int64)
        self.activations = np.zeros(self.n_behaviors, dtype=np.int64)
        self.steps = 0

    def attraction(self) -> np.ndarray:
        """``ŵ_j``, the observed activation frequency of each behaviour (0 when unobserved)."""
        return self.activations / np.maximum(self.observations, 1)

    def indices(self) -> np.ndarray:
        """The KL-UCB index ``U_j`` of every behaviour (1 when unobserved)."""
        t = max(self.steps, 3)
        budget = math.log(t) + 3.0 * math.log(math.log(t))
        mean = self.attraction()
        low, high = mean.copy(), np.ones_like(mean)
        for _ in range(50):  # bisection: kl(ŵ, q) is increasing in q on [ŵ, 1]
            mid = 0.5 * (low + high)
            inside = self.observations * _bernoulli_kl(mean, mid) <= budget
            low, high = np.where(inside, mid, low), np.where(inside, high, mid)
        return np.where(self.observations > 0, low, 1.0)

    def _top(self, scores: np.ndarray) -> tuple[int, ...]:
        order = np.lexsort((self.priority, -scores))  # highest score first, ties by priority
        return tuple(int(j) for j in order[:self.n_layers])

    def propose(self) -> tuple[int, ...]:
        return self._top(self.indices())

    def greedy(self) -> tuple[int, ...]:
        return self._top(self.attraction())

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        trace = self.episode_trace(ordering, info)
        ctrl = trace.controlling.ravel()
        seen = np.where(ctrl >= 0, ctrl + 1, self.n_layers)  # layers observed per step: down to the click
        layers = np.arange(self.n_layers)
        observed = layers[None, :] < seen[:, None]  # (records, m)
        clicked = layers[None, :] == ctrl[:, None]
        order = np.asarray(ordering)
        np.add.at(self.observations, order, observed.sum(axis=0))
        np.add.at(self.activations, order, clicked.sum(axis=0))
        self.steps += int(ctrl.size)
        self.episodes += 1

    def options(self) -> dict[str, Any]:
        return {"ties": self.ties}

    def _arrays(self) -> dict[str, Any]:
        return {"priority": self.priority, "observations": self.observations, "activations": self.activations,
                "steps": self.steps}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        for key in ("priority", "observations", "activations"):
            state[key] = state[key].copy()
        state["options"] = self.options()
        return state

    def _load(self, state) -> None:
        options = self._checked_options(state)
        super()._load(state)
        self.ties = options.get("ties", "random")
        if not np.array_equal(np.sort(self.priority), np.arange(self.n_behaviors)):
            raise ValueError(f"state['priority'] must be a permutation of the {self.n_behaviors} behaviours")
        if (self.activations > self.observations).any():
            raise ValueError("state['activations'] exceeds state['observations'] for some behaviour")
        self.steps = check_int("state['steps']", self.steps, 0)


class CascadeBatch(LearnerBatch):
    """``G`` :class:`CascadeKLUCB` learners at once (:mod:`ppssa_learners.common.batch`): the
    counts ``(G, n)``, the KL-UCB bisection for every run together (elementwise, as the learner's
    own), bit for bit the learners' ``propose / learn / greedy`` (``tests/test_batched_learners.py``)."""

    def __init__(self, learners) -> None:
        super().__init__(learners)
        first = learners[0]
        self.n, self.m = first.n_behaviors, first.n_layers
        self.priority = np.stack([learner.priority for learner in learners]).astype(np.int64)
        self.observations = np.stack([learner.observations for learner in learners]).astype(np.int64)
        self.activations = np.stack([learner.activations for learner in learners]).astype(np.int64)
        self.steps = np.array([learner.steps for learner in learners], dtype=np.int64)
        self.episodes = first.episodes

    def attraction(self) -> np.ndarray:
        return self.activations / np.maximum(self.observations, 1)

    def indices(self) -> np.ndarray:
        t = np.maximum(self.steps, 3).tolist()
        budget = np.array([math.log(x) + 3.0 * math.log(math.log(x)) for x in t])[:, None]
        mean = self.attraction()
        low, high = mean.copy(), np.ones_like(mean)
        for _ in range(50):  # the learner's bisection, every run at once
            mid = 0.5 * (low + high)
            inside = self.observations * _bernoulli_kl(mean, mid) <= budget
            low, high = np.where(inside, mid, low), np.where(inside, high, mid)
        return np.where(self.observations > 0, low, 1.0)

    def _top(self, scores: np.ndarray) -> np.ndarray:
        order = np.lexsort((self.priority, -scores), axis=-1)  # per run: highest first, ties by priority
        return order[:, :self.m]

    def propose(self) -> np.ndarray:
        return self._top(self.indices())

    def greedy(self) -> np.ndarray:
        return self._top(self.attraction())

    def learn(self, orderings: np.ndarray, rewards: np.ndarray, episodes: Any, rows: np.ndarray) -> None:
        from ppssa_learners.decomposition.batched import shared_records

        rewards = np.asarray(rewards, dtype=np.float64)
        if not np.isfinite(rewards).all():
            raise ValueError(f"reward must be a finite number, got {rewards[~np.isfinite(rewards)][0]!r}")
        shared = shared_records(episodes)
        ctrl, ran = shared.controlling[rows], shared.ran[rows]  # (G, H, robots), (G, H)
        g_count, _, robots = ctrl.shape
        kept = np.broadcast_to(ran[:, :, None], ctrl.shape)
        g_index = np.broadcast_to(np.arange(g_count)[:, None, None], ctrl.shape)[kept]
        seen = np.where(ctrl >= 0, ctrl + 1, self.m)[kept]  # layers observed per record: down to the click
        width = self.m + 1
        seen_counts = np.bincount(g_index * width + seen, minlength=g_count * width).reshape(g_count, width)
        # layer i is observed by the records that see more than i layers
        observed = seen_counts[:, ::-1].cumsum(axis=1)[:, ::-1][:, 1:]
        clicked_ctrl = ctrl[kept]
        hit = clicked_ctrl >= 0
        clicked = np.bincount(g_index[hit] * self.m + clicked_ctrl[hit], minlength=g_count * self.m).reshape(g_count, self.m)
        g_rows = np.arange(g_count)[:, None]
        self.observations[g_rows, orderings] += observed  # the layers hold distinct behaviours
        self.activations[g_rows, orderings] += clicked
        self.steps += ran.sum(axis=1) * robots
        self.episodes += 1

    def finish(self) -> None:
        for g, learner in enumerate(self.learners):
            learner.observations = self.observations[g].copy()
            learner.activations = self.activations[g].copy()
            learner.steps = int(self.steps[g])
            learner.episodes = self.episodes


def _check_sizes(n_behaviors: Any, n_layers: Any) -> None:
    # the base Learner converts with int(), which would take 5.5 behaviours for 5
    check_int("n_behaviors", n_behaviors, 1)
    if n_layers is not None:
        check_int(f"n_layers (m <= n_behaviors = {n_behaviors})", n_layers, 1, n_behaviors)


def _default_search(n_behaviors: Any, n_layers: Any) -> str:
    """The default oracle method for ``n`` behaviours in ``m`` layers (see :class:`SemiBandit`;
    bad sizes are left to the learner's own checks, which name them)."""
    m = n_behaviors if n_layers is None else n_layers
    if not (is_integer(n_behaviors) and is_integer(m) and 1 <= m <= n_behaviors):
        return "auto"
    n, m = int(n_behaviors), int(m)
    if math.perm(n, m) <= ENUMERATED_ORDERINGS:
        return "enumerate"
    return "exact" if n <= DP_MAX_BEHAVIORS and dp_states(n, m) <= DP_MAX_STATES else "auto"


def _bernoulli_kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``kl(p, q)`` of Bernoulli laws, elementwise (``0 · ln 0 = 0``)."""
    eps = 1e-15
    q = np.clip(q, eps, 1 - eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        first = np.where(p > 0, p * np.log(np.where(p > 0, p, 1) / q), 0.0)
        second = np.where(p < 1, (1 - p) * np.log(np.where(p < 1, 1 - p, 1) / (1 - q)), 0.0)
    return first + second

"""Empirical-Bayes Thompson sampling over orderings with the trace models as the prior (``"trace-eb"``).

``ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)``; described, with what was measured, in
``docs/trace_learner.md``. It sees what every trace learner sees (the episode reward and
``info["trace"]`` of the orderings it chose), nothing else.

**Per-ordering posteriors (consistency).** Every played ordering ``o`` keeps its episode count
``n_o`` and mean return ``ȳ_o``. Its value ``V_o`` (the expected episode reward, (4)) has the prior
``N(m(o), τ²)`` and the episode rewards are ``N(V_o, σ²)``, so the posterior is Gaussian with
precision ``1/τ² + n_o/σ²``. With enough episodes of ``o`` its own returns dominate whatever the
prior says: the learner is Thompson sampling over orderings with an informed prior, and keeps
re-proposing any ordering whose posterior could still be the best (none is ruled out for ever).

**The prior mean from the trace models.** Two decompositions of ``V_T`` credited from the trace,
kept by the semi-bandit learners' own machinery (:class:`~ppssa_learners.decomposition.semi_bandits.CTSZeroOrder`
and :class:`~ppssa_learners.decomposition.semi_bandits.CTSFirstOrder`, fed every episode): the ZO
table ``V[layer, behaviour]`` (6)/(13), read by (11) with ``P(L_i controls | T)``, and the FO table
``V_{i0}`` (19), ``V_{i>j}`` (16), credited by (23)/(24), read by (22) *weighted* (``Σ_s p(s)
V[T(c_s), T(q_s)]``, the exact expectation of FO's model, not (22)'s unweighted sum). Each cell is
its records' mean with one pseudo-record at the mean step reward ``r̄`` (``μ̃_e``). For the observed
activation patterns ``s`` every reading is linear in the table (``score(T) = W(T)·V``,
:mod:`ppssa_learners.common.scores`), so with every ordering's ``(pattern → cell)`` map kept
(:class:`_PatternCells`), scoring all orderings under a table is one gather and one product.
The two predictions are combined by an affine fit to the played orderings' mean returns:
``m(o) = β_0 + β_zo f_zo(o) + β_fo f_fo(o)``, generalised least squares with weights
``1 / (τ² + σ²/n_o)``, a flat prior on ``β_0`` and ``N(½, 1)`` priors on ``β_zo``, ``β_fo`` (the
predictions are per-record rewards, the episode reward their mean (4), so the slopes are
unit-free). The prior variance is empirical Bayes: ``τ²`` is the residual variance of the fit
beyond the episode noise (method of moments, with ``ν_τ = 2`` pseudo-residuals at
``τ_0² = tau0² · s²``). When the models fit the returns, ``τ`` is small and the learner follows
them (as fast as the semi-bandits); when the returns contradict them, ``τ`` grows and it becomes
Thompson sampling over orderings.

**Noise.** ``σ²`` is the pooled within-ordering variance of the episode rewards, with one
pseudo-episode at ``s²``, the variance of every episode reward seen (before two episodes: the
step rewards' variance).

**Proposals.** Each episode the two tables are drawn as combinatorial Thompson sampling draws
them (``θ_e ~ N(μ̃_e, σ̂²/(n_e + 1))``, the semi-bandits' :meth:`proposal_values`), every ordering's
prior mean is ``m̃(o)`` under the drawn tables, every ordering's value is drawn from its posterior,
and the argmax is played. Up to :data:`ENUMERATED` orderings (8!) every ordering is drawn; beyond,
the candidates are the played orderings and the best ordering of each drawn table by the
semi-bandits' oracle (the DP over placed sets, ``ppssa_envs.core.subset_dp``, or local search).
``greedy()`` is the argmax of the posterior mean (the same candidates, with the tables' own
best orderings instead of the drawn ones).

**Invariances.** Under ``r -> a r + b`` (``a > 0``) on every step reward, ``r̄``, ``σ̂``, ``μ̃``,
the drawn tables, the returns, ``σ``, ``s`` and ``τ`` map to ``a·(.) + b`` or ``a·(.)``, the
slopes do not change and the intercept absorbs the shift (with ``m = n`` layers; with ``m < n``
a shift changes what idle steps are worth to the tables, as for the semi-bandits), so every
posterior draw maps to ``a·(.) + b`` under the same normal draws and the argmax is the same:
the same orderings, up to floating-point rounding where two draws are within rounding of each
other (exact for ``a`` a power of two and ``b = 0``). Exact ties (within ``1e-9 s``) are broken by
a random priority over the orderings drawn once from the seed, never by index, so a relabelling
of the behaviours changes the results only in distribution.

**Pooling, where the task allows it.** A task whose reward is a function of the
controlling-behaviour sequence declares it (``Task.controlling_sequence_reward``; the
meta-environment and ``run_learning`` hand it on as ``info["controlling_sequence_reward"]``). There
an episode played with ordering ``A`` is exactly what every ordering ``B`` that hands control to
the same behaviour in every activation pattern of the episode would have earned on it (the same
controlling behaviours, the same steps, the same reward). The learner keeps *classes*: orderings
that hand control to the same behaviour in every pattern seen so far, in any episode
(:meth:`EmpiricalBayesTrace._classes`); each ordering's posterior counts the episodes of every
played ordering of its class (``n``, ``Σ y`` and the noise of the class, in place of the
ordering's own). A class splits as soon as a pattern that tells its members apart is seen, so an
ordering inherits only returns of situations in which it cannot be told from the played one, and
the inheriting stops once a telling situation occurs (the bias of inheriting returns from a
selection of episodes is bounded by how rarely that situation arises, and vanishes with it).
Orderings that differ only in patterns no episode has shown stay one class. The affine fit and
the prequential errors use each ordering's own returns. ``pool=True`` / ``False`` overrides the
declaration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate_patterns
from ppssa_envs.core.validation import check_array, check_int, check_number
from ppssa_learners.common.activation_stats import episode_counts
from ppssa_learners.common.base import Learner
from ppssa_learners.common.objectives import make_objective
from ppssa_learners.common.registry import register
from ppssa_learners.trace.pattern_layers import PatternLayers
from ppssa_learners.common.scores import direct_scores
from ppssa_learners.common.search import select
from ppssa_learners.decomposition.semi_bandits import CTSFirstOrder, CTSZeroOrder

__all__ = ["ENUMERATED", "EmpiricalBayesTrace"]

#: every ordering is scored and drawn up to this many (8! = 40320); beyond, the candidates are
#: the played orderings and the drawn tables' best orderings
ENUMERATED = 40_320
#: prior mean and precision of the two slopes (β_zo, β_fo): the average of the two models, sd 1
SLOPE_PRIOR_MEAN = 0.5
SLOPE_PRIOR_PRECISION = 1.0
#: pseudo-residuals of the empirical-Bayes τ² and pseudo-episodes of the noise σ²
TAU_PSEUDO = 2.0
NOISE_PSEUDO = 1.0
#: relative tolerance of exact ties, in units of the spread s
TIE_TOLERANCE = 1e-9
#: the prequential errors behind τ²: the last this many episodes'
ERROR_WINDOW = 50
#: how τ² reads them: ``"winsorised"`` (default): the mean of the squared errors, each capped at
#: ``WINSOR²`` times their robust scale (the median squared error ÷ 0.4549, the median of a χ²₁),
#: so that a few episodes of a rare slip do not make the models look useless; ``"mean"``
#: (uncapped) and ``"median"`` (the robust scale itself) are the variants measured against it
#: (``docs/trace_learner.md``)
TAU_READING = "winsorised"
WINSOR = 5.0
#: τ² is the excess less this many standard errors of it (0: the excess itself)
TAU_LCB = 0.0
#: the noise differs between orderings (``ordering_noise2``); False: the pooled σ² for every one
HETEROSCEDASTIC = True
#: pseudo-episodes at the pooled σ² of each ordering's own noise estimate
OWN_NOISE_PSEUDO = 3.0
#: the slopes' prior in the fit's normal equations: precision matrix and precision × mean
_PRIOR_PRECISION = np.diag([0.0, SLOPE_PRIOR_PRECISION, SLOPE_PRIOR_PRECISION])
_PRIOR_TERM = _PRIOR_PRECISION @ np.array([0.0, SLOPE_PRIOR_MEAN, SLOPE_PRIOR_MEAN])


class _PatternCells:
    """For every ordering (K, m) and every activation pattern seen, the ZO and FO cell that a
    record in that pattern credits under the ordering (``-1`` → a zero cell appended at the end):
    the linear maps ``W(T)`` of (11) and weighted (22), kept as indices so that an ordering's
    score under a table ``V`` is ``Σ_s p(s) V[cell(T, s)]``, one gather. Patterns are added as
    they are first seen, read from the trace learners' shared arbitration
    (:class:`~ppssa_learners.trace.pattern_layers.PatternLayers`)."""

    def __init__(self, orderings: np.ndarray, n: int) -> None:
        self.orderings, self.n = orderings, n
        self.m = orderings.shape[1]
        self.layers = PatternLayers.of(n, self.m)  # its orderings are these: all_orderings(n, m)
        self.zo = np.zeros((orderings.shape[0], 0), dtype=np.int32)
        self.fo = np.zeros((orderings.shape[0], 0), dtype=np.int32)
        self.top = np.zeros((orderings.shape[0], 0), dtype=np.int8)  # controlling behaviour, -1 none

    def add(self, keys: np.ndarray) -> None:
        if keys.size == 0:
            return
        columns = self.layers.at(keys)
        ctrl, top, entry = self.layers.ctrl[:, columns], self.layers.top[:, columns], self.layers.entry[:, columns]
        zo = np.where(ctrl >= 0, ctrl * self.n + top, self.m * self.n).astype(np.int32)  # (13)
        fo = np.where(entry >= 0, entry, self.n * (self.n + 1)).astype(np.int32)  # (23) / (24)
        # C-ordered (K, U) arrays, as the gather of score() and the classes read them best
        self.zo = np.concatenate([self.zo, zo], axis=1)
        self.fo = np.concatenate([self.fo, fo], axis=1)
        self.top = np.concatenate([self.top, top.astype(np.int8)], axis=1)

    @staticmethod
    def score(cells: np.ndarray, table: np.ndarray, probs: np.ndarray) -> np.ndarray:
        flat = np.concatenate([np.asarray(table, dtype=np.float64).ravel(), [0.0]])
        return flat[cells] @ probs


def _controllers(orderings: np.ndarray, keys: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every ordering (K, m) in every pattern ``keys`` (U,): the controlling layer, the next
    active layer and the controlling behaviour, each (K, U) and -1 where there is none."""
    bits = ((keys[:, None] >> np.arange(n)) & 1).astype(bool)
    ctrl, nxt = arbitrate_patterns(orderings, bits)
    top = np.where(ctrl >= 0, np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1), -1)
    return ctrl, nxt, top


def _row_classes(top: np.ndarray) -> np.ndarray:
    """A class id per row of ``top`` (K, U): rows equal element by element share one."""
    if top.shape[1] == 0:
        return np.zeros(top.shape[0], dtype=np.int64)
    rows = np.ascontiguousarray(top, dtype=np.int8)
    keys = rows.view(np.dtype((np.void, rows.shape[1])))[:, 0]
    return np.unique(keys, return_inverse=True)[1].reshape(-1).astype(np.int64)


@register("trace-eb", group="trace",
          description="empirical-Bayes Thompson sampling over orderings, prior from the ZO/FO trace models")
class EmpiricalBayesTrace(Learner):
    """Empirical-Bayes Thompson sampling over orderings with the trace models as its prior (module
    docstring).

    Args:
        n_behaviors, n_layers, seed: see :class:`~ppssa_learners.common.base.Learner`.
        tau0: the prior guess of ``τ`` (the models' error) in units of the spread ``s`` of the
            episode rewards, before the fit has residuals (default 0.1).
        ties: ``"random"`` (default): exact ties by a seeded random priority over the orderings;
            ``"lowest"``: by the lowest ordering index (kept to show what it does).
        pool: pool the returns of observationally equivalent orderings (module docstring):
            ``None`` (default) as ``info["controlling_sequence_reward"]`` declares it (absent:
            no), ``True`` / ``False`` regardless.
    """

    name = "trace-eb"
    uses_trace = True

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 tau0: float = 0.1, ties: str = "random", pool: bool | None = None) -> None:
        super().__init__(n_behaviors, n_layers, seed)
        self.tau0 = check_number("tau0", tau0, 0.0, low_open=True)
        if ties not in ("random", "lowest"):
            raise ValueError(f"ties must be one of ('random', 'lowest'), got {ties!r}")
        self.ties = ties
        if pool is not None and not isinstance(pool, (bool, np.bool_)):
            raise ValueError(f"pool must be True, False or None (as the task declares it), got {pool!r}")
        self.pool = None if pool is None else bool(pool)
        # whether returns are pooled over observationally equivalent orderings: the option, or
        # else the task's declaration in info["controlling_sequence_reward"] (absent: False)
        self.pooling = bool(pool)
        n, m = self.n_behaviors, self.n_layers
        inner_seeds = self.rng.integers(2**63, size=3)
        self.zo = CTSZeroOrder(n, m, seed=int(inner_seeds[0]))
        self.fo = CTSFirstOrder(n, m, seed=int(inner_seeds[1]))
        self.tie_seed = int(inner_seeds[2])
        self.enumerated = self.n_orderings <= ENUMERATED
        # per played ordering: the ordering, episodes, sum and sum of squares of its returns
        self.played: dict[tuple[int, ...], int] = {}
        self.played_orderings: list[tuple[int, ...]] = []
        self.counts = np.zeros(0, dtype=np.int64)
        self.sums = np.zeros(0)
        self.squares = np.zeros(0)
        # patterns seen (keys in first-seen order) and their record counts
        self.pattern_keys = np.zeros(0, dtype=np.int64)
        self.pattern_counts = np.zeros(0, dtype=np.int64)
        self.tau2_last: float | None = None
        # discounted sums of the squared prequential errors (their weight: discounted episodes)
        self.errors = np.zeros(0)
        self.error_noise = np.zeros(0)  # the noise variance expected of each error, as it was
        self._setup_candidates()

    def _setup_candidates(self) -> None:
        self._cells = None
        self._priority = None
        self._classes_all: tuple[int, np.ndarray] | None = None  # (patterns seen, class of every ordering)
        if self.enumerated:
            orderings = all_orderings(self.n_behaviors, self.n_layers)
            self._cells = _PatternCells(orderings, self.n_behaviors)
            self._cells.add(self.pattern_keys)
            if self.ties == "random":
                self._priority = np.random.default_rng(self.tie_seed).permutation(self.n_orderings)
        self._cache: dict[str, Any] = {}
        self._played_codes = np.zeros(0, dtype=np.int64)  # _played_index, as far as computed
        self._pattern_index: tuple[np.ndarray, dict[int, int]] | None = None  # (pattern_keys, key -> position)

    # ------------------------------------------------------------------ statistics
    def pattern_probs(self) -> np.ndarray:
        total = self.pattern_counts.sum()
        return self.pattern_counts / total if total else self.pattern_counts.astype(float)

    def _spread2(self) -> float:
        """``s²``: the variance of every episode reward seen (the step rewards' before 2 episodes)."""
        total = int(self.counts.sum())
        if total >= 2:
            mean = self.sums.sum() / total
            var = max(self.squares.sum() / total - mean * mean, 0.0)
            if var > 0:
                return var
        return self.zo.reward_std ** 2

    def noise2(self) -> float:
        """``σ²``: pooled within-ordering variance with :data:`NOISE_PSEUDO` pseudo-episodes at ``s²``."""
        within = float(np.sum(self._within()))
        dof = float(self.counts.sum() - self.counts.size)
        return (within + NOISE_PSEUDO * self._spread2_kept()) / (dof + NOISE_PSEUDO)

    def _within(self) -> np.ndarray:
        """Every played ordering's within sum of squares ``Σ y² - (Σ y)²/n`` (at least 0), kept
        until the next learn() (σ² and every σ_o² read it); read-only."""
        if "within" not in self._cache:
            within = np.maximum(self.squares - self.sums ** 2 / np.maximum(self.counts, 1), 0.0)
            within.setflags(write=False)
            self._cache["within"] = within
        return self._cache["within"]

    def _own_noise2(self, sigma2: float) -> np.ndarray:
        """:meth:`ordering_noise2`, kept until the next learn() (the fit, the posteriors and
        learn() read it at the fit's σ²); read-only."""
        cached = self._cache.get("own_noise2")
        if cached is None or cached[0] != sigma2:
            noise = self.ordering_noise2(sigma2)
            noise.setflags(write=False)
            cached = self._cache["own_noise2"] = (sigma2, noise)
        return cached[1]

    def _spread2_kept(self) -> float:
        """:meth:`_spread2`, kept until the next learn()."""
        if "spread2" not in self._cache:
            self._cache["spread2"] = self._spread2()
        return self._cache["spread2"]

    def ordering_noise2(self, sigma2: float) -> np.ndarray:
        """``σ_o²`` of every played ordering: its own within variance with :data:`OWN_NOISE_PSEUDO`
        pseudo-episodes at the pooled ``σ²`` (the noise differs between orderings: a slip-prone
        ordering's returns spread far more than a safe one's)."""
        if not HETEROSCEDASTIC:
            return np.full(self.counts.size, sigma2)
        return (self._within() + OWN_NOISE_PSEUDO * sigma2) / (self.counts - 1 + OWN_NOISE_PSEUDO)

    def _predictions(self, candidates: np.ndarray | None, tables: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(2, K) ZO and FO predictions of every candidate (all orderings when enumerated)."""
        probs = self.pattern_probs()
        if candidates is None:
            return np.stack([_PatternCells.score(self._cells.zo, tables[0], probs),
                             _PatternCells.score(self._cells.fo, tables[1], probs)])
        patterns = ((self.pattern_keys[:, None] >> np.arange(self.n_behaviors)) & 1).astype(bool)
        return np.stack([direct_scores(candidates, patterns, probs, tables[0], "zo_conditional"),
                         direct_scores(candidates, patterns, probs, tables[1], "fo_weighted")])

    def fit(self) -> tuple[np.ndarray, float, float]:
        """``(β (3,), τ², σ²)``: the affine fit of the played means on the two model predictions."""
        if "fit" in self._cache:
            return self._cache["fit"]
        sigma2 = self.noise2()
        spread2 = self._spread2_kept()
        beta = np.array([0.0, SLOPE_PRIOR_MEAN, SLOPE_PRIOR_MEAN])
        tau2_prior = (self.tau0 ** 2) * spread2
        tau2 = tau2_prior if self.tau2_last is None else self.tau2_last
        k = self.counts.size
        if k:
            if self.enumerated:
                x = self._full_means()[:, self._played_index()].T
            else:
                x = self._predictions(np.array(self.played_orderings, dtype=np.int64), self._mean_tables()).T
            y = self.sums / self.counts
            design = np.column_stack([np.ones(k), x])
            weights = 1.0 / (tau2 + self._own_noise2(sigma2) / self.counts)
            gram = design.T @ (weights[:, None] * design) + _PRIOR_PRECISION
            beta = np.linalg.solve(gram, design.T @ (weights * y) + _PRIOR_TERM)
        # empirical Bayes on the prequential errors: each episode's return against the prior mean
        # the fit gave its ordering before the episode (in-sample residuals would understate the
        # models' error: their tables are credited from exactly these episodes)
        count = self.errors.size
        noise = float(np.mean(self.error_noise)) if count else 0.0
        if count == 0:
            excess = 0.0
        elif TAU_READING == "median":
            excess = _median(self.errors ** 2) / 0.4549364231195724 - noise
        elif TAU_READING == "winsorised":
            robust = _median(self.errors ** 2) / 0.4549364231195724
            capped = np.minimum(self.errors ** 2, WINSOR ** 2 * robust)
            excess = float(np.mean(capped)) - noise
            if TAU_LCB > 0 and count > 1:  # only the model error the errors show beyond their own spread
                excess -= TAU_LCB * float(np.std(capped)) / math.sqrt(count)
        else:
            excess = float(np.mean(self.errors ** 2)) - noise
        tau2 = (max(excess, 0.0) * count + TAU_PSEUDO * tau2_prior) / (count + TAU_PSEUDO)
        tau2 = max(tau2, 1e-12 * spread2, 1e-300)
        self._cache["fit"] = (beta, tau2, sigma2)
        return self._cache["fit"]

    def _mean_tables(self) -> tuple[np.ndarray, np.ndarray]:
        return self.zo.shrunk_means(), self.fo.shrunk_means()

    def _full_means(self) -> np.ndarray:
        if "full" not in self._cache:
            self._cache["full"] = self._predictions(None, self._mean_tables())
        return self._cache["full"]

    def _played_index(self) -> np.ndarray:
        """The index of every played ordering among all (enumerated), in slot order: extended as
        orderings are first played, not re-encoded at every fit and proposal."""
        known = self._played_codes.size
        if known < len(self.played_orderings):
            new = [self._index_of(o) for o in self.played_orderings[known:]]
            self._played_codes = np.concatenate([self._played_codes, np.array(new, dtype=np.int64)])
        return self._played_codes

    def _index_of(self, ordering: tuple[int, ...]) -> int:
        """``encode(ordering)`` of a checked ordering (enumerated), by a table kept per ``(n, m)``."""
        return _ordering_index(self.n_behaviors, self.n_layers, self._cells.orderings)[ordering]

    def _prior_mean_of(self, ordering: tuple[int, ...], beta: np.ndarray) -> float:
        """``m(o)`` under the model means and the fit ``beta``."""
        if self.enumerated:
            return float(beta[0] + beta[1:] @ self._full_means()[:, self._index_of(ordering)])
        if self.pattern_keys.size == 0:
            return float(beta[0])
        x = self._predictions(np.array([ordering], dtype=np.int64), self._mean_tables())[:, 0]
        return float(beta[0] + beta[1:] @ x)

    def _oracle(self, kind: str, table: np.ndarray) -> tuple[int, ...]:
        """The best ordering under ``table`` by the semi-bandits' oracle (beyond enumeration)."""
        learner = self.zo if kind == "zo" else self.fo
        patterns = ((self.pattern_keys[:, None] >> np.arange(self.n_behaviors)) & 1).astype(bool)
        objective = make_objective(kind, "weighted" if kind == "fo" else "conditional", table, self.n_behaviors,
                                   self.n_layers, patterns=patterns, probs=self.pattern_probs())
        return select(objective, learner.search).ordering

    def _best(self, values: np.ndarray, candidates: np.ndarray | None) -> tuple[int, ...]:
        """The argmax of ``values``; ties within tolerance by the random priority (or index)."""
        tolerance = TIE_TOLERANCE * math.sqrt(self._spread2_kept())
        top = np.flatnonzero(values >= values.max() - tolerance)
        if candidates is None:
            pick = top[0] if self._priority is None else top[np.argmin(self._priority[top])]
            return tuple(int(x) for x in self._cells.orderings[pick])
        if top.size > 1 and self.ties == "random":
            keys = [hash((self.tie_seed, tuple(int(x) for x in candidates[i]))) for i in top]
            pick = top[int(np.argmin(keys))]
        else:
            pick = top[0]
        return tuple(int(x) for x in candidates[pick])

    def _classes(self, candidates: np.ndarray | None) -> np.ndarray:
        """The class of every ordering (``candidates`` None: all, enumerated) or candidate:
        orderings in one class hand control to the same behaviour in every activation pattern
        seen so far, so that (where the reward is a function of the controlling-behaviour
        sequence) any played episode is exactly what each of them would have earned on it."""
        if candidates is None:
            if self._classes_all is None or self._classes_all[0] != self.pattern_keys.size:
                top = self._cells.top
                self._classes_all = (self.pattern_keys.size, _row_classes(top))
            return self._classes_all[1]
        return _row_classes(_controllers(candidates, self.pattern_keys, self.n_behaviors)[2])

    def _pooled_evidence(self, slots: np.ndarray, classes: np.ndarray, sigma2: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(n, Σ y, σ²)`` behind every value: the episodes of every played ordering of its class
        (every played ordering has a slot among the values), and their noise as
        :meth:`ordering_noise2` reads one ordering's."""
        played = slots >= 0
        class_of_slot = np.empty(self.counts.size, dtype=np.int64)
        class_of_slot[slots[played]] = classes[played]
        size = int(classes.max()) + 1
        n = np.bincount(class_of_slot, weights=self.counts, minlength=size)
        sums = np.bincount(class_of_slot, weights=self.sums, minlength=size)
        squares = np.bincount(class_of_slot, weights=self.squares, minlength=size)
        if HETEROSCEDASTIC:
            within = np.maximum(squares - sums ** 2 / np.maximum(n, 1), 0.0)
            noise = (within + OWN_NOISE_PSEUDO * sigma2) / (n - 1 + OWN_NOISE_PSEUDO)
        else:
            noise = np.full(size, sigma2)
        return n[classes], sums[classes], noise[classes]

    def _posterior(self, prior_mean: np.ndarray, slots: np.ndarray, tau2: float, sigma2: float,
                   draws: np.ndarray | None, classes: np.ndarray | None = None,
                   evidence: tuple | None = None) -> np.ndarray:
        """Posterior means (``draws`` None) or draws of the values, given prior means; ``slots[i]``
        is the played slot of value ``i`` (-1: never played); ``classes`` (pooling) the class of
        each value, whose played episodes all count for it; ``evidence``: :meth:`_evidence` of
        these, when already computed."""
        mask, precision, term, root = self._evidence(slots, tau2, sigma2, classes) if evidence is None else evidence
        mean = prior_mean.copy()
        if mask is not None:
            mean[mask] = (prior_mean[mask] / tau2 + term) / precision[mask]
        return mean if draws is None else mean + draws / root

    def _evidence(self, slots: np.ndarray, tau2: float, sigma2: float, classes: np.ndarray | None) -> tuple:
        """What the returns give every value's posterior, whatever its prior mean: ``(mask,
        precision, term, sqrt(precision))``, the values with returns (None: none), every
        value's precision ``1/τ² + n/σ_o²`` and ``Σ y / σ_o²`` of those in ``mask``."""
        precision = np.full(slots.shape, 1.0 / tau2)
        mask = term = None
        if classes is not None and self.counts.size:
            n, sums, own = self._pooled_evidence(slots, classes, sigma2)
            mask = n > 0
            precision[mask] = 1.0 / tau2 + n[mask] / own[mask]
            term = sums[mask] / own[mask]
        else:
            played = slots >= 0
            if played.any():
                n = self.counts[slots[played]]
                own = self._own_noise2(sigma2)[slots[played]]
                precision[played] = 1.0 / tau2 + n / own
                mask, term = played, self.sums[slots[played]] / own
        return mask, precision, term, np.sqrt(precision)

    def _all_evidence(self, tau2: float, sigma2: float) -> tuple:
        """:meth:`_evidence` of every ordering (enumerated), kept until the next learn():
        greedy() and propose() read the same."""
        if "evidence" not in self._cache:
            self._cache["evidence"] = self._evidence(self._slots_all(), tau2, sigma2,
                                                     self._classes(None) if self.pooling else None)
        return self._cache["evidence"]

    def _slots_all(self) -> np.ndarray:
        """The played slot of every ordering (-1: never played), kept until the next learn()."""
        if "slots" not in self._cache:
            slots = np.full(self.n_orderings, -1, dtype=np.int64)
            if self.counts.size:
                slots[self._played_index()] = np.arange(self.counts.size)
            slots.setflags(write=False)
            self._cache["slots"] = slots
        return self._cache["slots"]

    # ------------------------------------------------------------------ Learner
    def greedy(self) -> tuple[int, ...]:
        if "greedy" in self._cache:
            return self._cache["greedy"]
        beta, tau2, sigma2 = self.fit()
        if self.enumerated:
            prior = beta[0] + beta[1:] @ self._full_means()
            choice = self._best(self._posterior(prior, self._slots_all(), tau2, sigma2, None,
                                                evidence=self._all_evidence(tau2, sigma2)), None)
        else:
            tables = self._mean_tables()
            candidates = self._candidates([self._oracle("zo", tables[0]), self._oracle("fo", tables[1])])
            prior = beta[0] + beta[1:] @ self._predictions(candidates, tables)
            choice = self._best(self._posterior(prior, self._slots_of(candidates), tau2, sigma2, None,
                                                self._classes(candidates) if self.pooling else None), candidates)
        self._cache["greedy"] = choice
        return choice

    def _candidates(self, extra: list[tuple[int, ...]]) -> np.ndarray:
        chosen = list(dict.fromkeys(self.played_orderings + extra))
        return np.array(chosen, dtype=np.int64).reshape(-1, self.n_layers)

    def _slots_of(self, candidates: np.ndarray) -> np.ndarray:
        return np.array([self.played.get(tuple(int(x) for x in c), -1) for c in candidates], dtype=np.int64)

    def propose(self) -> tuple[int, ...]:
        beta, tau2, sigma2 = self.fit()
        drawn = (self.zo.proposal_values(), self.fo.proposal_values())  # CTS draws of both tables
        if self.enumerated:
            prior = beta[0] + beta[1:] @ self._predictions(None, drawn)
            draws = self.rng.standard_normal(self.n_orderings)
            return self._best(self._posterior(prior, self._slots_all(), tau2, sigma2, draws,
                                              evidence=self._all_evidence(tau2, sigma2)), None)
        candidates = self._candidates([self._oracle("zo", drawn[0]), self._oracle("fo", drawn[1])])
        prior = beta[0] + beta[1:] @ self._predictions(candidates, drawn)
        draws = self.rng.standard_normal(candidates.shape[0])
        return self._best(self._posterior(prior, self._slots_of(candidates), tau2, sigma2, draws,
                                          self._classes(candidates) if self.pooling else None), candidates)

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        trace = self.episode_trace(ordering, info)
        if self.pool is None:
            declared = info.get("controlling_sequence_reward", False)
            if not isinstance(declared, (bool, np.bool_)):
                raise ValueError("info['controlling_sequence_reward'] must be a bool (the task's declaration), "
                                 f"got {declared!r}")
            self.pooling = bool(declared)
        beta, tau2, _ = self.fit()
        self.tau2_last = float(tau2)  # the next fit's starting weights
        if self.counts.size:  # before any return the fit has no intercept: no prediction to score
            error = float(reward) - self._prior_mean_of(ordering, beta)
            slot = self.played.get(ordering)
            noise = self.fit()[2] if slot is None else float(self._own_noise2(self.fit()[2])[slot])
            self.errors = np.append(self.errors, error)[-ERROR_WINDOW:]
            self.error_noise = np.append(self.error_noise, noise)[-ERROR_WINDOW:]
        # lost steps are records of the slip step, as the tables ("per_step") credit them; the two
        # tables' statistics are these counts
        counted = episode_counts(trace, self.n_layers)
        _, keys, counts = counted
        self.zo.learn_trace(ordering, trace, counted)
        self.fo.learn_trace(ordering, trace, counted)
        if self._pattern_index is None or self._pattern_index[0] is not self.pattern_keys:
            self._pattern_index = (self.pattern_keys, {k: i for i, k in enumerate(self.pattern_keys.tolist())})
        index = self._pattern_index[1]
        keys_list = keys.tolist()
        new = np.array([k for k in keys_list if k not in index], dtype=np.int64)
        if new.size:
            index.update((k, self.pattern_keys.size + i) for i, k in enumerate(new.tolist()))
            self.pattern_keys = np.concatenate([self.pattern_keys, new])
            self.pattern_counts = np.concatenate([self.pattern_counts, np.zeros(new.size, dtype=np.int64)])
            self._pattern_index = (self.pattern_keys, index)
            if self._cells is not None:
                self._cells.add(new)
        self.pattern_counts[[index[k] for k in keys_list]] += counts
        slot = self.played.get(ordering)
        if slot is None:
            slot = self.played[ordering] = len(self.played_orderings)
            self.played_orderings.append(ordering)
            self.counts = np.append(self.counts, 0)
            self.sums, self.squares = np.append(self.sums, 0.0), np.append(self.squares, 0.0)
        self.counts[slot] += 1
        self.sums[slot] += float(reward)
        self.squares[slot] += float(reward) ** 2
        self.episodes += 1
        self._cache = {}

    # ------------------------------------------------------------------ state
    def options(self) -> dict[str, Any]:
        return {"tau0": self.tau0, "ties": self.ties, "pool": self.pool}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state.update({"options": self.options(), "zo": self.zo.state_dict(), "fo": self.fo.state_dict(),
                      "tie_seed": self.tie_seed, "played_orderings": [list(o) for o in self.played_orderings],
                      "counts": self.counts.copy(), "sums": self.sums.copy(), "squares": self.squares.copy(),
                      "pattern_keys": self.pattern_keys.copy(), "pattern_counts": self.pattern_counts.copy(),
                      "tau2_last": self.tau2_last, "errors": self.errors.copy(),
                      "error_noise": self.error_noise.copy(), "pooling": self.pooling})
        return state

    def _load(self, state) -> None:
        options = self._checked_options(state, ("zo", "fo", "tie_seed", "played_orderings", "counts", "sums",
                                                "squares", "pattern_keys", "pattern_counts", "tau2_last",
                                                "errors", "error_noise", "pooling"))
        super()._load(state)
        self.tau0, self.ties, self.pool = options["tau0"], options["ties"], options["pool"]
        pooling = state["pooling"]
        if not isinstance(pooling, (bool, np.bool_)) or (self.pool is not None and bool(pooling) != self.pool):
            raise ValueError(f"state['pooling'] must be a bool{'' if self.pool is None else f' equal to pool={self.pool}'}, "
                             f"got {pooling!r}")
        self.pooling = bool(pooling)
        for key in ("zo", "fo"):
            inner = state[key]
            if not isinstance(inner, dict):
                raise ValueError(f"state[{key!r}] must be the state of the {key.upper()} table's learner")
            # the tables' learners are made with fixed options, and their generators (the CTS draws)
            # are checked here: numpy takes a bool or a float in a generator state without a word
            if inner.get("options") != getattr(self, key).options():
                raise ValueError(f"state[{key!r}]['options'] must be {getattr(self, key).options()}, "
                                 f"got {inner.get('options')!r}")
            _check_generator_state(f"state[{key!r}]['rng']", inner.get("rng"))
            getattr(self, key).load_state_dict(inner)
            if getattr(self, key).episodes != self.episodes:
                raise ValueError(f"state[{key!r}] has {getattr(self, key).episodes} episodes, the learner {self.episodes}")
        self.tie_seed = check_int("state['tie_seed']", state["tie_seed"], 0)
        played = state["played_orderings"]
        if not isinstance(played, (list, tuple)):
            raise ValueError(f"state['played_orderings'] must be a list of orderings, got {played!r}")
        try:
            orderings = [self.check_ordering(o) for o in played]
        except (TypeError, ValueError) as error:
            raise ValueError(f"state['played_orderings']: {error}") from None
        if len(set(orderings)) != len(orderings):
            raise ValueError("state['played_orderings'] repeats an ordering")
        k = len(orderings)
        counts = check_array("state['counts']", state["counts"], np.int64, (k,), minimum=1)
        sums = check_array("state['sums']", state["sums"], np.float64, (k,))
        squares = check_array("state['squares']", state["squares"], np.float64, (k,), minimum=0)
        if int(counts.sum()) != self.episodes:
            raise ValueError(f"state['counts'] sum to {int(counts.sum())} episodes, the learner has {self.episodes}")
        if (squares * counts < sums ** 2 * (1 - 1e-9) - 1e-300).any():
            raise ValueError("state['squares'] is below what state['sums'] allows (Σ y² >= (Σ y)² / n)")
        keys = check_array("state['pattern_keys']", state["pattern_keys"], np.int64, (None,), minimum=0,
                           maximum=2 ** self.n_behaviors - 1)
        pattern_counts = check_array("state['pattern_counts']", state["pattern_counts"], np.int64, keys.shape, minimum=1)
        if np.unique(keys).size != keys.size:
            raise ValueError("state['pattern_keys'] repeats a pattern")
        tau2 = state["tau2_last"]
        if (tau2 is None) != (self.episodes == 0):
            raise ValueError(f"state['tau2_last'] must be None before the first episode and a variance after, got {tau2!r}")
        self.tau2_last = None if tau2 is None else check_number("state['tau2_last']", tau2, 0.0)
        errors = check_array("state['errors']", state["errors"], np.float64, (None,))
        if errors.size > min(ERROR_WINDOW, max(self.episodes - 1, 0)):
            raise ValueError(f"state['errors'] holds {errors.size} prequential errors; at most "
                             f"{min(ERROR_WINDOW, max(self.episodes - 1, 0))} after {self.episodes} episodes")
        error_noise = check_array("state['error_noise']", state["error_noise"], np.float64, errors.shape, minimum=0)
        self.played_orderings, self.played = orderings, {o: i for i, o in enumerate(orderings)}
        self.counts, self.sums, self.squares = counts, sums, squares
        self.pattern_keys, self.pattern_counts = keys, pattern_counts
        self.errors, self.error_noise = errors, error_noise
        self._setup_candidates()


def _median(values: np.ndarray) -> float:
    """``np.median`` of finite values, without its generic machinery: the middle order statistic,
    or the mean of the two middle ones (``(a + b) / 2``, what ``np.mean`` of two gives)."""
    half = values.size // 2
    if values.size % 2:
        return float(np.partition(values, half)[half])
    low, high = np.partition(values, (half - 1, half))[half - 1:half + 1]
    return float((low + high) / 2.0)


_ORDERING_INDEX: dict[tuple[int, int], dict[tuple[int, ...], int]] = {}


def _ordering_index(n: int, m: int, orderings: np.ndarray) -> dict[tuple[int, ...], int]:
    """ordering -> its index among ``orderings`` = ``all_orderings(n, m)`` (what ``encode`` gives),
    built once per ``(n, m)``."""
    if (n, m) not in _ORDERING_INDEX:
        _ORDERING_INDEX[(n, m)] = {tuple(o): i for i, o in enumerate(orderings.tolist())}
    return _ORDERING_INDEX[(n, m)]


def _check_generator_state(name: str, state: Any) -> None:
    """A PCG64 generator state (``bit_generator.state``) with integers where integers belong."""
    def integer(value: Any, low: int, high: int) -> bool:
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and low <= value < high

    inner = state.get("state") if isinstance(state, dict) else None
    if not (isinstance(state, dict) and state.get("bit_generator") == "PCG64" and isinstance(inner, dict)
            and set(inner) == {"state", "inc"} and integer(inner["state"], 0, 2 ** 128)
            and integer(inner["inc"], 0, 2 ** 128) and integer(state.get("has_uint32"), 0, 2)
            and integer(state.get("uinteger"), 0, 2 ** 32)):
        raise ValueError(f"{name} is not a PCG64 generator state, got {state!r}")

"""A trace learner of our own: exact counterfactual returns guard a Thompson-sampled decomposition.

``ppssa_learners.make("trace", n_behaviors=5, seed=0)``. It sees what every trace learner sees
(the meta-environment's episode reward and ``info["trace"]`` for the orderings it chose) and
nothing else: never the simulator, an oracle or the episode seeds. Three parts, each answering
one weakness of the paper's learners.

**1. Decomposed values (what to believe).** The first-order table of the paper, ``V_{i0}`` (19)
and ``V_{i>j}`` (16), kept as *sample means* of the records credited to each entry by (23)/(24)
(a record is one robot at one step; each step lost after a slip is one more record of the slip
step's entries, as in the paper's learners). Sample means satisfy (14); (36)'s
``α = 0.1·0.99^e`` does not (``Σ α`` is finite), which freezes the paper's tables after a few
hundred episodes. The score of a candidate ``T``: the selection rules' one vocabulary
(:mod:`ppssa_learners.common.scores`), ``selection=`` and ``table=``:

* ``selection="conditional"`` (default): (22) as printed — the unweighted sum ``V_{T(i)0} +
  Σ_{q>i} V_{T(i)>T(q)}`` — times ``P(L_i controls | T)``, estimated *for each candidate* from the
  activation patterns seen so far, arbitrated under ``T``;
* ``selection="weighted"``: ``Σ_s p(s) V[T(c_s), T(q_s)]`` over the patterns ``s`` seen (``c_s``,
  ``q_s`` the controlling and next active layers of ``T`` in ``s``);
* ``table="zo"``: (11) with ``P(L_i controls | T)``, on a ZO table ``V[layer, behaviour]``
  credited by (13) (then the table is ``(m, n)``; ZO has no inner sum, so both readings are one).

``selection="pooled"`` (the ZO/FO learners' ``P(L_i)``) is refused: the returns of part 3 and the
Thompson draws score candidates under ``P(L_i controls | T)``. The former ``form=`` option
(``"conditional"``, ``"weighted"``, ``"zo"``) still works, with a ``DeprecationWarning``.

For fixed pattern statistics every rule is linear in the table, ``score(T) = W(T) · V``
(:func:`~ppssa_learners.common.scores.score_weights`), so scoring all candidates under a drawn
table is one product.

**2. Combinatorial Thompson sampling (what to try).** ``propose()`` draws every table entry from
a Normal posterior ``N(mean_e, (c·s_e)² / k_e)`` (``c = thompson_scale``, ``k_e`` the number of
episodes that credited ``e``, ``s_e`` the spread of ``e``'s per-episode means once ``k_e >= 3``
and the spread of all credited records before; an entry never credited is drawn from
``N(0, (c·s)²)``), scores every candidate under the drawn table and plays the argmax among the
orderings not ruled out (part 3): enumeration up to
:data:`~ppssa_learners.common.search.TRACE_ENUMERATION_LIMIT` orderings, local search beyond. Records of one episode are strongly correlated, so the posterior counts episodes,
not records. This replaces the paper's random swap: an ordering is tried about as often as it
could be the best under the current uncertainty, so the entries that decide the argmax are the
ones that get sampled. With probability ``uniform0 / sqrt(1 + t/100)`` (``t`` episodes so far)
the proposal is instead a uniformly random ordering not ruled out: every ordering keeps being
tried (the rate sums to infinity), which part 3 needs.

**3. Exact counterfactual returns (what to trust).** The dynamics are deterministic given the
episode and the sequence of controlling behaviours, and an ordering is a function from
activation patterns to the behaviour that controls. So an ordering ``T'`` that picks the same
behaviour as the played ``T`` in every activation pattern of the episode's trace (every robot,
every step) would have produced exactly the same episode and the same reward: an exact, free
sample of ``T'``. Which ``T'`` agree depends on the episode, so pooling such samples naively is
biased (an ordering that differs from ``T`` only in a rare situation would inherit exactly the
episodes in which that situation did not arise). The learner pools them without that bias: the
episodes are grouped by the ordering played, and ``T'`` inherits a group's rewards only when it
agreed with *every* episode of the group, so the group is an unbiased sample of ``T'`` as well
(which episodes it holds did not depend on them). Agreement is tested on behaviours, not
commands (the trace has no commands), so it is conservative: two orderings whose different
behaviours happen to command the same velocity do not pool. An ordering is **ruled out** when
the upper bound of its pooled returns lies below the best lower bound of any ordering, bounds
``mean ± beta(t)·sd/sqrt(count)`` with ``beta(t) = confidence · sqrt(2 ln(1 + t))`` (``sd`` the
pooled spread, at least ``sd_floor`` times the spread of all episode rewards; an ordering with
fewer than 2 pooled rewards is never ruled out and never rules out). ``greedy()`` is the best
*decomposed* score among the orderings not ruled out. A bias of the decomposition (state
confounded with action, a misspecified form) can reorder good orderings, but it cannot hold the
learner for ever on an ordering whose own returns are worse: the bounds are recomputed every
episode, every ordering keeps being sampled, and the width grows only like ``sqrt(ln t)``, so a
worse greedy ordering is ruled out once its returns and a better ordering's are known well
enough — consistency, at the speed of the returns (measured in ``docs/trace_learner.md``: slow
for the lifting task's misspecified ``selection="weighted"``).

Measured results (top-class shares, regret, episodes to 95%, the ablations) are in
``docs/trace_learner.md``, with the command that measured them.

**Ties**: scores within 1e-12 of the best (relative) tie; the previous greedy ordering stays when
it is among them, otherwise one is drawn uniformly by the learner's generator — never by index,
so results are invariant, in distribution, to a relabelling of the behaviours. Seeded runs are
reproducible bit for bit; ``state_dict`` holds the generator and every table.

Options (defaults): ``selection`` (``"conditional"``), ``table`` (``"fo"``), ``thompson_scale``
(1), ``uniform0`` (0.1), ``confidence`` (1), ``sd_floor`` (0.25), ``search`` (``"auto"``:
enumerate up to :data:`~ppssa_learners.common.search.TRACE_ENUMERATION_LIMIT` orderings, local
search beyond; or ``"enumerate"`` / ``"local"``),
``guard`` (True; False drops the returns, for ablations). Beyond enumeration the returns are
kept per stored episode and tested on demand for the local search's choice against the played
orderings (the played ordering with the best lower bound replaces a choice that is ruled out).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings, encode
from ppssa_envs.core.ppssa import arbitrate_patterns
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import check_array, check_bool, check_number, is_integer
from ppssa_learners.common.activation_stats import ActivationStats, episode_counts
from ppssa_learners.common.base import Learner, _checked_array
from ppssa_learners.common.registry import register
from ppssa_learners.common.scores import TABLES, check_selection, direct_scores, linear_rule
from ppssa_learners.common.search import TRACE_ENUMERATION_LIMIT, neighbours
from ppssa_learners.decomposition.updates import ordering_cells
from ppssa_learners.trace.pattern_layers import PatternLayers

__all__ = ["TraceLearner", "SUPPORTED_SELECTIONS", "SEARCHES"]

#: the readings of :data:`~ppssa_learners.common.scores.SELECTIONS` this learner scores with
#: (``"pooled"`` is not one: its candidates are always scored under ``P(L_i controls | T)``)
SUPPORTED_SELECTIONS = ("conditional", "weighted")
SEARCHES = ("auto", "enumerate", "local")
#: the deprecated ``form=`` -> (``table``, ``selection``)
_FORMS = {"conditional": ("fo", "conditional"), "weighted": ("fo", "weighted"), "zo": ("zo", "conditional")}
#: relative tolerance under which two scores are an exact tie
TIE_TOLERANCE = 1e-12
#: episodes over which the uniform share decays by 1/sqrt(2)
UNIFORM_HALF_LIFE = 100.0
#: local search (large n) restarts from a random ordering every this many episodes
RESTART_EVERY = 10


@register("trace", group="trace",
          description="this project's trace learner: Thompson sampling over the FO table, guarded by exact counterfactual returns")
class TraceLearner(Learner):
    """Thompson sampling over the decomposed (FO) values, guarded by exact counterfactual
    returns. The algorithm, its options and its rules: the module docstring."""

    name = "trace"
    uses_trace = True

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 selection: str = "conditional", table: str = "fo", thompson_scale: float = 1.0,
                 uniform0: float = 0.1, confidence: float = 1.0, sd_floor: float = 0.25, search: str = "auto",
                 guard: bool = True, form: str | None = None) -> None:
        super().__init__(n_behaviors, n_layers, seed)
        if form is not None:  # the former option: form="conditional" | "weighted" | "zo"
            if form not in _FORMS:
                raise ValueError(f"form (deprecated: use selection= and table=) must be one of {tuple(_FORMS)}, "
                                 f"got {form!r}")
            warnings.warn(f"TraceLearner(form={form!r}) is deprecated: use table={_FORMS[form][0]!r}, "
                          f"selection={_FORMS[form][1]!r}", DeprecationWarning, stacklevel=2)
            table, selection = _FORMS[form]
        if table not in TABLES:
            raise ValueError(f"table must be one of {TABLES}, got {table!r}")
        self.selection = check_selection(selection, SUPPORTED_SELECTIONS, "the trace learner")
        self.table = table
        self.rule = linear_rule(table, selection)  # ZO has no inner sum: weighted = conditional
        if search not in SEARCHES:
            raise ValueError(f"search must be one of {SEARCHES}, got {search!r}")
        if not isinstance(guard, (bool, np.bool_)):
            raise TypeError(f"guard must be a bool, got {guard!r}")
        self.search, self.guard = search, bool(guard)
        self.thompson_scale = check_number("thompson_scale", thompson_scale, 0)
        self.uniform0 = check_number("uniform0", uniform0, 0, 1)
        self.confidence = check_number("confidence", confidence, 0, low_open=True)
        self.sd_floor = check_number("sd_floor", sd_floor, 0, 1)
        n = self.n_behaviors
        self.enumerate = search == "enumerate" or (search == "auto" and self.n_orderings <= TRACE_ENUMERATION_LIMIT)
        # decomposed values: per entry, records' sum / count and per-episode means' sum / sum of squares / count
        shape = (self.n_layers, n) if table == "zo" else (n, n + 1)
        self.record_sum, self.record_count = np.zeros(shape), np.zeros(shape, dtype=np.int64)
        self.episode_mean_sum, self.episode_mean_sq = np.zeros(shape), np.zeros(shape)
        self.episode_count = np.zeros(shape, dtype=np.int64)
        self.reward_moments = np.zeros(3)  # count, sum, sum of squares of every credited record
        self.stats = ActivationStats(n, self.n_layers)
        # returns: one group per played ordering
        self.group_keys: list[tuple[int, ...]] = []
        self._group_index: dict[tuple[int, ...], int] = {}  # ordering -> its group (row)
        self.group_moments = np.zeros((0, 3))  # count, sum, sum of squares of the group's rewards
        self.episode_moments = np.zeros(3)  # of every episode reward
        if self.enumerate:
            self.candidates = all_orderings(n, self.n_layers)
            self.group_agrees = np.zeros((0, self.candidates.shape[0]), dtype=bool)  # agreed with every episode
        else:
            self.candidates = None
            # every stored episode's distinct patterns, the behaviour that controlled in each, its group
            self.seen_patterns = np.zeros((0, n), dtype=bool)
            self.seen_behaviours = np.zeros(0, dtype=np.int64)
            self.seen_groups = np.zeros(0, dtype=np.int64)
        self._greedy: tuple[int, ...] | None = None
        self._greedy_valid = False
        # what only learn() changes, computed once per episode instead of at each greedy() / propose()
        self._weights: np.ndarray | None = None
        self._allowed_cache: np.ndarray | None = None
        self._draw: tuple[np.ndarray, np.ndarray] | None = None  # (means, scale) of the Thompson draws
        self._greedy_index: int | None = None  # of the greedy ordering among the candidates, once known
        self._buffers: dict[str, np.ndarray] = {}  # spare rows of the group arrays (_append_row)
        # (the pattern keys, whether layer i controls each candidate in each of them), while no
        # new pattern is seen: the stats keep their keys array then
        self._controls: tuple[np.ndarray, list[np.ndarray]] | None = None
        self._layers = None if self.candidates is None else PatternLayers.of(n, self.n_layers)
        self._scatter: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ values
    def values(self) -> np.ndarray:
        """The decomposed table: sample means, 0 where nothing was credited yet."""
        return np.divide(self.record_sum, self.record_count, out=np.zeros_like(self.record_sum),
                         where=self.record_count > 0)

    def _pooled_sd(self) -> float:
        count, total, squares = self.reward_moments
        if count < 2:
            return 1.0
        return float(math.sqrt(max(squares / count - (total / count) ** 2, 0.0)) or 1.0)

    def _posterior_sample(self) -> np.ndarray:
        """One draw of the whole table from its per-entry Normal posterior (part 2)."""
        if self._draw is None:  # the means and scales change only in learn()
            pooled = self._pooled_sd()
            k = self.episode_count
            safe = np.maximum(k, 1)
            mean_of_means = self.episode_mean_sum / safe
            var = np.maximum(self.episode_mean_sq / safe - mean_of_means**2, 0.0) * k / np.maximum(k - 1, 1)
            spread = np.where(k >= 3, np.sqrt(var), pooled)
            scale = self.thompson_scale * np.where(k > 0, spread / np.sqrt(safe), pooled)
            self._draw = (self.values(), scale)
        means, scale = self._draw
        return means + scale * self.rng.standard_normal(scale.shape)

    def _weights_all(self) -> np.ndarray:
        if self._weights is None:
            self._weights = self._score_weights()
        return self._weights

    def _score_weights(self) -> np.ndarray:
        """:func:`~ppssa_learners.common.scores.score_weights` of the candidates, bit for bit (the
        same float operations in the same order; ``tests/test_trace_learner.py`` compares them),
        from the candidates' layers kept per pattern key (each pattern arbitrated once, when first
        seen) and, for the conditional rules, one scatter instead of a loop over layer pairs."""
        counts = self.stats.pattern_counts
        total = counts.sum()
        probs = counts / total if total else counts.astype(float)  # as ActivationStats.patterns()
        k, m = self.candidates.shape
        n = self.n_behaviors
        form = "zo" if self.rule == "zo_conditional" else self.rule[3:]
        w = np.zeros((k, m * n if form == "zo" else n * (n + 1)))
        if probs.size == 0:
            return w
        columns = self._layers.at(self.stats.pattern_keys)
        if form in ("conditional", "zo"):
            if self._controls is None or self._controls[0] is not self.stats.pattern_keys:
                # C order, as arbitrate_patterns gives it: the product's summation order depends on
                # the layout; kept while no new pattern is seen
                ctrl = np.ascontiguousarray(self._layers.ctrl[:, columns])
                self._controls = (self.stats.pattern_keys, [(ctrl == i).astype(float) for i in range(m)])
            # P(L_i controls | T), (m, K) laid end to end: one product per layer, as score_weights
            layer_p = np.concatenate([controls @ probs for controls in self._controls[1]])
            # every cell of a row gets one layer's P(L_i controls | T), added to 0: a copy
            destination, source = self._scatter_indices(form)
            w.reshape(-1)[destination] = layer_p[source]
            return w
        entry = self._layers.entry[:, columns]  # (K, U) the FO cell credited, -1 none
        ok = entry.T >= 0  # pattern-major, so that each cell adds its patterns' p(s) in pattern order
        rows = np.broadcast_to(np.arange(k), (columns.size, k))[ok]
        np.add.at(w, (rows, entry.T[ok]), np.broadcast_to(probs[:, None], ok.shape)[ok])
        return w

    def _scatter_indices(self, form: str) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices (into ``W``, into ``layer_p`` (m, K)) of the cells each layer's
        ``P(L_i controls | T)`` weighs: ZO ``(i, T(i))`` (11); FO ``(T(i), 0)`` and ``(T(i), T(q))``
        for ``q > i`` (22)."""
        if self._scatter is None:
            k, m = self.candidates.shape
            n = self.n_behaviors
            rows = np.arange(k)[:, None]
            if form == "zo":
                destination = rows * (m * n) + np.arange(m) * n + self.candidates
                source = np.arange(m) * k + rows
            else:
                width = n + 1
                destination, source = [], []
                for i in range(m):
                    upper = rows[:, 0] * (n * width) + self.candidates[:, i] * width
                    destination.append(upper)
                    source.append(i * k + rows[:, 0])
                    for q in range(i + 1, m):
                        destination.append(upper + self.candidates[:, q] + 1)
                        source.append(i * k + rows[:, 0])
                destination, source = np.stack(destination, axis=1), np.stack(source, axis=1)
            self._scatter = (destination.reshape(-1), source.reshape(-1))
        return self._scatter

    def scores(self, orderings: np.ndarray | None = None, table: np.ndarray | None = None) -> np.ndarray:
        """Decomposed score of each ordering (all of them by default) under ``table``
        (default: the sample means)."""
        if table is None:
            table = self.values() if self._draw is None else self._draw[0]  # the same sample means
        if orderings is None:
            if self.candidates is None:
                raise ValueError(f"n={self.n_behaviors}, m={self.n_layers} has {self.n_orderings} orderings: "
                                 "pass the orderings to score")
            return self._weights_all() @ table.ravel()
        orderings = np.atleast_2d(np.asarray(orderings, dtype=np.int64))
        patterns, probs = self.stats.patterns()
        return direct_scores(orderings, patterns, probs, table, self.rule)

    # ------------------------------------------------------------------ returns (part 3)
    def _beta(self) -> float:
        """Width of the return bounds in standard errors: ``confidence · sqrt(2 ln(1 + t))``."""
        return self.confidence * math.sqrt(2.0 * math.log(1.0 + self.episodes))

    def _bounds(self, moments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean, lower, upper) of pooled returns; rows with fewer than 2 rewards: (-inf, +inf)."""
        count, total, squares = moments[..., 0], moments[..., 1], moments[..., 2]
        safe = np.maximum(count, 1)
        mean = total / safe
        var = np.maximum(squares / safe - mean**2, 0.0) * count / np.maximum(count - 1, 1)
        overall = self.episode_moments
        base = math.sqrt(max(overall[2] / max(overall[0], 1) - (overall[1] / max(overall[0], 1)) ** 2, 0.0))
        sd = np.maximum(np.sqrt(var), self.sd_floor * base)
        half = self._beta() * sd / np.sqrt(safe)
        known = count >= 2
        return mean, np.where(known, mean - half, -np.inf), np.where(known, mean + half, np.inf)

    def pooled_returns(self, orderings: np.ndarray | None = None) -> np.ndarray:
        """(K, 3) count, sum and sum of squares of the exact returns each ordering inherits."""
        if orderings is None:
            return self.group_agrees.T.astype(float) @ self.group_moments
        orderings = np.atleast_2d(np.asarray(orderings, dtype=np.int64))
        groups = len(self.group_keys)
        ctrl, _ = arbitrate_patterns(orderings, self.seen_patterns)  # one product over every stored pattern
        chosen = np.where(ctrl >= 0, np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1), -1)
        mismatch = chosen != self.seen_behaviours  # (K, P)
        cell = np.arange(orderings.shape[0])[:, None] * groups + self.seen_groups
        disagreements = np.bincount(cell[mismatch], minlength=orderings.shape[0] * groups)
        agree = disagreements.reshape(orderings.shape[0], groups) == 0  # (K, G)
        return agree.astype(float) @ self.group_moments

    def ruled_out(self) -> np.ndarray:
        """Which candidate orderings the returns rule out (enumerated candidates only)."""
        return ~self._allowed()

    def _allowed(self) -> np.ndarray:
        """The candidates not ruled out, kept until the next learn() (greedy() and propose() both
        ask); read-only."""
        if self._allowed_cache is None:
            if not self.guard or not self.group_keys:
                allowed = np.ones(self.candidates.shape[0], dtype=bool)
            else:
                _, low, high = self._bounds(self.pooled_returns())
                allowed = ~(high < low.max())
            allowed.setflags(write=False)
            self._allowed_cache = allowed
        return self._allowed_cache

    # ------------------------------------------------------------------ selection
    def _pick(self, scores: np.ndarray, allowed: np.ndarray, keep: int | None) -> int:
        """Index of the best allowed score; exact ties: ``keep`` if tied, else uniform."""
        masked = np.where(allowed, scores, -np.inf)
        top = masked.max()
        if np.isfinite(top):
            tied = np.flatnonzero(masked >= top - TIE_TOLERANCE * max(1.0, abs(top)))
        else:  # +inf (bounds of orderings without returns): those tie
            tied = np.flatnonzero(masked == top)
        if keep is not None and keep in tied:
            return int(keep)
        return int(tied[self.rng.integers(tied.size)]) if tied.size > 1 else int(tied[0])

    def _local_search(self, table: np.ndarray, start: tuple[int, ...] | None) -> tuple[int, ...]:
        """Best-improvement local search (swaps, moves, replacements) from ``start``; also from a
        random ordering without a start and every :data:`RESTART_EVERY`-th episode; ties between
        neighbours broken uniformly."""
        starts = [] if start is None else [np.asarray(start)]
        if start is None or self.episodes % RESTART_EVERY == 0:
            starts.append(self.rng.permutation(self.n_behaviors)[: self.n_layers])
        best, best_value = None, -np.inf
        for current in starts:
            value = float(self.scores(current[None], table)[0])
            while True:
                moved, _, _ = neighbours(current, self.n_behaviors)
                values = self.scores(moved, table)
                if values.max() <= value + TIE_TOLERANCE * max(1.0, abs(value)):
                    break
                current = moved[self._pick(values, np.ones(values.size, dtype=bool), None)]
                value = float(values.max())
            if value > best_value:
                best, best_value = current, value
        return tuple(int(b) for b in best)

    def greedy(self) -> tuple[int, ...]:
        if self._greedy_valid:
            return self._greedy
        if self.candidates is not None:
            keep = self._greedy_index
            if keep is None and self._greedy is not None:  # a loaded state's
                keep = encode(self._greedy, self.n_behaviors)
            index = self._pick(self.scores(), self._allowed(), keep)
            self._greedy = tuple(self.candidates[index].tolist())
            self._greedy_index = index
        else:
            candidate = self._local_search(self.values(), self._greedy)
            self._greedy = self._confirm(candidate)
        self._greedy_valid = True
        return self._greedy

    def _confirm(self, candidate: tuple[int, ...]) -> tuple[int, ...]:
        """Large n: keep the decomposition's choice unless its returns are ruled out against the
        played orderings; then the played ordering with the best lower bound."""
        if not self.guard or not self.group_keys:
            return candidate
        played = np.array(self.group_keys)
        _, low, _ = self._bounds(self.pooled_returns(played))
        _, _, high = self._bounds(self.pooled_returns(np.array([candidate])))
        if high[0] >= low.max():
            return candidate
        return tuple(int(b) for b in played[self._pick(low, np.ones(low.size, dtype=bool), None)])

    def uniform_rate(self) -> float:
        return self.uniform0 / math.sqrt(1.0 + self.episodes / UNIFORM_HALF_LIFE)

    def propose(self) -> tuple[int, ...]:
        greedy = self.greedy()
        uniform = self.rng.random() < self.uniform_rate()
        if self.candidates is not None:
            allowed = self._allowed()
            if uniform:
                choices = np.flatnonzero(allowed)
                return tuple(int(b) for b in self.candidates[choices[self.rng.integers(choices.size)]])
            if self.thompson_scale == 0:
                return greedy
            index = self._pick(self._weights_all() @ self._posterior_sample().ravel(), allowed, None)
            return tuple(int(b) for b in self.candidates[index])
        if uniform:
            return tuple(int(b) for b in self.rng.permutation(self.n_behaviors)[: self.n_layers])
        if self.thompson_scale == 0:
            return greedy
        return self._local_search(self._posterior_sample(), greedy)

    # ------------------------------------------------------------------ learning
    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        ordering = self.check_episode(ordering, reward, info)
        if info is None or "trace" not in info:
            raise ValueError("the trace learner needs info['trace'] (run the meta-env with the trace recorded)")
        trace = Trace.from_mapping(ordering, info["trace"])
        if trace.n_behaviors != self.n_behaviors:
            raise ValueError(f"the trace has {trace.n_behaviors} behaviours, this learner {self.n_behaviors}")
        cell = ordering_cells(ordering, self.n_behaviors, self.table)
        if self.table == "zo":
            step_entries = cell[trace.controlling + 1]
        else:
            step_entries = cell[trace.controlling + 1, trace.next_active + 1]  # (steps, robots)
        entries, rewards = step_entries.ravel(), trace.reward.ravel()
        lost = trace.lost_reward
        if lost.size:  # each lost step: one record per robot of the slip step's entries
            entries = np.concatenate([entries, np.tile(step_entries[-1], lost.size)])
            rewards = np.concatenate([rewards, np.repeat(lost, step_entries.shape[1])])
        ok = entries >= 0
        entries, rewards = entries[ok], rewards[ok]
        shape = self.record_sum.shape
        cells = self.record_sum.size
        sums = np.bincount(entries, weights=rewards, minlength=cells)
        counts = np.bincount(entries, minlength=cells)
        self.record_sum += sums.reshape(shape)
        self.record_count += counts.reshape(shape)
        seen = counts > 0
        means = np.divide(sums, counts, out=np.zeros(cells), where=seen)
        self.episode_mean_sum += means.reshape(shape)
        self.episode_mean_sq += (means**2).reshape(shape)
        self.episode_count += seen.reshape(shape)
        self.reward_moments += [rewards.size, rewards.sum(), (rewards**2).sum()]
        keys, first = self._count_patterns(trace)
        self._weights = self._allowed_cache = self._draw = None
        self._add_return(ordering, float(reward), trace, keys, first)
        self.episodes += 1
        self._greedy_valid = False

    def _count_patterns(self, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
        """``self.stats.add`` of the episode's records, lost steps included (each one more record
        of the slip step's), the same counts without re-encoding the patterns; returns the
        episode's distinct pattern keys (sorted) and a record of each (any one: the records of a
        pattern have the same activations and, under the episode's ordering, the same
        controlling layer, which is all that is read of it)."""
        layers, keys, counts, first = episode_counts(trace, self.n_layers, with_record=True)
        self.stats.add_counts(layers, keys, counts)
        return keys, first

    def _add_return(self, ordering: tuple[int, ...], reward: float, trace: Trace, keys: np.ndarray,
                    first: np.ndarray) -> None:
        """Group the episode under its ordering; note which orderings agree with it (part 3).
        ``keys``: the episode's distinct patterns, ``first``: a record of each."""
        self.episode_moments += [1.0, reward, reward * reward]
        flat_ctrl = trace.controlling.reshape(-1)
        patterns = trace.active.reshape(-1, self.n_behaviors)[first]
        layer = flat_ctrl[first]
        behaviours = np.where(layer >= 0, np.asarray(ordering)[np.maximum(layer, 0)], -1)
        if len(self._group_index) != len(self.group_keys):  # (re)built after a state was loaded
            self._group_index = {key: g for g, key in enumerate(self.group_keys)}
        g = self._group_index.get(ordering)
        if g is None:
            g = self._group_index[ordering] = len(self.group_keys)
            self.group_keys.append(ordering)
            self._append_row("group_moments", 0.0)
            if self.candidates is not None:
                self._append_row("group_agrees", True)
        self.group_moments[g] += [1.0, reward, reward * reward]
        if self.candidates is not None:
            columns = self._layers.at(keys)
            chosen = self._layers.top[:, columns]  # (K, U) each candidate's behaviour
            self.group_agrees[g] &= (chosen == behaviours).all(axis=1)
        else:
            self.seen_patterns = np.concatenate([self.seen_patterns, patterns])
            self.seen_behaviours = np.concatenate([self.seen_behaviours, behaviours])
            self.seen_groups = np.concatenate([self.seen_groups, np.full(len(behaviours), g)])

    def _append_row(self, name: str, value: Any) -> None:
        """``self.<name>`` with one more row, filled with ``value``: a view of a buffer with spare
        rows (doubled when full), so that a new group does not copy every earlier one."""
        current = getattr(self, name)
        rows = current.shape[0]
        buffer = self._buffers.get(name)
        if buffer is None or current.base is not buffer or buffer.shape[0] == rows:
            buffer = np.empty((max(2 * rows, 8),) + current.shape[1:], dtype=current.dtype)
            buffer[:rows] = current
            self._buffers[name] = buffer
        buffer[rows] = value
        setattr(self, name, buffer[: rows + 1])

    def _load_returns(self, state) -> None:
        """Validate and adopt the returns of part 3: the groups (distinct valid orderings, their
        reward moments) and which orderings agree with them (or the stored episodes' patterns)."""
        keys = state["group_keys"]
        if not isinstance(keys, (list, tuple)):
            raise ValueError(f"state['group_keys'] must be a list of orderings, got {keys!r}")
        group_keys = [self.check_ordering(_ordering_list(f"state['group_keys'][{g}]", k)) for g, k in enumerate(keys)]
        if len(set(group_keys)) != len(group_keys):
            raise ValueError("state['group_keys'] repeats an ordering (one group per ordering played)")
        groups = len(group_keys)
        moments = check_array("state['group_moments']", state["group_moments"], float, (groups, 3))
        _check_moments("state['group_moments']", moments)
        _check_moments("state['episode_moments']", self.episode_moments[None, :])
        _check_moments("state['reward_moments']", self.reward_moments[None, :])
        credited, count = self.record_count, self.episode_count
        if not np.array_equal(credited > 0, count > 0) or (count > credited).any():
            raise ValueError("state['episode_count'] does not match state['record_count'] (an entry credited in "
                             "k episodes has at least k records)")
        if self.candidates is not None:
            missing = [k for k in ("group_agrees",) if k not in state]
            if missing:
                raise ValueError(f"the learner state lacks {missing}")
            agrees = check_array("state['group_agrees']", state["group_agrees"], bool,
                                 (groups, self.candidates.shape[0]))
            self.group_agrees = agrees
        else:
            missing = [k for k in ("seen_patterns", "seen_behaviours", "seen_groups") if k not in state]
            if missing:
                raise ValueError(f"the learner state lacks {missing}")
            patterns = check_array("state['seen_patterns']", state["seen_patterns"], bool, (None, self.n_behaviors))
            count = patterns.shape[0]
            self.seen_patterns = patterns
            self.seen_behaviours = check_array("state['seen_behaviours']", state["seen_behaviours"], np.int64,
                                               (count,), minimum=-1, maximum=self.n_behaviors - 1)
            self.seen_groups = check_array("state['seen_groups']", state["seen_groups"], np.int64, (count,),
                                           minimum=0, maximum=groups - 1)
        self.group_keys, self.group_moments = group_keys, moments
        self._group_index = {key: g for g, key in enumerate(group_keys)}

    # ------------------------------------------------------------------ state
    def options(self) -> dict[str, Any]:
        return {"selection": self.selection, "table": self.table, "thompson_scale": self.thompson_scale,
                "uniform0": self.uniform0, "confidence": self.confidence, "sd_floor": self.sd_floor,
                "search": self.search, "guard": self.guard}

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state.update({
            "options": self.options(),
            "record_sum": self.record_sum.copy(), "record_count": self.record_count.copy(),
            "episode_mean_sum": self.episode_mean_sum.copy(), "episode_mean_sq": self.episode_mean_sq.copy(),
            "episode_count": self.episode_count.copy(), "reward_moments": self.reward_moments.copy(),
            "episode_moments": self.episode_moments.copy(), "stats": self.stats.state(),
            "group_keys": [list(k) for k in self.group_keys], "group_moments": self.group_moments.copy(),
            "greedy": None if self._greedy is None else list(self._greedy),
            "greedy_valid": self._greedy_valid,
        })
        if self.candidates is not None:
            state["group_agrees"] = self.group_agrees.copy()
        else:
            state.update(seen_patterns=self.seen_patterns.copy(), seen_behaviours=self.seen_behaviours.copy(),
                         seen_groups=self.seen_groups.copy())
        return state

    def _load(self, state) -> None:
        saved = state.get("options") if isinstance(state, dict) else None
        if isinstance(saved, dict) and "form" in saved and saved.get("form") in _FORMS:
            # a state saved before form= was split into table= and selection=: read it in the new names
            table, selection = _FORMS[saved["form"]]
            warnings.warn(f"a trace learner state saved with form={saved['form']!r}: read as table={table!r}, "
                          f"selection={selection!r} (form= is deprecated)", DeprecationWarning, stacklevel=3)
            state = {**state, "options": {**{k: v for k, v in saved.items() if k != "form"},
                                          "table": table, "selection": selection}}
        options = self._checked_options(state, (
            "record_sum", "record_count", "episode_mean_sum", "episode_mean_sq", "episode_count", "reward_moments",
            "episode_moments", "stats", "group_keys", "group_moments", "greedy", "greedy_valid"))
        super()._load(state)
        if bool(self.candidates is not None) != bool(options["search"] == "enumerate" or (
                options["search"] == "auto" and self.n_orderings <= TRACE_ENUMERATION_LIMIT)):
            raise ValueError("state was saved with another search mode")
        # a state saved before form= was split into table= and selection= names them by its form
        self.table, self.selection = _FORMS[options["form"]] if "form" in options else (options["table"],
                                                                                         options["selection"])
        self.rule = linear_rule(self.table, self.selection)
        self.thompson_scale, self.uniform0 = options["thompson_scale"], options["uniform0"]
        self.confidence, self.sd_floor = options["confidence"], options["sd_floor"]
        self.search, self.guard = options["search"], options["guard"]
        for key in ("record_sum", "episode_mean_sum", "episode_mean_sq", "reward_moments", "episode_moments",
                    "record_count", "episode_count"):
            setattr(self, key, _checked_array(key, state[key], getattr(self, key)))
        self.stats.load(state["stats"])
        self._load_returns(state)
        greedy = state["greedy"]
        self._greedy = None if greedy is None else self.check_ordering(_ordering_list("state['greedy']", greedy))
        # a greedy ordering computed before saving stays: recomputing it could draw a tie again
        self._greedy_valid = check_bool("state['greedy_valid']", state["greedy_valid"]) and self._greedy is not None
        self._weights = self._allowed_cache = self._draw = self._greedy_index = self._controls = None


def _ordering_list(name: str, value: Any) -> list[int]:
    """A saved ordering: a list or tuple of integers (no strings, floats or bools)."""
    if not isinstance(value, (list, tuple, np.ndarray)) or not all(is_integer(b) for b in value):
        raise ValueError(f"{name} must be a list of behaviour indices, got {value!r}")
    return [int(b) for b in value]


def _check_moments(name: str, moments: np.ndarray) -> None:
    """Rows of (count, sum, sum of squares): a whole count >= 0, and squares that can be a sum's
    (``count·Σx² >= (Σx)²``, up to rounding)."""
    count, total, squares = moments.T
    if (count < 0).any() or (count != np.round(count)).any() or (squares < 0).any():
        raise ValueError(f"{name} must be rows of (count, sum, sum of squares) with a whole count >= 0")
    if (count * squares < total**2 * (1 - 1e-9) - 1e-9).any() or ((count == 0) & ((total != 0) | (squares != 0))).any():
        raise ValueError(f"{name}: a sum of squares smaller than the sum allows (not moments of any rewards)")

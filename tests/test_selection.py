"""Selection that scales: assignment, DP over placed sets and local search against brute force."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ppssa_learners
from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.core.subset_dp import subset_dp
from ppssa_learners.common import scores
from ppssa_learners.common.objectives import make_objective
from ppssa_learners.common.search import ENUMERATION_LIMIT, neighbours, resolve_search, select

RULES = [("zo", "pooled"), ("zo", "conditional"), ("fo", "pooled"), ("fo", "conditional"), ("fo", "weighted")]


def random_objective(kind: str, form: str, n: int, m: int, seed: int, n_patterns: int = 40,
                     integer: bool = False):
    """A random rule instance; ``integer`` draws small integer values (many exact ties)."""
    rng = np.random.default_rng(seed)
    shape = (m, n) if kind == "zo" else (n, n + 1)
    values = rng.integers(-2, 3, size=shape).astype(float) if integer else rng.normal(size=shape)
    layer_probs = rng.dirichlet(np.ones(m))
    patterns = np.unique(rng.random((n_patterns, n)) < rng.uniform(0.05, 0.8, n), axis=0)
    probs = rng.dirichlet(np.ones(patterns.shape[0]))
    return make_objective(kind, form, values, n, m, layer_probs=layer_probs, patterns=patterns, probs=probs)


sizes = st.integers(2, 7).flatmap(lambda n: st.tuples(st.just(n), st.integers(1, n)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(size=sizes, seed=st.integers(0, 2**32 - 1), rule=st.sampled_from(RULES), integer=st.booleans())
def test_exact_methods_equal_brute_force(size, seed, rule, integer):
    n, m = size
    objective = random_objective(*rule, n, m, seed, integer=integer)
    brute = objective.scores(all_orderings(n, m)).max()
    methods = ["dp", "exact"] + (["assignment"] if rule == ("zo", "pooled") else [])
    if rule == ("fo", "conditional") and m < n:  # no exact DP: "exact" enumerates, "dp" refuses
        methods = ["exact"]
        with pytest.raises(ValueError, match="m = n"):
            select(objective, "dp")
    for method in methods:
        result = select(objective, method)
        assert result.exact
        assert len(set(result.ordering)) == m and all(0 <= b < n for b in result.ordering)
        score = objective.scores(np.array([result.ordering]))[0]
        assert score == pytest.approx(brute, abs=1e-9), method
        assert result.score == pytest.approx(score, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(size=sizes, seed=st.integers(0, 2**32 - 1), rule=st.sampled_from(RULES))
def test_local_search_is_a_local_optimum_never_above_the_optimum(size, seed, rule):
    n, m = size
    objective = random_objective(*rule, n, m, seed)
    brute = objective.scores(all_orderings(n, m)).max()
    result = select(objective, "local")
    assert not result.exact
    score = objective.scores(np.array([result.ordering]))[0]
    assert score == pytest.approx(result.score, abs=1e-12)
    assert score <= brute + 1e-9
    moved, _, _ = neighbours(result.ordering, n)
    if moved.size:
        assert objective.scores(moved).max() <= score + 1e-9 * max(1.0, abs(score))


def test_local_search_usually_finds_the_optimum():
    hits = total = 0
    for seed in range(60):
        for rule in RULES:
            n = 4 + seed % 4
            objective = random_objective(*rule, n, n, seed)
            brute = objective.scores(all_orderings(n, n)).max()
            total += 1
            hits += select(objective, "local").score >= brute - 1e-9
    assert hits / total >= 0.9


@settings(max_examples=40, deadline=None)
@given(size=sizes, seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["zo", "fo"]))
def test_neighbour_scores_equal_full_scores(size, seed, kind):
    n, m = size
    objective = random_objective(kind, "weighted", n, m, seed)
    base = np.random.default_rng(seed).permutation(n)[:m]
    moved, extra, lowest = neighbours(base, n)
    if moved.size == 0:
        return
    np.testing.assert_allclose(objective.neighbour_scores(base, moved, extra, lowest), objective.scores(moved),
                               rtol=0, atol=1e-12)
    # every neighbour is a different valid ordering that agrees with base above `lowest`
    assert len({tuple(r) for r in moved}) == moved.shape[0]
    for row, low in zip(moved, lowest):
        assert np.array_equal(row[:low], base[:low]) and not np.array_equal(row, base)


# ---------------------------------------------------------------------- bit-identity for n <= 8
def _original_weighted(kind, values, patterns, probs, orderings):
    """The selection module's weighted scores as they were before the fast enumeration."""
    active = np.broadcast_to(patterns, (orderings.shape[0],) + patterns.shape)
    ctrl, nxt = arbitrate(active, orderings)
    if kind == "zo":
        behavior = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
        contribution = np.where(ctrl >= 0, values[np.maximum(ctrl, 0), behavior], 0.0)
    else:
        top = np.take_along_axis(orderings, np.maximum(ctrl, 0), axis=1)
        column = np.where(nxt >= 0, np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
        contribution = np.where(ctrl >= 0, values[top, column], 0.0)
    return contribution @ probs


@pytest.mark.parametrize("kind", ["zo", "fo"])
@pytest.mark.parametrize("selection_form", ["pooled", "weighted"])
def test_greedy_for_small_n_is_the_original_enumeration(kind, selection_form):
    rng = np.random.default_rng(7)
    for trial in range(6):
        n = (5, 6, 3)[trial % 3]
        learner = ppssa_learners.make(kind, n_behaviors=n, seed=trial, selection=selection_form, ties="lowest")
        assert learner.n_orderings <= ENUMERATION_LIMIT
        # tables with exact ties (integer values) and observed statistics
        learner.values[...] = rng.integers(-1, 2, size=learner.values.shape)
        active = rng.random((30, 2, n)) < 0.5
        learner.stats.add(active, np.where(active.any(-1), active.argmax(-1), -1))
        orderings = all_orderings(n, n)
        if selection_form == "weighted":
            patterns, probs = learner.stats.patterns()
            expected_scores = _original_weighted(kind, learner.values, patterns, probs, orderings)
            assert np.array_equal(learner.scores(), expected_scores)
        else:
            expected_scores = learner.scores(np.array(orderings))  # pooled scores are unchanged code
        expected = tuple(int(x) for x in orderings[int(np.argmax(expected_scores))])
        assert learner.greedy() == expected
        assert learner.last_selection == "enumerate"


def test_learner_search_option_and_state():
    learner = ppssa_learners.make("fo", n_behaviors=10, seed=0, selection="weighted", search="local")
    with pytest.raises(ValueError, match="search must be one of"):
        ppssa_learners.make("zo", n_behaviors=5, search="fast")
    rng = np.random.default_rng(0)
    for _ in range(3):
        order = tuple(int(x) for x in rng.permutation(10))
        active = rng.random((20, 1, 10)) < 0.3
        layer_active = active[..., list(order)]
        ctrl = np.where(layer_active.any(-1), layer_active.argmax(-1), -1)
        below = layer_active & (np.arange(10) > ctrl[..., None])
        nxt = np.where(below.any(-1), below.argmax(-1), -1)
        learner.learn(order, 0.0, {"architecture": order, "trace": {
            "active": active, "controlling": ctrl, "next_active": nxt, "reward": rng.normal(size=(20, 1))}})
        learner.greedy()
    assert learner.last_selection == "local"
    clone = ppssa_learners.make("fo", n_behaviors=10, seed=0, selection="weighted")
    clone.load_state_dict(learner.state_dict())
    assert clone.search == "local" and clone.greedy() == learner.greedy()
    assert resolve_search(learner.objective(), "auto") == "dp"


def test_auto_picks_by_size():
    assert resolve_search(random_objective("fo", "weighted", 8, 8, 0), "auto") == "enumerate"
    assert resolve_search(random_objective("zo", "pooled", 12, 12, 0), "auto") == "assignment"
    assert resolve_search(random_objective("fo", "pooled", 12, 12, 0), "auto") == "dp"
    assert resolve_search(random_objective("zo", "weighted", 16, 16, 0), "auto") == "dp"
    assert resolve_search(random_objective("fo", "weighted", 17, 17, 0), "auto") == "local"
    with pytest.raises(ValueError, match="too many to enumerate"):
        resolve_search(random_objective("fo", "weighted", 17, 17, 0), "exact")
    with pytest.raises(ValueError, match="assignment"):
        resolve_search(random_objective("fo", "weighted", 6, 6, 0), "assignment")
    with pytest.raises(ValueError, match="search must be one of"):
        resolve_search(random_objective("fo", "weighted", 6, 6, 0), "fastest")


def test_subset_dp_small_cases():
    # one layer: the best single behaviour; all ties: the identity ordering
    assert subset_dp(4, 1, lambda k, s, p, a: np.array([[0.0, 3.0, 1.0, 3.0]]))[0] == (1,)
    assert subset_dp(5, 5, lambda k, s, p, a: np.zeros((s.size, 5)))[0] == (0, 1, 2, 3, 4)


@pytest.mark.parametrize("rule", RULES)
def test_selection_for_twenty_behaviours_completes(rule):
    n = 20
    objective = random_objective(*rule, n, n, seed=1, n_patterns=3000)
    start = time.perf_counter()
    result = select(objective)  # auto: assignment for ZO literal, local search otherwise
    elapsed = time.perf_counter() - start
    assert elapsed < 5.0  # a functional bound (the benchmark reports the real timings)
    assert sorted(result.ordering) == list(range(n))
    assert result.method == ("assignment" if rule == ("zo", "pooled") else "local")
    assert math.isfinite(result.score)


def test_make_objective_errors():
    with pytest.raises(ValueError, match="shape"):
        make_objective("zo", "pooled", np.zeros((3, 3)), 4, 3, layer_probs=np.ones(3))
    with pytest.raises(ValueError, match="layer_probs"):
        make_objective("zo", "pooled", np.zeros((3, 4)), 4, 3)
    with pytest.raises(ValueError, match="patterns"):
        make_objective("fo", "weighted", np.zeros((4, 5)), 4, 3)
    with pytest.raises(ValueError, match="unknown rule"):
        make_objective("so", "pooled", np.zeros((3, 4)), 4, 3, layer_probs=np.ones(3))

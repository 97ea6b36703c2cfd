"""The paper's zero-order (ZO) and first-order (FO) learners, §II.B-C, and the learner registry.

Update rules are checked against traces built by hand (eqs (13), (23), (24) applied record by
record in (step, robot) order, with the learning rate (36)); the selection rules (11), (22) and
their weighted forms against brute force over every ordering; convergence on a tiny constructed
task whose best ordering is known.
"""

from __future__ import annotations

import copy
import importlib.metadata
import itertools
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppssa_learners
from ppssa_learners.common.loop import run_learning
from ppssa_envs.meta.architecture_selection import ArchitectureSelectionEnv
from ppssa_envs.core.orderings import all_orderings, encode
from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.core.task import EpisodeBatch
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common import registry
from ppssa_learners.common.base import Learner
import ppssa_envs.core.registry
from ppssa_envs.core.registry import Registry
from ppssa_envs.core.trace import Trace
from ppssa_learners.decomposition.exploration import random_change
from ppssa_learners.decomposition.updates import update_values
from ppssa_learners.decomposition.first_order import FirstOrderLearner
from ppssa_learners.decomposition.zero_order import ZeroOrderLearner


# =========================================================================== helpers
def plain_arbitration(active_row, ordering) -> tuple[int, int]:
    """(controlling layer, next active layer) of one record, -1 for none, by definition."""
    layers = [i for i, b in enumerate(ordering) if active_row[b]]
    return (layers[0] if layers else -1), (layers[1] if len(layers) > 1 else -1)


def make_info(ordering, active, reward) -> dict:
    """A meta-env-like info for one episode: the trace of ``ordering`` on ``active`` (t, r, n)."""
    active = np.asarray(active, dtype=bool)
    t_max, robots, _ = active.shape
    ctrl = np.full((t_max, robots), -1, dtype=np.int64)
    nxt = np.full((t_max, robots), -1, dtype=np.int64)
    for t in range(t_max):
        for r in range(robots):
            ctrl[t, r], nxt[t, r] = plain_arbitration(active[t, r], ordering)
    reward = np.asarray(reward, dtype=np.float64)
    return {"architecture": tuple(ordering),
            "trace": {"active": active, "controlling": ctrl, "next_active": nxt, "reward": reward}}


def episode_reward(info) -> float:
    return float(info["trace"]["reward"].mean())


def sequential_zo(values, info, alpha):
    """(13) record by record in (t, robot) order: V[i, T(i)] <- (1-α) V + α r when layer i controls."""
    values = values.copy()
    ordering, trace = info["architecture"], info["trace"]
    for t in range(trace["reward"].shape[0]):
        for r in range(trace["reward"].shape[1]):
            i = int(trace["controlling"][t, r])
            if i < 0:
                continue
            j = ordering[i]
            values[i, j] = (1 - alpha) * values[i, j] + alpha * trace["reward"][t, r]
    return values


def sequential_fo(values, info, alpha):
    """(23) / (24) record by record in (t, robot) order; column 0 = V_i0, column j+1 = V_{i>j}."""
    values = values.copy()
    ordering, trace = info["architecture"], info["trace"]
    for t in range(trace["reward"].shape[0]):
        for r in range(trace["reward"].shape[1]):
            c, q = int(trace["controlling"][t, r]), int(trace["next_active"][t, r])
            if c < 0:
                continue
            i = ordering[c]
            col = 0 if q < 0 else ordering[q] + 1
            values[i, col] = (1 - alpha) * values[i, col] + alpha * trace["reward"][t, r]
    return values


# The hand-built episode: n = 3 behaviours, T = (1, 2, 0) (layer 0 holds B1, layer 1 B2, layer 2
# B0), two robots, four steps. active[t][r] lists (B0, B1, B2).
HAND_ORDERING = (1, 2, 0)
HAND_ACTIVE = [
    [[1, 1, 1], [0, 1, 0]],  # t0: r0 all -> L0 (B1) ctrl, L1 (B2) next; r1 B1 alone -> L0
    [[1, 1, 0], [0, 0, 0]],  # t1: r0 B1 ctrl, B0 (L2) next; r1 nobody -> no credit
    [[1, 0, 0], [1, 0, 1]],  # t2: r0 B0 alone -> L2; r1 B2 ctrl (L1), B0 (L2) next
    [[0, 1, 0], [0, 1, 1]],  # t3: r0 B1 alone; r1 B1 ctrl, B2 next
]
HAND_REWARD = [[1.0, 3.0], [2.0, 100.0], [-2.0, 4.0], [5.0, 0.0]]
HAND_CONTROLLING = [[0, 0], [0, -1], [2, 1], [0, 0]]
HAND_NEXT = [[1, -1], [2, -1], [-1, 2], [-1, 1]]


def hand_info() -> dict:
    info = make_info(HAND_ORDERING, HAND_ACTIVE, HAND_REWARD)
    # the arbitration written out by hand agrees with the definition
    np.testing.assert_array_equal(info["trace"]["controlling"], HAND_CONTROLLING)
    np.testing.assert_array_equal(info["trace"]["next_active"], HAND_NEXT)
    return info


# =========================================================================== registry
def test_make_zo_and_fo():
    zo = ppssa_learners.make("zo", n_behaviors=5, seed=0)
    fo = ppssa_learners.make("fo", n_behaviors=5, seed=0)
    assert isinstance(zo, ZeroOrderLearner) and isinstance(fo, FirstOrderLearner)
    assert isinstance(zo, Learner) and zo.uses_trace and fo.uses_trace
    assert zo.values.shape == (5, 5)  # m × n (12)
    assert fo.values.shape == (5, 6)  # n × (n+1): V_i0 and V_{i>j} (25)
    assert ppssa_learners.make("zo", n_behaviors=5, n_layers=3).values.shape == (3, 5)
    assert ppssa_learners.make("fo", n_behaviors=5, n_layers=3).values.shape == (5, 6)
    assert {"zo", "fo"} <= set(ppssa_learners.available())
    assert len(zo.propose()) == 5 and len(zo.greedy()) == 5


def test_unknown_learner_lists_known_names():
    with pytest.raises(ValueError) as error:
        ppssa_learners.make("zeroth", n_behaviors=5)
    message = str(error.value)
    assert "'zeroth'" in message
    for name in ppssa_learners.available():
        assert name in message


def test_register_refuses_a_second_class_under_a_taken_name():
    with pytest.raises(ValueError, match="'zo'"):
        registry.register("zo", FirstOrderLearner, group="paper")
    assert ppssa_learners.spec("zo").factory is ZeroOrderLearner  # unchanged
    registry.register("zo", ZeroOrderLearner, group="paper",  # the same entry again: a no-op
                      description=ppssa_learners.spec("zo").description)


def test_every_learner_carries_its_metadata():
    for name in ppssa_learners.available():
        spec = ppssa_learners.spec(name)
        assert spec.name == name and spec.group in registry.GROUPS and spec.description
        assert spec.extra is None or spec.extra in registry.EXTRA_INSTALL
    assert ppssa_learners.spec("fo").uses_trace and not ppssa_learners.spec("ucb1").uses_trace
    assert ppssa_learners.spec("dqn").budget_dependent and not ppssa_learners.spec("ppo").budget_dependent
    assert ppssa_learners.spec("ppo").needs_budget and ppssa_learners.spec("ppo").extra == "sb3"


def fresh_learner_registry(monkeypatch, entry_points):
    """A copy of the learner registry whose entry-point group yields ``entry_points``."""
    fresh = Registry("learner", entry_point_group=registry.ENTRY_POINT_GROUP, wrap=registry.LEARNERS._wrap)
    for name, spec in registry.LEARNERS.items():
        fresh.register(name, spec)
    monkeypatch.setattr(registry, "LEARNERS", fresh)
    calls = []

    def fake_entry_points(**kwargs):
        calls.append(kwargs)
        return [ep for ep in entry_points if ep.group == kwargs.get("group")]

    monkeypatch.setattr(ppssa_envs.core.registry, "entry_points", fake_entry_points)
    return calls


class ConstantLearner(Learner):
    """An outside learner: always the identity ordering."""

    name = "constant_from_entry_point"

    def __init__(self, n_behaviors, n_layers=None, seed=None, flavour="plain"):
        super().__init__(n_behaviors, n_layers, seed)
        self.flavour = flavour

    def propose(self):
        return tuple(range(self.n_layers))

    def greedy(self):
        return tuple(range(self.n_layers))

    def learn(self, ordering, reward, info):
        self.check_episode(ordering, reward, info)
        self.episodes += 1


def test_entry_point_learner_is_picked_up(monkeypatch):
    eps = [importlib.metadata.EntryPoint(name="outside", value=f"{__name__}:ConstantLearner",
                                         group=registry.ENTRY_POINT_GROUP)]
    calls = fresh_learner_registry(monkeypatch, eps)
    assert "outside" in ppssa_learners.available()
    assert ppssa_learners.spec("outside").group == "outside"
    learner = ppssa_learners.make("outside", n_behaviors=4, n_layers=2, seed=1, flavour="spicy")
    assert isinstance(learner, ConstantLearner)
    assert (learner.n_behaviors, learner.n_layers, learner.seed, learner.flavour) == (4, 2, 1, "spicy")
    assert learner.propose() == (0, 1)
    assert calls == [{"group": "ppssa.learners"}]  # loaded once, from the documented group
    assert "zo" in ppssa_learners.available()  # built-ins still there
    with pytest.raises(ValueError, match="outside"):
        ppssa_learners.make("nope", n_behaviors=4)


def test_entry_point_does_not_shadow_a_builtin(monkeypatch):
    eps = [importlib.metadata.EntryPoint(name="zo", value=f"{__name__}:ConstantLearner",
                                         group=registry.ENTRY_POINT_GROUP)]
    fresh_learner_registry(monkeypatch, eps)
    assert isinstance(ppssa_learners.make("zo", n_behaviors=5), ZeroOrderLearner)


# =========================================================================== update rules
def test_zo_update_against_hand_computed_trace():
    learner = ppssa_learners.make("zo", n_behaviors=3, seed=0, alpha0=0.5, decay=1.0)
    learner.learn(HAND_ORDERING, episode_reward(hand_info()), hand_info())
    expected = np.zeros((3, 3))
    # V[0, T(0)=1]: 1.0 (t0r0) -> 0.5; 3.0 (t0r1) -> 1.75; 2.0 (t1r0) -> 1.875;
    #               5.0 (t3r0) -> 3.4375; 0.0 (t3r1) -> 1.71875
    expected[0, 1] = 1.71875
    expected[1, 2] = 2.0  # t2r1: 0.5 * 4
    expected[2, 0] = -1.0  # t2r0: 0.5 * -2
    np.testing.assert_allclose(learner.values, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(learner.visits, [[0, 5, 0], [0, 0, 1], [1, 0, 0]])
    np.testing.assert_allclose(learner.values, sequential_zo(np.zeros((3, 3)), hand_info(), 0.5), atol=1e-12)
    np.testing.assert_array_equal(learner.stats.layer_counts, [5, 1, 1])
    np.testing.assert_allclose(learner.stats.layer_probabilities(), [5 / 7, 1 / 7, 1 / 7])


def test_fo_update_against_hand_computed_trace():
    learner = ppssa_learners.make("fo", n_behaviors=3, seed=0, alpha0=0.5, decay=1.0)
    learner.learn(HAND_ORDERING, episode_reward(hand_info()), hand_info())
    expected = np.zeros((3, 4))
    expected[1, 3] = 0.25  # V[B1 > B2]: 1.0 (t0r0) -> 0.5; 0.0 (t3r1) -> 0.25          (24)
    expected[1, 0] = 3.25  # V[B1, 0]: 3.0 (t0r1) -> 1.5; 5.0 (t3r0) -> 3.25            (23)
    expected[1, 1] = 1.0  # V[B1 > B0]: 2.0 (t1r0)                                     (24)
    expected[0, 0] = -1.0  # V[B0, 0]: -2.0 (t2r0)                                      (23)
    expected[2, 1] = 2.0  # V[B2 > B0]: 4.0 (t2r1)                                     (24)
    np.testing.assert_allclose(learner.values, expected, rtol=0, atol=1e-12)
    assert learner.visits.sum() == 7  # every record but the one where nobody is active
    np.testing.assert_allclose(learner.values, sequential_fo(np.zeros((3, 4)), hand_info(), 0.5), atol=1e-12)


@pytest.mark.parametrize("name, sequential", [("zo", sequential_zo), ("fo", sequential_fo)])
def test_learning_rate_follows_36_across_episodes(name, sequential):
    """α_episode = α0 · 0.99^episode (36), the same α for every record of an episode."""
    rng = np.random.default_rng(1)
    learner = ppssa_learners.make(name, n_behaviors=3, seed=0, alpha0=0.5)  # paper decay 0.99
    assert learner.decay == 0.99 and learner.schedule == "paper"
    expected = learner.values.copy()
    for episode in range(6):
        alpha = 0.5 * 0.99**episode
        assert learner.alpha == pytest.approx(alpha, rel=1e-12)
        ordering = tuple(int(x) for x in rng.permutation(3))
        info = make_info(ordering, rng.random((5, 2, 3)) < 0.6, rng.normal(size=(5, 2)))
        expected = sequential(expected, info, alpha)
        learner.learn(ordering, episode_reward(info), info)
        np.testing.assert_allclose(learner.values, expected, rtol=1e-12, atol=1e-12)
    assert learner.episodes == 6


def test_paper_defaults_alpha0_01():
    learner = ppssa_learners.make("zo", n_behaviors=5)
    assert (learner.alpha0, learner.decay, learner.schedule, learner.selection) == (0.1, 0.99, "paper", "conditional")
    assert learner.alpha == pytest.approx(0.1)
    info = make_info((0, 1, 2, 3, 4), np.ones((1, 1, 5), dtype=bool), [[1.0]])
    for _ in range(10):
        learner.learn((0, 1, 2, 3, 4), 1.0, info)
    assert learner.alpha == pytest.approx(0.1 * 0.99**10)


def test_schedule_constant_keeps_alpha0():
    learner = ppssa_learners.make("zo", n_behaviors=3, alpha0=0.3, schedule="constant")
    expected = learner.values.copy()
    for episode in range(4):
        assert learner.alpha == 0.3
        info = hand_info()
        expected = sequential_zo(expected, info, 0.3)
        learner.learn(HAND_ORDERING, 0.0, info)
    np.testing.assert_allclose(learner.values, expected, atol=1e-12)


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_schedule_count_gives_sample_means(name):
    """``"count"``: α = 1/visits, the running mean of every reward the entry received (the initial
    value is forgotten at the first visit)."""
    learner = ppssa_learners.make(name, n_behaviors=3, schedule="count", initial_value=7.0)
    rewards = {}
    for _ in range(3):
        info = hand_info()
        learner.learn(HAND_ORDERING, 0.0, info)
        tr = info["trace"]
        for t in range(4):
            for r in range(2):
                c, q = tr["controlling"][t, r], tr["next_active"][t, r]
                if c < 0:
                    continue
                if name == "zo":
                    key = (c, HAND_ORDERING[c])
                else:
                    key = (HAND_ORDERING[c], 0 if q < 0 else HAND_ORDERING[q] + 1)
                rewards.setdefault(key, []).append(tr["reward"][t, r])
    expected = np.full(learner.values.shape, 7.0)
    for key, values in rewards.items():
        expected[key] = np.mean(values)
    np.testing.assert_allclose(learner.values, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_records_without_a_controlling_layer_credit_nothing(name):
    learner = ppssa_learners.make(name, n_behaviors=3, alpha0=0.5, initial_value=0.25)
    before = learner.values.copy()
    info = make_info((1, 2, 0), np.zeros((4, 2, 3), dtype=bool), np.full((4, 2), 9.0))
    assert (info["trace"]["controlling"] == -1).all()
    learner.learn((1, 2, 0), 9.0, info)
    np.testing.assert_array_equal(learner.values, before)
    assert learner.visits.sum() == 0
    assert learner.episodes == 1
    # with m < n a behaviour that is not in T may be active: still no layer controls
    small = ppssa_learners.make(name, n_behaviors=3, n_layers=2, alpha0=0.5)
    active = np.zeros((2, 2, 3), dtype=bool)
    active[..., 0] = True  # only B0, which is not in T = (2, 1)
    small.learn((2, 1), 1.0, make_info((2, 1), active, np.ones((2, 2))))
    assert small.visits.sum() == 0 and not small.values.any()


def test_zo_with_fewer_layers_than_behaviours():
    learner = ppssa_learners.make("zo", n_behaviors=4, n_layers=2, alpha0=0.5, decay=1.0)
    ordering = (3, 1)
    active = np.array([[[1, 1, 0, 1]], [[1, 1, 0, 0]], [[0, 0, 1, 0]]], dtype=bool)
    info = make_info(ordering, active, [[1.0], [2.0], [50.0]])
    np.testing.assert_array_equal(info["trace"]["controlling"], [[0], [1], [-1]])
    learner.learn(ordering, 1.0, info)
    expected = np.zeros((2, 4))
    expected[0, 3] = 0.5
    expected[1, 1] = 1.0
    np.testing.assert_allclose(learner.values, expected, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(
    size=st.integers(1, 8),
    data=st.data(),
    alpha=st.floats(1e-6, 1.0),
    schedule=st.sampled_from(["paper", "constant", "count"]),
)
def test_update_values_equals_sequential_loop(size, data, alpha, schedule):
    n_records = data.draw(st.integers(0, 40))
    entries = np.array(data.draw(st.lists(st.integers(0, size - 1), min_size=n_records, max_size=n_records)),
                       dtype=np.int64)
    rewards = np.array(data.draw(st.lists(st.floats(-100, 100), min_size=n_records, max_size=n_records)),
                       dtype=np.float64)
    values = np.array(data.draw(st.lists(st.floats(-10, 10), min_size=size, max_size=size)))
    visits = np.array(data.draw(st.lists(st.integers(0, 5), min_size=size, max_size=size)), dtype=np.int64)
    exp_values, exp_visits = values.copy(), visits.copy()
    for e, r in zip(entries, rewards):
        exp_visits[e] += 1
        a = 1.0 / exp_visits[e] if schedule == "count" else alpha
        exp_values[e] = (1 - a) * exp_values[e] + a * r
    update_values(values, visits, entries, rewards, alpha, schedule)
    np.testing.assert_array_equal(visits, exp_visits)
    np.testing.assert_allclose(values, exp_values, rtol=1e-9, atol=1e-9)


# =========================================================================== selection rules
def brute_zo_pooled(V, P, n, m):
    return [sum(V[i][T[i]] * P[i] for i in range(m)) for T in itertools.permutations(range(n), m)]


def brute_fo_pooled(V, P, n, m):
    scores = []
    for T in itertools.permutations(range(n), m):
        total = 0.0
        for i in range(m):
            part = V[T[i]][0]  # V_{i0}
            for q in range(i + 1, m):  # Σ_{j = T(i+1)}^{T(m)} V_{i>j}   (22)
                part += V[T[i]][T[q] + 1]
            total += part * P[i]
        scores.append(total)
    return scores


def brute_rule(name, selection, V, P, patterns, probs, n, m):
    if selection == "pooled":
        return brute_zo_pooled(V, P, n, m) if name == "zo" else brute_fo_pooled(V, P, n, m)
    return brute_patterns(V, patterns, probs, n, m, name, selection)


def brute_patterns(V, patterns, probs, n, m, name, selection):
    """Σ_s p(s) · (what the rule credits in pattern s under T), from the definitions: ZO
    V[c][T(c)] (conditional = weighted); FO conditional V_{T(c)0} + Σ_{q below c} V_{T(c)>T(q)}
    (22); FO weighted V_{T(c)>T(q)} with q the next active layer (0 column when none)."""
    scores = []
    for T in itertools.permutations(range(n), m):
        total = 0.0
        for s, p in zip(patterns, probs):
            bits = [bool((s >> b) & 1) for b in range(n)]
            c, q = plain_arbitration(bits, T)
            if c < 0:
                continue
            if name == "zo":
                total += p * V[c][T[c]]
            elif selection == "conditional":
                total += p * (V[T[c]][0] + sum(V[T[c]][T[k] + 1] for k in range(c + 1, m)))
            else:
                total += p * V[T[c]][0 if q < 0 else T[q] + 1]
        scores.append(total)
    return scores


def random_stats(learner, rng, n, m):
    layer_counts = rng.integers(0, 30, size=m)
    layer_counts[rng.integers(m)] += 1
    keys = np.sort(rng.choice(2**n, size=int(rng.integers(1, 2**n)), replace=False))
    counts = rng.integers(1, 20, size=keys.size)
    learner.stats.layer_counts = layer_counts.astype(np.int64)
    learner.stats.pattern_keys = keys.astype(np.int64)
    learner.stats.pattern_counts = counts.astype(np.int64)
    return layer_counts / layer_counts.sum(), keys.tolist(), (counts / counts.sum()).tolist()


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n, m", [(5, 5), (5, 3), (4, 2)])
@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("selection", ["conditional", "pooled", "weighted"])
def test_selection_against_brute_force(name, selection, n, m, seed):
    rng = np.random.default_rng([seed, n, m])
    learner = ppssa_learners.make(name, n_behaviors=n, n_layers=m, selection=selection, explore=0.0, ties="lowest")
    learner.values = rng.normal(size=learner.values.shape)
    P, patterns, probs = random_stats(learner, rng, n, m)
    V = learner.values.tolist()
    brute = brute_rule(name, selection, V, P, patterns, probs, n, m)
    np.testing.assert_allclose(learner.scores(), brute, rtol=1e-10, atol=1e-12)
    best = list(itertools.permutations(range(n), m))[int(np.argmax(brute))]
    assert learner.greedy() == best
    assert learner.propose() == best  # explore = 0: no change
    # scores of a subset of candidates
    subset = all_orderings(n, m)[[0, 3, len(brute) - 1]]
    np.testing.assert_allclose(learner.scores(subset), np.array(brute)[[0, 3, len(brute) - 1]], atol=1e-12)


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("selection", ["conditional", "pooled", "weighted"])
def test_selection_statistics_from_learned_traces(name, selection):
    """The probabilities the rules use are the frequencies in the traces learned from."""
    rng = np.random.default_rng(5)
    n = 5
    learner = ppssa_learners.make(name, n_behaviors=n, selection=selection, seed=0, ties="lowest")
    layer_counts = np.zeros(n)
    pattern_counts: dict[int, int] = {}
    for _ in range(6):
        ordering = tuple(int(x) for x in rng.permutation(n))
        active = rng.random((7, 3, n)) < rng.uniform(0.1, 0.7)
        info = make_info(ordering, active, rng.normal(size=(7, 3)))
        learner.learn(ordering, episode_reward(info), info)
        for row in active.reshape(-1, n):
            c, _ = plain_arbitration(row, ordering)
            if c >= 0:
                layer_counts[c] += 1
            key = sum(1 << b for b in range(n) if row[b])
            pattern_counts[key] = pattern_counts.get(key, 0) + 1
    total = sum(pattern_counts.values())
    patterns = sorted(pattern_counts)
    probs = [pattern_counts[s] / total for s in patterns]
    V = learner.values.tolist()
    P = (layer_counts / layer_counts.sum()).tolist()
    brute = brute_rule(name, selection, V, P, patterns, probs, n, n)
    np.testing.assert_allclose(learner.scores(), brute, rtol=1e-10, atol=1e-12)
    assert learner.greedy() == list(itertools.permutations(range(n)))[int(np.argmax(brute))]


def test_pooled_layer_probability_is_uniform_before_any_record():
    learner = ppssa_learners.make("zo", n_behaviors=3, selection="pooled", ties="lowest")
    np.testing.assert_allclose(learner.stats.layer_probabilities(), [1 / 3] * 3)
    assert learner.greedy() == (0, 1, 2)  # all scores tie: the lowest ordering index


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_ties_are_broken_uniformly_at_random_not_by_index(name):
    # before any record every ordering ties: the greedy ordering must be uniform over all 3! = 6
    picks = [ppssa_learners.make(name, n_behaviors=3, seed=s).greedy() for s in range(600)]
    counts = np.array([picks.count(t) for t in itertools.permutations(range(3))])
    assert (counts > 60).all(), counts  # 100 expected each; P(any < 60) is below 1e-4
    learner = ppssa_learners.make(name, n_behaviors=3, seed=1)
    assert all(learner.greedy() == learner.greedy() for _ in range(3))  # deterministic per learner


# =========================================================================== exploration
def test_exploration_rate_and_random_change():
    learner = ppssa_learners.make("zo", n_behaviors=5, seed=3, explore=0.2)
    greedy = learner.greedy()
    proposals = [learner.propose() for _ in range(3000)]
    changed = [p for p in proposals if p != greedy]
    assert 0.17 < len(changed) / len(proposals) < 0.23
    for p in changed:  # a random change: two layers swapped
        assert sorted(p) == sorted(greedy)
        assert sum(a != b for a, b in zip(p, greedy)) == 2
    never = ppssa_learners.make("zo", n_behaviors=5, seed=3, explore=0.0)
    assert all(never.propose() == never.greedy() for _ in range(200))
    always = ppssa_learners.make("fo", n_behaviors=5, seed=3, explore=1.0)
    assert all(always.propose() != always.greedy() for _ in range(200))


def test_random_change_with_fewer_layers():
    rng = np.random.default_rng(0)
    ordering = (4, 0, 2)
    seen_replacement = seen_swap = False
    for _ in range(300):
        changed = random_change(ordering, 5, rng)
        assert len(changed) == 3 and len(set(changed)) == 3 and changed != ordering
        differ = sum(a != b for a, b in zip(changed, ordering))
        if set(changed) == set(ordering):
            assert differ == 2
            seen_swap = True
        else:
            assert differ == 1 and len(set(changed) - set(ordering)) == 1
            seen_replacement = True
    assert seen_swap and seen_replacement


# =========================================================================== convergence
class ToyTask:
    """A deterministic 3-behaviour, 2-robot task (implements ``ppssa_envs.core.task.Task``).

    Every episode has the same 10 steps: 6 with every behaviour active, 3 with B0 and B1, 1 with
    B0 alone (robot 1 sees the same steps in another order). The reward of a record depends only
    on the controlling behaviour: B2 -0.5, B1 -1, B0 -2.5. So the best ordering puts B2 over B1
    over B0: T* = (2, 1, 0), uniquely. (All rewards are below the initial value 0, so entries not
    yet visited look promising and the paper's random-change exploration reaches T*.)
    """

    name = "toy"
    n_behaviors = 3
    behavior_names = ("b0", "b1", "b2")
    n_robots = 2
    horizon = 10
    REWARD = np.array([-2.5, -1.0, -0.5])
    STEPS = [(1, 1, 1)] * 6 + [(1, 1, 0)] * 3 + [(1, 0, 0)]

    def run(self, orderings, seeds, record="trace"):
        orderings = np.atleast_2d(np.asarray(orderings, dtype=np.int64))
        b, m = orderings.shape
        one = np.array(self.STEPS, dtype=bool)
        steps = np.stack([one, np.roll(one, 3, axis=0)], axis=1)  # (H, 2, n)
        active = np.broadcast_to(steps, (b,) + steps.shape).copy()
        ctrl, nxt = arbitrate(active, orderings)
        behaviour = np.take_along_axis(orderings, np.maximum(ctrl, 0).reshape(b, -1), axis=1)
        reward = np.where(ctrl >= 0, self.REWARD[behaviour.reshape(ctrl.shape)], 0.0)
        keep = record != "none"
        return EpisodeBatch(
            orderings=np.repeat(orderings[:, None, :], 2, axis=1),
            episode_reward=reward.sum(axis=(1, 2)) / (self.horizon * self.n_robots),
            n_steps=np.full(b, self.horizon),
            active=active if keep else None,
            controlling=ctrl if keep else None,
            next_active=nxt if keep else None,
            reward=reward,
        )

    def config(self):
        return {"task": self.name}


TOY_BEST = (2, 1, 0)


def test_toy_task_has_a_unique_best_ordering():
    task = ToyTask()
    orderings = all_orderings(3)
    values = task.run(orderings, np.zeros(len(orderings), dtype=np.int64), record="none").episode_reward
    best = int(np.argmax(values))
    assert tuple(orderings[best]) == TOY_BEST
    assert (np.sort(values)[-1] - np.sort(values)[-2]) > 0.1


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("selection", ["conditional", "pooled", "weighted"])
def test_learners_converge_on_toy_task(name, selection):
    task = ToyTask()
    n_runs = 8
    learners = [ppssa_learners.make(name, n_behaviors=3, seed=s, selection=selection) for s in range(n_runs)]
    result = run_learning(task, learners, np.zeros((n_runs, 60), dtype=np.int64))
    finals = [learner.greedy() for learner in learners]
    assert finals == [TOY_BEST] * n_runs, finals
    np.testing.assert_array_equal(result.greedy[:, -10:], np.broadcast_to(TOY_BEST, (n_runs, 10, 3)))
    # most of the late proposals are T* itself (the rest are explorations around it)
    assert (result.chosen[:, -20:] == TOY_BEST).all(axis=-1).mean() > 0.6


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_manual_loop_through_the_meta_env_with_a_custom_task(name):
    env = ArchitectureSelectionEnv(task=ToyTask())
    assert env.action_space.n == 6
    learner = ppssa_learners.make(name, n_behaviors=3, seed=0)
    env.reset(seed=0)
    for _ in range(60):
        ordering = learner.propose()
        _, reward, _, _, info = env.step(encode(ordering, 3))
        assert info["architecture"] == ordering
        learner.learn(ordering, reward, info)
    assert learner.greedy() == TOY_BEST


# =========================================================================== save / load, seeding
def drive(learner, task, seeds):
    """Proposals, greedy orderings and rewards of a learner run on the given episode seeds."""
    log = []
    for seed in seeds:
        ordering = learner.propose()
        batch = task.run(np.array([ordering]), np.array([seed]))
        info = {"architecture": ordering, "trace": batch.trace(0)}
        learner.learn(ordering, float(batch.episode_reward[0]), info)
        log.append((ordering, learner.greedy(), float(batch.episode_reward[0])))
    return log


@pytest.fixture(scope="module")
def lifting():
    return LiftingTask(horizon=40)


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("selection", ["conditional", "pooled", "weighted"])
def test_saved_and_loaded_learner_continues_identically(name, selection, lifting):
    a = ppssa_learners.make(name, n_behaviors=5, seed=11, selection=selection, explore=0.5)
    drive(a, lifting, range(100, 112))
    state = pickle.loads(pickle.dumps(a.state_dict()))
    saved = copy.deepcopy(state)
    continued = drive(a, lifting, range(200, 215))
    np.testing.assert_array_equal(state["values"], saved["values"])  # the state is a snapshot
    b = ppssa_learners.make(name, n_behaviors=5, seed=999, selection="pooled" if selection != "pooled" else "weighted",
                            explore=0.1)
    b.load_state_dict(state)
    assert b.selection == selection and b.explore == 0.5 and b.episodes == 12
    assert drive(b, lifting, range(200, 215)) == continued
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.visits, b.visits)


def test_state_dict_of_a_wrong_learner_or_size_is_rejected():
    zo5 = ppssa_learners.make("zo", n_behaviors=5)
    fo5 = ppssa_learners.make("fo", n_behaviors=5)
    with pytest.raises(ValueError, match="'zo'"):
        fo5.load_state_dict(zo5.state_dict())
    with pytest.raises(ValueError, match="'fo'"):
        zo5.load_state_dict(fo5.state_dict())
    with pytest.raises(ValueError, match="n=5"):
        ppssa_learners.make("zo", n_behaviors=4).load_state_dict(zo5.state_dict())
    with pytest.raises(ValueError, match="m=3"):
        zo5.load_state_dict(ppssa_learners.make("zo", n_behaviors=5, n_layers=3).state_dict())
    state = zo5.state_dict()
    state["values"] = np.zeros((5, 6))
    with pytest.raises(ValueError, match="values"):
        ppssa_learners.make("zo", n_behaviors=5).load_state_dict(state)


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_seeded_learners_identical(name, lifting):
    one = ppssa_learners.make(name, n_behaviors=5, seed=42, explore=0.5)
    two = ppssa_learners.make(name, n_behaviors=5, seed=42, explore=0.5)
    assert drive(one, lifting, range(20)) == drive(two, lifting, range(20))
    np.testing.assert_array_equal(one.values, two.values)
    other = ppssa_learners.make(name, n_behaviors=5, seed=43, explore=0.5)
    assert [p for p, _, _ in drive(other, lifting, range(20))] != [p for p, _, _ in drive(
        ppssa_learners.make(name, n_behaviors=5, seed=42, explore=0.5), lifting, range(20))]


def test_harness_runs_are_seeded(lifting):
    def run():
        learners = [ppssa_learners.make(n, n_behaviors=5, seed=s) for n in ("zo", "fo") for s in (0, 1)]
        return run_learning(lifting, learners, np.arange(4 * 6).reshape(4, 6) + 500)

    a, b = run(), run()
    np.testing.assert_array_equal(a.chosen, b.chosen)
    np.testing.assert_array_equal(a.greedy, b.greedy)
    np.testing.assert_array_equal(a.rewards, b.rewards)


# =========================================================================== bad input
@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("option, value", [
    ("alpha0", -0.1), ("alpha0", float("nan")), ("alpha0", 0.0), ("alpha0", float("inf")), ("alpha0", "0.1"),
    ("decay", -0.5), ("decay", float("nan")),
    ("explore", -0.01), ("explore", 1.01), ("explore", float("nan")),
    ("schedule", "harmonic"), ("selection", "softmax"), ("initial_value", float("nan")),
])
def test_bad_options_rejected(name, option, value):
    with pytest.raises(ValueError, match=option):
        ppssa_learners.make(name, n_behaviors=5, **{option: value})


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("m", [0, 6, -2])
def test_bad_n_layers_rejected(name, m):
    with pytest.raises(ValueError, match="n_layers"):
        ppssa_learners.make(name, n_behaviors=5, n_layers=m)


@pytest.fixture
def fresh():
    return ppssa_learners.make("fo", n_behaviors=3, seed=0, alpha0=0.5)


def assert_untouched(learner):
    assert learner.episodes == 0 and learner.visits.sum() == 0 and not learner.values.any()
    assert learner.stats.layer_counts.sum() == 0


def test_learn_ordering_must_match_info_architecture(fresh):
    info = hand_info()
    with pytest.raises(ValueError, match=r"\(2, 1, 0\).*\(1, 2, 0\)"):
        fresh.learn((2, 1, 0), 0.0, info)
    assert_untouched(fresh)


def test_learn_trace_must_match_the_ordering(fresh):
    info = hand_info()
    del info["architecture"]  # only the trace can tell
    with pytest.raises(ValueError, match="does not match"):
        fresh.learn((2, 1, 0), 0.0, info)
    info = hand_info()
    info["trace"]["controlling"] = info["trace"]["controlling"].copy()
    info["trace"]["controlling"][2, 0] = 0  # B1 (layer 0) is not active at t2 r0
    with pytest.raises(ValueError, match="does not match"):
        fresh.learn(HAND_ORDERING, 0.0, info)
    assert_untouched(fresh)


def test_learn_trace_next_active_must_match_the_ordering(fresh):
    info = hand_info()
    info["trace"]["next_active"] = info["trace"]["next_active"].copy()
    info["trace"]["next_active"][0, 0] = 2  # at t0 r0 the next active layer is 1 (B2), not 2
    with pytest.raises(ValueError):
        fresh.learn(HAND_ORDERING, 0.0, info)


@pytest.mark.parametrize("reward", [float("nan"), float("inf"), "1.0", None])
def test_learn_rejects_a_bad_reward(fresh, reward):
    with pytest.raises(ValueError, match="reward"):
        fresh.learn(HAND_ORDERING, reward, hand_info())
    assert_untouched(fresh)


def test_learn_rejects_nan_in_the_trace_rewards(fresh):
    info = hand_info()
    info["trace"]["reward"] = info["trace"]["reward"].copy()
    info["trace"]["reward"][1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fresh.learn(HAND_ORDERING, 0.0, info)
    assert_untouched(fresh)


def test_learn_rejects_malformed_traces(fresh):
    with pytest.raises(ValueError, match="trace"):
        fresh.learn(HAND_ORDERING, 0.0, {"architecture": HAND_ORDERING})
    info = hand_info()
    del info["trace"]["next_active"]
    with pytest.raises(ValueError, match="next_active"):
        fresh.learn(HAND_ORDERING, 0.0, info)
    info = hand_info()
    info["trace"]["reward"] = info["trace"]["reward"][:, :1]
    with pytest.raises(ValueError, match="reward"):
        fresh.learn(HAND_ORDERING, 0.0, info)
    info = hand_info()
    info["trace"]["active"] = info["trace"]["active"][..., :2]
    with pytest.raises(ValueError, match="active"):
        fresh.learn(HAND_ORDERING, 0.0, info)
    with pytest.raises(ValueError, match="repeat"):
        fresh.learn((1, 1, 0), 0.0, hand_info())
    with pytest.raises(ValueError, match="layers"):
        fresh.learn((1, 2), 0.0, hand_info())
    assert_untouched(fresh)


def test_trace_from_mapping_validates_once():
    info = hand_info()
    info["trace"]["next_active"] = info["trace"]["next_active"].copy()
    info["trace"]["next_active"][0, 0] = 3
    with pytest.raises(ValueError, match="next_active"):
        Trace.from_mapping(HAND_ORDERING, info["trace"])
    checked = Trace.from_mapping(HAND_ORDERING, hand_info()["trace"])
    assert checked.active.dtype == bool and checked.controlling.dtype == np.int64
    assert not checked.reward.flags.writeable
    assert math.isclose(checked.reward.sum(), np.sum(HAND_REWARD))
    assert Trace.from_mapping(HAND_ORDERING, checked) is checked  # a Trace is not checked again

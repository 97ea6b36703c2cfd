"""The trace learner (``ppssa_learners.trace.learner``): decomposed values, the score weights,
exact counterfactual returns, the returns guard, ties, relabelling, seeding and save/load."""

from __future__ import annotations

import copy
import itertools
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppssa_learners
from ppssa_learners.common.loop import run_learning
from ppssa_envs.core.orderings import all_orderings, encode
from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.synthetic.paper_shapes import SyntheticTask
from ppssa_envs.core.task import EpisodeBatch
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.scores import fo_weighted_scores, zo_conditional_scores as zo_weighted_scores
from ppssa_learners.common.search import neighbours
from ppssa_learners.common.scores import direct_scores, score_weights
from ppssa_learners.trace.learner import TraceLearner


# =========================================================================== helpers
def drive(learner, task, seeds):
    """(proposal, greedy, reward) per episode of a learner run on the given episode seeds."""
    log = []
    for seed in seeds:
        ordering = learner.propose()
        batch = task.run(np.array([ordering]), np.array([seed]))
        learner.learn(ordering, float(batch.episode_reward[0]), {"architecture": ordering, "trace": batch.trace(0)})
        log.append((ordering, learner.greedy(), float(batch.episode_reward[0])))
    return log


class RelabelledTask:
    """``task`` with its behaviours renumbered: behaviour ``j`` here is ``perm[j]`` there."""

    def __init__(self, task, perm):
        self.task, self.perm = task, np.asarray(perm)
        self.n_behaviors, self.n_robots = task.n_behaviors, task.n_robots
        self.name = f"relabelled-{task.name}"

    def run(self, orderings, seeds, record="trace"):
        batch = self.task.run(self.perm[np.asarray(orderings)], seeds, record=record)
        active = None if batch.active is None else batch.active[..., self.perm]  # column j = old perm[j]
        return EpisodeBatch(orderings=np.argsort(self.perm)[batch.orderings], episode_reward=batch.episode_reward,
                            n_steps=batch.n_steps, active=active, controlling=batch.controlling,
                            next_active=batch.next_active, reward=batch.reward, lost_reward=batch.lost_reward)


def brute_conditional(values, patterns, probs, ordering):
    """(22) with P(L_i controls | T) by definition, one ordering."""
    m = len(ordering)
    layer_p = np.zeros(m)
    for pattern, p in zip(patterns, probs):
        layers = [i for i, b in enumerate(ordering) if pattern[b]]
        if layers:
            layer_p[layers[0]] += p
    return sum(layer_p[i] * (values[ordering[i], 0] + sum(values[ordering[i], ordering[q] + 1] for q in range(i + 1, m)))
               for i in range(m))


@pytest.fixture(scope="module")
def lifting():
    return LiftingTask(horizon=60)


# =========================================================================== interface
def test_registered_and_made_by_name():
    learner = ppssa_learners.make("trace", n_behaviors=5, seed=0)
    assert isinstance(learner, TraceLearner) and learner.uses_trace
    assert len(learner.propose()) == 5 and len(learner.greedy()) == 5


@pytest.mark.parametrize("option, value, error", [
    ("form", "pooled", ValueError), ("selection", "pooled", ValueError), ("selection", "pool", ValueError),
    ("table", "so", ValueError), ("search", "dp", ValueError), ("guard", 1, TypeError),
    ("thompson_scale", -1.0, ValueError), ("uniform0", 1.5, ValueError), ("confidence", 0.0, ValueError),
    ("sd_floor", float("nan"), ValueError),
])
def test_bad_options_rejected(option, value, error):
    with pytest.raises(error, match=option):
        TraceLearner(5, seed=0, **{option: value})


def test_learn_needs_the_trace_of_that_ordering(lifting):
    learner = TraceLearner(5, seed=0)
    batch = lifting.run(np.array([(0, 1, 2, 3, 4)]), np.array([3]))
    with pytest.raises(ValueError, match="trace"):
        learner.learn((0, 1, 2, 3, 4), float(batch.episode_reward[0]), {"architecture": (0, 1, 2, 3, 4)})
    with pytest.raises(ValueError, match="does not match"):
        learner.learn((4, 3, 2, 1, 0), 0.0, {"trace": batch.trace(0)})


# =========================================================================== values and scores
def test_values_are_sample_means_of_the_records():
    """One robot, 2 behaviours: steps with both active and with B0 alone; lost steps repeat the
    slip step's entry."""
    active = np.array([[[1, 1]], [[1, 0]], [[1, 1]]], dtype=bool)  # (t, r, n)
    ordering = (1, 0)
    ctrl, nxt = arbitrate(active, np.array(ordering))
    trace = {"active": active, "controlling": ctrl, "next_active": nxt,
             "reward": np.array([[1.0], [2.0], [4.0]]), "lost_reward": np.array([-1.0, -3.0])}
    learner = TraceLearner(2, seed=0)
    learner.learn(ordering, 0.5, {"architecture": ordering, "trace": trace})
    values = learner.values()
    # B1 controls with B0 next at steps 0 and 2, and for the two lost steps: (1 + 4 - 1 - 3) / 4
    assert values[1, 1] == pytest.approx(0.25)
    assert values[0, 0] == pytest.approx(2.0)  # B0 alone at step 1
    assert learner.record_count[1, 1] == 4 and learner.record_count[0, 0] == 1
    assert values[0, 2] == 0 and values[1, 0] == 0  # never credited


def test_zo_form_credits_layer_and_behaviour():
    active = np.array([[[1, 1]], [[1, 0]]], dtype=bool)
    ordering = (1, 0)
    ctrl, nxt = arbitrate(active, np.array(ordering))
    trace = {"active": active, "controlling": ctrl, "next_active": nxt, "reward": np.array([[1.0], [3.0]]),
             "lost_reward": np.zeros(0)}
    learner = TraceLearner(2, seed=0, table="zo")
    learner.learn(ordering, 2.0, {"architecture": ordering, "trace": trace})
    np.testing.assert_array_equal(learner.values(), [[0.0, 1.0], [3.0, 0.0]])  # V[layer, behaviour] (13)


@pytest.mark.parametrize("form, table, selection", [("conditional", "fo", "conditional"),
                                                    ("weighted", "fo", "weighted"), ("zo", "zo", "conditional")])
def test_the_former_form_option_is_a_deprecated_alias(lifting, form, table, selection):
    with pytest.warns(DeprecationWarning, match=f"table={table!r}, selection={selection!r}"):
        old = TraceLearner(5, seed=3, form=form)
    new = TraceLearner(5, seed=3, table=table, selection=selection)
    assert (old.table, old.selection, old.rule) == (new.table, new.selection, new.rule)
    drive(old, lifting, range(6))
    drive(new, lifting, range(6))
    assert old.greedy() == new.greedy() and np.array_equal(old.values(), new.values())


def test_a_state_saved_with_the_former_form_option_loads(lifting):
    learner = TraceLearner(5, seed=1, table="zo")
    drive(learner, lifting, range(4))
    state = learner.state_dict()
    assert state["options"]["table"] == "zo" and "form" not in state["options"]
    options = {k: v for k, v in state["options"].items() if k not in ("table", "selection")}
    old_state = {**state, "options": {**options, "form": "zo"}}
    restored = TraceLearner(5, seed=9, table="zo")
    with pytest.warns(DeprecationWarning):
        restored.load_state_dict(old_state)
    assert (restored.table, restored.selection, restored.rule) == ("zo", "conditional", "zo_conditional")
    assert restored.propose() == learner.propose()


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 5), st.integers(0, 2**31 - 1))
def test_score_weights_match_their_definitions(n, seed):
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(n, n + 1))
    patterns = rng.random((7, n)) < 0.5
    probs = rng.dirichlet(np.ones(7))
    orderings = all_orderings(n)
    conditional = score_weights(orderings, patterns, probs, n, "fo_conditional") @ values.ravel()
    expected = [brute_conditional(values, patterns, probs, tuple(t)) for t in orderings]
    np.testing.assert_allclose(conditional, expected, atol=1e-12)
    weighted = score_weights(orderings, patterns, probs, n, "fo_weighted") @ values.ravel()
    np.testing.assert_allclose(weighted, fo_weighted_scores(values, patterns, probs, orderings), atol=1e-12)
    zo_values = rng.normal(size=(n, n))
    zo = score_weights(orderings, patterns, probs, n, "zo_conditional") @ zo_values.ravel()
    np.testing.assert_allclose(zo, zo_weighted_scores(zo_values, patterns, probs, orderings), atol=1e-12)


@pytest.mark.parametrize("options", [{}, {"selection": "weighted"}, {"table": "zo"}])
@pytest.mark.parametrize("n, m", [(5, 5), (4, 2), (6, 6)])
def test_the_kept_score_weights_are_score_weights_bit_for_bit(lifting, options, n, m):
    """The learner builds W from its per-pattern arbitration and one scatter
    (``TraceLearner._score_weights``), not by :func:`score_weights`: the two are equal bit for bit
    at every episode (the same float operations in the same order), with patterns arriving in
    any order."""
    task = lifting if n == 5 else SyntheticTask(n_behaviors=n, n_layers=m, shape="fo", instance_seed=1)
    learner = TraceLearner(n, m, seed=2, **options)
    for seed in range(25):
        ordering = learner.propose()
        batch = task.run(np.array([ordering]), np.array([seed]))
        learner.learn(ordering, float(batch.episode_reward[0]), {"architecture": ordering, "trace": batch.trace(0)})
        patterns, probs = learner.stats.patterns()
        expected = score_weights(learner.candidates, patterns, probs, n, learner.rule)
        assert np.array_equal(learner._score_weights(), expected), seed
        assert learner._score_weights().tobytes() == expected.tobytes()


def test_the_weights_check_catches_a_reordered_sum(monkeypatch, lifting):
    """Mutant: the weighted rule's p(s) added to each cell in reverse pattern order — equal to
    rounding, not bit for bit; the check above must see it."""
    learner = TraceLearner(5, seed=2, selection="weighted")
    drive(learner, lifting, range(25))
    keys, counts = learner.stats.pattern_keys, learner.stats.pattern_counts
    learner.stats.pattern_keys, learner.stats.pattern_counts = keys[::-1].copy(), counts[::-1].copy()
    reordered = learner._score_weights()
    learner.stats.pattern_keys, learner.stats.pattern_counts = keys, counts
    patterns, probs = learner.stats.patterns()
    expected = score_weights(learner.candidates, patterns, probs, 5, learner.rule)
    np.testing.assert_allclose(reordered, expected, rtol=1e-12)
    assert not np.array_equal(reordered, expected)


def test_the_pattern_counts_are_activation_stats_add(lifting):
    """learn() counts the patterns itself (once for the stats and the returns): the same stats
    as ActivationStats.add fed every record, each lost step one more record of the slip step's;
    lifting episodes slip, so lost steps are among them."""
    from ppssa_learners.common.activation_stats import ActivationStats

    learner, reference, lost = TraceLearner(5, seed=4), ActivationStats(5, 5), 0
    for seed in range(40):
        ordering = learner.propose()
        batch = lifting.run(np.array([ordering]), np.array([seed]))
        trace = batch.trace(0)
        learner.learn(ordering, float(batch.episode_reward[0]), {"architecture": ordering, "trace": trace})
        repeat = trace.lost_reward.size
        lost += repeat > 0
        reference.add(np.concatenate([trace.active, np.repeat(trace.active[-1:], repeat, axis=0)]),
                      np.concatenate([trace.controlling, np.repeat(trace.controlling[-1:], repeat, axis=0)]))
        for key, value in reference.state().items():
            np.testing.assert_array_equal(learner.stats.state()[key], value)
    assert lost >= 3


# =========================================================================== exact counterfactuals
@settings(max_examples=6, deadline=None)
@given(st.permutations(range(5)), st.integers(0, 2**40))
def test_orderings_that_agree_with_an_episode_earn_exactly_its_reward(ordering, seed):
    task = LiftingTask()
    learner = TraceLearner(5, seed=0)
    drive_one = task.run(np.array([ordering]), np.array([seed]))
    learner.learn(tuple(ordering), float(drive_one.episode_reward[0]),
                  {"architecture": tuple(ordering), "trace": drive_one.trace(0)})
    agree = learner.group_agrees[0]
    assert agree[encode(tuple(ordering), 5)]
    orderings = learner.candidates
    rewards = task.run(orderings, np.full(len(orderings), seed), record="none").episode_reward
    np.testing.assert_array_equal(rewards[agree], drive_one.episode_reward[0])  # exactly, bit for bit
    assert learner.pooled_returns()[agree, 0].tolist() == [1.0] * int(agree.sum())
    assert (learner.pooled_returns()[~agree, 0] == 0).all()


def test_a_group_stops_sharing_once_an_episode_disagrees(lifting):
    learner = TraceLearner(5, seed=0)
    hand = (2, 4, 3, 1, 0)
    drive_seeds = range(40)
    for seed in drive_seeds:
        batch = lifting.run(np.array([hand]), np.array([seed]))
        learner.learn(hand, float(batch.episode_reward[0]), {"architecture": hand, "trace": batch.trace(0)})
    agree = learner.group_agrees[0]
    rewards = lifting.run(np.repeat(learner.candidates, len(drive_seeds), axis=0),
                          np.tile(np.array(drive_seeds), len(learner.candidates)), record="none").episode_reward
    same = (rewards.reshape(len(learner.candidates), -1) == rewards.reshape(len(learner.candidates), -1)[
        encode(hand, 5)]).all(axis=1)
    # every ordering that inherits the group's returns earned exactly them on all 40 episodes
    assert (same[agree]).all() and agree.sum() >= 2
    np.testing.assert_array_equal(learner.pooled_returns()[agree], np.broadcast_to(learner.group_moments[0], (agree.sum(), 3)))


# =========================================================================== the guard (consistency)
class MisleadingTask:
    """Two behaviours, both always active: the top layer controls every step. The trace's
    per-step rewards favour B0 on top (1 against 0), but the episode reward — what the team
    actually earns — favours B1 on top (0.8 against 0.2, plus noise). A decomposition alone is
    trapped on (0, 1); returns are not."""

    name, n_behaviors, n_robots, horizon = "misleading", 2, 1, 5

    def run(self, orderings, seeds, record="trace"):
        orderings = np.atleast_2d(np.asarray(orderings, dtype=np.int64))
        b = orderings.shape[0]
        active = np.ones((b, self.horizon, 1, 2), dtype=bool)
        ctrl, nxt = arbitrate(active, orderings)
        top = orderings[:, 0]
        noise = np.array([np.random.default_rng(int(s)).normal(0, 0.3) for s in seeds])
        return EpisodeBatch(orderings=orderings[:, None, :], episode_reward=np.where(top == 1, 0.8, 0.2) + noise,
                            n_steps=np.full(b, self.horizon), active=active, controlling=ctrl, next_active=nxt,
                            reward=np.broadcast_to(np.where(top == 0, 1.0, 0.0)[:, None, None], (b, self.horizon, 1)))


@pytest.mark.parametrize("guard, expected", [(True, (1, 0)), (False, (0, 1))])
def test_returns_guard_overrides_a_biased_decomposition(guard, expected):
    runs = 6
    learners = [TraceLearner(2, seed=s, guard=guard, uniform0=0.3) for s in range(runs)]
    seeds = np.arange(runs * 300).reshape(runs, 300)
    result = run_learning(MisleadingTask(), learners, seeds)
    assert [learner.greedy() for learner in learners] == [expected] * runs
    if guard:
        assert all(learner.ruled_out()[encode((0, 1), 2)] for learner in learners)
        assert (result.greedy[:, -50:] == expected).all()


# =========================================================================== ties, relabelling
def test_ties_are_broken_uniformly_not_by_index():
    firsts = [encode(TraceLearner(5, seed=s).greedy(), 5) for s in range(600)]
    counts = np.bincount(firsts, minlength=120)
    assert (counts > 0).sum() > 100  # 600 uniform draws over 120 orderings: ~119 distinct expected
    assert counts.max() <= 16 and counts[0] <= 16  # no favourite, least of all the lowest index


def test_greedy_keeps_its_ordering_among_exact_ties(lifting):
    learner = TraceLearner(5, seed=3)
    drive(learner, lifting, range(3))
    first = learner.greedy()
    learner._greedy_valid = False  # recompute on unchanged tables
    assert learner.greedy() == first


def _final_values(task, perm, runs=24, episodes=12):
    """True-ish value (mean over 24 common episodes) of each run's final greedy ordering, mapped
    back to the original labels."""
    relabelled = RelabelledTask(task, perm)
    learners = [TraceLearner(task.n_behaviors, seed=1000 + s) for s in range(runs)]
    seeds = np.arange(runs * episodes).reshape(runs, episodes) + 7
    run_learning(relabelled, learners, seeds)
    finals = np.array([np.asarray(perm)[list(learner.greedy())] for learner in learners])
    check = np.arange(24) + 10_000
    rewards = task.run(np.repeat(finals, check.size, axis=0), np.tile(check, runs), record="none").episode_reward
    return rewards.reshape(runs, -1).mean(axis=1)


@pytest.mark.parametrize("task", [LiftingTask(horizon=80), SyntheticTask(5, instance_seed=2, shape="fo", horizon=10)],
                         ids=["lifting", "synthetic"])
def test_results_are_invariant_to_a_relabelling_of_the_behaviours(task):
    n = task.n_behaviors
    identity = _final_values(task, np.arange(n))
    relabelled = _final_values(task, np.random.default_rng(5).permutation(n))
    gap = abs(identity.mean() - relabelled.mean())
    se = np.sqrt(identity.var(ddof=1) / identity.size + relabelled.var(ddof=1) / relabelled.size)
    assert gap <= 3 * se + 1e-9, (identity.mean(), relabelled.mean(), se)


# =========================================================================== seeding, save / load, search
def test_seeded_runs_are_identical(lifting):
    logs = [drive(TraceLearner(5, seed=21), lifting, range(50, 62)) for _ in range(2)]
    assert logs[0] == logs[1]
    assert drive(TraceLearner(5, seed=22), lifting, range(50, 62)) != logs[0]


@pytest.mark.parametrize("n, search", [(5, "auto"), (5, "local")])
def test_saved_and_loaded_learner_continues_identically(n, search, lifting):
    a = TraceLearner(n, seed=11, search=search, uniform0=0.3)
    drive(a, lifting, range(100, 110))
    state = pickle.loads(pickle.dumps(a.state_dict()))
    saved = copy.deepcopy(state)
    continued = drive(a, lifting, range(200, 210))
    np.testing.assert_array_equal(state["record_sum"], saved["record_sum"])  # the state is a snapshot
    b = TraceLearner(n, seed=999, search=search)
    b.load_state_dict(state)
    assert b.uniform0 == 0.3 and b.episodes == 10
    assert drive(b, lifting, range(200, 210)) == continued


def test_state_of_another_learner_is_rejected():
    with pytest.raises(ValueError, match="learner"):
        TraceLearner(5, seed=0).load_state_dict(ppssa_learners.make("fo", n_behaviors=5, seed=0).state_dict())


def test_local_search_ends_in_a_local_optimum_and_scales_past_enumeration():
    task = SyntheticTask(10, instance_seed=1, shape="fo", horizon=10)
    learner = TraceLearner(10, seed=0)
    assert learner.candidates is None  # 10! orderings: no enumeration
    run_learning(task, [learner], np.arange(8)[None, :])
    best = np.array(learner.greedy())
    moved, _, _ = neighbours(best, 10)
    assert learner.scores(moved).max() <= learner.scores(best[None])[0] + 1e-9


def test_local_search_finds_the_enumerated_optimum_on_small_tasks(lifting):
    for seed in range(4):
        learner = TraceLearner(5, seed=seed)
        drive(learner, lifting, range(seed * 10, seed * 10 + 8))
        found = learner._local_search(learner.values(), None)
        assert learner.scores(np.array([found]))[0] == pytest.approx(learner.scores().max())


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 6), st.sampled_from(["fo_conditional", "fo_weighted", "zo_conditional"]),
       st.integers(0, 2**31 - 1))
def test_direct_scores_equal_the_weights(n, form, seed):
    rng = np.random.default_rng(seed)
    patterns = rng.random((9, n)) < 0.4
    probs = rng.dirichlet(np.ones(9))
    for m in range(1, n + 1):
        values = rng.normal(size=(m, n) if form == "zo_conditional" else (n, n + 1))
        orderings = np.array([rng.permutation(n)[:m] for _ in range(5)])
        np.testing.assert_allclose(direct_scores(orderings, patterns, probs, values, form),
                                   score_weights(orderings, patterns, probs, n, form) @ values.ravel(), atol=1e-12)


def test_large_n_pooling_equals_the_enumerated_one(lifting):
    """The on-demand agreement test (used when n is too large to enumerate) pools exactly what
    arbitrating every stored pattern under every ordering gives."""
    learner = TraceLearner(5, seed=4, search="local")
    assert learner.candidates is None
    drive(learner, lifting, range(300, 316))
    candidates = all_orderings(5)
    agree = np.ones((len(learner.group_keys), len(candidates)), dtype=bool)
    for g in range(len(learner.group_keys)):
        rows = learner.seen_groups == g
        patterns = learner.seen_patterns[rows]
        ctrl, _ = arbitrate(np.broadcast_to(patterns, (len(candidates),) + patterns.shape), candidates)
        chosen = np.where(ctrl >= 0, np.take_along_axis(candidates, np.maximum(ctrl, 0), axis=1), -1)
        agree[g] = (chosen == learner.seen_behaviours[rows]).all(axis=1)
    np.testing.assert_array_equal(learner.pooled_returns(candidates), agree.T.astype(float) @ learner.group_moments)
    played = [encode(k, 5) for k in learner.group_keys]
    assert agree[np.arange(len(played)), played].all()  # each played ordering agrees with its own episodes

"""The semi-bandits from the literature (CUCB, CTS, CascadeKL-UCB): registry, learning on small
synthetic worlds, bit-for-bit reproducibility, state round trips, reward-transform invariance."""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.core.wrappers import ScaledTask, ShiftedTask
from ppssa_envs.synthetic.paper_shapes import SyntheticTask
from ppssa_learners.decomposition.semi_bandits import CascadeKLUCB, SemiBandit
from ppssa_learners.common.loop import episode_seed_table, run_learning

TABLE_LEARNERS = ["cucb-zo", "cucb-fo", "cts-zo", "cts-fo"]
ALL = TABLE_LEARNERS + ["cascade-klucb"]


def run(task, name, seeds=(0, 1, 2), episodes=60, **options):
    learners = [ppssa_learners.make(name, n_behaviors=task.n_behaviors, seed=s, **options) for s in seeds]
    return run_learning(task, learners, episode_seed_table(7, len(seeds), episodes))


def test_registered_as_semi_bandits_that_read_the_trace():
    assert set(ppssa_learners.available("semi-bandit")) == set(ALL)
    for name in ALL:
        spec = ppssa_learners.spec(name)
        assert spec.group == "semi-bandit" and spec.uses_trace and not spec.needs_budget and spec.extra is None
        learner = ppssa_learners.make(name, n_behaviors=5, seed=0)
        assert learner.name == name and learner.uses_trace
        assert len(learner.propose()) == 5 and len(learner.greedy()) == 5
    assert "Chen, Wang & Yuan" in ppssa_learners.spec("cucb-zo").description
    assert "Wang & Chen" in ppssa_learners.spec("cts-fo").description
    assert "Kveton" in ppssa_learners.spec("cascade-klucb").description


@pytest.mark.parametrize("name, shape", [("cucb-zo", "zo"), ("cts-zo", "zo"), ("cucb-fo", "fo"), ("cts-fo", "fo")])
def test_learns_the_exact_best_ordering_of_its_own_shape(name, shape):
    task = SyntheticTask(n_behaviors=4, shape=shape, instance_seed=2, noise=0.3, horizon=20)
    best, value = task.best()
    result = run(task, name, episodes=200)
    final = task.value(result.greedy[:, -1])
    assert (value - final <= 0.01 * abs(value) + 1e-12).all(), (best, result.greedy[:, -1], value - final)
    # the first proposals explore: more than one ordering is tried
    assert len({tuple(o) for o in result.chosen[0, :30]}) > 3


def test_cascade_klucb_finds_the_most_often_active_set_in_a_cascade_world():
    # step reward 1 when a layer is active, 0 idle: the cascade model; best 2 of 6 = the two
    # most often active behaviours
    probs = [0.1, 0.5, 0.2, 0.45, 0.15, 0.3]
    task = SyntheticTask(n_behaviors=6, n_layers=2, activation_probs=probs, means=np.ones((6, 6)), noise=0.0,
                         horizon=20)
    learners = [ppssa_learners.make("cascade-klucb", n_behaviors=6, n_layers=2, seed=s) for s in range(3)]
    result = run_learning(task, learners, episode_seed_table(3, 3, 150))
    for greedy in result.greedy[:, -1]:
        assert set(greedy.tolist()) == {1, 3}
    best, value = task.best()
    assert set(best) == {1, 3}
    np.testing.assert_allclose(task.value(result.greedy[:, -1]), value)
    # the learner's estimates are the activation frequencies it observed through the cascade
    learner = result.learners[0]
    observed = learner.observations > 50
    np.testing.assert_allclose(learner.attraction()[observed], np.array(probs)[observed], atol=0.1)


@pytest.mark.parametrize("name", ALL)
def test_seeded_runs_are_reproducible_bit_for_bit(name):
    task = SyntheticTask(n_behaviors=5, shape="fo", instance_seed=4, noise=0.5, horizon=10)
    first, second = run(task, name, episodes=25), run(task, name, episodes=25)
    assert np.array_equal(first.chosen, second.chosen) and np.array_equal(first.greedy, second.greedy)
    assert np.array_equal(first.rewards, second.rewards)


def test_thompson_draws_depend_on_the_seed():
    task = SyntheticTask(n_behaviors=5, shape="fo", instance_seed=4, noise=0.5, horizon=10)
    result = run(task, "cts-fo", seeds=(0, 1), episodes=25)
    assert not np.array_equal(result.chosen[0], result.chosen[1])


@pytest.mark.parametrize("name", ALL)
def test_state_dict_round_trip_continues_identically(name):
    task = SyntheticTask(n_behaviors=5, shape="zo", instance_seed=1, noise=0.5, horizon=10)
    seeds = episode_seed_table(5, 1, 40)[0]
    learner = ppssa_learners.make(name, n_behaviors=5, seed=3)
    for e in range(20):
        ordering = learner.propose()
        batch = task.run(np.array([ordering]), seeds[e:e + 1])
        learner.learn(ordering, float(batch.episode_reward[0]), batch.info(0))
    copy = ppssa_learners.make(name, n_behaviors=5, seed=99)
    copy.load_state_dict(learner.state_dict())
    assert copy.greedy() == learner.greedy()
    for e in range(20, 40):
        ordering = learner.propose()
        assert copy.propose() == ordering
        batch = task.run(np.array([ordering]), seeds[e:e + 1])
        for each in (learner, copy):
            each.learn(ordering, float(batch.episode_reward[0]), batch.info(0))
        assert copy.greedy() == learner.greedy()


def test_a_corrupt_state_is_rejected_and_changes_nothing():
    learner = ppssa_learners.make("cucb-zo", n_behaviors=4, seed=0)
    state = learner.state_dict()
    for key, value, match in [("reward_m2", -1.0, "reward_m2"), ("reward_count", -3, "reward_count"),
                              ("options", {"c": -1.0}, "c must be")]:
        with pytest.raises(ValueError, match=match):
            learner.load_state_dict({**state, key: value})
    cascade = ppssa_learners.make("cascade-klucb", n_behaviors=4, seed=0)
    state = cascade.state_dict()
    with pytest.raises(ValueError, match="activations"):
        cascade.load_state_dict({**state, "activations": np.array([5, 0, 0, 0])})
    with pytest.raises(ValueError, match="priority"):
        cascade.load_state_dict({**state, "priority": np.array([0, 0, 1, 2])})
    assert cascade.observations.sum() == 0


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="c must be"):
        ppssa_learners.make("cucb-fo", n_behaviors=4, c=-0.5)
    with pytest.raises(ValueError, match="ties"):
        ppssa_learners.make("cascade-klucb", n_behaviors=4, ties="first")
    with pytest.raises(TypeError):
        ppssa_learners.make("cts-zo", n_behaviors=4, c=1.0)  # Thompson sampling has no radius


def _shift_and_scale_runs(name, episodes=40):
    # an always-active behaviour (p = 1), m = n: a shift changes no ordering's rank
    task = SyntheticTask(n_behaviors=5, shape="fo", instance_seed=6, noise=0.5, horizon=10,
                         activation_probs=[0.3, 0.2, 1.0, 0.5, 0.4])
    runs = [run(world, name, episodes=episodes) for world in (task, ShiftedTask(task, 2.0), ScaledTask(task, 7.5))]
    return [r.chosen for r in runs], [r.greedy for r in runs]


@pytest.mark.parametrize("name", ALL)
def test_proposals_are_invariant_to_a_shift_and_a_scaling_of_the_reward(name):
    chosen, greedy = _shift_and_scale_runs(name)
    for other in (1, 2):
        assert np.array_equal(chosen[0], chosen[other]) and np.array_equal(greedy[0], greedy[other])


def test_the_invariance_tests_catch_a_fixed_unit_and_a_zero_prior(monkeypatch):
    # mutant 1: the confidence radius in a fixed unit (sigma = 1) -> scaling changes the proposals
    monkeypatch.setattr(SemiBandit, "reward_std", property(lambda self: 1.0))
    chosen, _ = _shift_and_scale_runs("cucb-fo")
    assert not np.array_equal(chosen[0], chosen[2])
    monkeypatch.undo()
    # mutant 2: a cell never credited is worth 0 instead of the mean step reward -> a shift shows
    monkeypatch.setattr(SemiBandit, "shrunk_means", lambda self: self.values.copy())
    chosen, _ = _shift_and_scale_runs("cucb-fo")
    assert not np.array_equal(chosen[0], chosen[1])


def test_cascade_learner_reads_the_cascade_part_of_the_trace():
    learner = CascadeKLUCB(4, 3, seed=0)
    task = SyntheticTask(n_behaviors=4, n_layers=3, instance_seed=0, noise=0.0, horizon=5)
    batch = task.run(np.array([[2, 0, 1]]), np.array([11]))
    learner.learn((2, 0, 1), float(batch.episode_reward[0]), batch.info(0))
    ctrl = batch.controlling[0, :, 0]
    # behaviour 2 (top layer) is observed on every step, behaviour 3 (not placed) never
    assert learner.observations[2] == 5 and learner.observations[3] == 0
    assert learner.activations[2] == int((ctrl == 0).sum())
    assert learner.observations[0] == int((ctrl != 0).sum())
    assert learner.activations.sum() == int((ctrl >= 0).sum())


def test_the_default_oracle_enumerates_small_problems_and_runs_the_dp_beyond():
    assert ppssa_learners.make("cucb-zo", n_behaviors=6).search == "enumerate"
    assert ppssa_learners.make("cts-fo", n_behaviors=7).search == "exact"
    assert ppssa_learners.make("cts-fo", n_behaviors=12, n_layers=4).search == "exact"
    assert ppssa_learners.make("cucb-fo", n_behaviors=20).search == "auto"
    assert ppssa_learners.make("cucb-fo", n_behaviors=7, search="enumerate").search == "enumerate"
    learner = ppssa_learners.make("cts-fo", n_behaviors=7, seed=0)
    task = SyntheticTask(n_behaviors=7, shape="fo", instance_seed=0, horizon=10)
    result = run_learning(task, [learner], episode_seed_table(0, 1, 3))
    assert learner.last_selection == "dp" and result.greedy.shape == (1, 3, 7)
    with pytest.raises(ValueError, match="n_behaviors|integer"):
        ppssa_learners.make("cucb-zo", n_behaviors=5.5)

"""Plain bandits over the orderings: update rules, tie-breaking, state, options."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ppssa_learners
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_envs import decode, encode
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.baselines.bandits import MAX_ARMS, UCB1, EpsilonGreedy, GaussianThompson, OrderingBandit

BANDITS = ["random", "egreedy", "ucb1", "thompson"]


def arm(index: int, n: int = 5, m: int | None = None) -> tuple[int, ...]:
    return decode(index, n, m)


def test_registered_and_reward_only():
    for name in BANDITS:
        learner = ppssa_learners.make(name, n_behaviors=5, seed=0)
        assert isinstance(learner, OrderingBandit)
        assert learner.uses_trace is False
        assert learner.n_orderings == 120


def test_sample_means_and_greedy_among_played_arms():
    learner = ppssa_learners.make("random", n_behaviors=5, seed=0)
    learner.learn(arm(7), -1.0, None)
    learner.learn(arm(3), -0.5, {"architecture": arm(3)})
    learner.learn(arm(7), 0.5, None)
    means = learner.means()
    assert means[7] == pytest.approx(-0.25) and means[3] == pytest.approx(-0.5)
    assert np.isnan(means[0])
    assert learner.counts.sum() == 3 and learner.episodes == 3
    # unplayed arms (NaN) are never greedy, even though every played mean is negative
    assert learner.greedy() == arm(7)


def test_greedy_before_any_episode_follows_the_tie_rule():
    assert ppssa_learners.make("egreedy", n_behaviors=5, seed=0, ties="lowest").greedy() == arm(0)
    learner = ppssa_learners.make("egreedy", n_behaviors=5, seed=0)  # default: random ties
    assert learner.ties == "random"
    assert learner.greedy() == arm(int(np.argmin(learner.priority)))


def test_epsilon_greedy_update_rule():
    learner = EpsilonGreedy(5, seed=1, epsilon=0.0)
    learner.learn(arm(3), 1.0)
    learner.learn(arm(5), 0.5)
    assert all(learner.propose() == arm(3) for _ in range(5))
    learner.learn(arm(3), -1.0)  # mean of arm 3 drops to 0 < 0.5
    assert learner.propose() == arm(5)
    # epsilon = 1: always a uniformly random arm, whatever the means
    explorer = EpsilonGreedy(5, seed=2, epsilon=1.0)
    explorer.learn(arm(3), 1.0)
    assert len({explorer.propose() for _ in range(200)}) > 50


def test_epsilon_greedy_explores_at_rate_epsilon():
    learner = EpsilonGreedy(5, seed=3, epsilon=0.25)
    learner.learn(arm(10), 1.0)
    others = sum(learner.propose() != arm(10) for _ in range(4000))
    assert others / 4000 == pytest.approx(0.25 * 119 / 120, abs=0.03)


def test_ucb1_plays_every_arm_once_in_seeded_random_order_then_uses_the_index():
    learner = UCB1(3, n_layers=2, seed=4, c=0.5)  # 6 arms
    rewards = [0.1, 0.9, -0.3, 0.4, 0.2, 0.0]
    first = []
    for _ in range(6):
        ordering = learner.propose()
        first.append(encode(ordering, 3))
        learner.learn(ordering, rewards[encode(ordering, 3)])
    assert sorted(first) == list(range(6))
    assert first == list(learner.initial_order)
    assert first != list(range(6))  # random, not index order (for this seed)
    assert first == list(UCB1(3, n_layers=2, seed=4).initial_order)  # seeded
    # by hand: t = 6, every n = 1 -> index = reward + 0.5 * sqrt(2 ln 6)
    bonus = 0.5 * math.sqrt(2 * math.log(6))
    np.testing.assert_allclose(learner.scores(), np.array(rewards) + bonus)
    assert learner.propose() == arm(1, 3, 2)
    learner.learn(arm(1, 3, 2), -0.9)  # arm 1: mean 0, n = 2; t = 7
    expected = np.array(rewards) + 0.5 * np.sqrt(2 * math.log(7) / np.array([1, 2, 1, 1, 1, 1]))
    expected[1] = 0.0 + 0.5 * math.sqrt(2 * math.log(7) / 2)
    np.testing.assert_allclose(learner.scores(), expected)
    assert learner.propose() == arm(3, 3, 2)  # 0.4 + bonus(n=1) is now the highest


def test_ucb1_with_c_zero_is_greedy_after_the_first_round():
    learner = UCB1(3, n_layers=2, seed=0, c=0.0)
    for _ in range(6):
        ordering = learner.propose()
        learner.learn(ordering, float(encode(ordering, 3)))
    assert learner.propose() == arm(5, 3, 2)


def test_thompson_posterior_by_hand():
    learner = GaussianThompson(5, seed=0, prior_mean=0.0, prior_std=1.0, noise_std=0.5)
    learner.learn(arm(2), 1.0)
    learner.learn(arm(2), 0.0)
    mean, std = learner.posterior()
    # precision = 1/1 + 2/0.25 = 9; mean = (0 + 1/0.25) / 9 = 4/9; std = 1/3
    assert mean[2] == pytest.approx(4 / 9) and std[2] == pytest.approx(1 / 3)
    assert mean[0] == 0.0 and std[0] == 1.0  # the prior
    # a confident posterior well above the rest is (almost) always sampled highest
    sure = GaussianThompson(5, seed=1, prior_std=0.01, noise_std=0.01)
    for _ in range(50):
        sure.learn(arm(9), 0.5)
    assert all(sure.propose() == arm(9) for _ in range(20))


def test_tie_breaking_lowest_and_seeded_random():
    lowest = EpsilonGreedy(5, seed=0, epsilon=0.0, ties="lowest")
    for index in (40, 7, 90):
        lowest.learn(arm(index), 0.3)
    assert lowest.greedy() == arm(7) and lowest.propose() == arm(7)

    def random_winner(seed: int) -> tuple[int, ...]:
        learner = EpsilonGreedy(5, seed=seed, epsilon=0.0, ties="random")
        for index in (40, 7, 90):
            learner.learn(arm(index), 0.3)
        winner = learner.greedy()
        assert winner == arm(min((40, 7, 90), key=lambda a: learner.priority[a]))
        assert learner.propose() == winner  # the same rule for proposals
        assert learner.greedy() == winner  # and it consumes nothing
        return winner

    winners = [random_winner(seed) for seed in range(12)]
    assert winners[0] == random_winner(0)  # deterministic per seed
    assert len(set(winners)) > 1  # but not always the lowest index


def assert_in_step(a, b, episodes: int, rng: np.random.Generator, extra_greedy_calls: int = 0) -> None:
    """Drive two learners with the same rewards; they must propose and report the same."""
    for _ in range(episodes):
        oa, ob = a.propose(), b.propose()
        assert oa == ob
        reward = float(rng.normal())
        a.learn(oa, reward)
        b.learn(ob, reward)
        for _ in range(extra_greedy_calls):
            a.greedy()
        assert a.greedy() == b.greedy()


def test_greedy_does_not_consume_the_generator():
    a = ppssa_learners.make("thompson", n_behaviors=5, seed=5, ties="random")
    b = ppssa_learners.make("thompson", n_behaviors=5, seed=5, ties="random")
    assert_in_step(a, b, 30, np.random.default_rng(0), extra_greedy_calls=3)


@pytest.mark.parametrize("name", BANDITS)
@pytest.mark.parametrize("ties", ["lowest", "random"])
def test_state_round_trip_continues_identically(name, ties):
    rng = np.random.default_rng(1)
    learner = ppssa_learners.make(name, n_behaviors=5, seed=11, ties=ties)
    for _ in range(130):  # past UCB1's first round
        ordering = learner.propose()
        learner.learn(ordering, float(rng.normal()))
    state = learner.state_dict()
    clone = ppssa_learners.make(name, n_behaviors=5, seed=999)
    clone.load_state_dict(state)
    assert clone.options() == learner.options()
    assert_in_step(learner, clone, 40, rng)
    # the state is a copy: learning afterwards does not change it
    assert state["counts"].sum() == 130


def test_state_of_another_learner_is_refused():
    state = ppssa_learners.make("ucb1", n_behaviors=5, seed=0).state_dict()
    with pytest.raises(ValueError, match="ucb1"):
        ppssa_learners.make("thompson", n_behaviors=5, seed=0).load_state_dict(state)


@pytest.mark.parametrize("name, options, text", [
    ("egreedy", {"epsilon": float("nan")}, "epsilon.*nan"),
    ("egreedy", {"epsilon": 1.5}, "epsilon.*1.5"),
    ("egreedy", {"epsilon": -0.1}, "epsilon.*-0.1"),
    ("ucb1", {"c": -1.0}, "c must.*-1.0"),
    ("ucb1", {"c": float("inf")}, "c must.*inf"),
    ("thompson", {"prior_std": 0.0}, "prior_std.*0.0"),
    ("thompson", {"noise_std": -0.3}, "noise_std.*-0.3"),
    ("thompson", {"prior_mean": float("nan")}, "prior_mean.*nan"),
    ("random", {"ties": "first"}, "ties.*first"),
])
def test_bad_options(name, options, text):
    with pytest.raises(ValueError, match=text):
        ppssa_learners.make(name, n_behaviors=5, seed=0, **options)


def test_unknown_option_is_a_type_error():
    with pytest.raises(TypeError):
        ppssa_learners.make("ucb1", n_behaviors=5, seed=0, epsilon=0.1)


def test_bad_episodes():
    learner = ppssa_learners.make("ucb1", n_behaviors=5, seed=0)
    with pytest.raises(ValueError, match="reward"):
        learner.learn(arm(0), float("nan"))
    with pytest.raises(ValueError):
        learner.learn((0, 0, 1, 2, 3), 0.0)


def test_too_many_orderings_are_refused():
    with pytest.raises(ValueError, match=f"one arm per ordering.*362880.*{MAX_ARMS}"):
        ppssa_learners.make("ucb1", n_behaviors=9, seed=0)
    assert ppssa_learners.make("ucb1", n_behaviors=6, n_layers=3, seed=0).n_orderings == 120


@pytest.mark.parametrize("name", BANDITS)
def test_smoke_under_the_harness(name):
    task = LiftingTask(horizon=30)
    learners = [ppssa_learners.make(name, n_behaviors=5, seed=s) for s in range(2)]
    result = run_learning(task, learners, episode_seed_table(0, 2, 6))
    assert result.rewards.shape == (2, 6) and np.isfinite(result.rewards).all()
    for r, learner in enumerate(learners):
        assert learner.episodes == 6
        assert tuple(result.greedy[r, -1]) == learner.greedy()

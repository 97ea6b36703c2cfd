"""The outside worlds through BehaviorTask: cartpole, mountaincar, simple-spread (mpe2): registry,
the behaviours' tables, rewards, hand-designed orderings, errors, the ecosystem's checkers."""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ppssa_envs  # noqa: F401  (registers the tasks and the meta-env)
from ppssa_envs.core.task import TASKS, make_task
from ppssa_envs.worlds import cartpole, mountain_car, simple_spread


def test_registered_with_hand_designed_orderings_and_oracle_episodes():
    for name, module in [("cartpole", cartpole), ("mountaincar", mountain_car)]:
        task = make_task(name, horizon=20)
        assert name in TASKS and task.name == name and task.behavior_names == module.BEHAVIOR_NAMES
        assert task.hand_designed == module.HAND_DESIGNED and task.oracle_episodes >= 2
        assert task.controlling_sequence_reward is True
    assert "simple-spread" in TASKS


def test_cartpole_is_the_readme_example():
    task = make_task("cartpole", horizon=200)
    seeds = np.arange(8)
    hand = task.run(np.array([cartpole.HAND_DESIGNED] * 8), seeds)
    recenter_first = task.run(np.array([(cartpole.RECENTER, cartpole.CATCH_LEFT, cartpole.CATCH_RIGHT)] * 8), seeds)
    assert hand.episode_reward.mean() > 0.9 > 0.2 > recenter_first.episode_reward.mean()
    trace = hand.trace(0)
    assert set(np.unique(trace.reward)) == {1.0}  # every step reward is +1
    # the two catches are never active together, recenter always is
    assert not (trace.active[..., 0] & trace.active[..., 1]).any() and trace.active[..., 2].all()


def test_mountaincar_rewards_are_all_minus_one_and_the_flag_ends_the_episode():
    task = make_task("mountaincar")
    seeds = np.arange(4)
    hand = task.run(np.array([mountain_car.HAND_DESIGNED] * 4), seeds)
    assert hand.outcome["success"].all() and (hand.n_steps < 200).all()
    assert -1.0 < hand.episode_reward.max() < -0.3
    for b in range(4):
        assert set(np.unique(hand.trace(b).reward)) == {-1.0}
        np.testing.assert_allclose(hand.episode_reward[b], -hand.n_steps[b] / 200)
    coast_first = task.run(np.array([(4, 0, 1, 2, 3)] * 4), seeds)
    assert not coast_first.outcome["success"].any() and (coast_first.episode_reward == -1.0).all()


def test_bad_arguments_name_the_argument():
    for name, kwargs, match in [("cartpole", {"horizon": 501}, "horizon"), ("cartpole", {"threshold": -1.0}, "threshold"),
                                ("mountaincar", {"horizon": 0}, "horizon"),
                                ("mountaincar", {"wall_position": 2.0}, "wall_position")]:
        with pytest.raises(ValueError, match=match):
            make_task(name, **kwargs)


def test_the_meta_env_runs_a_world_and_passes_gymnasium_s_checker():
    env = gym.make("ppssa/ArchitectureSelection-v1", task="cartpole", horizon=30)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    _, reward, *_, info = env.step(env.unwrapped.encode_ordering(cartpole.HAND_DESIGNED))
    assert 0 < reward <= 1 and info["trace"].n_steps <= 30


def test_simple_spread_names_the_extra_when_mpe2_is_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "mpe2", None)  # import mpe2 now raises ImportError
    with pytest.raises(ImportError, match=r"ppssa\[mpe\]"):
        make_task("simple-spread")


def test_simple_spread_three_agents_five_behaviours():
    mpe2 = pytest.importorskip("mpe2")
    from pettingzoo.test import parallel_api_test

    assert mpe2.__version__ == simple_spread.MPE2_VERSION
    task = make_task("simple-spread", horizon=10)
    parallel_api_test(simple_spread.require_mpe2().parallel_env(N=3, max_cycles=10, continuous_actions=False),
                      num_cycles=10)
    assert task.n_robots == 3 and task.behavior_names == simple_spread.BEHAVIOR_NAMES
    assert task.oracle_episodes >= 2 and task.controlling_sequence_reward is True
    batch = task.run(np.array([simple_spread.HAND_DESIGNED, (4, 3, 2, 1, 0)]), np.array([1, 1]))
    assert batch.active.shape == (2, 10, 3, 5) and (batch.reward[:, :batch.n_steps.min()] < 0).all()
    assert batch.active[..., simple_spread.GO_NEAREST].all()
    assert batch.episode_reward[0] != batch.episode_reward[1]
    # go_nearest on top: every agent controlled by it, on every step
    assert (batch.controlling[1] == 0).all()
    again = task.run(np.array([simple_spread.HAND_DESIGNED]), np.array([1]))
    np.testing.assert_array_equal(again.reward[0], batch.reward[0])  # reset(seed) fixes the episode


def test_towards_moves_along_the_larger_component():
    d = np.array([[1.0, 0.2], [-1.0, 0.2], [0.1, 0.5], [0.1, -0.5]])
    assert simple_spread.towards(d).tolist() == [simple_spread.RIGHT, simple_spread.LEFT, simple_spread.UP,
                                                 simple_spread.DOWN]

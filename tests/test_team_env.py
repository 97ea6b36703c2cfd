"""``gymnasium.make("ppssa/Lifting-v1")``: the whole team as one Gymnasium env (joint action,
concatenated observation, team reward), beside the unchanged PettingZoo id."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env

import ppssa_envs
from ppssa_envs.lifting.team import TeamEnv

ID = "ppssa/Lifting-v1"


def test_the_id_is_in_both_registries():
    assert ID in gym.registry and ID in ppssa_envs.GYMNASIUM_ENVS
    assert isinstance(pettingzoo.make("parallel", ID), pettingzoo.ParallelEnv)  # unchanged
    env = gym.make(ID)
    assert isinstance(env.unwrapped, TeamEnv)
    assert env.observation_space.shape == (15,) and env.action_space.shape == (3,)
    assert env.observation_space.dtype == env.action_space.dtype == np.float32


def test_gymnasium_check_env():
    check_env(gym.make(ID).unwrapped, skip_render_check=True)
    check_env(gym.make(ID, render_mode="rgb_array").unwrapped)


def test_sb3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="We recommend you to use a symmetric")  # [0, 100] velocities
        sb3_checker.check_env(gym.make(ID), warn=True)


def test_it_is_the_pettingzoo_env_seen_as_a_team():
    team, agents_env = gym.make(ID), pettingzoo.make("parallel", ID)
    agents = agents_env.possible_agents
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        joint, _ = team.reset(seed=seed)
        per_agent, _ = agents_env.reset(seed=seed)
        total, steps = 0.0, 0
        while True:
            np.testing.assert_array_equal(joint, np.concatenate([per_agent[a] for a in agents]))
            action = rng.uniform(0, 6, size=3).astype(np.float32)
            joint, reward, terminated, truncated, info = team.step(action)
            per_agent, rewards, terminations, truncations, _ = agents_env.step(
                {a: action[i:i + 1] for i, a in enumerate(agents)})
            assert reward == pytest.approx(np.mean([rewards[a] for a in agents]), abs=0, rel=1e-15)
            assert terminated == any(terminations.values())
            assert set(info) == set(agents)
            total, steps = total + reward, steps + 1
            if terminated or truncated:
                assert truncated == (not terminated and any(truncations.values()))
                break
        assert 0 < steps <= 200


def test_a_wrong_joint_action_is_refused():
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="the joint action has 3 entries .* shape \\(2,\\)"):
        env.step(np.zeros(2, np.float32))


def test_only_box_agents_make_a_team():
    class Discrete:
        possible_agents = ["a"]
        observation_space = staticmethod(lambda agent: gym.spaces.Box(0, 1, (2,)))
        action_space = staticmethod(lambda agent: gym.spaces.Discrete(2))

    with pytest.raises(ValueError, match="agent 'a' has"):
        TeamEnv(Discrete())


def test_sb3_ppo_trains_on_it_reproducibly():
    sb3 = pytest.importorskip("stable_baselines3")

    def train() -> np.ndarray:
        model = sb3.PPO("MlpPolicy", gym.make(ID), n_steps=256, batch_size=64, n_epochs=2, seed=3, device="cpu")
        model.learn(total_timesteps=512)
        observation, _ = gym.make(ID).reset(seed=0)
        return model.predict(observation, deterministic=True)[0]

    first = train()
    assert first.shape == (3,)
    np.testing.assert_array_equal(first, train())

"""The learned-arbiter lifting env (``ppssa_envs.lifting.arbiter``): spaces, the PPSSA as a special
case bit for bit, the masking of inactive choices, seeding, the SB3 face and a short PPO run."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.arbiter import ARBITER_INFO_DTYPES, ARBITER_INFO_KEYS, N_ARBITER_OBS, LiftingArbiterVectorEnv
from ppssa_envs.lifting.lifting import N_OBS
from ppssa_envs.lifting.vector import LiftingVectorEnv

SEEDS = [0, 7, 11, 123456789, 5, 99]


def highest_active(observations: np.ndarray, ordering) -> np.ndarray:
    """What the PPSSA ``ordering`` lets control, read from the activation columns."""
    active = observations[:, N_OBS:] > 0.5
    choice = np.full(len(observations), -1)
    for behavior in ordering[::-1]:
        choice = np.where(active[:, behavior], behavior, choice)
    return choice


def play(venv: LiftingArbiterVectorEnv, policy, seeds):
    """Rewards (N, H, 3) and controlling behaviours of each copy's first episode under ``policy``."""
    n, horizon = len(seeds), venv.params.horizon
    obs, _ = venv.reset(options={"episode_seeds": seeds})
    rewards = np.zeros((n, horizon, 3))
    controlling = np.full((n, horizon, 3), -1)
    running = np.ones(n, dtype=bool)
    for t in range(horizon):
        obs, r, terminated, truncated, infos = venv.step(policy(obs))
        rewards[running, t] = r.reshape(n, 3)[running]
        controlling[running, t] = infos["controlling_behavior"].reshape(n, 3)[running]
        running &= ~(terminated | truncated).reshape(n, 3)[:, 0]
    return rewards, controlling


def expected_rewards(ordering, seeds, params):
    """``simulate``'s per-step rewards with the lost tail paid on the slip step, as the env pays it."""
    trace = lt.simulate(ordering, seeds, params, record="trace")
    reward = trace.reward.copy()
    tail = lt.lost_tail_table(params)
    for b in np.flatnonzero(trace.failed):
        reward[b, trace.n_steps[b] - 1] += tail[trace.n_steps[b]]
    behavior = np.where(trace.controlling >= 0,
                        np.take_along_axis(trace.orderings[:, None, :, :].repeat(params.horizon, 1),
                                           np.maximum(trace.controlling, 0)[..., None], axis=-1)[..., 0], -1)
    return trace, reward, behavior


@pytest.mark.parametrize("ordering", [lt.HAND_DESIGNED, (0, 1, 2, 3, 4), (3, 4, 2, 1, 0), (1, 0, 2, 3, 4),
                                      (2, 1, 0)])
def test_choosing_what_an_ordering_would_choose_is_that_ppssa_bit_for_bit(ordering):
    venv = LiftingArbiterVectorEnv(len(SEEDS))
    rewards, controlling = play(venv, lambda obs: highest_active(obs, ordering), SEEDS)
    trace, expected, behavior = expected_rewards(ordering, SEEDS, venv.params)
    np.testing.assert_array_equal(rewards, expected)  # bit for bit, including the lost steps
    np.testing.assert_array_equal(controlling, behavior)
    team = rewards.sum(axis=(1, 2)) / (3 * venv.params.horizon)
    np.testing.assert_allclose(team, trace.episode_reward, rtol=0, atol=1e-12)


def test_the_cases_above_include_failures():
    assert lt.simulate((0, 1, 2, 3, 4), SEEDS, record="none").failed.any()
    assert not lt.simulate(lt.HAND_DESIGNED, SEEDS, record="none").failed.all()


@pytest.mark.parametrize("fallback,always,equals", [
    (lt.HAND_DESIGNED, lt.STOP_AT_GOAL, lt.HAND_DESIGNED),  # stop_at_goal is the hand-designed top layer
    (lt.HAND_DESIGNED, lt.SLOW_DOWN, (4, 2, 3, 1, 0)),
    ((0, 2, 4, 3, 1), lt.STOP_AT_GOAL, (2, 0, 4, 3, 1)),  # push_more first: inactive -> push_more
    ((0, 2, 4, 3, 1), lt.PUSH_MORE, (0, 1, 2, 3, 4)),
])
def test_inactive_choices_are_masked_to_the_fallback_ordering(fallback, always, equals):
    venv = LiftingArbiterVectorEnv(len(SEEDS), fallback=fallback)
    rewards, controlling = play(venv, lambda obs: np.full(len(obs), always), SEEDS)
    _, expected, behavior = expected_rewards(equals, SEEDS, venv.params)
    np.testing.assert_array_equal(rewards, expected)
    np.testing.assert_array_equal(controlling, behavior)


def test_spaces_and_observations():
    venv = LiftingArbiterVectorEnv(3)
    plain = LiftingVectorEnv(3)
    assert venv.num_envs == 9 and venv.single_action_space == spaces.Discrete(5)
    assert venv.action_space == spaces.MultiDiscrete([5] * 9)
    box = venv.single_observation_space
    assert box.shape == (N_ARBITER_OBS,) == (10,) and box.dtype == np.float32
    np.testing.assert_array_equal(box.low[:N_OBS], plain.single_observation_space.low)
    np.testing.assert_array_equal(box.high[:N_OBS], plain.single_observation_space.high)
    np.testing.assert_array_equal(box.low[N_OBS:], 0) and np.testing.assert_array_equal(box.high[N_OBS:], 1)
    obs, infos = venv.reset(seed=1)
    plain_obs, _ = plain.reset(seed=1)
    venv.action_space.seed(1)
    assert set(infos) == set(ARBITER_INFO_KEYS) | {"_" + k for k in ARBITER_INFO_KEYS}
    for _ in range(250):
        assert venv.observation_space.contains(obs)
        np.testing.assert_array_equal(obs[:, :N_OBS], plain_obs)  # the lifting env's observation first
        active = lt.activations(lt.observe(venv.core.state), venv.params).reshape(9, 5)
        np.testing.assert_array_equal(obs[:, N_OBS:], active)  # then the exact activations
        assert (obs[:, N_OBS + lt.PUSH_MORE] == 1).all()
        for key in ARBITER_INFO_KEYS:
            assert infos[key].shape == (9,) and infos[key].dtype == ARBITER_INFO_DTYPES[key]
        actions = venv.action_space.sample()
        command = venv.core.commands_from(actions)  # what the arbiter env will command ...
        obs, rewards, _, _, infos = venv.step(actions)
        plain_obs, plain_rewards, _, _, _ = plain.step(command.reshape(-1, 1))  # ... is the plain env's action
        np.testing.assert_array_equal(rewards, plain_rewards)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(0, 4), min_size=9, max_size=9))
def test_the_controlling_behaviour_is_always_active(seed, pattern):
    venv = LiftingArbiterVectorEnv(3, horizon=60)
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for t in range(60):
        actions = np.array(pattern) if t % 2 else rng.integers(0, 5, 9)
        active = obs[:, N_OBS:] > 0.5
        obs, _, _, _, infos = venv.step(actions)
        started = infos["controlling_behavior"] == -1  # NEXT_STEP autoreset rows
        rows = np.flatnonzero(~started)
        chosen_active = active[rows, actions[rows]]
        np.testing.assert_array_equal(infos["inactive_choice"][rows], ~chosen_active)
        controlling = infos["controlling_behavior"][rows]
        assert active[rows, controlling].all()
        np.testing.assert_array_equal(controlling[chosen_active], actions[rows][chosen_active])


def test_seeding_is_reproducible():
    def run(seed):
        venv = LiftingArbiterVectorEnv(4)
        obs, infos = venv.reset(seed=seed)
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(400):
            obs, rewards, _, _, infos = venv.step(rng.integers(0, 5, 12))
            seen += [obs, rewards, infos["episode_seed"]]
        return seen

    a, b, c = run(3), run(3), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


@pytest.mark.parametrize("actions,match", [
    (np.full(6, 5), r"row 0 \(copy 0, robot_0\) is 5; expected a behaviour index in 0\.\.4"),
    (np.array([0, 0, 0, -1, 0, 0]), r"row 3 \(copy 1, robot_0\) is -1"),
    (np.array([0, 0, 0, 0, 1.5, 0]), r"row 4 .* is 1\.5"),
    (np.array([0, 0, 0, 0, 0, np.nan]), r"row 5 .* is nan"),
    (np.zeros((6, 2), dtype=int), r"shape \(6,\) or \(6, 1\).*\(6, 2\)"),
    (np.array(["a"] * 6), r"integer array .*<U1"),
])
def test_bad_actions(actions, match):
    venv = LiftingArbiterVectorEnv(2)
    venv.reset(seed=0)
    before = venv.core.state.z.copy()
    with pytest.raises(ValueError, match=match):
        venv.step(actions)
    np.testing.assert_array_equal(venv.core.state.z, before)


def test_integral_float_actions_are_accepted():
    venv = LiftingArbiterVectorEnv(2)
    venv.reset(seed=0)
    venv.step(np.array([[0.0], [1.0], [2.0], [3.0], [4.0], [0.0]]))


@pytest.mark.parametrize("fallback,match", [((2, 1, 0), "all 5 behaviours.*3 layers"), ((0, 0, 1, 2, 3), "fallback.*0"),
                                            (("push_more", "nope", 1, 2, 3), "nope")])
def test_bad_fallback(fallback, match):
    with pytest.raises(ValueError, match=match):
        LiftingArbiterVectorEnv(2, fallback=fallback)


def test_importing_the_arbiter_env_needs_neither_sb3_nor_torch():
    code = ("import sys, ppssa_envs.lifting.arbiter as la; la.LiftingArbiterVectorEnv(2).reset(seed=0); "
            "print('stable_baselines3' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# --------------------------------------------------------------------------- Stable-Baselines3
def test_sb3_face_equals_the_gymnasium_face_with_same_step_autoreset():
    pytest.importorskip("stable_baselines3")
    from ppssa_envs.lifting.sb3 import sb3_arbiter_vec_env

    n, horizon = 4, 20
    sb3 = sb3_arbiter_vec_env(n, horizon=horizon)
    gym_env = LiftingArbiterVectorEnv(n, horizon=horizon)
    sb3.seed(5)
    obs = sb3.reset()
    gym_obs, _ = gym_env.reset(seed=5)
    np.testing.assert_array_equal(obs, gym_obs)
    assert set(sb3.reset_infos[0]) == set(ARBITER_INFO_KEYS)
    rng = np.random.default_rng(1)
    ends = 0
    for t in range(45):
        actions = rng.integers(0, 5, 3 * n)
        actions[:3] = 0  # copy 0: push_more only, it slips
        obs, rewards, dones, infos = sb3.step(actions)
        gym_obs, gym_rewards, terminated, truncated, gym_infos = gym_env.step(actions)
        np.testing.assert_array_equal(rewards, gym_rewards)
        np.testing.assert_array_equal(dones, terminated | truncated)
        for row in np.flatnonzero(dones):
            np.testing.assert_array_equal(infos[row]["terminal_observation"], gym_obs[row])
            assert infos[row]["TimeLimit.truncated"] == truncated[row]
        assert all(info["controlling_behavior"] == c for info, c in zip(infos, gym_infos["controlling_behavior"]))
        ends += int(dones.sum())
        if dones.any():  # NEXT_STEP: the Gymnasium face starts the next episodes on its next step
            gym_obs, _, _, _, _ = gym_env.step(actions)
            np.testing.assert_array_equal(obs[dones], gym_obs[dones])
            break
    assert ends >= 3


def test_short_ppo_run_is_reproducible():
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from ppssa_envs.lifting.sb3 import sb3_arbiter_vec_env

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        def train():
            model = PPO("MlpPolicy", sb3_arbiter_vec_env(4, horizon=30), n_steps=16, batch_size=64, n_epochs=2,
                        seed=3, device="cpu")
            model.learn(total_timesteps=2 * 16 * 12)
            obs = model.get_env().reset()
            return model.predict(obs, deterministic=True)[0], [p.detach().clone() for p in model.policy.parameters()]

        (actions_a, params_a), (actions_b, params_b) = train(), train()
        assert actions_a.shape == (12,) and ((0 <= actions_a) & (actions_a < 5)).all()
        np.testing.assert_array_equal(actions_a, actions_b)
        assert all(torch.equal(x, y) for x, y in zip(params_a, params_b))
    finally:
        torch.set_num_threads(threads)

"""The vectorised lifting env (``ppssa_envs.lifting.vector``) as a Gymnasium ``VectorEnv``: every
copy equals the PettingZoo env bit for bit, autoreset, seeding, infos, wrappers, bad input."""

from __future__ import annotations

import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting import lifting as lifting_v0
from ppssa_envs.lifting.controller import PPSSAController
from ppssa_envs.lifting.lifting import AGENTS, INFO_KEYS
from ppssa_envs.lifting.vector import INFO_DTYPES, LiftingVectorEnv


def mixed_actions(rng, num_copies, gentle_from=2):
    """Reckless commands for the first copies (they slip), gentle ones for the rest (they reach
    the horizon), so both episode ends and autoresets happen."""
    actions = rng.uniform(0, 2.5, (num_copies, 3))
    actions[:gentle_from, 0] = 100.0  # one robot rushes ahead: the object tilts and slips
    return actions.astype(np.float32).reshape(-1, 1)


def test_every_copy_equals_the_pettingzoo_env_across_autoresets():
    n, horizon = 5, 25
    venv = LiftingVectorEnv(n, horizon=horizon)
    obs, infos = venv.reset(options={"episode_seeds": [3, 1, 4, 1, 5]})
    singles = [lifting_v0.parallel_env(horizon=horizon) for _ in range(n)]
    for c, env in enumerate(singles):
        single_obs, single_infos = env.reset(options={"episode_seed": [3, 1, 4, 1, 5][c]})
        for i, agent in enumerate(AGENTS):
            np.testing.assert_array_equal(obs[3 * c + i], single_obs[agent])
            assert {k: infos[k][3 * c + i] for k in INFO_KEYS} == single_infos[agent]
    rng = np.random.default_rng(0)
    ended = np.zeros(n, dtype=bool)
    ends = {"failed": 0, "truncated": 0}
    for _ in range(120):
        actions = mixed_actions(rng, n)
        obs, rewards, terminations, truncations, infos = venv.step(actions)
        for c, env in enumerate(singles):
            rows = slice(3 * c, 3 * c + 3)
            if ended[c]:  # NEXT_STEP: this step started the copy's next episode
                single_obs, single_infos = env.reset(options={"episode_seed": int(infos["episode_seed"][3 * c])})
                single_rewards = dict.fromkeys(AGENTS, 0.0)
                single_terms = single_truncs = dict.fromkeys(AGENTS, False)
            else:
                single_obs, single_rewards, single_terms, single_truncs, single_infos = env.step(
                    {agent: actions[3 * c + i] for i, agent in enumerate(AGENTS)})
            for i, agent in enumerate(AGENTS):
                row = 3 * c + i
                np.testing.assert_array_equal(obs[row], single_obs[agent])
                assert rewards[row] == single_rewards[agent]
                assert terminations[row] == single_terms[agent] and truncations[row] == single_truncs[agent]
                assert {k: infos[k][row].item() for k in INFO_KEYS} == single_infos[agent]
            ended[c] = bool(terminations[rows].any() or truncations[rows].any())
            ends["failed"] += bool(terminations[3 * c])
            ends["truncated"] += bool(truncations[3 * c])
    assert ends["failed"] >= 5 and ends["truncated"] >= 5


def test_ppssa_through_the_vector_env_equals_simulate():
    orderings = [lt.HAND_DESIGNED, (0, 1, 2, 3, 4), (3, 4, 2, 1, 0), (2, 1, 0)]
    seeds = [0, 7, 11, 123456789]
    venv = LiftingVectorEnv(len(seeds))
    venv.reset(options={"episode_seeds": seeds})
    controllers = [PPSSAController(order) for order in orderings]
    rewards = [[] for _ in seeds]
    done = np.zeros(len(seeds), dtype=bool)
    for _ in range(venv.params.horizon):
        s = venv.core.state  # the float64 state: what the PPSSA must read to match the batch core
        lowest, highest = lt.extremes(s.z)
        actions = np.zeros((len(seeds), 3))
        for c, controller in enumerate(controllers):
            rows = {a: np.array([s.z[c, i], s.v[c, i], s.tilt[c], lowest[c, i], highest[c, i]])
                    for i, a in enumerate(AGENTS)}
            actions[c] = [controller.act(rows)[a][0] for a in AGENTS]
        _, r, term, trunc, _ = venv.step(actions.reshape(-1, 1))
        for c in np.flatnonzero(~done):
            rewards[c].append(r[3 * c:3 * c + 3])
        done |= term[::3] | trunc[::3]
        if done.all():
            break
    assert done.all()
    for c, (order, seed) in enumerate(zip(orderings, seeds)):
        expected = lt.simulate(order, [seed])
        n = int(expected.n_steps[0])
        got = np.array(rewards[c])
        assert got.shape == (n, 3)
        np.testing.assert_array_equal(got[:-1], expected.reward[0, :n - 1])
        tail = lt.lost_tail_table(venv.params)[n] if expected.failed[0] else 0.0
        np.testing.assert_array_equal(got[-1], expected.reward[0, n - 1] + tail)
        assert got.sum() / (600) == pytest.approx(expected.episode_reward[0], rel=1e-12)


def test_spaces_infos_and_data_are_fresh_every_step():
    venv = LiftingVectorEnv(3)
    assert venv.num_envs == 9 and venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.single_observation_space == lifting_v0.parallel_env().observation_space("robot_0")
    assert venv.single_action_space == lifting_v0.parallel_env().action_space("robot_0")
    assert venv.observation_space.shape == (9, 5) and venv.action_space.shape == (9, 1)
    obs, infos = venv.reset(seed=2)
    venv.action_space.seed(2)
    previous = obs
    for _ in range(300):
        assert venv.observation_space.contains(obs)
        assert set(infos) == set(INFO_KEYS) | {"_" + k for k in INFO_KEYS}
        for key in INFO_KEYS:
            assert infos[key].shape == (9,) and infos[key].dtype == INFO_DTYPES[key]
            assert infos["_" + key].all()
        obs, rewards, terminations, truncations, infos = venv.step(venv.action_space.sample())
        assert obs is not previous and not np.shares_memory(obs, previous)
        assert rewards.shape == terminations.shape == truncations.shape == (9,)
        assert rewards.dtype == np.float64 and terminations.dtype == truncations.dtype == np.bool_
        previous = obs


# --------------------------------------------------------------------------- seeding
def _episode_seeds(venv, steps=150, seed=None):
    # the same commands for each copy whatever the batch: robot 0 rushes ahead, the others creep
    actions = np.tile([100.0, 2.0, 2.0], venv.num_copies)
    _, infos = venv.reset(seed=seed)
    seen = [infos["episode_seed"][::3].copy()]
    for _ in range(steps):
        _, _, _, _, infos = venv.step(actions)
        seen.append(infos["episode_seed"][::3].copy())
    return np.array(seen)


def test_seeded_streams_are_reproducible_per_copy_and_independent_of_the_batch_size():
    a, b = _episode_seeds(LiftingVectorEnv(4), seed=9), _episode_seeds(LiftingVectorEnv(4), seed=9)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a[-1])) == 4  # every copy its own episodes
    assert len(np.unique(a[:, 0])) > 3  # copy 0 went through several episodes
    wider = _episode_seeds(LiftingVectorEnv(7), seed=9)
    np.testing.assert_array_equal(wider[:, :4], a)  # copy c's stream does not depend on N
    assert not np.array_equal(_episode_seeds(LiftingVectorEnv(4), seed=10), a)
    # reset(seed=None) continues the streams; reset(seed=s) restarts them
    venv = LiftingVectorEnv(4)
    first = venv.reset(seed=9)[1]["episode_seed"]
    second = venv.reset()[1]["episode_seed"]
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(venv.reset(seed=9)[1]["episode_seed"], first)


def test_unseeded_envs_and_their_copies_play_different_episodes():
    venv = LiftingVectorEnv(2)
    copies = [pickle.loads(pickle.dumps(venv)) for _ in range(3)]
    seeds = {tuple(c.reset()[1]["episode_seed"][::3]) for c in copies}
    assert len(seeds) == 3


def test_episode_seeds_option_plays_those_episodes_then_continues_the_stream():
    venv = LiftingVectorEnv(2, horizon=3)
    venv.reset(seed=4)
    obs, infos = venv.reset(options={"episode_seeds": [2**64 - 1, 5]})
    np.testing.assert_array_equal(infos["episode_seed"][::3], [2**64 - 1, 5])
    single = lifting_v0.parallel_env(horizon=3)
    single_obs, _ = single.reset(options={"episode_seed": 5})
    np.testing.assert_array_equal(obs[3:6], np.stack([single_obs[a] for a in AGENTS]))


# --------------------------------------------------------------------------- Gymnasium's vector wrappers
# DtypeObservation on any finite float32 Box: Gymnasium 1.4's Box compares float32 bounds with
# float64's minimum and warns of an overflow (upstream; CartPole's infinite bounds skip that branch)
@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_gymnasium_vector_wrappers():
    from gymnasium.wrappers import vector as vw

    venv = LiftingVectorEnv(4, horizon=20)
    actions = vw.ClipAction(vw.RescaleAction(venv, np.float32(-1.0), np.float32(1.0)))
    observations = vw.FlattenObservation(vw.NormalizeObservation(vw.DtypeObservation(actions, np.float64)))
    wrapped = vw.NormalizeReward(vw.RecordEpisodeStatistics(observations))
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (12, 5) and obs.dtype == wrapped.observation_space.dtype
    policy_outputs = gym.spaces.Box(-1.5, 1.5, (12, 1), np.float32, seed=0)  # clipped to [-1, 1], rescaled
    finished = 0
    for _ in range(45):
        obs, rewards, terminations, truncations, infos = wrapped.step(policy_outputs.sample())
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        if "episode" in infos:
            finished += int(infos["_episode"].sum())
            assert set(infos["episode"]) >= {"r", "l"}
    assert finished >= 12  # every robot row finished at least one 20-step episode
    listed = vw.DictInfoToList(LiftingVectorEnv(2))
    _, info_list = listed.reset(seed=0)
    assert len(info_list) == 6 and set(info_list[0]) == set(INFO_KEYS)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("actions,match", [
    (np.ones((6, 2)), r"shape \(6, 1\) or \(6,\).*\(6, 2\)"),
    (np.ones(5), r"shape \(6, 1\).*\(5,\)"),
    (np.array(["a"] * 6), r"numeric .*<U1"),
    (np.array([1, 1, 1, 1, np.nan, 1.0]), r"row 4 \(copy 1, robot_1\) is nan"),
    (np.array([1, 1, 1, 1, 1, 101.0]), r"row 5 \(copy 1, robot_2\) is 101\.0.*\[0, 100\.0\]"),
    (np.array([-1, 1, 1, 1, 1, 1.0]), r"row 0 .* is -1\.0"),
])
def test_bad_actions(actions, match):
    venv = LiftingVectorEnv(2)
    venv.reset(seed=0)
    before = venv.core.state.z.copy()
    with pytest.raises(ValueError, match=match):
        venv.step(actions)
    np.testing.assert_array_equal(venv.core.state.z, before)


def test_bad_construction_reset_and_step_order():
    for bad in (0, 1.5, True, "2"):
        with pytest.raises(ValueError, match="num_copies must be an integer >= 1"):
            LiftingVectorEnv(bad)
    with pytest.raises(TypeError, match="params must be a ppssa_envs.lifting.simulator.LiftingParams"):
        LiftingVectorEnv(2, params={"horizon": 3})
    with pytest.raises(TypeError, match="bogus"):
        LiftingVectorEnv(2, bogus=1)
    venv = LiftingVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.ones(6))
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        venv.reset(seed=-1)
    with pytest.raises(ValueError, match=r"2 integers in \[0, 2\*\*64\)"):
        venv.reset(options={"episode_seeds": [1, 2, 3]})
    with pytest.raises(ValueError, match=r"2 integers"):
        venv.reset(options={"episode_seeds": [1, -2]})
    with pytest.raises(ValueError, match="unknown reset option"):
        venv.reset(options={"episode_seed": 1})
    with pytest.raises(NotImplementedError, match="render_mode"):
        venv.render()


def test_importing_the_vector_env_needs_neither_sb3_nor_torch():
    code = ("import sys, ppssa_envs.lifting.vector as lv; lv.LiftingVectorEnv(2).reset(seed=0); "
            "print('stable_baselines3' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]

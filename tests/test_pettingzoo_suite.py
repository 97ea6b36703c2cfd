"""``ppssa/Lifting-v1`` under PettingZoo's whole test module, its AEC factories, human rendering,
spaces that hold, and the keep-alive and copy behaviour outside libraries rely on."""

from __future__ import annotations

import copy
import gc
import pickle
import warnings
import weakref

import numpy as np
import pettingzoo
import pytest
import supersuit as ss
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import ppssa_envs  # noqa: F401  (registers ppssa/Lifting-v1)
from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting import lifting as lifting_v0
from ppssa_envs.lifting.controller import PPSSAController
from ppssa_envs.lifting.lifting import AGENTS, INFO_KEYS

INFO_TYPES = {"episode_seed": int, "step": int, "tilt": float, "failed": bool, "success": bool,
              "step_reward": float, "lost_steps": int, "lost_reward": float}


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")


def _no_warnings(check, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check(*args, **kwargs)
    assert not [str(w.message) for w in caught]


# --------------------------------------------------------------------------- PettingZoo's test module
def test_parallel_api_test_without_warnings():
    _no_warnings(parallel_api_test, lifting_v0.parallel_env(), num_cycles=300)


def test_parallel_seed_test():
    _no_warnings(parallel_seed_test, lifting_v0.parallel_env, num_cycles=300)


def test_api_test_on_the_aec_env_without_warnings():
    _no_warnings(api_test, lifting_v0.env(), num_cycles=300)


def test_api_test_on_the_registered_aec_env():
    env = pettingzoo.make("aec", "ppssa/Lifting-v1", horizon=50)
    assert isinstance(env, pettingzoo.AECEnv) and env.unwrapped.params.horizon == 50
    _no_warnings(api_test, env, num_cycles=100)


def test_seed_test_on_the_aec_env():
    _no_warnings(seed_test, lifting_v0.env, num_cycles=300)


def test_max_cycles_test():
    _no_warnings(max_cycles_test, lifting_v0)


def test_render_test_headless():
    _no_warnings(render_test, lambda render_mode=None: lifting_v0.env(render_mode=render_mode, horizon=20))


def test_state_test():
    _no_warnings(state_test, lifting_v0.env(), lifting_v0.parallel_env(), num_cycles=300)


def test_raw_env_is_the_unwrapped_aec_view():
    raw, wrapped = lifting_v0.raw_env(horizon=5), lifting_v0.env(horizon=5)
    assert isinstance(raw, pettingzoo.AECEnv) and isinstance(wrapped, pettingzoo.AECEnv)
    assert isinstance(raw.unwrapped, lifting_v0.LiftingParallelEnv)
    assert wrapped.unwrapped.params == raw.unwrapped.params
    _no_warnings(api_test, raw, num_cycles=20)


def test_aec_and_parallel_play_the_same_episode():
    par, aec = lifting_v0.parallel_env(), lifting_v0.env()
    par.reset(options={"episode_seed": 11})
    aec.reset(options={"episode_seed": 11})
    controller = PPSSAController(lt.HAND_DESIGNED)
    rewards_par, rewards_aec = [], []
    while par.agents:
        actions = controller.act(par.exact_observations())
        _, rewards, *_ = par.step(actions)
        rewards_par.append([rewards[a] for a in AGENTS])
        for agent in AGENTS:
            aec.step(actions[agent])
        rewards_aec.append([aec.rewards[a] for a in AGENTS])
    assert rewards_par == rewards_aec and len(rewards_par) == 200


# --------------------------------------------------------------------------- human rendering
def test_human_render_opens_a_window_and_returns_none():
    env = lifting_v0.parallel_env(render_mode="human", horizon=3)
    env.reset(seed=0)  # draws the first frame
    assert env._window is not None
    import pygame

    assert pygame.display.get_surface().get_size() == (480, 320)
    assert env.render() is None
    while env.agents:
        env.step({agent: np.array([2.0], dtype=np.float32) for agent in env.agents})
    env.close()
    assert env._window is None and not pygame.display.get_init()
    env.close()  # closing twice is fine
    clone = pickle.loads(pickle.dumps(env))  # a human env still pickles (the window stays behind)
    assert clone._window is None


def test_human_render_without_pygame_names_the_extra(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pygame(name, *args, **kwargs):
        if name == "pygame" or name.startswith("pygame."):
            raise ImportError("No module named 'pygame'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    from gymnasium.error import DependencyNotInstalled

    env = lifting_v0.parallel_env(render_mode="human")
    with pytest.raises(DependencyNotInstalled, match=r"ppssa\[render\]"):
        env.reset(seed=0)


# --------------------------------------------------------------------------- spaces that hold
def _check_inside(env, observations, infos):
    for agent, obs in observations.items():
        space = env.observation_space(agent)
        assert obs.dtype == np.float32 and space.contains(obs), (agent, obs)
    state = env.state()
    assert state.dtype == np.float32 and env.state_space.contains(state), state
    for info in infos.values():
        assert tuple(info) == INFO_KEYS
        assert {k: type(v) for k, v in info.items()} == INFO_TYPES


@pytest.mark.parametrize("overrides", [{}, {"v_command_limit": 7.3, "initial_height_max": 1.1, "dt": 0.03},
                                       {"v_unloaded": 30.0, "load_slowdown": 0.5, "horizon": 60}])
def test_thousands_of_random_and_ppssa_steps_stay_inside_the_spaces(overrides):
    env = lifting_v0.parallel_env(**overrides)
    for agent in AGENTS:
        env.action_space(agent).seed(7)
    steps = 0
    controllers = [PPSSAController(order, env.params) for order in (lt.HAND_DESIGNED, (0, 1, 2, 3, 4), (4, 3))]
    episode = 0
    while steps < 2500:  # thousands of steps, random and PPSSA-controlled episodes in turn
        episode += 1
        observations, infos = env.reset(seed=episode)
        _check_inside(env, observations, infos)
        controller = controllers[episode % 4] if episode % 4 < 3 else None
        while env.agents:
            if controller is None:  # random actions, including the top of the box
                actions = {a: env.action_space(a).sample() for a in env.agents}
                actions["robot_0"] = env.action_space("robot_0").high.copy()
            else:
                actions = controller.act(observations)
                for agent, action in actions.items():
                    assert env.action_space(agent).contains(action.astype(np.float32))
            observations, rewards, terminations, truncations, infos = env.step(actions)
            _check_inside(env, observations, infos)
            for agent in AGENTS:
                info = infos[agent]
                assert rewards[agent] == info["step_reward"] + info["lost_reward"]
                assert (info["lost_steps"] > 0) == info["failed"] == terminations[agent]
            steps += 1


def test_pushing_flat_out_for_the_whole_horizon_stays_below_the_height_bound():
    # no tilt (c.g. at the centroid, equal starts, no load slowdown): every robot rises at the
    # top speed for the whole horizon, the case the bound is derived from
    env = lifting_v0.parallel_env(cg_spread=0.0, load_slowdown=0.0, initial_height_max=0.0, horizon=500)
    env.reset(seed=0)
    limit = env.params.v_command_limit
    while env.agents:
        observations, *_ = env.step({a: limit for a in env.agents})
    top = env.exact_state()[:3]
    np.testing.assert_allclose(top, 500 * 0.01 * 8.0)
    assert env.observation_space("robot_0").contains(observations["robot_0"])
    assert (top <= lifting_v0.height_limit(env.params)).all()


@settings(max_examples=25, deadline=None)
@given(dt=st.floats(1e-3, 0.1), horizon=st.integers(1, 300), v_command_limit=st.floats(0.5, 200.0),
       v_unloaded=st.floats(0.5, 50.0), initial_height_max=st.floats(0.0, 5.0), seed=st.integers(0, 2**32))
def test_the_height_bound_holds_for_any_parameters(dt, horizon, v_command_limit, v_unloaded, initial_height_max, seed):
    env = lifting_v0.parallel_env(dt=dt, horizon=horizon, v_command_limit=v_command_limit, v_unloaded=v_unloaded,
                                  initial_height_max=initial_height_max, load_slowdown=0.0, cg_spread=0.0,
                                  tilt_limit=89.0)
    observations, _ = env.reset(seed=seed)
    while env.agents:  # every robot at the top of the box: the fastest rise there is
        observations, *_ = env.step({a: env.action_space(a).high.copy() for a in env.agents})
    for agent in AGENTS:
        assert env.observation_space(agent).contains(observations[agent])
    assert env.state_space.contains(env.state())
    assert (env.exact_state()[:3] <= lifting_v0.height_limit(env.params)).all()


def test_float32_sample_at_a_limit_that_float32_rounds_up_is_accepted_and_clipped():
    env = lifting_v0.parallel_env(v_command_limit=0.1)
    high = env.action_space("robot_0").high
    assert float(high[0]) > 0.1  # float32(0.1) rounds up
    env.reset(seed=0)
    env.step({a: high.copy() for a in AGENTS})
    np.testing.assert_array_equal(env.exact_state()[3:6], 0.1)


# --------------------------------------------------------------------------- info schema
def test_reset_and_step_infos_have_the_same_keys_and_types():
    env = lifting_v0.parallel_env()
    _, reset_infos = env.reset(seed=1)
    _, _, _, _, step_infos = env.step({a: 1.0 for a in AGENTS})
    for agent in AGENTS:
        assert {k: type(v) for k, v in reset_infos[agent].items()} == INFO_TYPES
        assert {k: type(v) for k, v in step_infos[agent].items()} == INFO_TYPES
    assert reset_infos["robot_0"]["step"] == 0 and step_infos["robot_0"]["step"] == 1


# --------------------------------------------------------------------------- keep-alive and copies
def test_envs_are_not_kept_alive_by_their_spaces():
    env = lifting_v0.parallel_env()
    env.observation_space("robot_0"), env.action_space("robot_1")
    env.reset(seed=0)
    ref = weakref.ref(env)
    del env
    gc.collect()
    assert ref() is None


def test_unseeded_copies_play_different_episodes_and_seeded_copies_the_same():
    env = lifting_v0.parallel_env()
    copies = [pickle.loads(pickle.dumps(env)) for _ in range(4)] + [copy.deepcopy(env)]
    seeds = [c.reset()[1]["robot_0"]["episode_seed"] for c in copies]
    assert len(set(seeds)) == len(seeds)
    env.reset()  # an env reset before it is copied: still unseeded, still fresh per reset
    assert len({pickle.loads(pickle.dumps(env)).reset()[1]["robot_0"]["episode_seed"] for _ in range(4)}) == 4
    env.reset(seed=3)
    twins = [pickle.loads(pickle.dumps(env)) for _ in range(2)]
    assert twins[0].reset()[1] == twins[1].reset()[1]


@pytest.mark.parametrize("seed", [-1, 1.5, "abc", True, None])
def test_bad_reset_seed_and_options(seed):
    env = lifting_v0.parallel_env()
    if seed is None:
        with pytest.raises(ValueError, match="options must be a dict.*'episode_seed'"):
            env.reset(options="episode_seed")
        return
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0 .*got " + repr(seed).replace(".", r"\.")):
        env.reset(seed=seed)


def test_bad_params_and_largest_episode_seed():
    with pytest.raises(TypeError, match="params must be a ppssa_envs.lifting.simulator.LiftingParams.*dict"):
        lifting_v0.parallel_env(params={"horizon": 5})
    env = lifting_v0.parallel_env()
    _, infos = env.reset(options={"episode_seed": 2**64 - 1})
    assert infos["robot_0"]["episode_seed"] == 2**64 - 1
    with pytest.raises(ValueError, match=r"\[0, 2\*\*64\)"):
        env.reset(options={"episode_seed": 2**64})


# --------------------------------------------------------------------------- SuperSuit
def _copy_seeds(infos):
    return [info["episode_seed"] for info in infos][::3]  # one per copy (its three robots share it)


def test_supersuit_wrappers_and_which_copies_play_their_own_episodes():
    env = ss.normalize_obs_v0(lifting_v0.parallel_env())  # refuses infinite observation bounds
    observations, _ = env.reset()
    assert all(0.0 <= obs.min() and obs.max() <= 1.0 and obs.dtype == np.float32 for obs in observations.values())

    # unseeded before copying: every copy draws its own episodes, at every reset
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 4, num_cpus=0, base_class="gymnasium")
    obs, infos = venv.reset()
    assert obs.shape == (12, 5) and len(set(_copy_seeds(infos))) == 4
    assert not set(_copy_seeds(venv.reset()[1])) & set(_copy_seeds(infos))
    venv.step(np.ones((12, 1), dtype=np.float32))

    # seeding the copies through SuperSuit: copy i gets seed s + i, reproducible and different
    first = _copy_seeds(venv.reset(seed=3)[1])
    assert first == _copy_seeds(venv.reset(seed=3)[1]) and len(set(first)) == 4

    # seeded *before* copying (as PettingZoo's SB3 tutorial does): the copies carry the same
    # generator and replay the same episodes -- documented in lifting_v0's docstring
    seeded = lifting_v0.parallel_env()
    seeded.reset(seed=0)
    replaying = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(seeded), 3, num_cpus=0)
    assert len(set(_copy_seeds(replaying.reset()[1]))) == 1

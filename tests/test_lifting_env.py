"""The PettingZoo parallel env ``ppssa/Lifting-v1`` and the PPSSA controller driving it."""

from __future__ import annotations

import warnings

import numpy as np
import pettingzoo
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

import ppssa_envs  # noqa: F401  (registers ppssa/Lifting-v1)
from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.controller import PPSSAController, run_episode
from ppssa_envs.lifting.simulator import BEHAVIOR_NAMES, HAND_DESIGNED, LiftingParams
from ppssa_envs.lifting.lifting import AGENTS, LiftingParallelEnv, height_limit, parallel_env
from ppssa_envs.core.ppssa import arbitrate

ENV_ID = "ppssa/Lifting-v1"
PUSH_ON_TOP = (0, 1, 2, 3, 4)


def make(**kwargs) -> LiftingParallelEnv:
    return pettingzoo.make("parallel", ENV_ID, **kwargs)


def seed_where(ordering, failed: bool, params=None, seeds=range(60)) -> int:
    trace = lt.simulate(ordering, list(seeds), params, record="none")
    found = np.nonzero(trace.failed == failed)[0]
    assert found.size, f"no {'failing' if failed else 'surviving'} episode for {ordering}"
    return int(list(seeds)[found[0]])


# --------------------------------------------------------------------------- PettingZoo API
def test_registered_and_parallel_api_test():
    env = make()
    assert isinstance(env, LiftingParallelEnv)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"] == list(AGENTS)
    parallel_api_test(env, num_cycles=300)


def test_parallel_seed_test():
    parallel_seed_test(lambda: make())


def test_parallel_env_factory_and_max_cycles():
    env = parallel_env(horizon=12, delta_z=0.05)
    assert (env.params.horizon, env.params.delta_z) == (12, 0.05)
    assert make(max_cycles=7).params.horizon == 7
    params = LiftingParams(tau0=4.0)
    assert make(params=params, horizon=20).params == params.replace(horizon=20)


def test_overrides_are_validated():
    with pytest.raises(TypeError, match="bogus"):
        make(bogus=1)
    with pytest.raises(ValueError, match=r"horizon .*got 0"):
        make(horizon=0)
    with pytest.raises(ValueError, match=r"tilt_limit \(3\.0\) must exceed tau0"):
        make(tilt_limit=3.0)


def test_spaces_per_agent():
    env = make()
    for agent in env.possible_agents:
        obs_space, act_space = env.observation_space(agent), env.action_space(agent)
        assert obs_space is env.observation_space(agent)  # same object on every call
        assert act_space is env.action_space(agent)
        assert isinstance(obs_space, spaces.Box) and obs_space.shape == (5,)
        assert obs_space.dtype == np.float32 and act_space.dtype == np.float32
        np.testing.assert_array_equal(obs_space.low, np.zeros(5))
        # height: 0.3 + 200 steps * 0.01 s * min(100, 8), rounded up to float32
        np.testing.assert_array_equal(obs_space.high[1:], [100.0, 90.0, 1.0, 1.0])
        assert obs_space.high[0] == np.float32(height_limit(env.params)) >= 16.3
        assert obs_space.high[0] == pytest.approx(16.3, rel=1e-6)
        assert obs_space.is_bounded("both")
        assert isinstance(act_space, spaces.Box) and act_space.shape == (1,)
        np.testing.assert_array_equal(act_space.low, [0.0])
        np.testing.assert_array_equal(act_space.high, [100.0])
    assert make(v_command_limit=20.0).action_space("robot_0").high[0] == 20.0
    slow = make(v_command_limit=4.0, horizon=50).observation_space("robot_0")
    assert slow.high[0] == pytest.approx(0.3 + 50 * 0.01 * 4.0, rel=1e-6) and slow.high[1] == 4.0
    assert len({id(env.observation_space(a)) for a in AGENTS}) == 3  # each agent its own object
    with pytest.raises(ValueError, match="'robot_7'"):
        env.observation_space("robot_7")
    with pytest.raises(ValueError, match="'robot_7'"):
        env.action_space("robot_7")


def test_observations_state_and_state_space():
    env = make()
    assert isinstance(env.state_space, spaces.Box) and env.state_space.shape == (7,)
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    observations, infos = env.reset(seed=3)
    assert set(observations) == set(env.agents) == set(infos)
    controller = PPSSAController(HAND_DESIGNED, env.params)
    steps = 0
    while env.agents:
        state = env.state()
        assert state.shape == (7,) and state.dtype == np.float32
        assert env.state_space.contains(state)
        np.testing.assert_array_equal(state, env.exact_state().astype(np.float32))
        rows = np.stack([observations[a] for a in AGENTS])
        np.testing.assert_array_equal(state[:3], rows[:, 0])  # heights
        np.testing.assert_array_equal(state[3:6], rows[:, 1])  # velocities
        np.testing.assert_array_equal(np.full(3, state[6]), rows[:, 2])  # tilt
        lowest, highest = lt.extremes(state[:3])
        np.testing.assert_array_equal(rows[:, 3], lowest)
        np.testing.assert_array_equal(rows[:, 4], highest)
        exact = env.exact_state()
        assert exact[6] == float(lt.tilt_degrees(exact[None, :3], env.params)[0])
        for agent in AGENTS:
            assert env.observation_space(agent).contains(observations[agent])
        observations, *_ = env.step(controller.act(observations))
        steps += 1
    assert steps == env.params.horizon


# --------------------------------------------------------------------------- bad input
def _actions(**changes):
    actions = {agent: np.array([1.0]) for agent in AGENTS}
    actions.update(changes)
    return actions


@pytest.mark.parametrize("actions,match", [
    (_actions(robot_0=np.array([1.0, 2.0])), r"robot_0 .*shape \(2,\)"),
    (_actions(robot_1=np.array([[1.0]])), r"robot_1 .*shape \(1, 1\)"),
    (_actions(robot_2=float("nan")), r"robot_2 is nan"),
    (_actions(robot_0=np.array([np.nan])), r"robot_0 is nan"),
    (_actions(robot_0=-1.0), r"robot_0 is -1\.0.*\[0, 100\.0\]"),
    (_actions(robot_0=100.5), r"robot_0 is 100\.5.*\[0, 100\.0\]"),
    (_actions(robot_1=float("inf")), r"robot_1 is inf"),
    (_actions(robot_0="fast"), r"robot_0 .*'fast'"),
    (_actions(robot_1={"v": 1.0}), r"robot_1 .*\{'v': 1\.0\}"),
    (_actions(robot_1=True), r"robot_1 .*True"),
    (_actions(robot_1=np.array([True])), r"robot_1 .*True"),
    (_actions(robot_2=1 + 2j), r"robot_2 .*\(1\+2j\)"),
    (_actions(robot_0=b"1"), r"robot_0 .*b'1'"),
    (_actions(**{"7": 1.0}), r"unknown agent\(s\) \['7'\]"),
    (_actions(robot_9=1.0), r"unknown agent\(s\) \['robot_9'\]"),
    ({"robot_0": 1.0, "robot_1": 1.0}, r"missing .*\['robot_2'\]"),
    ({}, r"missing .*\['robot_0', 'robot_1', 'robot_2'\]"),
    ([1.0, 1.0, 1.0], r"must be a dict .*list"),
    (np.ones(3), r"must be a dict .*ndarray"),
])
def test_bad_actions_raise_value_error_naming_the_value(actions, match):
    env = make()
    env.reset(seed=0)
    before = env.state()
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)  # nothing moved


def test_plain_floats_and_boundary_actions_are_accepted():
    env = make()
    env.reset(seed=0)
    _, rewards, *_ = env.step({"robot_0": 0.0, "robot_1": 100.0, "robot_2": np.float32(2.5)})
    np.testing.assert_array_equal(env.state()[3:6], [0.0, 100.0, 2.5])
    assert set(rewards) == set(AGENTS)


def test_step_outside_an_episode_raises():
    env = make(horizon=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(_actions())
    env.reset(seed=0)
    env.step(_actions())
    env.step(_actions())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(_actions())


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True])
def test_bad_episode_seed_option(bad):
    with pytest.raises(ValueError, match=r"episode_seed.*" + repr(bad).replace(".", r"\.")):
        make().reset(options={"episode_seed": bad})


# --------------------------------------------------------------------------- rendering
def test_unknown_render_mode_raises():
    with pytest.raises(ValueError, match="'ansi'"):
        parallel_env(render_mode="ansi")


def test_render_none_without_render_mode():
    env = make()
    env.reset(seed=0)
    assert env.render() is None


def test_render_rgb_array_changes_as_robots_move():
    env = make(render_mode="rgb_array")
    with pytest.raises(RuntimeError):
        env.render()
    env.reset(options={"episode_seed": 1})
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 0 and first.shape[1] > 0
    np.testing.assert_array_equal(env.render(), first)  # same state, same picture
    for _ in range(20):
        env.step({agent: np.array([5.0]) for agent in env.agents})
    moved = env.render()
    assert moved.shape == first.shape and moved.dtype == np.uint8
    assert (moved != first).any(axis=2).sum() > 100


def test_run_episode_frames():
    env = make(render_mode="rgb_array", horizon=5)
    out = run_episode(env, PPSSAController(HAND_DESIGNED, env.params), options={"episode_seed": 0},
                      frames=True)
    assert len(out["frames"]) == 6  # the start and one per step
    assert all(f.shape == out["frames"][0].shape and f.dtype == np.uint8 for f in out["frames"])


# --------------------------------------------------------------------------- env == simulate
def _compare_with_simulate(ordering, episode_seed, params=None, **env_kwargs):
    env = make(params=params, **env_kwargs)
    out = run_episode(env, PPSSAController(ordering, env.params), options={"episode_seed": episode_seed})
    trace = lt.simulate(ordering, [episode_seed], env.params)
    n = int(trace.n_steps[0])
    got = out["trace"]
    assert out["episode_seed"] == episode_seed
    assert got.reward.shape == (n, 3)
    np.testing.assert_array_equal(got.reward, trace.reward[0, :n])
    np.testing.assert_array_equal(got.active, trace.active[0, :n])
    np.testing.assert_array_equal(got.controlling, trace.controlling[0, :n])
    np.testing.assert_array_equal(got.next_active, trace.next_active[0, :n])
    np.testing.assert_array_equal(out["z"], trace.z[0, :n + 1])
    np.testing.assert_array_equal(out["tilt"], trace.tilt[0, :n + 1])
    assert out["failed"] == bool(trace.failed[0])
    assert out["success"] == bool(trace.success[0])
    return out, trace


@pytest.mark.parametrize("ordering", [HAND_DESIGNED, PUSH_ON_TOP, (2, 1, 0), (4, 3, 2, 1, 0),
                                      (3, 4, 2, 1, 0), (4, 3)])
@pytest.mark.parametrize("episode_seed", [0, 7, 123456789])
def test_controller_through_env_equals_simulate(ordering, episode_seed):
    _compare_with_simulate(ordering, episode_seed)


def test_controller_through_env_equals_simulate_on_a_failing_episode():
    seed = seed_where(PUSH_ON_TOP, failed=True)
    out, trace = _compare_with_simulate(PUSH_ON_TOP, seed)
    assert out["failed"] and trace.failed[0]
    assert len(out["trace"].reward) == trace.n_steps[0] < lt.LiftingParams().horizon


def test_controller_with_names_equals_indices():
    names = [BEHAVIOR_NAMES[i] for i in HAND_DESIGNED]
    out, _ = _compare_with_simulate(names, 5)
    env = make()
    by_index = run_episode(env, PPSSAController(HAND_DESIGNED), options={"episode_seed": 5})
    np.testing.assert_array_equal(out["trace"].reward, by_index["trace"].reward)


@pytest.mark.parametrize("changes", [{"hurry_up_literal": True}, {"delta_z": 0.05, "horizon": 120},
                                     {"tau0": 3.0, "tilt_limit": 7.0}])
def test_controller_through_env_equals_simulate_with_overridden_params(changes):
    for ordering in (HAND_DESIGNED, (3, 4, 2, 1, 0)):
        for seed in (0, 10):
            _compare_with_simulate(ordering, seed, **changes)


PER_ROBOT = {"robot_0": HAND_DESIGNED, "robot_1": PUSH_ON_TOP, "robot_2": (4, 3, 2, 1, 0)}


def test_per_robot_orderings_trace_follows_each_robots_own_ordering():
    env = make()
    controller = PPSSAController(PER_ROBOT, env.params)
    out = run_episode(env, controller, options={"episode_seed": 0})
    got = out["trace"]
    n = len(got.reward)
    assert n > 0
    for i, agent in enumerate(AGENTS):
        ordering = np.array(PER_ROBOT[agent])
        ctrl, nxt = arbitrate(got.active[:, i][None], ordering[None])
        np.testing.assert_array_equal(got.controlling[:, i], ctrl[0])
        np.testing.assert_array_equal(got.next_active[:, i], nxt[0])
    # robot_1 has push_more (always active) on top: it always controls
    np.testing.assert_array_equal(got.controlling[:, 1], 0)
    # the same as one team with three different architectures in simulate
    trace = lt.simulate(np.array([[PER_ROBOT[a] for a in AGENTS]]), [0], env.params)
    k = int(trace.n_steps[0])
    assert k == n
    np.testing.assert_array_equal(got.reward, trace.reward[0, :k])
    np.testing.assert_array_equal(got.controlling, trace.controlling[0, :k])
    np.testing.assert_array_equal(out["z"], trace.z[0, :k + 1])


def test_controller_rejects_bad_orderings():
    with pytest.raises(ValueError, match=r"\['robot_2'\]"):
        PPSSAController({"robot_0": HAND_DESIGNED, "robot_1": HAND_DESIGNED})
    with pytest.raises(ValueError, match="same number of layers"):
        PPSSAController({"robot_0": HAND_DESIGNED, "robot_1": HAND_DESIGNED, "robot_2": (2, 0)})
    with pytest.raises(ValueError, match=r"repeats"):
        PPSSAController((2, 2, 0))
    with pytest.raises(ValueError, match=r"unknown behaviour name 'fly'"):
        PPSSAController(("fly",))


# --------------------------------------------------------------------------- seeding and episode end
def test_reset_with_the_same_seed_gives_identical_trajectories():
    env_a, env_b = make(), make()
    runs = [run_episode(env, PPSSAController(HAND_DESIGNED), seed=42) for env in (env_a, env_a, env_b)]
    for other in runs[1:]:
        assert other["episode_seed"] == runs[0]["episode_seed"]
        np.testing.assert_array_equal(other["z"], runs[0]["z"])
        np.testing.assert_array_equal(other["tilt"], runs[0]["tilt"])
        np.testing.assert_array_equal(other["trace"].reward, runs[0]["trace"].reward)
    different = run_episode(env_a, PPSSAController(HAND_DESIGNED), seed=43)
    assert different["episode_seed"] != runs[0]["episode_seed"]
    assert not np.array_equal(different["z"][0], runs[0]["z"][0])


def test_reset_without_seed_continues_the_generator():
    env = make()
    env.reset(seed=5)
    first = env.episode_seed
    env.reset()
    second = env.episode_seed
    env.reset(seed=5)
    assert env.episode_seed == first
    env.reset()
    assert env.episode_seed == second != first


def _play(env, controller, **reset_kwargs):
    observations, _ = env.reset(**reset_kwargs)
    history = []
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(controller.act(observations))
        history.append((rewards, terminations, truncations, infos))
    return history


def test_termination_on_failure():
    seed = seed_where(PUSH_ON_TOP, failed=True)
    trace = lt.simulate(PUSH_ON_TOP, [seed])
    env = make()
    history = _play(env, PPSSAController(PUSH_ON_TOP), options={"episode_seed": seed})
    assert len(history) == trace.n_steps[0]
    for _, terminations, truncations, infos in history[:-1]:
        assert not any(terminations.values()) and not any(truncations.values())
        assert not any(info["failed"] for info in infos.values())
    rewards, terminations, truncations, infos = history[-1]
    assert terminations == {agent: True for agent in AGENTS}
    assert truncations == {agent: False for agent in AGENTS}
    assert all(info["failed"] and not info["success"] for info in infos.values())
    assert all(info["tilt"] > env.params.tilt_limit for info in infos.values())
    assert env.agents == []
    # the lost tail of the horizon is on the last reward
    n = len(history)
    step_only = lt.step_reward(trace.tilt[0, n - 1], trace.tilt[0, n], trace.z[0, n], trace.v[0, n],
                               n, env.params)
    tail = lt.lost_tail_table(env.params)[n]
    assert tail < -1.0
    for i, agent in enumerate(AGENTS):
        # the env pays the lost steps on the slip step; the batch core's trace keeps them apart
        assert infos[agent]["step_reward"] == trace.reward[0, n - 1, i]
        assert rewards[agent] == trace.reward[0, n - 1, i] + tail
        assert rewards[agent] == pytest.approx(step_only[i] + tail, abs=1e-12)
        assert infos[agent]["lost_reward"] == tail and infos[agent]["lost_steps"] == env.params.horizon - n
        assert rewards[agent] == infos[agent]["step_reward"] + infos[agent]["lost_reward"]
        assert infos[agent]["lost_reward"] == pytest.approx(trace.lost_reward[0, n:].sum(), abs=1e-9)
    # the controller's trace recovers the per-step lost rewards of the batch core, bit for bit
    out = run_episode(make(), PPSSAController(PUSH_ON_TOP), options={"episode_seed": seed})
    assert out["trace"].lost_reward.shape == (env.params.horizon - n,)
    np.testing.assert_array_equal(out["trace"].lost_reward, trace.lost_reward[0, n:])


def test_truncation_at_the_horizon():
    env = make(horizon=7)
    history = _play(env, PPSSAController(HAND_DESIGNED), options={"episode_seed": 0})
    assert len(history) == 7
    for i, (_, terminations, truncations, infos) in enumerate(history):
        last = i == 6
        assert terminations == {agent: False for agent in AGENTS}
        assert truncations == {agent: last for agent in AGENTS}
        assert all(info["step"] == i + 1 for info in infos.values())
        assert not any(info["success"] for info in infos.values())  # far from the goal after 7 steps
    assert env.agents == []


def test_successful_episode_reward_sum_equals_simulate_episode_reward():
    seed = seed_where(HAND_DESIGNED, failed=False)
    trace = lt.simulate(HAND_DESIGNED, [seed])
    assert trace.success[0]
    env = make()
    history = _play(env, PPSSAController(HAND_DESIGNED), options={"episode_seed": seed})
    H = env.params.horizon
    assert len(history) == H
    _, terminations, truncations, infos = history[-1]
    assert all(truncations.values()) and not any(terminations.values())
    assert all(info["success"] and not info["failed"] for info in infos.values())
    total = sum(sum(rewards.values()) for rewards, *_ in history)
    assert total / (H * 3) == pytest.approx(trace.episode_reward[0], rel=1e-12, abs=1e-12)


def test_failing_episode_reward_sum_equals_simulate_episode_reward():
    seed = seed_where(PUSH_ON_TOP, failed=True)
    trace = lt.simulate(PUSH_ON_TOP, [seed])
    env = make()
    history = _play(env, PPSSAController(PUSH_ON_TOP), options={"episode_seed": seed})
    total = sum(sum(rewards.values()) for rewards, *_ in history)
    assert total / (env.params.horizon * 3) == pytest.approx(trace.episode_reward[0], rel=1e-12)


def test_the_v0_id_and_module_are_aliases_that_say_what_changed():
    from ppssa_envs import lifting_v0, lifting_v1

    with pytest.warns(DeprecationWarning, match="lifting_v1.*float32"):
        old = pettingzoo.make("parallel", "ppssa/Lifting-v0", horizon=20)
    new = pettingzoo.make("parallel", ENV_ID, horizon=20)
    assert isinstance(old, LiftingParallelEnv) and old.metadata["name"] == new.metadata["name"] == "lifting_v1"
    old_obs, _ = old.reset(seed=3)
    new_obs, _ = new.reset(seed=3)
    assert all(np.array_equal(old_obs[a], new_obs[a]) for a in AGENTS)
    for factory in ("parallel_env", "env", "raw_env"):
        with pytest.warns(DeprecationWarning, match="changes since v0"):
            getattr(lifting_v0, factory)()
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)
            getattr(lifting_v1, factory)()

"""The architecture-selection meta-environment ``ppssa/ArchitectureSelection-v1`` (single and native
vector), against its module docstring (the spec) and docs/design.md §4."""

from __future__ import annotations

import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import ppssa_envs
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.meta.architecture_selection import ArchitectureSelectionEnv, ArchitectureSelectionVectorEnv
from ppssa_envs.lifting.simulator import HAND_DESIGNED, LiftingParams, N_BEHAVIORS, N_ROBOTS
from ppssa_envs.core.orderings import all_orderings, decode, encode
from ppssa_envs.core.trace import Trace

ENV_ID = "ppssa/ArchitectureSelection-v1"
HORIZON = 60  # short episodes keep the suite fast; every check below holds for any horizon


def make(**kwargs):
    kwargs.setdefault("horizon", HORIZON)
    return gym.make(ENV_ID, **kwargs)


def highest_active_layers(active: np.ndarray, ordering) -> tuple[np.ndarray, np.ndarray]:
    """Controlling / next active layer of every (step, robot), by a plain loop (docs/design.md §2)."""
    t_max, robots, _ = active.shape
    ctrl = np.full((t_max, robots), -1)
    nxt = np.full((t_max, robots), -1)
    for t in range(t_max):
        for r in range(robots):
            layers = [i for i, b in enumerate(ordering) if active[t, r, b]]
            if layers:
                ctrl[t, r] = layers[0]
            if len(layers) > 1:
                nxt[t, r] = layers[1]
    return ctrl, nxt


# --------------------------------------------------------------------------- registration
def test_make_by_id_after_import():
    env = gym.make(ENV_ID, task="lifting")
    assert isinstance(env.unwrapped, ArchitectureSelectionEnv)
    assert env.unwrapped.task.name == "lifting"


def test_make_with_module_prefix():
    env = gym.make("ppssa_envs:ppssa/ArchitectureSelection-v1")
    assert isinstance(env.unwrapped, ArchitectureSelectionEnv)
    obs, _ = env.reset(seed=0)
    _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert terminated and not truncated and math.isfinite(reward)


def test_task_kwargs_reach_the_task():
    env = gym.make(ENV_ID, task="lifting", delta_z=0.05, horizon=17)
    params = env.unwrapped.task.params
    assert (params.delta_z, params.horizon) == (0.05, 17)
    env.reset(seed=0)
    info = env.step(0)[4]
    assert info["trace"].reward.shape[0] <= 17


# --------------------------------------------------------------------------- env checkers
def test_gymnasium_env_checker_passes():
    check_env(make().unwrapped, skip_render_check=True)
    check_env(make(action_encoding="multidiscrete", repeats="collapse").unwrapped, skip_render_check=True)
    check_env(make(n_layers=2).unwrapped, skip_render_check=True)


def test_stable_baselines3_env_checker_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(make().unwrapped, warn=False)
    sb3_checker.check_env(make(action_encoding="multidiscrete", repeats="collapse").unwrapped, warn=False)


# --------------------------------------------------------------------------- spaces
def test_default_spaces():
    env = make()
    assert env.action_space == spaces.Discrete(120)
    assert env.observation_space == spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (1,) and env.observation_space.contains(obs)
    assert info["action"] == -1 and info["trace"].n_steps == 0  # the step keys, "no episode yet"


def test_multidiscrete_option():
    env = make(action_encoding="multidiscrete")
    assert env.action_space == spaces.MultiDiscrete([5] * 5)
    env.reset(seed=0)
    info = env.step(np.array(HAND_DESIGNED))[4]
    assert info["architecture"] == HAND_DESIGNED
    assert info["action"] == encode(HAND_DESIGNED, 5)


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
def test_n_layers_gives_partial_permutations(m):
    env = make(n_layers=m)
    assert env.action_space == spaces.Discrete(math.factorial(5) // math.factorial(5 - m))
    assert make(n_layers=m, action_encoding="multidiscrete").action_space == spaces.MultiDiscrete([5] * m)


def test_n_layers_below_n_runs_episodes():
    env = make(n_layers=3)
    ordering = (2, 4, 0)  # stop_at_goal > slow_down > push_more
    env.reset(seed=3)
    _, reward, terminated, _, info = env.step(encode(ordering, 5))
    assert terminated and math.isfinite(reward)
    assert info["architecture"] == ordering
    trace = info["trace"]
    assert trace.active.shape[1:] == (N_ROBOTS, N_BEHAVIORS)
    for key in ("controlling", "next_active"):
        assert getattr(trace, key).min() >= -1 and getattr(trace, key).max() < 3
    assert (trace.controlling >= 0).any()  # push_more is in T, so some layer controls
    ctrl, nxt = highest_active_layers(trace.active, ordering)
    np.testing.assert_array_equal(trace.controlling, ctrl)
    np.testing.assert_array_equal(trace.next_active, nxt)
    expected = lifting_task.simulate(ordering, [info["episode_seed"]], env.unwrapped.task.params)
    assert reward == pytest.approx(float(expected.episode_reward[0]), rel=1e-12, abs=1e-12)


def test_encode_decode_helpers_round_trip():
    env = make().unwrapped
    for index, ordering in enumerate(all_orderings(5)):
        assert env.decode_action(index) == tuple(ordering)
        assert env.encode_ordering(tuple(ordering)) == index
        assert ppssa_envs.encode(tuple(ordering), 5) == index
        assert ppssa_envs.decode(index, 5) == tuple(ordering)
    md = make(action_encoding="multidiscrete").unwrapped
    np.testing.assert_array_equal(md.encode_ordering(HAND_DESIGNED), HAND_DESIGNED)
    assert md.decode_action(md.encode_ordering(HAND_DESIGNED)) == HAND_DESIGNED


# --------------------------------------------------------------------------- repeats
def test_repeated_behaviour_rejected_by_default():
    env = make(action_encoding="multidiscrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"repeat.*push_more"):
        env.step(np.array([0, 0, 1, 2, 3]))


def test_repeated_behaviour_collapsed_when_asked():
    env = make(action_encoding="multidiscrete", repeats="collapse")
    env.reset(seed=0, options={"episode_seed": 11})
    _, reward, _, _, info = env.step(np.array([2, 1, 2, 0, 1]))
    assert info["architecture"] == (2, 1, 0)  # each lower copy removed, the upper one kept
    expected = lifting_task.simulate((2, 1, 0), [11], env.unwrapped.task.params, record="trace")
    assert reward == pytest.approx(float(expected.episode_reward[0]), rel=1e-12, abs=1e-12)
    assert info["trace"].controlling.max() < 3


def test_bad_repeats_and_encoding_options():
    with pytest.raises(ValueError, match="repeats"):
        make(action_encoding="multidiscrete", repeats="keep")
    with pytest.raises(ValueError, match="action_encoding"):
        make(action_encoding="onehot")


# --------------------------------------------------------------------------- one step
def test_info_keys_shapes_and_types():
    env = make()
    env.reset(seed=0)
    action = encode(HAND_DESIGNED, 5)
    obs, reward, terminated, truncated, info = env.step(action)
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float)
    assert terminated is True and truncated is False
    for key in ("architecture", "trace", "success", "failed", "max_tilt", "final_heights"):
        assert key in info, key
    assert info["architecture"] == HAND_DESIGNED and isinstance(info["architecture"], tuple)
    assert all(type(b) is int for b in info["architecture"])
    trace = info["trace"]
    assert isinstance(trace, Trace) and trace.ordering == HAND_DESIGNED
    t = trace.active.shape[0]
    assert 1 <= t <= HORIZON
    assert trace.active.shape == (t, 3, 5) and trace.active.dtype == bool
    for key in ("controlling", "next_active"):
        assert getattr(trace, key).shape == (t, 3) and np.issubdtype(getattr(trace, key).dtype, np.integer)
        assert getattr(trace, key).min() >= -1 and getattr(trace, key).max() < 5
    assert trace.reward.shape == (t, 3) and np.issubdtype(trace.reward.dtype, np.floating)
    assert isinstance(info["success"], bool) and isinstance(info["failed"], bool)
    assert isinstance(info["max_tilt"], float) and info["max_tilt"] >= 0
    assert np.asarray(info["final_heights"]).shape == (3,)
    # the trace is the PPSSA arbitration of the chosen ordering
    ctrl, nxt = highest_active_layers(trace.active, HAND_DESIGNED)
    np.testing.assert_array_equal(trace.controlling, ctrl)
    np.testing.assert_array_equal(trace.next_active, nxt)


@pytest.mark.parametrize("action", [0, 37, 119])
def test_reward_is_trace_mean_over_horizon(action):
    env = make()
    env.reset(seed=action)
    _, reward, _, _, info = env.step(action)
    horizon = env.unwrapped.task.horizon
    assert horizon == HORIZON
    assert reward == pytest.approx(info["trace"].reward.sum() / (horizon * 3), rel=1e-12, abs=1e-12)


def test_failed_episode_reward_still_over_whole_horizon():
    """A slipping episode stops early; its reward is still divided by the full horizon."""
    env = make(horizon=200)
    ordering = (0, 1, 3, 4, 2)  # push_more on top: pushes regardless of tilt
    failed = None
    for seed in range(40):
        env.reset(options={"episode_seed": seed})
        _, reward, _, _, info = env.step(encode(ordering, 5))
        if info["failed"]:
            failed = (reward, info)
            break
    assert failed is not None, "expected a failing episode with push_more on top"
    reward, info = failed
    steps_run = info["trace"].reward.shape[0]
    assert steps_run < 200
    assert info["trace"].lost_reward.shape == (200 - steps_run,)
    total = info["trace"].reward.sum() + 3 * info["trace"].lost_reward.sum()
    assert reward == pytest.approx(total / (200 * 3), rel=1e-12, abs=1e-12)


def test_stepping_again_without_reset_runs_another_episode():
    env = make()
    env.reset(seed=0)
    first = env.step(3)[4]["episode_seed"]
    _, _, terminated, _, info = env.step(3)
    assert terminated and info["episode_seed"] != first


# --------------------------------------------------------------------------- seeding
def test_seeded_reset_gives_identical_rewards():
    def run(env):
        env.reset(seed=123)
        return [env.step(a)[1] for a in (0, 50, 119, 0)]

    env = make()
    first = run(env)
    assert run(env) == first
    assert run(make()) == first
    env.reset(seed=124)
    assert [env.step(a)[1] for a in (0, 50, 119, 0)] != first


def test_episode_seed_option_matches_simulate():
    env = make()
    for ordering, e in [(HAND_DESIGNED, 5), ((0, 1, 2, 3, 4), 77), ((3, 1, 4, 0, 2), 2**40)]:
        env.reset(options={"episode_seed": e})
        _, reward, _, _, info = env.step(encode(ordering, 5))
        assert info["episode_seed"] == e
        expected = lifting_task.simulate(ordering, [e], LiftingParams(horizon=HORIZON), record="trace")
        assert reward == float(expected.episode_reward[0])
        t = int(expected.n_steps[0])
        for key in ("active", "controlling", "next_active", "reward"):
            np.testing.assert_array_equal(getattr(info["trace"], key), getattr(expected, key)[0, :t])
        assert info["success"] == bool(expected.success[0])
        assert info["failed"] == bool(expected.failed[0])
        assert info["max_tilt"] == float(expected.max_tilt[0])
        np.testing.assert_array_equal(info["final_heights"], expected.final_heights[0])


def test_episode_seed_option_fixes_only_the_next_episode():
    env = make()
    env.reset(seed=0, options={"episode_seed": 9})
    assert env.step(0)[4]["episode_seed"] == 9
    assert env.step(0)[4]["episode_seed"] != 9


@pytest.mark.parametrize("bad", [-1, 1.5, "7", True])
def test_bad_episode_seed_option(bad):
    env = make()
    with pytest.raises(ValueError, match="episode_seed"):
        env.reset(options={"episode_seed": bad})


# --------------------------------------------------------------------------- vector env
def test_native_vector_env_matches_single_env():
    n, s = 6, 1000
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", horizon=HORIZON)
    assert isinstance(venv, ArchitectureSelectionVectorEnv)
    assert venv.single_action_space == spaces.Discrete(120)
    assert venv.action_space == spaces.MultiDiscrete([120] * n)
    obs, _ = venv.reset(seed=0, options={"episode_seed": s})
    assert obs.shape == (n, 1)
    actions = np.array([0, 7, 42, encode(HAND_DESIGNED, 5), 100, 119])
    obs, rewards, terminated, truncated, info = venv.step(actions)
    assert obs.shape == (n, 1) and rewards.shape == (n,)
    assert terminated.all() and not truncated.any()
    np.testing.assert_array_equal(info["episode_seed"], s + np.arange(n))
    assert info["architecture"].shape == (n, 5)
    single = make()
    for k, action in enumerate(actions):
        single.reset(options={"episode_seed": s + k})
        _, reward, _, _, sinfo = single.step(int(action))
        assert rewards[k] == reward, (k, rewards[k], reward)
        assert tuple(info["architecture"][k]) == sinfo["architecture"] == decode(int(action), 5)
        t = int(info["n_steps"][k])
        assert t == sinfo["trace"].reward.shape[0]
        for key in ("active", "controlling", "next_active", "reward"):
            np.testing.assert_array_equal(getattr(info["trace"][k], key), getattr(sinfo["trace"], key))
        assert info["trace"][k] == sinfo["trace"]
        assert bool(info["success"][k]) == sinfo["success"]
        assert bool(info["failed"][k]) == sinfo["failed"]


def test_vector_env_seeded_reset_reproducible():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", horizon=HORIZON)
    venv.reset(seed=5)
    a = venv.step(np.array([1, 2, 3]))[1]
    venv.reset(seed=5)
    np.testing.assert_array_equal(venv.step(np.array([1, 2, 3]))[1], a)


def test_vector_env_bad_actions():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", horizon=HORIZON)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="120"):
        venv.step(np.array([0, 120, 1]))
    with pytest.raises(ValueError, match="-4"):
        venv.step(np.array([0, -4, 1]))
    with pytest.raises(ValueError):
        venv.step(np.array([0.5, 1.0, 2.0]))
    with pytest.raises(ValueError):
        venv.step(np.array([0, 1]))
    with pytest.raises(ValueError):
        ArchitectureSelectionVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="n_layers"):
        ArchitectureSelectionVectorEnv(num_envs=2, n_layers=6)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("action, shown", [(120, "120"), (-1, "-1"), (10**6, "1000000"),
                                           (1.5, "1.5"), (np.float64(3.0), "3.0"),
                                           (np.array([1, 2]), "[1, 2]"), ("3", "'3'")])
def test_bad_discrete_action_names_the_value(action, shown):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(shown)):
        env.step(action)


@pytest.mark.parametrize("action, shown", [([0, 1, 2, 3, 7], "7"), ([0, 1, 2, -1, 4], "-1"),
                                           ([0, 1, 2], "(3,)"), ([0, 1, 2, 3, 4, 0], "(6,)"),
                                           ([0, 1.5, 2, 3, 4], "1.5")])
def test_bad_multidiscrete_action_names_the_value(action, shown):
    env = make(action_encoding="multidiscrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(shown)):
        env.step(np.array(action))


@pytest.mark.parametrize("m", [0, 6, -1])
def test_bad_n_layers(m):
    with pytest.raises(ValueError, match="n_layers"):
        make(n_layers=m)


def test_unknown_task():
    with pytest.raises(ValueError, match="lifting"):
        gym.make(ENV_ID, task="juggling")


def test_vector_env_reports_same_step_autoreset_like_sync_vector_env():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    envs = RecordEpisodeStatistics(gym.make_vec("ppssa/ArchitectureSelection-v1", num_envs=3,
                                                vectorization_mode="vector_entry_point", horizon=30,
                                                autoreset_mode="same_step"))
    envs.reset(seed=0)
    _, reward, terminated, _, info = envs.step(np.array([0, 5, 71]))
    assert terminated.all() and info["_final_obs"].all() and info["_final_info"].all()
    np.testing.assert_array_equal(info["final_info"]["architecture"], info["architecture"])
    np.testing.assert_allclose(info["episode"]["r"], reward)  # one-step episodes
    assert (info["episode"]["l"] == 1).all()


@pytest.mark.parametrize("wrap", ["flatten", "dtype", "transform", "normalize_reward", "clip_reward",
                                  "dict_info_to_list"])
def test_vector_env_works_with_gymnasium_vector_wrappers(wrap):
    from gymnasium.wrappers import vector as vw

    wrappers = {
        "flatten": vw.FlattenObservation,
        "dtype": lambda e: vw.DtypeObservation(e, np.float64),
        "transform": lambda e: vw.TransformObservation(e, lambda o: o + 1.0, e.observation_space),
        "normalize_reward": vw.NormalizeReward,
        "clip_reward": lambda e: vw.ClipReward(e, -1.0, 1.0),
        "dict_info_to_list": vw.DictInfoToList,
    }
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", horizon=30)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.DISABLED
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="overflow encountered in cast")  # Gymnasium 1.4, Box(float32)
        wrapped = wrappers[wrap](envs)
        wrapped.reset(seed=0)
        for _ in range(3):  # stepping again without a reset: every step is a fresh episode
            obs, reward, terminated, truncated, info = wrapped.step(wrapped.action_space.sample())
    assert terminated.all() and not truncated.any() and np.isfinite(reward).all()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_sync_and_async_with_the_trace(mode):
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode=mode, horizon=60)
    envs.reset(seed=0)
    lengths = set()
    for step in range(4):  # episodes of different lengths (push_more on top slips early)
        _, reward, terminated, _, info = envs.step(np.array([0, encode(HAND_DESIGNED, 5), 7]))
        assert np.isfinite(reward).all()
        assert terminated.all() == (step % 2 == 0)  # Gymnasium's NEXT_STEP: every other step resets
        if terminated.all():
            assert all(isinstance(t, Trace) for t in info["trace"])
            lengths |= {t.n_steps for t in info["trace"]}
    assert len(lengths) > 1, lengths
    envs.close()


def test_reset_and_step_infos_have_the_same_keys_and_types():
    env = gym.make(ENV_ID, horizon=30)
    _, reset_info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(env.action_space.sample())
    assert reset_info.keys() == step_info.keys()
    for key in step_info:
        assert type(reset_info[key]) is type(step_info[key]), key


@pytest.mark.parametrize("task_kwargs", [{"horizon": 30}, {"task": "synthetic", "n_behaviors": 4, "horizon": 5}])
@pytest.mark.parametrize("record_trace", [True, False])
def test_single_and_vector_infos_have_the_same_keys_at_reset_and_step(task_kwargs, record_trace):
    """One info builder: the vector env's infos are the single env's, batched (reset included)."""
    single = gym.make(ENV_ID, record_trace=record_trace, **task_kwargs)
    vector = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", record_trace=record_trace,
                          **task_kwargs)
    _, single_reset = single.reset(seed=0)
    _, vector_reset = vector.reset(seed=0)
    _, _, _, _, single_step = single.step(single.action_space.sample())
    _, _, _, _, vector_step = vector.step(vector.action_space.sample())
    keys = single_reset.keys()
    assert {"action", "architecture", "episode_reward", "episode_seed", "n_steps"} <= set(keys)
    assert ("trace" in keys) == record_trace
    assert keys == single_step.keys() == vector_reset.keys() == vector_step.keys()
    for key in keys:
        assert len(vector_reset[key]) == len(vector_step[key]) == 3, key
        single_value = np.asarray(single_step[key]) if key != "trace" else single_step[key]
        if key != "trace":
            assert np.asarray(vector_step[key]).shape[1:] == single_value.shape, key
            assert np.asarray(vector_reset[key]).dtype.kind == np.asarray(vector_step[key]).dtype.kind, key
    assert (vector_reset["action"] == -1).all() and (vector_reset["n_steps"] == 0).all()
    assert (vector_reset["episode_seed"] == -1).all()
    _, fixed = vector.reset(options={"episode_seed": 40})
    assert fixed["episode_seed"].tolist() == [40, 41, 42]
    single_index = encode(single_step["architecture"], single.unwrapped.n_behaviors)
    assert single_step["action"] == single_index
    if record_trace:
        assert single_step["n_steps"] == single_step["trace"].n_steps
        assert vector_step["n_steps"].tolist() == [t.n_steps for t in vector_step["trace"]]
    assert vector_step["action"].tolist() == [encode(tuple(a), vector.n_behaviors) for a in vector_step["architecture"]]


class _CountingTask:
    """The lifting task, counting its runs; with or without the declared outcome schema."""

    def __init__(self, declare: bool) -> None:
        from ppssa_envs.lifting.task import LiftingTask

        self.inner, self.runs = LiftingTask(horizon=20), 0
        self.name, self.n_behaviors, self.n_robots = "counting", N_BEHAVIORS, N_ROBOTS
        self.behavior_names = self.inner.behavior_names
        if declare:
            self.outcome_schema = self.inner.outcome_schema

    def run(self, orderings, seeds, record="trace"):
        self.runs += 1
        return self.inner.run(orderings, seeds, record=record)

    def config(self):
        return self.inner.config()


def test_reset_info_comes_from_the_declared_outcome_schema_not_a_probe_episode():
    task = _CountingTask(declare=True)
    env = ArchitectureSelectionEnv(task=task)
    vector = ArchitectureSelectionVectorEnv(2, task=task)
    _, info = env.reset(seed=0)
    vector.reset(seed=0)
    assert task.runs == 0
    assert info["final_heights"].shape == (N_ROBOTS,) and info["success"] is False and info["max_tilt"] == 0.0
    # a task without the hook is asked by one probe episode, once
    legacy = _CountingTask(declare=False)
    env = ArchitectureSelectionEnv(task=legacy)
    _, legacy_info = env.reset(seed=0)
    env.reset(seed=1)
    assert legacy.runs == 1
    assert legacy_info.keys() == info.keys()
    assert all(type(legacy_info[k]) is type(info[k]) for k in info)


def test_the_lifting_tasks_declared_outcome_schema_is_what_it_returns():
    from ppssa_envs.core.task import outcome_schema_of
    from ppssa_envs.lifting.task import LiftingTask

    task = LiftingTask(horizon=25)
    batch = task.run(np.array([HAND_DESIGNED, HAND_DESIGNED[::-1]]), np.array([1, 2]))
    assert outcome_schema_of(batch) == task.outcome_schema()


def test_the_v0_id_is_an_alias_that_says_what_changed():
    with pytest.warns(DeprecationWarning, match="ArchitectureSelection-v1.*n_steps"):
        old = gym.make("ppssa/ArchitectureSelection-v0", horizon=30)
    new = gym.make(ENV_ID, horizon=30)
    assert isinstance(old.unwrapped, ArchitectureSelectionEnv)
    old.reset(seed=4)
    new.reset(seed=4)
    assert old.step(17)[1] == new.step(17)[1]
    with pytest.warns(DeprecationWarning, match="ArchitectureSelection-v1"):
        vector = gym.make_vec("ppssa/ArchitectureSelection-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(vector, ArchitectureSelectionVectorEnv)


@pytest.mark.parametrize("kwargs, match", [
    ({"task": None}, "task must be"),
    ({"params": {"delta_z": 0.1}}, "LiftingParams"),
    ({"record_trace": "no"}, "record_trace"),
    ({"task": "synthetic", "n_behaviors": 5.7}, "n_behaviors"),
    ({"task": "synthetic", "n_behaviors": 21}, "multidiscrete"),
])
def test_bad_construction_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)


def test_twenty_one_behaviours_work_with_multidiscrete():
    env = gym.make(ENV_ID, task="synthetic", n_behaviors=21, action_encoding="multidiscrete", horizon=5)
    env.reset(seed=0)
    _, reward, *_ = env.step(np.arange(21))
    assert np.isfinite(reward)


@pytest.mark.parametrize("reset, match", [
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"seed": "abc"}, "seed"),
    ({"options": "episode_seed"}, "options must be a dict"), ({"options": {"episode_seed": 2**64}}, "episode_seed"),
])
def test_bad_reset_arguments_are_named(reset, match):
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=match):
        env.reset(**reset)


def test_vector_env_takes_large_fixed_episode_seeds_without_wrapping():
    envs = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", horizon=20)
    envs.reset(options={"episode_seed": 2**63 - 2})
    info = envs.step(np.zeros(4, dtype=np.int64))[4]
    assert [int(s) for s in info["episode_seed"]] == [2**63 - 2 + k for k in range(4)]
    single = gym.make(ENV_ID, horizon=20)
    single.reset(options={"episode_seed": 2**63 + 1})  # the vector env's 4th sub-env's episode
    envs.reset(options={"episode_seed": 2**63 - 2})
    assert single.step(0)[1] == envs.step(np.zeros(4, dtype=np.int64))[1][3]
    with pytest.raises(ValueError, match="episode_seed"):
        envs.reset(options={"episode_seed": 2**64 - 2})  # 2**64 - 2 + 3 would overflow


@pytest.mark.parametrize("action", [True, 1 + 2j, b"x", 3.0, "7", None])
def test_actions_of_the_wrong_type_are_refused(action):
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)

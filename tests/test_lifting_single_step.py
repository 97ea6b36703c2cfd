"""The single lifting env steps in Python floats (``ppssa_envs.lifting.single_step``): its
episodes must be the previous env's bit for bit.

The reference is a frozen copy of the env as it was (``tests/frozen_lifting_env.py``, stepping
``model.advance`` on a batch of one). Both envs play the same seeds under the same actions, side
by side, and every output is compared exactly: observations (dtype, shape, bytes), rewards
(the float's bits, so the sign of a zero counts), terminations, truncations, infos (keys in
order, types, bits), the agents, ``state()``, ``exact_state()`` and ``exact_observations()``;
bad actions must raise the same exception with the same message.
"""

from __future__ import annotations

import copy
import math
import pickle
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from frozen_lifting_env import FrozenLiftingParallelEnv
from ppssa_envs.lifting.controller import PPSSAController
from ppssa_envs.lifting.lifting import LiftingParallelEnv
from ppssa_envs.lifting.simulator import HAND_DESIGNED, LiftingParams


def assert_same(new, old, where="") -> None:
    """``new`` and ``old`` equal in type and bits, recursively (dict order included)."""
    assert type(new) is type(old), f"{where}: {type(new).__name__} vs {type(old).__name__}"
    if isinstance(old, dict):
        assert list(new) == list(old), f"{where}: keys {list(new)} vs {list(old)}"
        for key in old:
            assert_same(new[key], old[key], f"{where}[{key!r}]")
    elif isinstance(old, (list, tuple)):
        assert len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old)):
            assert_same(a, b, f"{where}[{i}]")
    elif isinstance(old, np.ndarray):
        assert (new.dtype, new.shape, new.flags.writeable) == (old.dtype, old.shape, old.flags.writeable), where
        assert new.tobytes() == old.tobytes(), f"{where}: {new!r} vs {old!r}"
    elif isinstance(old, float):
        assert struct.pack("<d", new) == struct.pack("<d", old), f"{where}: {new!r} vs {old!r}"
    else:
        assert new == old, f"{where}: {new!r} vs {old!r}"


def both(params: LiftingParams | None = None) -> tuple[LiftingParallelEnv, FrozenLiftingParallelEnv]:
    return LiftingParallelEnv(params=params), FrozenLiftingParallelEnv(params=params)


def assert_same_views(new_env, old_env, where: str) -> None:
    assert new_env.agents == old_env.agents, where
    assert_same(new_env.state(), old_env.state(), f"{where} state()")
    assert_same(new_env.exact_state(), old_env.exact_state(), f"{where} exact_state()")
    assert_same(new_env.exact_observations(), old_env.exact_observations(), f"{where} exact_observations()")


def play_side_by_side(new_env, old_env, choose_actions, reset_kwargs) -> int:
    """Play one episode in both envs; ``choose_actions(observations, step)`` gives the actions
    (the same object to both). Returns the steps played."""
    new_out, old_out = new_env.reset(**reset_kwargs), old_env.reset(**reset_kwargs)
    assert_same(new_out, old_out, "reset")
    assert_same_views(new_env, old_env, "reset")
    observations, step = new_out[0], 0
    while old_env.agents:
        actions = choose_actions(new_env, observations, step)
        new_out, old_out = new_env.step(actions), old_env.step(actions)
        assert_same(new_out, old_out, f"step {step + 1}")
        assert_same_views(new_env, old_env, f"step {step + 1}")
        observations, step = new_out[0], step + 1
    assert not new_env.agents
    return step


def as_kind(value: float, kind: str):
    """One commanded velocity in one of the accepted action forms."""
    return {
        "f32": lambda v: np.array([v], dtype=np.float32),
        "f64": lambda v: np.array([v], dtype=np.float64),
        "float": float,
        "np_float64": np.float64,
        "np_float32": np.float32,
        "zero_d": lambda v: np.array(v),
        "list": lambda v: [v],
        "int": lambda v: int(v),
        "np_int": lambda v: np.int64(int(v)),
    }[kind](value)


KINDS = ("f32", "f64", "float", "np_float64", "np_float32", "zero_d", "list", "int", "np_int")


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("high", [8.0, 100.0])
def test_random_float_array_actions_play_the_same_episodes(seed, high):
    """The common case (float32 arrays of shape (1,) as a Box samples them), random velocities
    up to the speed caps (the object tilts, often slips) or up to the command limit."""
    rng = np.random.default_rng(seed)
    new_env, old_env = both()

    def actions(env, observations, step):
        return {a: rng.uniform(0.0, high, size=1).astype(np.float32) for a in env.possible_agents}

    for episode in range(3):
        play_side_by_side(new_env, old_env, actions, {"seed": seed} if episode == 0 else {})


@pytest.mark.parametrize("ordering", [HAND_DESIGNED, (0, 1, 2, 3, 4), (2, 4, 3, 1, 0)])
@pytest.mark.parametrize("episode_seed", [0, 7, 2**64 - 1])
def test_ppssa_controller_episodes_are_the_same(ordering, episode_seed):
    """The PPSSA controller's float64 commands (zeros at the goal, v_max, ...)."""
    new_env, old_env = both()
    controller = PPSSAController(ordering, new_env.params)

    def actions(env, observations, step):
        return controller.act(env.exact_observations())

    play_side_by_side(new_env, old_env, actions, {"options": {"episode_seed": episode_seed}})


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**63 - 2),
    values=st.lists(st.one_of(st.sampled_from([0.0, -0.0, 1.0, 5.0, 8.0, 100.0, 100.0 + 1e-6, 4.999999999]),
                              st.floats(0.0, 100.0)), min_size=3, max_size=60),
    kinds=st.lists(st.sampled_from(KINDS), min_size=3, max_size=7),
    params=st.sampled_from([None, LiftingParams(delta_z=0.05), LiftingParams(horizon=37, v_command_limit=7.3),
                            LiftingParams(hurry_up_literal=True, tau0=2.0, dt=1)]),
)
def test_any_accepted_action_form_and_edge_value_plays_the_same_episode(seed, values, kinds, params):
    """Every accepted form (arrays, scalars, ints, lists), ``-0.0``, the limit and values just
    above it (within float32 rounding: clipped), cycled over the episode."""
    new_env, old_env = both(params)
    limit = new_env.params.v_command_limit
    accepted = float(np.float32(new_env._action_high))

    def actions(env, observations, step):
        out = {}
        for i, agent in enumerate(env.possible_agents):
            value = min(values[(3 * step + i) % len(values)], accepted)
            kind = kinds[(step + i) % len(kinds)]
            if kind in ("int", "np_int") and not value.is_integer():
                kind = "f64"
            if kind in ("f32", "np_float32") and float(np.float32(value)) > accepted:
                kind = "f64"
            out[agent] = as_kind(min(value, limit) if kind in ("int", "np_int") else value, kind)
        return out

    play_side_by_side(new_env, old_env, actions, {"seed": seed})


BAD_ACTIONS = [
    None,
    [np.array([1.0])] * 3,
    {"robot_0": np.array([1.0]), "robot_1": np.array([1.0])},  # one missing
    {"robot_0": np.array([1.0]), "robot_1": np.array([1.0]), "robot_2": np.array([1.0]), "robot_3": 1.0},
    {"robot_0": np.array([1.0]), "robot_1": np.array([1.0]), 7: 1.0},
    {"robot_0": np.array([1.0]), "robot_1": np.array([-1.0]), "robot_2": np.array([1.0])},
    {"robot_0": np.array([1.0]), "robot_1": np.array([1.0]), "robot_2": np.array([np.nan])},
    {"robot_0": np.array([101.0]), "robot_1": np.array([1.0]), "robot_2": np.array([1.0])},
    {"robot_0": np.array([1.0, 2.0]), "robot_1": np.array([1.0]), "robot_2": np.array([1.0])},
    {"robot_0": np.array([[1.0]]), "robot_1": np.array([1.0]), "robot_2": np.array([1.0])},
    {"robot_0": "1.0", "robot_1": np.array([1.0]), "robot_2": np.array([1.0])},
    {"robot_0": True, "robot_1": np.array([1.0]), "robot_2": np.array([1.0])},
    {"robot_0": 1.0, "robot_1": 1j, "robot_2": np.array([1.0])},
    {"robot_0": 1.0, "robot_1": 2.0, "robot_2": np.array([math.inf])},
    {"robot_0": 1.0, "robot_1": 2.0, "robot_2": {"v": 1.0}},
    {"robot_0": 1.0, "robot_1": 2.0, "robot_2": np.array([1], dtype=np.complex128)},
    {"robot_0": 1.0, "robot_1": 2.0, "robot_2": np.array([b"1"])},
]


@pytest.mark.parametrize("actions", BAD_ACTIONS, ids=range(len(BAD_ACTIONS)))
def test_bad_actions_raise_the_same_errors(actions):
    new_env, old_env = both()
    new_env.reset(seed=3)
    old_env.reset(seed=3)
    with pytest.raises(Exception) as old_error:
        old_env.step(actions)
    with pytest.raises(type(old_error.value)) as new_error:
        new_env.step(actions)
    assert str(new_error.value) == str(old_error.value)
    # the bad call changed nothing: both go on with the same episode
    good = {a: np.array([3.0], dtype=np.float32) for a in new_env.possible_agents}
    assert_same(new_env.step(good), old_env.step(good), "after a bad action")


def test_step_before_reset_and_after_the_end_raise_the_same_errors():
    new_env, old_env = both(LiftingParams(horizon=2))
    good = {a: np.array([3.0]) for a in new_env.possible_agents}
    for env in (new_env, old_env):
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(good)
        with pytest.raises(RuntimeError, match="before reset"):
            env.state()
        with pytest.raises(RuntimeError, match="before reset"):
            env.exact_observations()
        env.reset(seed=0)
        env.step(good)
        env.step(good)
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(good)
    assert_same_views(new_env, old_env, "after the end")


def test_returned_observations_are_not_changed_by_later_steps():
    env = LiftingParallelEnv()
    observations, _ = env.reset(seed=5)
    kept = [observations]
    copies = [{a: o.copy() for a, o in observations.items()}]
    while env.agents:
        observations = env.step({a: np.array([6.0], dtype=np.float32) for a in env.agents})[0]
        kept.append(observations)
        copies.append({a: o.copy() for a, o in observations.items()})
    for held, copied in zip(kept, copies):
        assert_same(held, copied)


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda env: pickle.loads(pickle.dumps(env))])
def test_a_copy_taken_mid_episode_continues_the_same_episode(clone):
    env = LiftingParallelEnv()
    env.reset(seed=11)
    actions = {a: np.array([2.5]) for a in env.possible_agents}
    for _ in range(20):
        env.step(actions)
    twin = clone(env)
    for _ in range(30):
        assert_same(twin.step(actions), env.step(actions))
    assert_same(twin.reset(), env.reset())  # the seeded generator travelled too


@pytest.mark.parametrize("container", ["reversed", "ordered", "subclass"])
def test_action_dicts_in_another_order_or_of_another_type_play_the_same_episode(container):
    from collections import OrderedDict

    class Actions(dict):
        pass

    rng = np.random.default_rng(4)
    new_env, old_env = both()

    def actions(env, observations, step):
        items = [(a, rng.uniform(0.0, 9.0, size=1)) for a in env.possible_agents]
        if container == "reversed":
            return dict(reversed(items))
        return (OrderedDict if container == "ordered" else Actions)(items)

    play_side_by_side(new_env, old_env, actions, {"seed": 9})


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**64 - 1),
       commands=st.lists(st.tuples(*[st.one_of(st.floats(-5.0, 120.0), st.sampled_from([0.0, -0.0, 100.0]))] * 3),
                         min_size=1, max_size=40))
def test_single_episode_advance_is_model_advance_on_a_batch_of_one(seed, commands):
    """The step itself, against the model's batch step, for any command (negative, above the
    limit, signed zeros: the env never sends those, the class handles them as the model does)."""
    from ppssa_envs.lifting import model
    from ppssa_envs.lifting.single_step import SingleEpisode

    params = LiftingParams()
    episode = SingleEpisode(seed, params)
    state = model.initial_state(model.sample_episodes(np.array([seed], dtype=np.uint64), params), params)
    for command in commands:
        if not episode.running:
            break
        reward, slipped = model.advance(state, np.array([command]), params, include_lost=False)
        *own, failed = episode.advance(*command)
        assert_same(own, reward[0].tolist(), "reward")
        assert failed is bool(slipped[0])
        assert_same(episode.z, state.z[0].tolist(), "z")
        assert_same(episode.v, state.v[0].tolist(), "v")
        assert_same(episode.tilt, float(state.tilt[0]), "tilt")
        assert (episode.step, episode.failed) == (int(state.step[0]), bool(state.failed[0]))

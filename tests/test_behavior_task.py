"""The generic task over an outside env (:mod:`ppssa_envs.core.behavior_task`): trace, seeds, horizon,
errors, vectorised behaviours, PettingZoo parallel envs, and the meta-env and learners on it."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test

import ppssa_envs  # noqa: F401  (registers the meta-env)
import ppssa_learners
from ppssa_envs.core.behavior_task import Behavior, BehaviorError, BehaviorTask, as_behavior
from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate

HORIZON = 60


def falling(o):
    return o[2] + 0.5 * o[3]


def cartpole_behaviors(vectorized: bool = False) -> list[Behavior]:
    if vectorized:
        fall = lambda s: s[:, 2] + 0.5 * s[:, 3]  # noqa: E731
        return [
            Behavior("catch_left", lambda s: fall(s) < -0.02, lambda s: np.zeros(len(s), dtype=np.int64), True),
            Behavior("catch_right", lambda s: fall(s) > 0.02, lambda s: np.ones(len(s), dtype=np.int64), True),
            Behavior("recenter", lambda s: np.ones(len(s), dtype=bool), lambda s: (s[:, 0] < 0).astype(np.int64),
                     True),
        ]
    return [
        Behavior("catch_left", lambda o: falling(o) < -0.02, lambda o: 0),
        Behavior("catch_right", lambda o: falling(o) > 0.02, lambda o: 1),
        Behavior("recenter", lambda o: True, lambda o: int(o[0] < 0)),
    ]


@functools.lru_cache(maxsize=None)
def cartpole(vectorized: bool = False) -> BehaviorTask:
    return BehaviorTask("CartPole-v1", cartpole_behaviors(vectorized), horizon=HORIZON, name="cartpole")


ORDERINGS = all_orderings(3)


def run_all(task, seeds=(0, 1, 2), record="trace"):
    seeds = np.array(seeds)
    return task.run(np.repeat(ORDERINGS, len(seeds), axis=0), np.tile(seeds, len(ORDERINGS)), record=record)


# --------------------------------------------------------------------------- the trace
def test_trace_shapes_padding_and_reward():
    batch = run_all(cartpole())
    B = len(ORDERINGS) * 3
    assert batch.active.shape == (B, HORIZON, 1, 3)
    assert batch.controlling.shape == batch.next_active.shape == batch.reward.shape == (B, HORIZON, 1)
    assert batch.lost_reward.shape == (B, HORIZON)
    for b in range(B):
        t = int(batch.n_steps[b])
        assert 1 <= t <= HORIZON
        # padded after the end: nothing active, no layer, no reward
        assert not batch.active[b, t:].any()
        assert (batch.controlling[b, t:] == -1).all() and (batch.next_active[b, t:] == -1).all()
        assert (batch.reward[b, t:] == 0).all() and (batch.reward[b, :t] == 1).all()  # CartPole: +1 a step
        # the controlling/next layers are the arbitration of the recorded activations
        ctrl, nxt = arbitrate(batch.active[b, :t, 0], np.broadcast_to(batch.orderings[b, 0], (t, 3)))
        assert np.array_equal(ctrl, batch.controlling[b, :t, 0]) and np.array_equal(nxt, batch.next_active[b, :t, 0])
    # the episode reward is the return over the horizon (lost steps count 0)
    np.testing.assert_allclose(batch.episode_reward, batch.n_steps / HORIZON)
    np.testing.assert_allclose(batch.outcome["return"], batch.n_steps)
    assert (batch.outcome["terminated"] == (batch.n_steps < HORIZON)).all()
    assert (batch.outcome["truncated"] == False).all()  # noqa: E712  (the horizon is not the env's limit)


def test_the_ordering_matters_and_recenter_on_top_fails():
    batch = run_all(cartpole(), seeds=range(5), record="none")
    value = batch.episode_reward.reshape(len(ORDERINGS), 5).mean(axis=1)
    good = [i for i, o in enumerate(ORDERINGS) if o[-1] == 2]  # recenter below both catches
    assert (value[good] == 1.0).all() and np.delete(value, good).max() < 0.9
    assert value[[4, 5]].max() < 0.6  # recenter on top


def test_same_seed_is_the_same_start_under_every_ordering_and_runs_are_reproducible():
    task = cartpole()
    first = run_all(task, seeds=(7,))
    again = run_all(cartpole(vectorized=True), seeds=(7,))  # another task object, fresh envs
    for name in ("episode_reward", "n_steps", "active", "controlling", "next_active", "reward"):
        assert np.array_equal(getattr(first, name), getattr(again, name)), name
    # the first step's activations depend only on the start: the same under all 6 orderings
    assert (first.active[:, 0] == first.active[0, 0]).all()
    assert np.array_equal(task.run(ORDERINGS[:1], np.array([7])).reward, first.reward[:1])


def test_a_batch_larger_than_max_envs_runs_in_slices_with_the_same_results():
    sliced = BehaviorTask("CartPole-v1", cartpole_behaviors(True), horizon=HORIZON, max_envs=4)
    whole = run_all(cartpole(vectorized=True))
    parts = run_all(sliced)
    assert len(sliced._envs) == 4
    for name in ("episode_reward", "n_steps", "active", "controlling", "next_active", "reward", "lost_reward"):
        assert np.array_equal(getattr(whole, name), getattr(parts, name)), name
    for key in whole.outcome:
        assert np.array_equal(whole.outcome[key], parts.outcome[key]), key


def test_vectorized_and_plain_behaviours_agree():
    plain, vector = run_all(cartpole()), run_all(cartpole(vectorized=True))
    for name in ("episode_reward", "n_steps", "active", "controlling", "next_active", "reward", "lost_reward"):
        assert np.array_equal(getattr(plain, name), getattr(vector, name)), name


def test_horizon_defaults_to_the_env_limit_and_lost_step_reward_counts():
    assert BehaviorTask("CartPole-v1", cartpole_behaviors()).horizon == 500
    task = BehaviorTask("CartPole-v1", cartpole_behaviors(), horizon=HORIZON, lost_step_reward=-1.0)
    batch = task.run(np.array([[2, 0, 1]]), np.array([0]))  # recenter on top: falls early
    t = int(batch.n_steps[0])
    assert t < HORIZON
    assert (batch.lost_reward[0, t:] == -1).all() and (batch.lost_reward[0, :t] == 0).all()
    assert batch.episode_reward[0] == pytest.approx((t - (HORIZON - t)) / HORIZON)
    assert len(batch.trace(0).lost_reward) == HORIZON - t


@settings(max_examples=15, deadline=None)
@given(st.lists(st.permutations([0, 1, 2]), min_size=1, max_size=4),
       st.lists(st.integers(0, 2**62), min_size=4, max_size=4))
def test_every_batch_equals_its_episodes_run_alone(orderings, seeds):
    """An episode's result depends on its ordering and seed only, not on the rest of the batch."""
    task = cartpole(vectorized=True)
    seeds = np.array(seeds[: len(orderings)], dtype=np.int64)
    batch = task.run(np.array(orderings), seeds)
    for b in range(len(orderings)):
        alone = task.run(np.array(orderings[b:b + 1]), seeds[b:b + 1])
        assert alone.episode_reward[0] == batch.episode_reward[b]
        assert np.array_equal(alone.active[0], batch.active[b])


# --------------------------------------------------------------------------- errors
def test_an_action_outside_the_space_names_the_behaviour_and_the_step():
    task = BehaviorTask("CartPole-v1", [Behavior("fine", lambda o: o[2] > 0, lambda o: 1),
                                        Behavior("wild", lambda o: True, lambda o: 7)], horizon=20)
    with pytest.raises(BehaviorError, match=r"behaviour 'wild' returned action 7 at step \d+ .*Discrete\(2\)") as info:
        task.run(np.array([[0, 1]]), np.array([0]))
    assert info.value.behavior == "wild" and info.value.episode_seed == 0


def test_an_exception_in_a_behaviour_is_reported_with_its_name_and_step():
    def boom(o):
        if o[0] > -10:
            raise ZeroDivisionError("no")
        return 0

    task = BehaviorTask("CartPole-v1", [Behavior("always", lambda o: True, boom)], horizon=5)
    with pytest.raises(BehaviorError, match=r"behaviour 'always' raised ZeroDivisionError in act at step 0") as info:
        task.run(np.array([[0]]), np.array([3]))
    assert isinstance(info.value.__cause__, ZeroDivisionError) and info.value.step == 0
    bad_predicate = BehaviorTask("CartPole-v1", [Behavior("odd", lambda o: o[99] > 0, lambda o: 0)], horizon=5,
                                 default_action=0)
    with pytest.raises(BehaviorError, match=r"behaviour 'odd' raised IndexError in is_active at step 0"):
        bad_predicate.run(np.array([[0]]), np.array([3]))


def test_no_active_layer_without_a_default_is_an_error_and_with_one_it_is_sent():
    never = [Behavior("never", lambda o: False, lambda o: 1)]
    with pytest.raises(BehaviorError, match=r"no behaviour is active at step 0 .* no default_action"):
        BehaviorTask("CartPole-v1", never, horizon=5).run(np.array([[0]]), np.array([0]))
    batch = BehaviorTask("CartPole-v1", never, horizon=5, default_action=0).run(np.array([[0]]), np.array([0]))
    assert (batch.controlling[0, : batch.n_steps[0]] == -1).all()
    with pytest.raises(ValueError, match="default_action 5 is not in"):
        BehaviorTask("CartPole-v1", never, horizon=5, default_action=5)


def test_is_active_must_return_booleans():
    task = BehaviorTask("CartPole-v1", [Behavior("vague", lambda o: "yes", lambda o: 0)], horizon=5)
    with pytest.raises(BehaviorError, match=r"'vague': is_active must return a bool, got 'yes' at step 0"):
        task.run(np.array([[0]]), np.array([0]))
    short = BehaviorTask("CartPole-v1", [Behavior("short", lambda s: np.ones(1, bool), lambda s: np.zeros(len(s)), True)],
                         horizon=5)
    with pytest.raises(BehaviorError, match=r"'short': vectorized is_active must return 2 booleans"):
        short.run(np.array([[0], [0]]), np.array([0, 1]))


def test_bad_behaviours_and_arguments_are_rejected():
    with pytest.raises(TypeError, match="a behaviour must be"):
        as_behavior(42)
    with pytest.raises(TypeError, match="is_active must be callable"):
        as_behavior(("x", True, lambda o: 0))
    with pytest.raises(ValueError, match=r"unique, repeated: \['a'\]"):
        BehaviorTask("CartPole-v1", [("a", lambda o: True, lambda o: 0)] * 2)
    with pytest.raises(ValueError, match="at least one behaviour"):
        BehaviorTask("CartPole-v1", [])
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        BehaviorTask("CartPole-v1", cartpole_behaviors(), horizon=0)
    with pytest.raises(TypeError, match="env must be"):
        BehaviorTask(3, cartpole_behaviors())
    task = cartpole()
    with pytest.raises(ValueError, match=r"orderings must be \(B=1, m\)"):
        task.run(np.array([[0, 1, 2], [1, 0, 2]]), np.array([0]))
    with pytest.raises(ValueError, match="behaviour indices in"):
        task.run(np.array([[0, 1, 3]]), np.array([0]))


def test_objects_and_tuples_are_behaviours():
    class Catch:
        name, vectorized = "catch", False

        def is_active(self, o):
            return abs(falling(o)) > 0.02

        def act(self, o):
            return int(falling(o) > 0)

    task = BehaviorTask("CartPole-v1", [Catch(), ("recenter", lambda o: True, lambda o: int(o[0] < 0))], horizon=30)
    assert task.behavior_names == ("catch", "recenter")
    assert task.run(np.array([[0, 1]]), np.array([0])).n_steps[0] == 30


# --------------------------------------------------------------------------- the meta-env and learners
def test_meta_env_passes_check_env_and_the_vector_env_runs_a_batch():
    task = cartpole(vectorized=True)
    env = gym.make("ppssa/ArchitectureSelection-v1", task=task)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(0)
    assert terminated and info["trace"].active.shape[1:] == (1, 3)
    assert info["episode_reward"] == reward and "return" in info
    vec = gym.make_vec("ppssa/ArchitectureSelection-v1", num_envs=4, vectorization_mode="vector_entry_point", task=task)
    vec.reset(seed=0)
    _, rewards, _, _, info = vec.step(np.array([0, 1, 4, 5]))
    assert rewards.shape == (4,) and len(info["trace"]) == 4
    assert all(t.active.shape[1:] == (1, 3) and t.n_steps <= HORIZON for t in info["trace"])


@pytest.mark.parametrize("name, options", [("zo", {}), ("fo", {"selection": "weighted"}), ("egreedy", {})])
def test_learners_run_on_it_unchanged(name, options):
    # FO's default reading keeps (22)'s unweighted sum over the lower behaviours: with rewards that
    # are all positive (CartPole's +1 per step) it puts the always-active recenter on top, above
    # every behaviour it adds to its sum (docs/lunar_lander.md); the weighted reading does not
    task = cartpole(vectorized=True)
    env = gym.make("ppssa/ArchitectureSelection-v1", task=task)
    learner = ppssa_learners.make(name, n_behaviors=3, seed=0, **options)
    env.reset(seed=0)
    for _ in range(25):
        ordering = learner.propose()
        _, reward, _, _, info = env.step(env.unwrapped.encode_ordering(ordering))
        learner.learn(ordering, reward, info)
    if name != "egreedy":  # a plain bandit has tried few of the 6 arms after 25 episodes
        assert learner.greedy()[-1] == 2  # recenter (always active) below both catches


def test_config_names_the_env_and_behaviours():
    config = cartpole().config()
    assert config["task"] == "cartpole" and config["env"] == "CartPole-v1" and config["horizon"] == HORIZON
    assert config["behaviors"] == ["catch_left", "catch_right", "recenter"]


# --------------------------------------------------------------------------- PettingZoo
class Corridor(ParallelEnv):
    """A tiny parallel env: each agent walks a line (action 0 left, 1 right) from a seeded start;
    reward 1 per step within one of the centre, else 0; an agent leaves at |position| >= 3, the
    episode ends at step 30."""

    metadata = {"name": "corridor_v0", "render_modes": []}

    def __init__(self, n_agents: int = 2) -> None:
        self.possible_agents = [f"walker_{i}" for i in range(n_agents)]
        self.render_mode = None
        self._observation_space = spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float32)
        self._action_space = spaces.Discrete(2)

    def observation_space(self, agent):
        return self._observation_space

    def action_space(self, agent):
        return self._action_space

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.position = {a: float(rng.integers(-2, 3)) for a in self.agents}
        self.t = 0
        return {a: np.array([self.position[a]], dtype=np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        for agent, action in actions.items():
            self.position[agent] += 1.0 if action == 1 else -1.0
        obs = {a: np.array([self.position[a]], dtype=np.float32) for a in self.agents}
        rewards = {a: float(abs(self.position[a]) <= 1) for a in self.agents}
        terms = {a: abs(self.position[a]) >= 3 for a in self.agents}
        truncs = {a: self.t >= 30 for a in self.agents}
        infos = {a: {} for a in self.agents}
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos


def walkers() -> list[Behavior]:
    return [
        Behavior("go_left", lambda o: o[0] > 0, lambda o: 0),
        Behavior("go_right", lambda o: o[0] < 0, lambda o: 1),
        Behavior("go_right_always", lambda o: True, lambda o: 1),
    ]


def test_corridor_is_a_valid_parallel_env():
    parallel_api_test(Corridor(), num_cycles=40)


def test_pettingzoo_team_and_per_agent_orderings():
    task = BehaviorTask(Corridor, walkers(), horizon=40, name="corridor")
    assert task.parallel and task.n_robots == 2 and task.horizon == 40
    good, bad = (0, 1, 2), (2, 0, 1)
    team = task.run(np.array([good, bad]), np.array([5, 5]))
    assert team.active.shape == (2, 40, 2, 3) and team.reward.shape == (2, 40, 2)
    assert team.n_steps[0] == 30 and team.outcome["truncated"][0]  # the good team never leaves
    assert team.episode_reward[0] > team.episode_reward[1]
    assert team.outcome["terminated"][1] and team.n_steps[1] < 30  # always right: both walk off
    # one ordering per agent: agent 0 good, agent 1 bad
    mixed = task.run(np.array([[good, bad]]), np.array([5]))
    assert np.array_equal(mixed.reward[0, :, 0], team.reward[0, :, 0])
    left = int(np.flatnonzero(mixed.controlling[0, :, 1] >= 0).max()) + 1  # agent 1 leaves early
    assert left < 30 and (mixed.reward[0, left:, 1] == 0).all() and not mixed.active[0, left:, 1].any()
    env = gym.make("ppssa/ArchitectureSelection-v1", task=task)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.unwrapped.encode_ordering(good))
    assert info["trace"].reward.shape == (30, 2)

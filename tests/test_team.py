"""Per-robot learners: each robot agent carries its own learner and ordering."""

from __future__ import annotations

import numpy as np
import pettingzoo
import pytest

import ppssa_envs  # noqa: F401  (registers the envs)
from ppssa_envs.lifting import simulator as lt
from ppssa_learners.common.team import PerRobotLearners, run_per_robot_episode


def make_env():
    return pettingzoo.make("parallel", "ppssa/Lifting-v1", horizon=60)


def test_each_robot_learns_only_from_its_own_records():
    env = make_env()
    team = PerRobotLearners("zo", env.possible_agents, n_behaviors=5, seed=1, explore=0.0)
    episode = run_per_robot_episode(env, team, options={"episode_seed": 5})
    orderings = episode["orderings"]
    trace = episode["trace"]
    for r, agent in enumerate(env.possible_agents):
        learner = team.learners[agent]
        order = orderings[agent]
        # every credited entry of robot r's table is one of the (layer, behaviour) pairs robot r used
        used = {(int(layer), order[layer]) for layer in trace.controlling[:, r] if layer >= 0}
        touched = {tuple(ix) for ix in np.argwhere(learner.visits > 0)}
        assert touched == {(layer, behavior) for layer, behavior in used}
        assert learner.visits.sum() == (trace.controlling[:, r] >= 0).sum()


def test_per_robot_orderings_match_the_batch_core():
    env = make_env()
    team = PerRobotLearners("fo", env.possible_agents, n_behaviors=5, seed=2)
    for e in range(3):
        episode = run_per_robot_episode(env, team, options={"episode_seed": e})
        order = np.array([[episode["orderings"][a] for a in env.possible_agents]])
        batch = lt.simulate(order, [e], env.params)
        steps = int(batch.n_steps[0])
        np.testing.assert_array_equal(batch.reward[0, :steps], episode["trace"].reward)
        np.testing.assert_array_equal(batch.controlling[0, :steps], episode["trace"].controlling)


def test_seeded_teams_are_identical_and_robots_differ():
    def run(seed):
        env = make_env()
        team = PerRobotLearners("zo", env.possible_agents, n_behaviors=5, seed=seed)
        return [run_per_robot_episode(env, team, options={"episode_seed": e})["orderings"] for e in range(6)]

    assert run(7) == run(7)
    team = PerRobotLearners("zo", ["a", "b"], n_behaviors=5, seed=7, explore=1.0)
    proposals = [team.propose() for _ in range(10)]
    assert any(p["a"] != p["b"] for p in proposals)  # independent exploration streams


def test_state_round_trip_and_bad_input():
    env = make_env()
    team = PerRobotLearners("zo", env.possible_agents, n_behaviors=5, seed=4)
    run_per_robot_episode(env, team, options={"episode_seed": 1})
    copy = PerRobotLearners("zo", env.possible_agents, n_behaviors=5, seed=99)
    copy.load_state_dict(team.state_dict())
    assert copy.propose() == team.propose()
    with pytest.raises(ValueError, match=r"no ordering given for agent\(s\) \['robot_2'\]"):
        team.learn({"robot_0": (0, 1, 2, 3, 4), "robot_1": (0, 1, 2, 3, 4)}, {"controlling": np.zeros((1, 3))}, 60)
    with pytest.raises(ValueError, match="at least one agent"):
        PerRobotLearners("zo", [], n_behaviors=5)
    with pytest.raises(ValueError, match="unknown learner 'nope'"):
        PerRobotLearners("nope", env.possible_agents, n_behaviors=5)

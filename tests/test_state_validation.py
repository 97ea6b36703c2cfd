"""load_state_dict validates everything before it assigns anything (a rejected state changes nothing)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning


@pytest.fixture(scope="module")
def trained():
    task = LiftingTask(horizon=40)
    names = ["zo", "fo", "ucb1", "thompson", "egreedy"]
    learners = [ppssa_learners.make(name, n_behaviors=5, seed=3) for name in names]
    run_learning(task, learners, episode_seed_table(0, len(learners), 6))
    return dict(zip(names, learners))


def snapshot(learner) -> bytes:
    return pickle.dumps(learner.state_dict())


def corrupt(state: dict, path: tuple, value) -> dict:
    bad = copy.deepcopy(state)
    target = bad
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value(target[path[-1]]) if callable(value) else value
    return bad


DECOMPOSITION_DAMAGE = [
    (("values",), lambda v: np.full_like(v, np.nan), "NaN"),
    (("episodes",), -1000, "episodes"),
    (("visits",), lambda v: v - 10**6, "negative"),
    (("values",), lambda v: v[:2], "shape"),
    (("stats", "layer_counts"), lambda v: v[:2], "layer_counts"),
    (("stats", "pattern_counts"), lambda v: -np.ones_like(v), "counts"),
    (("stats", "pattern_keys"), lambda v: v[::-1].copy(), "sorted"),
    (("options",), lambda o: {**o, "alpha0": 7.0}, "alpha0"),
    (("options",), lambda o: {**o, "flavour": "x"}, "options"),
    (("greedy_last",), [0, 0, 1, 2, 3], "repeat"),
    (("rng",), {"bit_generator": "PCG64"}, "rng"),
    (("values",), KeyError, "lacks"),
    (("stats",), None, "stats"),
]


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("path, value, match", DECOMPOSITION_DAMAGE, ids=lambda x: str(x)[:30])
def test_a_corrupt_decomposition_state_is_rejected_and_changes_nothing(trained, name, path, value, match):
    learner = trained[name]
    state = learner.state_dict()
    before = snapshot(learner)
    with pytest.raises(ValueError, match=match):
        learner.load_state_dict(corrupt(state, path, value))
    assert snapshot(learner) == before


BANDIT_DAMAGE = [
    (("counts",), lambda v: v - 5, "negative"),
    (("sums",), lambda v: v * np.nan, "NaN"),
    (("priority",), lambda v: np.zeros_like(v), "permutation"),
    (("episodes",), -1, "episodes"),
    (("options",), lambda o: {**o, "ties": "sideways"}, "ties"),
    (("counts",), KeyError, "lacks"),
]


@pytest.mark.parametrize("name", ["ucb1", "thompson", "egreedy"])
@pytest.mark.parametrize("path, value, match", BANDIT_DAMAGE, ids=lambda x: str(x)[:30])
def test_a_corrupt_bandit_state_is_rejected_and_changes_nothing(trained, name, path, value, match):
    learner = trained[name]
    before = snapshot(learner)
    with pytest.raises(ValueError, match=match):
        learner.load_state_dict(corrupt(learner.state_dict(), path, value))
    assert snapshot(learner) == before


@pytest.mark.parametrize("state", [None, [], "state"])
def test_a_state_that_is_not_a_mapping_is_rejected(trained, state):
    with pytest.raises(ValueError, match="mapping"):
        trained["zo"].load_state_dict(state)


@pytest.mark.parametrize("name", ["zo", "fo", "ucb1", "thompson"])
def test_a_good_state_still_loads(trained, name):
    fresh = ppssa_learners.make(name, n_behaviors=5, seed=99)
    fresh.load_state_dict(trained[name].state_dict())
    assert fresh.greedy() == trained[name].greedy() and fresh.episodes == trained[name].episodes

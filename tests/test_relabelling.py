"""Results do not depend on how the behaviours are numbered (``docs/design.md`` §5).

A learner runs on the task as numbered and on the same task with its behaviours relabelled
(:class:`~ppssa_envs.core.task.RelabelledTask`); its greedy orderings, mapped back to the original
numbering, must have the same distribution of true values. The same check must detect the bias
of breaking ties by ordering index (``ties="lowest"``), so it has the power to fail.
"""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs import all_orderings, encode
from ppssa_envs.synthetic.paper_shapes import SyntheticTask
from ppssa_envs.core.task import RelabelledTask
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning

RUNS = 60
REVERSED = np.array([4, 3, 2, 1, 0])


@pytest.fixture(scope="module")
def lifting():
    task = LiftingTask(delta_z=0.2)
    episodes = episode_seed_table(99, 1, 100)[0]
    orderings = all_orderings(5)
    values = task.run(np.repeat(orderings, episodes.size, axis=0), np.tile(episodes, len(orderings)),
                      record="none").episode_reward.reshape(len(orderings), -1).mean(axis=1)
    return task, values


def greedy_values(task, values, permutation, name, episodes, **options):
    """True value of every run's greedy ordering after each episode, on ``task`` relabelled."""
    relabelled = RelabelledTask(task, permutation)
    learners = [ppssa_learners.make(name, n_behaviors=task.n_behaviors, seed=1000 + r, **options)
                for r in range(RUNS)]
    result = run_learning(relabelled, learners, episode_seed_table(0, RUNS, episodes))
    original = relabelled.to_original(result.greedy)
    return np.array([[values[encode(tuple(o), task.n_behaviors)] for o in run] for run in original])


def z_score(a: np.ndarray, b: np.ndarray) -> float:
    """Welch's statistic of the difference of two means."""
    return float(abs(a.mean() - b.mean()) / np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size + 1e-12))


def test_relabelled_task_runs_the_same_episodes(lifting):
    task, _ = lifting
    relabelled = RelabelledTask(task, REVERSED)
    ordering = np.array([[4 - b for b in (2, 4, 3, 1, 0)]])  # the hand-designed one, renumbered
    a = task.run(np.array([[2, 4, 3, 1, 0]]), np.array([5]))
    b = relabelled.run(ordering, np.array([5]))
    assert a.episode_reward[0] == b.episode_reward[0]
    np.testing.assert_array_equal(a.active[..., REVERSED], b.active)
    np.testing.assert_array_equal(b.orderings[0, 0], ordering[0])
    assert relabelled.behavior_names[0] == "slow_down"
    with pytest.raises(ValueError, match="permutation"):
        RelabelledTask(task, [0, 0, 1, 2, 3])


@pytest.mark.parametrize("name", ["zo", "fo"])
def test_lifting_results_do_not_depend_on_the_numbering(lifting, name):
    task, values = lifting
    plain = greedy_values(task, values, np.arange(5), name, 8)
    relabelled = greedy_values(task, values, REVERSED, name, 8)
    for episode in (2, 7):  # early (ties everywhere) and later
        assert z_score(plain[:, episode], relabelled[:, episode]) < 4.0, episode


def test_the_check_detects_index_order_ties(lifting):
    task, values = lifting
    plain = greedy_values(task, values, np.arange(5), "zo", 3, ties="lowest")
    relabelled = greedy_values(task, values, REVERSED, "zo", 3, ties="lowest")
    assert z_score(plain[:, 2], relabelled[:, 2]) > 4.0


def test_synthetic_results_do_not_depend_on_the_numbering():
    task = SyntheticTask(n_behaviors=5, shape="fo", instance_seed=3, horizon=20)
    values = task.value(all_orderings(5))
    permutation = np.array([2, 0, 4, 1, 3])
    for name in ("fo", "ucb1"):
        plain = greedy_values(task, values, np.arange(5), name, 6)
        relabelled = greedy_values(task, values, permutation, name, 6)
        assert z_score(plain[:, -1], relabelled[:, -1]) < 4.0, name


# every registered learner that reads the trace and is invariant to the numbering
TRACE_READERS = ["trace", "trace-eb", "cucb-zo", "cucb-fo", "cts-zo", "cts-fo"]
#: those with a ``ties`` option, whose index-order mutant ``ties="lowest"`` the check must catch
WITH_TIES = ["zo", "fo", "trace-eb", "cucb-zo", "cucb-fo", "cts-zo", "cts-fo"]


def top_behaviours(task, permutation, name, episodes, **options):
    """(runs, episodes + 1): the behaviour (original numbering) on top of every run's greedy
    ordering before the first episode and after each, on ``task`` relabelled."""
    relabelled = RelabelledTask(task, permutation)
    learners = [ppssa_learners.make(name, n_behaviors=task.n_behaviors, seed=1000 + r, **options)
                for r in range(RUNS)]
    before = np.array([learner.greedy() for learner in learners])[:, None, :]
    result = run_learning(relabelled, learners, episode_seed_table(0, RUNS, episodes))
    return relabelled.to_original(np.concatenate([before, result.greedy], axis=1))[..., 0]


def top_share_z(a: np.ndarray, b: np.ndarray, n: int) -> float:
    """The largest Welch statistic, over the behaviours, of the difference of the shares of runs
    with that behaviour on top."""
    return max(z_score((a == k).astype(float), (b == k).astype(float)) for k in range(n))


SYMMETRIC = dict(n_behaviors=5, shape="zo", instance_seed=3, horizon=20)
PERMUTATION = np.array([2, 0, 4, 1, 3])


@pytest.mark.parametrize("name", TRACE_READERS)
def test_trace_readers_do_not_depend_on_the_numbering(name):
    task = SyntheticTask(**SYMMETRIC)
    values = task.value(all_orderings(5))
    plain = greedy_values(task, values, np.arange(5), name, 6)
    relabelled = greedy_values(task, values, PERMUTATION, name, 6)
    for episode in (0, 5):
        assert z_score(plain[:, episode], relabelled[:, episode]) < 4.0, episode
    plain_top = top_behaviours(task, np.arange(5), name, 2)
    relabelled_top = top_behaviours(task, PERMUTATION, name, 2)
    for episode in range(3):
        assert top_share_z(plain_top[:, episode], relabelled_top[:, episode], 5) < 4.0, episode


@pytest.mark.parametrize("name", WITH_TIES)
def test_the_check_detects_index_order_ties_of_every_learner_with_a_tie_rule(name):
    task = SyntheticTask(**SYMMETRIC)
    plain_top = top_behaviours(task, np.arange(5), name, 2, ties="lowest")
    relabelled_top = top_behaviours(task, PERMUTATION, name, 2, ties="lowest")
    assert max(top_share_z(plain_top[:, e], relabelled_top[:, e], 5) for e in range(3)) > 4.0

"""Which registered trace-reading learners are invariant to the reward's origin and unit, tested.

Every registered learner that reads the trace is declared here (``SHIFT_INVARIANT``): with the
same seed, on the task with every step reward ``r`` replaced by ``a r`` (``a > 0``) it must propose
exactly the same orderings, and by ``r + 2`` as well where it is declared shift-invariant, while
for the paper's ZO/FO and the first trace learner (declared not shift-invariant: their tables
start at 0 and FO's reading (22) sums lower behaviours unweighted, ``docs/trace_learner.md``) the
shift must change the proposals — the documented statement, tested. Each invariance check is
also run on a mutant that must fail it (the semi-bandits' pseudo-record at 0 instead of the mean
step reward; their bonus and draws not scaled by the spread), so it has the power to fail.
The world (``m = n``, some behaviour active at most steps) is one where a shift changes no
ordering's rank. ``tests/test_trace_eb.py`` has the trace-eb mutants.
"""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.core.task import make_task
from ppssa_envs.core.wrappers import ScaledTask, ShiftedTask
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.decomposition.semi_bandits import SemiBandit

#: every registered learner that reads the trace: is it invariant to a shift of every step reward?
SHIFT_INVARIANT = {"zo": False, "fo": False, "trace": False, "trace-eb": True, "cucb-zo": True, "cucb-fo": True,
                   "cts-zo": True, "cts-fo": True, "cascade-klucb": True}


def world():
    return make_task("synthetic", n_behaviors=5, instance_seed=0, noise=0.5, horizon=20, shape="fo")


def proposals(task, name, episodes=40):
    learners = [ppssa_learners.make(name, n_behaviors=5, seed=100 + r) for r in range(2)]
    return run_learning(task, learners, episode_seed_table(3, 2, episodes)).chosen


def test_every_trace_reader_is_declared():
    readers = {m for m in ppssa_learners.available() if ppssa_learners.spec(m).uses_trace
               and ppssa_learners.spec(m).group != "outside"}
    assert readers == set(SHIFT_INVARIANT)


@pytest.mark.parametrize("name", sorted(SHIFT_INVARIANT))
def test_a_shift_of_every_step_reward(name):
    same = np.array_equal(proposals(world(), name), proposals(ShiftedTask(world(), 2.0), name))
    assert same == SHIFT_INVARIANT[name]


@pytest.mark.parametrize("name", sorted(SHIFT_INVARIANT))
@pytest.mark.parametrize("scale", [2.0, 3.7])
def test_a_positive_scaling_of_every_step_reward(name, scale):
    np.testing.assert_array_equal(proposals(world(), name), proposals(ScaledTask(world(), scale), name))


@pytest.mark.parametrize("name", ["cucb-zo", "cts-fo"])
def test_the_shift_check_detects_a_pseudo_record_at_zero(monkeypatch, name):
    monkeypatch.setattr(SemiBandit, "shrunk_means", lambda self: self.values * self.visits / (self.visits + 1))
    assert not np.array_equal(proposals(world(), name), proposals(ShiftedTask(world(), 2.0), name))


@pytest.mark.parametrize("name", ["cucb-zo", "cts-fo"])
def test_the_scale_check_detects_an_unscaled_bonus(monkeypatch, name):
    monkeypatch.setattr(SemiBandit, "reward_std", property(lambda self: 1.0))
    assert not np.array_equal(proposals(world(), name), proposals(ScaledTask(world(), 3.7), name))

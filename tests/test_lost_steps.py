"""Steps lost after the object slips: one record each, credited to what controlled at the slip."""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.task import LiftingTask


def tiny_trace(lost):
    # n = 3, T = (1, 2, 0); two robots, two steps; at the last step robot 0 is controlled by
    # layer 0 (B1) and robot 1 by layer 1 (B2, B1 inactive)
    active = np.array([[[True, True, False], [True, True, True]],
                       [[True, True, True], [True, False, True]]])
    controlling = np.array([[0, 0], [0, 1]])
    next_active = np.array([[2, 1], [1, 2]])
    reward = np.array([[1.0, 2.0], [3.0, 4.0]])
    return {"active": active, "controlling": controlling, "next_active": next_active,
            "reward": reward, "lost_reward": np.asarray(lost, dtype=float)}


def sequential_zo(records, alpha, shape):
    values = np.zeros(shape)
    for (i, j), r in records:
        values[i, j] = (1 - alpha) * values[i, j] + alpha * r
    return values


def test_zo_credits_each_lost_step_to_the_slip_controllers_in_order():
    ordering = (1, 2, 0)
    zo = ppssa_learners.make("zo", n_behaviors=3, alpha0=0.5, decay=1.0, explore=0.0)
    zo.learn(ordering, -1.0, {"architecture": ordering, "trace": tiny_trace([-5.0, -7.0])})
    records = [((0, 1), 1.0), ((0, 1), 2.0), ((0, 1), 3.0), ((1, 2), 4.0),
               # lost steps: step by step, robot by robot, to the slip step's entries
               ((0, 1), -5.0), ((1, 2), -5.0), ((0, 1), -7.0), ((1, 2), -7.0)]
    np.testing.assert_allclose(zo.values, sequential_zo(records, 0.5, (3, 3)), rtol=0, atol=1e-12)
    assert zo.visits[0, 1] == 5 and zo.visits[1, 2] == 3


def test_fo_credits_lost_steps_to_the_slip_records_pair():
    ordering = (1, 2, 0)
    fo = ppssa_learners.make("fo", n_behaviors=3, alpha0=1.0, decay=1.0, explore=0.0)
    fo.learn(ordering, -1.0, {"architecture": ordering, "trace": tiny_trace([-9.0])})
    # with α = 1 an entry holds its last record: robot 0's slip record is B1 > B2 (column 3,
    # also robot 1's first record), robot 1's is B2 > B0 (column 1); both take the lost step's -9
    assert fo.values[1, 3] == -9.0 and fo.values[2, 1] == -9.0 and fo.values[1, 1] == 1.0
    assert fo.visits[1, 3] == 2 + 1 and fo.visits[2, 1] == 1 + 1


def test_no_lost_steps_is_the_plain_update_and_bad_lost_rewards_are_rejected():
    ordering = (1, 2, 0)
    a = ppssa_learners.make("zo", n_behaviors=3, alpha0=0.5, decay=1.0)
    b = ppssa_learners.make("zo", n_behaviors=3, alpha0=0.5, decay=1.0)
    with_empty = tiny_trace([])
    without = {k: v for k, v in tiny_trace([]).items() if k != "lost_reward"}
    a.learn(ordering, 0.0, {"architecture": ordering, "trace": with_empty})
    b.learn(ordering, 0.0, {"architecture": ordering, "trace": without})
    np.testing.assert_array_equal(a.values, b.values)
    for bad, match in (([np.nan], "finite"), ([[1.0]], "1-d")):
        with pytest.raises(ValueError, match=match):
            a.learn(ordering, 0.0, {"architecture": ordering, "trace": tiny_trace(bad)})


def test_learners_see_the_horizon_through_the_lost_steps():
    task = LiftingTask(horizon=120)
    ordering = (0, 1, 2, 3, 4)  # push_more on top: the object slips
    seeds = np.arange(20)
    batch = task.run(np.array([ordering] * seeds.size), seeds)
    b = int(np.flatnonzero(batch.outcome["failed"])[0])
    trace = batch.trace(b)
    steps = trace.reward.shape[0]
    assert trace.lost_reward.shape == (120 - steps,)
    # the trace, lost steps included, adds up to the episode reward over the horizon
    total = trace.reward.sum() + lt.N_ROBOTS * trace.lost_reward.sum()
    assert batch.episode_reward[b] == pytest.approx(total / (120 * lt.N_ROBOTS), abs=1e-12)
    # every record stays on the per-step reward scale: no lump of the whole lost horizon
    assert np.abs(trace.reward).max() < 5 and np.abs(trace.lost_reward).max() < 5
    zo = ppssa_learners.make("zo", n_behaviors=5, schedule="count")
    zo.learn(ordering, float(batch.episode_reward[b]), {"architecture": ordering, "trace": trace})
    # with sample means, the decomposition weighted by the records' frequencies is V_T (4)
    weights = zo.visits / zo.visits.sum()
    assert (zo.values * weights).sum() == pytest.approx(batch.episode_reward[b], abs=1e-9)

"""The higher-order and state-feedback synthetic shapes: traces, exact values against pattern sums
and Monte Carlo, the exact optimum by enumeration, the registry, errors; the reward wrappers."""

from __future__ import annotations

import itertools
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppssa_envs  # noqa: F401  (registers the tasks)
from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.task import make_task
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.wrappers import ScaledTask, ShiftedTask
from ppssa_envs.synthetic.exact import MAX_ENUMERATED
from ppssa_envs.synthetic.higher_order import HigherOrderTask
from ppssa_envs.synthetic.state_feedback import StateFeedbackTask

SHAPES = ["synthetic-higher-order", "synthetic-state-feedback"]


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("robots", [1, 2])
def test_traces_are_valid_arbitration_traces_with_common_random_numbers(name, robots):
    task = make_task(name, n_behaviors=6, instance_seed=2, noise=0.3, horizon=12, robots=robots)
    orderings = all_orderings(6, 4)[[0, 77, 301]]
    batch = task.run(orderings, np.array([5, 6, 7]))
    assert batch.active.shape == (3, 12, robots, 6) and batch.reward.shape == (3, 12, robots)
    for b in range(3):
        trace = batch.trace(b)
        Trace.from_arrays(trace.ordering, trace.active, trace.controlling, trace.next_active, trace.reward)  # checks
    np.testing.assert_allclose(batch.episode_reward, batch.reward.mean(axis=(1, 2)))
    again = task.run(orderings, np.array([5, 6, 7]))
    assert np.array_equal(again.reward, batch.reward) and np.array_equal(again.active, batch.active)
    np.testing.assert_allclose(batch.outcome["expected_reward"], task.value(orderings))


def test_state_feedback_activations_follow_the_previous_controller():
    task = StateFeedbackTask(n_behaviors=3, instance_seed=0, horizon=4000, noise=0.0, p_low=0.05, p_high=0.95)
    batch = task.run(np.array([[0, 1, 2]]), np.array([3]))
    ordering = np.array([0, 1, 2])
    ctrl = batch.controlling[0, :, 0]
    previous = np.concatenate([[3], np.where(ctrl[:-1] >= 0, ordering[np.maximum(ctrl[:-1], 0)], 3)])
    for state in range(4):
        steps = previous == state
        if steps.sum() > 300:
            freq = batch.active[0, steps, 0].mean(axis=0)
            np.testing.assert_allclose(freq, task.activation_table[state], atol=0.1)
    # the reward is the controlling behaviour's mean: a function of the controlling sequence
    controller = np.where(ctrl >= 0, ordering[np.maximum(ctrl, 0)], -1)
    expected = np.where(controller >= 0, task.means[np.maximum(controller, 0)], 0.0)
    np.testing.assert_allclose(batch.reward[0, :, 0], expected)
    assert StateFeedbackTask.controlling_sequence_reward is True
    assert HigherOrderTask.controlling_sequence_reward is False


def test_higher_order_reward_depends_on_the_three_highest_active_layers():
    task = HigherOrderTask(n_behaviors=5, instance_seed=4, noise=0.0, horizon=50)
    ordering = np.array([3, 0, 4, 1, 2])
    batch = task.run(ordering[None], np.array([9]))
    A, B, C, H = task.top_means, task.second_means, task.third_means, task.interaction
    for t in range(50):
        layers = np.flatnonzero(batch.active[0, t, 0][ordering])[:3]
        if layers.size == 0:
            assert batch.reward[0, t, 0] == 0.0
            continue
        b = [int(ordering[i]) for i in layers] + [5] * (3 - layers.size)
        expected = H[b[0], b[1], b[2]] + sum(table[i, ordering[i]] for table, i in zip((A, B, C), layers))
        assert batch.reward[0, t, 0] == pytest.approx(expected)


@pytest.mark.parametrize("name", SHAPES)
def test_exact_values_match_monte_carlo(name):
    task = make_task(name, n_behaviors=5, instance_seed=3, noise=0.5, horizon=10)
    orderings = all_orderings(5, 5)[[0, 40, 119]]
    exact = task.value(orderings)
    episodes = 3000
    for ordering, value in zip(orderings, exact):
        rewards = task.run(np.repeat(ordering[None], episodes, 0), np.arange(episodes), record="none").episode_reward
        assert abs(rewards.mean() - value) < 3.9 * rewards.std(ddof=1) / np.sqrt(episodes)  # 99.99%


def test_higher_order_closed_form_equals_the_pattern_sum():
    task = HigherOrderTask(n_behaviors=6, instance_seed=5, idle_reward=0.3)
    for m in (6, 3, 1):
        chosen = all_orderings(6, m)[::7]
        np.testing.assert_allclose(task.value(chosen), task.value_by_patterns(chosen), atol=1e-12)


@pytest.mark.parametrize("name", SHAPES)
def test_best_is_the_maximum_of_every_ordering_and_beats_random(name):
    task = make_task(name, n_behaviors=6, instance_seed=1)
    orderings, values = task.exact_values()
    assert orderings.shape == (720, 6) and values.shape == (720,)
    best, value = task.best()
    assert value == pytest.approx(values.max()) and task.value(best)[0] == pytest.approx(value)
    assert value > task.random_value() and np.unique(np.round(values, 12)).size > 100
    assert make_task(name, n_behaviors=4, n_layers=2).exact_values()[0].shape == (12, 2)


@pytest.mark.parametrize("name", SHAPES)
def test_enumeration_limit_and_bad_input(name):
    task = make_task(name, n_behaviors=10)
    with pytest.raises(ValueError, match=str(MAX_ENUMERATED)):
        task.best()
    assert np.isfinite(task.value(np.arange(10))[0])  # value() stays exact beyond the limit
    for kwargs, match in [({"n_behaviors": 0}, "n_behaviors"), ({"noise": -1.0}, "noise"),
                          ({"n_behaviors": 3, "n_layers": 4}, "n_layers"), ({"horizon": 2.5}, "horizon"),
                          ({"p_low": 0.7, "p_high": 0.2}, "p_low"), ({"instance_seed": True}, "instance_seed")]:
        with pytest.raises(ValueError, match=match):
            make_task(name, **kwargs)
    with pytest.raises(ValueError, match="repeats"):
        make_task(name, n_behaviors=4).run(np.array([[0, 0, 1, 2]]), np.array([1]))


@pytest.mark.parametrize("name", SHAPES)
def test_shift_and_scale_wrappers_transform_every_reward_and_value(name):
    task = make_task(name, n_behaviors=4, instance_seed=2, horizon=8)
    orderings = all_orderings(4, 4)[[0, 9, 23]]
    seeds = np.array([1, 2, 3])
    base = task.run(orderings, seeds)
    for wrapped, f in [(ShiftedTask(task, 2.5), lambda x: x + 2.5), (ScaledTask(task, 3.0), lambda x: 3.0 * x),
                       (ShiftedTask(ScaledTask(task, 2.0), -1.0), lambda x: 2.0 * x - 1.0)]:
        batch = wrapped.run(orderings, seeds)
        np.testing.assert_allclose(batch.reward, f(base.reward))
        np.testing.assert_allclose(batch.episode_reward, f(base.episode_reward))
        np.testing.assert_allclose(batch.outcome["expected_reward"], f(base.outcome["expected_reward"]))
        assert np.array_equal(batch.active, base.active) and np.array_equal(batch.controlling, base.controlling)
        np.testing.assert_allclose(wrapped.value(orderings), f(task.value(orderings)))
        assert wrapped.best()[0] == task.best()[0] and wrapped.best()[1] == pytest.approx(f(task.best()[1]))
        np.testing.assert_allclose(wrapped.exact_values()[1], f(task.exact_values()[1]))
        assert wrapped.controlling_sequence_reward == task.controlling_sequence_reward
        assert wrapped.horizon == task.horizon and wrapped.n_behaviors == 4
        assert wrapped.config() != task.config()
    nested = pickle.loads(pickle.dumps(ShiftedTask(ScaledTask(task, 2.0), 1.0)))  # executors pickle tasks
    assert nested.config()["reward_shift"] == 1.0 and nested.config()["reward_scale_factor"] == 2.0
    assert not hasattr(ShiftedTask(make_task("cartpole", horizon=5), 1.0), "best")  # only what the inner has
    with pytest.raises(ValueError, match="scale"):
        ScaledTask(task, 0.0)
    with pytest.raises(ValueError, match="shift"):
        ShiftedTask(task, float("nan"))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 6), layers=st.integers(1, 6), idle=st.floats(-2, 2))
def test_higher_order_closed_form_is_the_pattern_sum_for_any_instance(seed, n, layers, idle):
    task = HigherOrderTask(n_behaviors=n, instance_seed=seed, idle_reward=idle, p_low=0.0, p_high=1.0)
    chosen = all_orderings(n, min(layers, n))[::5]
    np.testing.assert_allclose(task.value(chosen), task.value_by_patterns(chosen), atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_state_feedback_value_is_the_sum_over_every_activation_history(seed):
    # n = 3 behaviours, 3 steps: all (2^3)^3 = 512 activation histories, each arbitrated
    task = StateFeedbackTask(n_behaviors=3, instance_seed=seed, horizon=3, idle_reward=0.4)
    patterns = ((np.arange(8)[:, None] >> np.arange(3)) & 1).astype(bool)
    for ordering in ([2, 0, 1], [1, 2], [0]):
        total = 0.0
        for history in itertools.product(range(8), repeat=3):
            state, probability, reward = 3, 1.0, 0.0
            for index in history:
                active = patterns[index]
                p = task.activation_table[state]
                probability *= np.prod(np.where(active, p, 1 - p))
                on = [b for b in ordering if active[b]]
                reward += task.means[on[0]] if on else task.idle_reward
                state = on[0] if on else 3
            total += probability * reward / 3
        assert task.value(ordering)[0] == pytest.approx(total, abs=1e-12)

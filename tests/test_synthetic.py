"""The synthetic task: trace, exact values against Monte Carlo, the exact optimum, learners, errors."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import ppssa_envs  # noqa: F401  (registers the meta-env and task="synthetic")
import ppssa_learners
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.synthetic.paper_shapes import SyntheticTask
from ppssa_envs.core.task import TASKS, make_task


@pytest.mark.parametrize("shape", ["zo", "fo"])
@pytest.mark.parametrize("robots", [1, 2])
def test_trace_and_rewards(shape, robots):
    task = SyntheticTask(n_behaviors=6, shape=shape, instance_seed=1, horizon=15, robots=robots, noise=0.0)
    orderings = all_orderings(6, 4)[[0, 50, 300]]
    batch = task.run(orderings, np.array([1, 2, 3]))
    assert batch.active.shape == (3, 15, robots, 6) and batch.active.dtype == bool
    assert batch.controlling.shape == batch.next_active.shape == batch.reward.shape == (3, 15, robots)
    assert batch.orderings.shape == (3, robots, 4)
    ctrl, nxt = arbitrate(batch.active.reshape(3, -1, 6), orderings)
    assert np.array_equal(ctrl.reshape(3, 15, robots), batch.controlling)
    assert np.array_equal(nxt.reshape(3, 15, robots), batch.next_active)
    # noise-free rewards are the table's means of the situation
    mu = task.instance.means
    b, t, r = 1, 4, 0
    c, q = batch.controlling[b, t, r], batch.next_active[b, t, r]
    top = orderings[b][c] if c >= 0 else None
    expected = 0.0 if c < 0 else (mu[c, top] if shape == "zo" else mu[top, orderings[b][q] + 1 if q >= 0 else 0])
    assert batch.reward[b, t, r] == pytest.approx(expected)
    np.testing.assert_allclose(batch.episode_reward, batch.reward.mean(axis=(1, 2)))
    # common random numbers: an episode seed is the same activations under any ordering
    again = task.run(all_orderings(6, 4)[[7, 7, 7]], np.array([1, 2, 3]))
    assert np.array_equal(again.active, batch.active)
    assert "expected_reward" in batch.outcome


@pytest.mark.parametrize("shape", ["zo", "fo"])
@pytest.mark.parametrize("correlation", [0.0, 0.7])
def test_exact_values_match_pattern_sum_and_monte_carlo(shape, correlation):
    task = SyntheticTask(n_behaviors=5, shape=shape, instance_seed=3, correlation=correlation, horizon=10,
                         noise=0.5, p_low=0.2, p_high=0.7)
    orderings = all_orderings(5, 5)[::17]
    exact = task.value(orderings)
    np.testing.assert_allclose(task.value_by_patterns(orderings), exact, atol=1e-12)
    episodes = 3000
    seeds = np.arange(episodes)
    for ordering, value in zip(orderings[:3], exact[:3]):
        rewards = task.run(np.repeat(ordering[None], episodes, 0), seeds, record="none").episode_reward
        half = 3.9 * rewards.std(ddof=1) / np.sqrt(episodes)  # 99.99% interval: no flaky failures
        assert abs(rewards.mean() - value) < half


def test_marginals_and_correlation_of_the_latent_factor():
    task = SyntheticTask(n_behaviors=4, instance_seed=0, correlation=0.8, activation_probs=[0.5, 0.5, 0.3, 0.9],
                         horizon=50)
    bits, probs = task.pattern_distribution()
    np.testing.assert_allclose(bits.T.astype(float) @ probs, [0.5, 0.5, 0.3, 0.9], atol=1e-12)
    lam = task.instance.loadings
    joint = (bits[:, 0] & bits[:, 1]).astype(float) @ probs
    correlation = (joint - 0.25) / 0.25
    assert correlation == pytest.approx(0.8 * lam[0] * lam[1])
    # the simulator draws the same law
    batch = task.run(np.arange(4), np.arange(400), record="trace")
    active = batch.active.reshape(-1, 4)
    np.testing.assert_allclose(active.mean(axis=0), [0.5, 0.5, 0.3, 0.9], atol=0.02)


def test_layer_probabilities_closed_form():
    task = SyntheticTask(n_behaviors=3, activation_probs=[0.5, 0.2, 1.0])
    np.testing.assert_allclose(task.layer_probabilities((1, 0, 2)), [0.2, 0.8 * 0.5, 0.8 * 0.5 * 1.0])


@pytest.mark.parametrize("shape", ["zo", "fo"])
@pytest.mark.parametrize("n,m,correlation", [(6, 6, 0.0), (7, 4, 0.0), (6, 5, 0.6), (7, 7, 0.3)])
def test_exact_best_is_the_brute_force_best(shape, n, m, correlation):
    task = SyntheticTask(n_behaviors=n, n_layers=m, shape=shape, instance_seed=n * 10 + m, correlation=correlation)
    values = task.value(all_orderings(n, m))
    ordering, value = task.best()
    assert value == pytest.approx(values.max(), abs=1e-12)
    assert task.value(ordering)[0] == pytest.approx(value)


def test_exact_best_for_twelve_behaviours_beats_every_sampled_ordering():
    for shape in ("zo", "fo"):
        task = SyntheticTask(n_behaviors=12, shape=shape, instance_seed=5)
        ordering, value = task.best()
        assert sorted(ordering) == list(range(12))
        rng = np.random.default_rng(0)
        sample = np.argsort(rng.random((20000, 12)), axis=1)
        assert task.value(sample).max() <= value + 1e-12
        # and no single swap of two layers improves it (a necessary condition of optimality)
        swaps = np.array([np.array(ordering)[np.r_[:a, b, a + 1:b, a, b + 1:12]]
                          for a in range(12) for b in range(a + 1, 12)])
        assert task.value(swaps).max() <= value + 1e-12


def _learn(kind: str, shape: str, instance_seed: int, runs: int = 3, episodes: int = 150):
    task = SyntheticTask(n_behaviors=5, shape=shape, instance_seed=instance_seed, horizon=20, noise=0.5)
    learners = [ppssa_learners.make(kind, n_behaviors=5, seed=r, selection="weighted", schedule="count",
                                    explore=0.3) for r in range(runs)]
    result = run_learning(task, learners, episode_seed_table(instance_seed, runs, episodes))
    return task, result.greedy[:, -1]


@pytest.mark.parametrize("kind", ["zo", "fo"])
def test_each_learner_finds_the_exact_optimum_of_its_own_shape(kind):
    # The weighted rule with the learner's own representation equals the true V_T once the table
    # holds the true means, so on an instance of its own shape the learner converges to the
    # optimum (instances, budget and seeds fixed: deterministic).
    for instance_seed in (0, 1):
        task, finals = _learn(kind, kind, instance_seed)
        _, best_value = task.best()
        np.testing.assert_allclose(task.value(finals), best_value, atol=1e-12)


def test_meta_env_runs_the_synthetic_task():
    assert "synthetic" in TASKS
    env = gym.make("ppssa/ArchitectureSelection-v1", task="synthetic", n_behaviors=8, n_layers=6, shape="fo",
                   horizon=12)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and not truncated and np.isfinite(reward)
    assert info["trace"].active.shape == (12, 1, 8)
    assert len(info["architecture"]) == 6 and np.isfinite(info["expected_reward"])
    json.dumps(env.unwrapped.task.config())
    learner = ppssa_learners.make("fo", n_behaviors=8, n_layers=6, seed=0)
    learner.learn(info["architecture"], reward, info)  # the trace is what the learners read
    assert make_task("synthetic", n_behaviors=3).n_behaviors == 3


def test_instances_are_reproducible_and_differ_by_seed():
    a, b = SyntheticTask(n_behaviors=6, instance_seed=4), SyntheticTask(n_behaviors=6, instance_seed=4)
    c = SyntheticTask(n_behaviors=6, instance_seed=5)
    assert np.array_equal(a.instance.means, b.instance.means)
    assert not np.array_equal(a.instance.means, c.instance.means)
    # the probabilities do not depend on the shape
    fo = SyntheticTask(n_behaviors=6, instance_seed=4, shape="fo")
    assert np.array_equal(a.instance.activation_probs, fo.instance.activation_probs)


@pytest.mark.parametrize("kwargs,message", [
    ({"n_behaviors": 0}, "n_behaviors must be an integer >= 1"),
    ({"n_behaviors": 3, "n_layers": 4}, "m <= n"),
    ({"n_behaviors": 3, "activation_probs": [0.5, 1.2, 0.1]}, "probabilities in \\[0, 1\\]"),
    ({"n_behaviors": 3, "activation_probs": [0.5, 0.1]}, "shape"),
    ({"p_low": -0.1}, "p_low"),
    ({"p_high": 1.5}, "p_high"),
    ({"p_low": 0.7, "p_high": 0.2}, "p_low must be <= p_high"),
    ({"noise": -1.0}, "noise"),
    ({"correlation": 2.0}, "correlation"),
    ({"shape": "so"}, "shape must be one of"),
    ({"horizon": 0}, "horizon"),
    ({"robots": 0}, "robots"),
    ({"n_behaviors": 3, "means": np.zeros((2, 2))}, "means must have shape"),
])
def test_bad_input_is_a_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SyntheticTask(**kwargs)


def test_bad_orderings_and_seeds():
    task = SyntheticTask(n_behaviors=4)
    with pytest.raises(ValueError, match="repeats a behaviour"):
        task.run(np.array([[0, 0, 1]]), np.array([1]))
    with pytest.raises(ValueError, match="behaviour indices"):
        task.value([0, 4])
    with pytest.raises(ValueError, match="episode seeds"):
        task.run(np.array([[0, 1]]), np.array([-1]))
    with pytest.raises(ValueError, match="n_layers"):
        task.best(5)


def test_benchmark_command_writes_its_files(tmp_path):
    from benchmarks.__main__ import main as cli_main

    out = tmp_path / "synthetic"
    code = cli_main(["synthetic", "--sizes", "4,9", "--instances", "1", "--runs", "2", "--episodes", "4",
                     "--methods", "zo-conditional,fo-pooled,ucb1,random-search", "--timing-repeats", "1",
                     "--out", str(out), "--no-progress"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    methods = {(r["n"], r["method"]) for r in summary["results"]}
    assert (4, "ucb1") in methods and (9, "ucb1") not in methods  # 9! arms: refused, and said so
    assert "ucb1@n=9" in summary["skipped"]
    assert all(r["reference_is_exact"] for r in summary["results"])
    assert all(r["regret"] >= -1e-9 for r in summary["results"])
    assert (out / "table.md").read_text().startswith("# Synthetic benchmark")
    assert (out / "synthetic.png").stat().st_size > 0

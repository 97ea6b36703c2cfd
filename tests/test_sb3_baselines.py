"""Stable-Baselines3 baselines: the lockstep learner equals a plain ``model.learn`` on the meta-env."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the SB3 extra is not installed "
                    "(README, Install: the CPU build of torch, then pip install -e .[sb3])")

import gymnasium as gym  # noqa: E402

import ppssa_envs  # noqa: E402,F401
from benchmarks.compare import CompareConfig, run_compare  # noqa: E402
from benchmarks.options import TaskChoice  # noqa: E402
from ppssa_learners.common.loop import episode_seed_table, run_learning  # noqa: E402
from ppssa_envs import LiftingParams  # noqa: E402
from ppssa_envs.lifting.task import LiftingTask  # noqa: E402
from ppssa_learners.baselines.sb3_baselines import (ALGORITHMS, BUDGET_DEPENDENT, HYPERPARAMETERS, SB3Learner,  # noqa: E402
                                          run_on_meta_env)

HORIZON = 30


@pytest.fixture(scope="module")
def task():
    return LiftingTask(horizon=HORIZON)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_lockstep_learner_equals_plain_learn_on_the_meta_env(task, algorithm):
    budget = 13  # not a multiple of PPO's n_steps (10) nor A2C's (5)
    seeds = episode_seed_table(3, 2, budget)
    learners = [SB3Learner(5, seed=40 + r, algorithm=algorithm, budget=budget) for r in range(2)]
    batched = run_learning(task, learners, seeds)
    for r in range(2):
        plain, model = run_on_meta_env(algorithm, 40 + r, budget, seeds[r], horizon=HORIZON)
        np.testing.assert_array_equal(plain.rewards[0], batched.rewards[r])
        np.testing.assert_array_equal(plain.chosen[0], batched.chosen[r])
        np.testing.assert_array_equal(plain.greedy[0], batched.greedy[r])
        assert model.num_timesteps == budget
    # the learner ran exactly its budget and says so when asked for more
    with pytest.raises(RuntimeError, match="budget of 13"):
        learners[0].propose()


def test_spaces_are_the_meta_envs_and_rewards_are_its_rewards(task):
    env = gym.make("ppssa/ArchitectureSelection-v1", horizon=HORIZON, record_trace=False)
    result, model = run_on_meta_env("a2c", 1, 5, episode_seed_table(0, 1, 5)[0], horizon=HORIZON)
    assert model.observation_space == env.observation_space
    assert model.action_space == env.action_space
    seeds = episode_seed_table(0, 1, 5)[0]
    again = task.run(result.chosen[0], seeds, record="none").episode_reward
    np.testing.assert_allclose(result.rewards[0], again)


@pytest.mark.parametrize("algorithm", [a for a in ALGORITHMS if not BUDGET_DEPENDENT[a]])
def test_budget_independent_algorithms_share_their_first_episodes(task, algorithm):
    seeds = episode_seed_table(5, 1, 20)
    short = run_learning(task, [SB3Learner(5, seed=2, algorithm=algorithm, budget=10)], seeds[:, :10])
    long = run_learning(task, [SB3Learner(5, seed=2, algorithm=algorithm, budget=20)], seeds)
    np.testing.assert_array_equal(short.chosen[0], long.chosen[0, :10])
    np.testing.assert_array_equal(short.greedy[0], long.greedy[0, :10])


def test_dqn_is_budget_dependent():
    assert BUDGET_DEPENDENT == {"ppo": False, "a2c": False, "dqn": True}
    assert "exploration_fraction" in HYPERPARAMETERS["dqn"]


def test_bad_use():
    with pytest.raises(ValueError, match="sac"):
        SB3Learner(5, seed=0, algorithm="sac", budget=5)
    with pytest.raises(ValueError, match="budget.*0"):
        SB3Learner(5, seed=0, algorithm="ppo", budget=0)
    learner = SB3Learner(5, seed=0, algorithm="dqn", budget=3)
    proposed = learner.propose()
    other = tuple(reversed(proposed))
    with pytest.raises(ValueError, match="its own action"):
        learner.learn(other, 0.0)
    with pytest.raises(NotImplementedError):
        learner.state_dict()
    learner.close()  # ends the worker thread of an unfinished run
    assert not learner._thread.is_alive()


def test_compare_with_sb3_resumes_identically(tmp_path):
    def config(name, **changes):
        return CompareConfig(methods=("ppo", "dqn"), budgets=(4, 7), runs=2, oracle_episodes=3,
                             task=TaskChoice("lifting", {"horizon": HORIZON}), out=tmp_path / name,
                             cache_dir=tmp_path / "cache", batch=2, progress=False, **changes)

    summary = run_compare(config("whole"))
    assert summary["methods"]["dqn"]["budget_dependent"] is True
    lines = (tmp_path / "whole" / "runs.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 7 + 2 * (4 + 7)  # dqn: one run per budget

    class Stop(Exception):
        pass

    def stop(unit):
        if unit.method == "dqn":
            raise Stop

    with pytest.raises(Stop):
        run_compare(config("cut"), on_unit=stop)
    run_compare(config("cut", resume=True))
    assert (tmp_path / "cut" / "runs.csv").read_bytes() == (tmp_path / "whole" / "runs.csv").read_bytes()


def test_runs_leave_no_log_folder_in_the_temporary_directory(task, tmp_path, monkeypatch):
    # SB3's quiet logger makes an empty SB3-<timestamp> folder per learn(): one per run of a suite
    import tempfile

    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    seeds = episode_seed_table(1, 1, 6)
    run_learning(task, [SB3Learner(5, seed=1, algorithm="a2c", budget=6)], seeds)
    run_on_meta_env("ppo", 1, 6, seeds[0], horizon=HORIZON)
    assert list(tmp_path.iterdir()) == []
    # a user who asks for output still gets SB3's logger (and its folder)
    run_on_meta_env("a2c", 1, 6, seeds[0], horizon=HORIZON, hyperparameters={"verbose": 1})
    assert [p.name[:4] for p in tmp_path.iterdir()] == ["SB3-"]

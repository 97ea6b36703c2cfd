"""``python -m benchmarks flat`` on a tiny budget: outputs, the evaluation's reward scale, seeding,
bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the SB3 extra is not installed "
                    "(README, Install: the CPU build of torch, then pip install -e .[sb3])")

from benchmarks import flat  # noqa: E402
from benchmarks.__main__ import main as cli  # noqa: E402
from benchmarks.oracle import episode_seeds  # noqa: E402
from ppssa_envs import HAND_DESIGNED, LiftingParams  # noqa: E402
from ppssa_envs.lifting.vector import LiftingVectorEnv  # noqa: E402

HORIZON = 30
ROLLOUT = 3 * 2 * 16  # environment steps of a rollout of 2 copies × 16 steps
TINY = ["--budget", str(2 * ROLLOUT + 1), "--runs", "2", "--oracle-episodes", "12", "--checkpoints", "2", "--horizon",
        str(HORIZON), "--num-copies", "2", "--n-steps", "16", "--no-progress"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("flat") / "out"
    assert cli(["flat", *TINY, "--out", str(out), "--cache-dir", str(out.parent / "cache")]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_writes_every_output(tiny_run):
    out, summary = tiny_run
    assert (out / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "table.md").read_text()
    assert summary["config"]["ppo"]["batch_size"] == ROLLOUT
    for row in ("hand-designed ordering", "best ordering", "zo (final", "fo (final", "flat (PPO)", "arbiter (PPO)",
                "arbiter_push_more (PPO)"):
        assert f"| {row}" in table
    assert not list(out.glob(".*.tmp"))  # atomic writes leave nothing behind
    assert set(summary["methods"]) == set(flat.METHODS)
    assert set(summary["trace_learners"]) == set(flat.TRACE_LEARNERS)


def test_budget_steps_and_trace_learner_episodes(tiny_run):
    _, summary = tiny_run
    for entry in summary["methods"].values():
        assert len(entry["runs"]) == 2
        for run in entry["runs"]:
            # PPO finishes the rollout that crosses the budget: three rollouts here
            assert run["env_steps"] == 3 * ROLLOUT
            assert [point["env_steps"] for point in run["curve"]][0] == 0
            assert run["curve"][-1]["env_steps"] == run["env_steps"]
            assert run["curve"][-1]["reward"] == run["reward"]
            assert 0 <= run["success_rate"] <= 1 and 0 <= run["failure_rate"] <= 1
            assert run["train_wall_s"] > 0
    episodes = (2 * ROLLOUT + 1) // (3 * HORIZON)
    for entry in summary["trace_learners"].values():
        assert entry["lifting_episodes"] == episodes
        assert all(len(run["greedy_value_curve"]) == episodes for run in entry["runs"])
    arbiter = summary["methods"]["arbiter"]["aggregate"]
    assert 0 <= arbiter["inactive_choice_rate"]["mean"] <= 1
    assert 0 <= arbiter["agrees_with_hand_designed"]["mean"] <= 1


def test_evaluation_is_the_oracles_reward_scale(tiny_run):
    _, summary = tiny_run
    check = summary["evaluation_check"]
    assert check["max_abs_episode_difference"] <= 1e-12
    assert check["reward"] == pytest.approx(summary["oracle"]["hand_designed"]["reward"], abs=1e-12)


def test_flat_evaluation_is_the_team_mean_per_step_reward_with_lost_steps():
    params = LiftingParams(horizon=HORIZON)
    seeds = episode_seeds(0, 6)
    command = np.tile([1.0, -0.2, -1.0], 6)  # robot 0 at v_unloaded = 8, robot 2 still: many slip
    result = flat.evaluate("flat", lambda obs: command.copy(), seeds, params)
    venv = LiftingVectorEnv(6, params)
    venv.reset(options={"episode_seeds": [int(s) for s in seeds]})
    total, running = np.zeros(6), np.ones(6, dtype=bool)
    for _ in range(HORIZON):
        _, rewards, terminated, truncated, _ = venv.step(flat.flat_command(command, params).reshape(-1, 1))
        total += np.where(running, rewards.reshape(6, 3).sum(axis=1), 0.0)
        running &= ~(terminated | truncated)[::3]
    np.testing.assert_array_equal(result["reward"], total / (3 * HORIZON))
    assert result["failed"].any()


def test_action_mapping_and_observation_scale():
    params = LiftingParams()
    np.testing.assert_array_equal(flat.flat_command(np.array([-3.0, -1.0, 0.0, 1.0, 2.0]), params),
                                  [0.0, 0.0, 4.0, 8.0, 8.0])
    np.testing.assert_array_equal(flat.observation_scale(params, 10), [3, 5, 5, 1, 1, 1, 1, 1, 1, 1])


def test_same_seed_same_results(tmp_path):
    def run(name):
        options = ["--budget", "100", "--runs", "1", "--oracle-episodes", "4", "--checkpoints", "1", "--horizon", "10",
                   "--num-copies", "2", "--n-steps", "8",
                   "--methods", "arbiter_push_more,flat", "--no-progress", "--no-cache", "--out", str(tmp_path / name)]
        assert cli(["flat", *options]) == 0
        return json.loads((tmp_path / name / "summary.json").read_text())

    a, b = run("a"), run("b")
    for method in ("arbiter_push_more", "flat"):
        for run_a, run_b in zip(a["methods"][method]["runs"], b["methods"][method]["runs"]):
            assert run_a["curve"] == run_b["curve"] and run_a["seed"] == run_b["seed"]
    assert a["config"]["trace_learner_episodes"] == 100 // (3 * 10)
    for name in flat.TRACE_LEARNERS:
        strip = [{k: v for k, v in run.items() if k != "train_wall_s"} for run in a["trace_learners"][name]["runs"]]
        assert strip == [{k: v for k, v in run.items() if k != "train_wall_s"}
                         for run in b["trace_learners"][name]["runs"]]


@pytest.mark.parametrize("options,message", [
    (["--methods", "flat,bogus"], "--methods must be a comma-separated subset of flat,arbiter"),
    (["--arbiter-fallback", "stop_at_goal>nope"], "--arbiter-fallback"),
    (["--arbiter-fallback", "stop_at_goal>push_more"], "must order all 5 behaviours"),
    (["--oracle-episodes", "1"], "--oracle-episodes must be at least 2"),
    (["--param", "tilt_limit=1"], "invalid task parameters"),
])
def test_bad_input_is_one_line(options, message, tmp_path, capsys):
    assert cli(["flat", "--out", str(tmp_path / "out"), "--no-progress", "--no-cache", *options]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_bad_budget_is_refused_by_argparse(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli(["flat", "--budget", "0", "--no-cache", "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "expected an integer in [1," in capsys.readouterr().err


def test_hand_designed_fallback_is_the_default():
    assert flat.method_fallback("arbiter", {"arbiter_fallback": HAND_DESIGNED}) == HAND_DESIGNED
    assert flat.method_fallback("arbiter_push_more", {})[0] == 0

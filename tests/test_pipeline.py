"""One pipeline for every task: the :class:`Task` base class and its hooks, and ``rank`` /
``compare`` taking the same functions for a user's :class:`BehaviorTask` as for lifting."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from benchmarks import oracle
from benchmarks.__main__ import main as cli
from ppssa_envs.core import task as tasks
from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.core.registry import Registry
from ppssa_envs.core.task import OutcomeField, RelabelledTask, Task
from ppssa_envs.lifting.task import LiftingTask
from ppssa_envs.synthetic.paper_shapes import SyntheticTask

REPO = Path(__file__).resolve().parents[1]


def cartpole(horizon: int = 20, **kwargs) -> BehaviorTask:
    fall = lambda s: s[:, 2] + 0.5 * s[:, 3]  # noqa: E731
    return BehaviorTask("CartPole-v1", [
        Behavior("catch_left", lambda s: fall(s) < -0.02, lambda s: np.zeros(len(s), np.int64), True),
        Behavior("catch_right", lambda s: fall(s) > 0.02, lambda s: np.ones(len(s), np.int64), True),
        Behavior("recenter", lambda s: np.ones(len(s), bool), lambda s: (s[:, 0] < 0).astype(np.int64), True),
    ], horizon=horizon, name="cartpole_pipeline", hand_designed=("catch_left", "catch_right", "recenter"), **kwargs)


def _builtin_tasks() -> list[Task]:
    """Every registered task that can be built here (with a short horizon), and a user's."""
    built = [SyntheticTask(shape="fo", robots=2), cartpole()]
    for name in tasks.TASKS.names():
        try:
            built.append(tasks.make_task(name, horizon=15))
        except ImportError:  # an optional extra (box2d, mpe2) is not installed
            pass
    return built


# --------------------------------------------------------------------------- the base class
@pytest.mark.parametrize("task", _builtin_tasks(), ids=lambda t: t.name)
def test_declared_outcome_schema_is_what_run_reports(task):
    assert isinstance(task, Task)
    batch = task.run(np.array([tuple(range(task.n_behaviors))] * 3), np.array([0, 5, 9]), record="none")
    schema = task.outcome_schema()
    assert list(schema) == list(batch.outcome)  # same keys, same order
    for key, field in schema.items():
        value = np.asarray(batch.outcome[key])
        assert value.dtype == np.dtype(field.dtype), key
        assert value.shape == (3, *field.shape), key
        empty = field.empty()
        assert np.shape(empty) == field.shape and not np.any(empty)
        # the reset value has the type EpisodeBatch.info hands out for this key
        assert type(empty) is type(batch.info(0)[key]), key


def test_an_undeclared_schema_is_read_from_one_probe_episode():
    task = cartpole(outcomes=lambda basic: {"steps_left": 20 - basic["n_steps"]})
    schema = task.outcome_schema()
    assert list(schema) == ["return", "terminated", "truncated", "steps_left"]
    assert np.dtype(schema["steps_left"].dtype) == np.int64 and schema["steps_left"].shape == ()
    declared = cartpole(outcomes=lambda basic: {"steps_left": 20 - basic["n_steps"]},
                        outcome_fields={"steps_left": OutcomeField(np.int64)})
    assert declared.outcome_schema() == schema
    with pytest.raises(TypeError, match="outcome_fields must be a dict of name -> OutcomeField"):
        cartpole(outcome_fields={"steps_left": "int64"})


def test_base_class_defaults():
    class Bare(Task):
        name, n_behaviors, behavior_names = "bare", 2, ("a", "b")

    bare = Bare()
    assert bare.hand_designed is None and bare.n_robots == 1 and bare.controlling_sequence_reward is False
    assert bare.config() == {"task": "bare"} and bare.source_modules() == (__name__,)
    assert bare.calibration_groups(np.array([[0, 1], [1, 0]])) == {}
    assert (bare.oracle_episodes, bare.benchmark_runs, bare.benchmark_budgets) == (100, 5, (50, 200))
    with pytest.raises(NotImplementedError, match="Bare must implement run"):
        bare.run(np.array([[0, 1]]), np.array([0]))


def test_lifting_declares_its_calibration_and_defaults():
    task = LiftingTask()
    groups = task.calibration_groups(oracle.all_orderings(5))
    assert {name: int(mask.sum()) for name, (_, mask) in groups.items()} == {
        "tilt_blind": 40, "push_more_above_dont_go_fast": 60}
    assert (task.oracle_episodes, task.benchmark_runs, task.benchmark_budgets) == (500, 20, (50, 200, 1000))


def test_relabelled_task_forwards_the_hooks():
    task = LiftingTask(horizon=10)
    permutation = [4, 2, 0, 1, 3]
    relabelled = RelabelledTask(task, permutation)
    assert tuple(relabelled.to_original(relabelled.hand_designed)) == task.hand_designed
    orderings = oracle.all_orderings(5)
    for name, (_, mask) in relabelled.calibration_groups(orderings).items():
        original = task.calibration_groups(relabelled.to_original(orderings))[name][1]
        np.testing.assert_array_equal(mask, original)
    assert relabelled.outcome_schema() == task.outcome_schema()
    assert relabelled.controlling_sequence_reward is True and relabelled.oracle_episodes == 500


# --------------------------------------------------------------------------- controlling_sequence_reward
def _swap_below_always_active(task: Task, top: tuple[int, ...], always: int) -> tuple[np.ndarray, np.ndarray]:
    """Rewards of two orderings that differ only below the always-active behaviour ``always``."""
    rest = [b for b in range(task.n_behaviors) if b not in top and b != always]
    a = np.array([(*top, always, *rest)] * 8)
    b = np.array([(*top, always, *rest[::-1])] * 8)
    seeds = np.arange(8)
    return task.run(a, seeds, record="none").episode_reward, task.run(b, seeds, record="none").episode_reward


def test_controlling_sequence_reward_holds_where_declared():
    lifting = LiftingTask(horizon=40)
    push_more = lifting.behavior_names.index("push_more")
    same_a, same_b = _swap_below_always_active(lifting, (4,), push_more)  # below push_more nothing controls
    assert lifting.controlling_sequence_reward and np.array_equal(same_a, same_b)
    pole = cartpole()
    a, b = _swap_below_always_active(pole, (), pole.behavior_names.index("recenter"))
    assert pole.controlling_sequence_reward and np.array_equal(a, b)
    # the first-order synthetic shape pays for the next-active layer too: not declared, and not true
    fo = SyntheticTask(shape="fo", activation_probs=[1.0, 0.5, 0.5, 0.5, 0.5], noise=0.0)
    a, b = _swap_below_always_active(fo, (), 0)
    assert not fo.controlling_sequence_reward and not np.array_equal(a, b)


# --------------------------------------------------------------------------- one pipeline
def test_no_branch_on_a_task_name_in_benchmarks():
    names = "|".join(re.escape(name) for name in sorted(tasks.TASKS.names()))
    quoted = rf"""["'](?:{names})["']"""
    patterns = [rf"(?:==|!=)\s*{quoted}", rf"{quoted}\s*(?:==|!=)", rf"\bin\s*[\(\[{{]\s*{quoted}",
                # a type test of the lifting or a Gymnasium-world task is a name test in disguise
                # (suite.py's exact-value detection still tests for SyntheticTask: to become a hook)
                r"isinstance\([^)]*\b(?:LiftingTask|LunarLanderTask|BehaviorTask)\b"]
    found = []
    for path in sorted((REPO / "benchmarks").glob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if any(re.search(pattern, line) for pattern in patterns):
                found.append(f"{path.name}:{number}: {line.strip()}")
    assert not found, "benchmarks/ branches on a task's name:\n" + "\n".join(found)
    # the grep finds what it is meant to find
    assert re.search(patterns[0], 'if config.task == "lifting":')
    assert re.search(patterns[3], "if isinstance(task, LiftingTask):")


def test_no_benchmarks_module_over_700_lines():
    long = {p.name: n for p in (REPO / "benchmarks").glob("*.py") if (n := len(p.read_text().splitlines())) > 700}
    assert not long, long


@pytest.fixture
def registered(monkeypatch):
    fresh = Registry("task")  # a copy of the task registry with the user's task in it
    for name, factory in tasks.TASKS.items():
        fresh.register(name, factory)
    fresh.register("cartpole_pipeline", cartpole)
    monkeypatch.setattr(tasks, "TASKS", fresh)


def test_rank_and_compare_take_the_same_functions_for_a_behavior_task_and_lifting(tmp_path, monkeypatch,
                                                                                   registered):
    from benchmarks import compare, rank

    seen: dict[str, list[str]] = {"chunk": [], "checks": [], "batch": []}
    chunk, checks, batch = oracle._chunk, rank.calibration_checks, compare.run_batch

    def spy_chunk(start, task, seeds, size):
        seen["chunk"].append(task.name)
        return chunk(start, task, seeds, size)

    def spy_checks(ranking, task):
        seen["checks"].append(task.name)
        return checks(ranking, task)

    def spy_batch(units, config, ranking):
        seen["batch"].append(config.task.name)
        return batch(units, config, ranking)

    monkeypatch.setattr(oracle, "_chunk", spy_chunk)
    monkeypatch.setattr(rank, "calibration_checks", spy_checks)
    monkeypatch.setattr(compare, "run_batch", spy_batch)
    cache = ["--cache-dir", str(tmp_path / "cache"), "--no-progress"]
    for name, horizon in (("lifting", "10"), ("cartpole_pipeline", "20")):
        out = tmp_path / f"rank_{name}"
        assert cli(["rank", "--task", name, "--horizon", horizon, "--oracle-episodes", "3", "--out", str(out),
                    *cache]) == 0
        assert json.loads((out / "rank.json").read_text())["task"] == name
        out = tmp_path / f"compare_{name}"
        assert cli(["compare", "--task", name, "--horizon", horizon, "--methods", "zo,fo,ucb1", "--budgets", "4",
                    "--runs", "2", "--oracle-episodes", "3", "--out", str(out), "--executor", "local", *cache]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["config"]["task"] == name and summary["oracle"]["from_cache"] is True  # rank's oracle
        assert set(summary["methods"]) == {"zo", "fo", "ucb1"}
    assert set(seen["chunk"]) == set(seen["checks"]) == set(seen["batch"]) == {"lifting", "cartpole_pipeline"}
    rows = (tmp_path / "compare_cartpole_pipeline" / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2 * 4
    assert set(rows[1].split(",")[4].split(">")) == {"catch_left", "catch_right", "recenter"}


def test_help_is_short_and_in_the_clis_words(capsys):
    from benchmarks.__main__ import COMMANDS

    for name in COMMANDS:
        with pytest.raises(SystemExit):
            cli([name, "--help"])
        text = capsys.readouterr().out
        description = text.split("\n\n")[1]
        assert len(description.splitlines()) <= 6, (name, description)
        assert ":func:" not in text and ":mod:" not in text and "``" not in text, name


def test_progress_bars_count_whole_units(capsys):
    from benchmarks.executor import make_executor

    with make_executor("local", progress=True) as executor:
        list(executor.run(abs, [1, -2, 3], weight=lambda unit: 5, desc="units", bar_unit="ep"))
    err = capsys.readouterr().err
    assert "15/15" in err and "15.0" not in err

"""A user's own task reaches every place that takes a task name — ``make_task``, the meta-env's
``task=``, ``--task`` of ``rank`` and ``compare`` — as ``FILE.py:FACTORY`` (a plain file, no
package), ``package.module:FACTORY``, or through the ``ppssa.tasks`` entry-point group of an
installed distribution (``docs/tasks.md``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ppssa_envs  # noqa: F401  (registers the built-in tasks)
from ppssa_envs.core.task import TASKS, is_task_reference, load_task_reference, make_task

REPO = Path(__file__).resolve().parents[1]

# three CartPole behaviours, the README's, in a user's file
TASK_FILE = '''
from ppssa_envs.core.behavior_task import Behavior, BehaviorTask

def falling(o):
    return o[2] + 0.5 * o[3]

def make_task(horizon=60):
    return BehaviorTask("CartPole-v1", [
        Behavior("catch_left", lambda o: falling(o) < -0.02, lambda o: 0),
        Behavior("catch_right", lambda o: falling(o) > 0.02, lambda o: 1),
        Behavior("recenter", lambda o: True, lambda o: int(o[0] < 0)),
    ], name="cartpole_from_a_file", horizon=horizon)

NOT_CALLABLE = 3
'''


@pytest.fixture
def task_file(tmp_path: Path) -> Path:
    path = tmp_path / "mytasks.py"
    path.write_text(TASK_FILE, encoding="utf-8")
    return path


def _cli(*args: str, cwd: Path, extra_path: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), str(extra_path or "")) if p),
           "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "benchmarks", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=240)


def test_references_are_recognised_by_form():
    for reference in ("mytasks.py:make_task", "pkg.mod:factory", "/abs/dir/t.py:f", "C:\\dir\\t.py:f"):
        assert is_task_reference(reference), reference
    for name in ("lifting", "mytasks.py", "pkg.mod:", ":f", "mod:not-an-identifier", 3, None):
        assert not is_task_reference(name), name


def test_a_task_in_a_plain_file_is_made_by_reference(task_file: Path):
    reference = f"{task_file}:make_task"
    assert reference in TASKS and reference not in TASKS.names()  # usable, not registered
    task = make_task(reference, horizon=20)
    assert task.name == "cartpole_from_a_file" and task.behavior_names == ("catch_left", "catch_right", "recenter")
    batch = task.run(np.array([[1, 0, 2]] * 2), np.arange(2), record="none")
    assert batch.episode_reward.shape == (2,) and (batch.episode_reward > 0).all()
    assert load_task_reference(reference) is load_task_reference(reference)  # the file is imported once


def test_a_relative_file_reference_is_read_from_the_current_directory(task_file: Path, monkeypatch):
    monkeypatch.chdir(task_file.parent)
    assert make_task("mytasks.py:make_task").horizon == 60


def test_the_meta_env_takes_a_reference(task_file: Path):
    env = gym.make("ppssa/ArchitectureSelection-v1", task=f"{task_file}:make_task", horizon=10)
    env.reset(seed=0)
    _, reward, *_ = env.step(0)
    assert 0 < reward <= 1


def test_a_module_reference_is_imported(tmp_path: Path, monkeypatch):
    (tmp_path / "my_task_module.py").write_text(TASK_FILE, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert make_task("my_task_module:make_task", horizon=5).horizon == 5
    sys.modules.pop("my_task_module", None)


def test_bad_references_are_refused_with_what_is_wrong(task_file: Path, tmp_path: Path):
    with pytest.raises(ImportError, match="no file .*missing.py"):
        make_task(f"{tmp_path / 'missing.py'}:make_task")
    with pytest.raises(ImportError, match="defines no 'make_tsk'"):
        make_task(f"{task_file}:make_tsk")
    with pytest.raises(ValueError, match="NOT_CALLABLE must be a callable .* got int"):
        make_task(f"{task_file}:NOT_CALLABLE")
    with pytest.raises(ImportError, match="cannot import module 'no_such_package_xyz.tasks'"):
        make_task("no_such_package_xyz.tasks:make_task")
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n", encoding="utf-8")
    with pytest.raises(ImportError, match="importing .*broken.py' failed: RuntimeError: boom"):
        make_task(f"{broken}:make_task")


def test_an_unknown_name_says_how_to_add_a_task():
    with pytest.raises(ValueError) as error:
        make_task("my_robot_task")
    message = str(error.value)
    assert "unknown task 'my_robot_task'" in message and "lifting" in message
    assert "FILE.py:FACTORY" in message and "package.module:FACTORY" in message and "'ppssa.tasks'" in message
    assert "\n" not in message


def test_rank_and_compare_run_a_task_from_a_plain_file(task_file: Path, tmp_path: Path):
    ranked = _cli("rank", "--task", "mytasks.py:make_task", "--task-arg", "horizon=40", "--episodes", "3",
                  "--out", str(tmp_path / "rank"), "--no-progress", "--cache-dir", str(tmp_path / "cache"),
                  cwd=task_file.parent)
    assert ranked.returncode == 0, ranked.stderr
    rows = (tmp_path / "rank" / "rank.csv").read_text().splitlines()
    assert len(rows) == 1 + 6  # header + the 3! orderings
    compared = _cli("compare", "--task", "mytasks.py:make_task", "--task-arg", "horizon=40", "--methods", "fo,ucb1",
                    "--budgets", "4", "--seeds", "2", "--oracle-episodes", "3", "--out", str(tmp_path / "compare"),
                    "--no-progress", "--cache-dir", str(tmp_path / "cache"), cwd=task_file.parent)
    assert compared.returncode == 0, compared.stderr
    summary = json.loads((tmp_path / "compare" / "summary.json").read_text())
    assert summary["config"]["task"] == "mytasks.py:make_task"
    assert set(summary["methods"]) == {"fo", "ucb1"}


def test_the_cli_says_both_ways_for_an_unknown_task(tmp_path: Path):
    for command in ("rank", "compare"):
        result = _cli(command, "--task", "my_robot_task", "--out", str(tmp_path / command), cwd=tmp_path)
        assert result.returncode != 0
        assert "unknown task 'my_robot_task'" in result.stderr and "FILE.py:FACTORY" in result.stderr
        assert "ppssa.tasks" in result.stderr


def test_the_entry_point_group_adds_an_installed_task(tmp_path: Path):
    """An installed distribution's ``[project.entry-points."ppssa.tasks"]``, as pip writes it:
    a ``.dist-info`` folder with ``entry_points.txt`` on ``sys.path``."""
    site = tmp_path / "site"
    (site / "my_robot_tasks-0.1.dist-info").mkdir(parents=True)
    (site / "my_robot_tasks.py").write_text(TASK_FILE, encoding="utf-8")
    (site / "my_robot_tasks-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: my-robot-tasks\nVersion: 0.1\n", encoding="utf-8")
    (site / "my_robot_tasks-0.1.dist-info" / "entry_points.txt").write_text(
        "[ppssa.tasks]\nmy_cartpole = my_robot_tasks:make_task\n", encoding="utf-8")
    probe = ("import ppssa_envs; from ppssa_envs.core.task import TASKS, make_task; "
             "print('my_cartpole' in TASKS.names(), make_task('my_cartpole', horizon=7).horizon)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(REPO), str(site)))}
    result = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["True", "7"]
    ranked = _cli("rank", "--task", "my_cartpole", "--task-arg", "horizon=30", "--episodes", "2",
                  "--out", str(tmp_path / "rank"), "--no-progress", "--no-cache", cwd=tmp_path, extra_path=site)
    assert ranked.returncode == 0, ranked.stderr
    assert len((tmp_path / "rank" / "rank.csv").read_text().splitlines()) == 7


def test_the_docs_example_file_is_a_task(tmp_path: Path):
    import re

    text = (REPO / "docs" / "tasks.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    (tmp_path / "mytasks.py").write_text(code, encoding="utf-8")
    task = make_task(f"{tmp_path / 'mytasks.py'}:make_task", horizon=200)
    assert task.behavior_names == ("push_right", "push_left", "start")
    swinging, stuck = task.run(np.array([(0, 1, 2), (2, 0, 1)]), np.array([0, 0]), record="none").episode_reward
    assert swinging > stuck == -1.0  # pumping reaches the flag; always pushing right never does

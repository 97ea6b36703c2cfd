"""One output guard for every command: locked, never clobbered, with or without --out.

Reproducers 1-3, 6, 7, 9, 10 and 13 of issue 20, each through the CLI as a user runs it.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.__main__ import main as cli
from benchmarks.common import LOCK_NAME, OutputDirError, claim_out_dir

ROOT = Path(__file__).resolve().parents[1]
RANK = ["rank", "--oracle-episodes", "2", "--horizon", "5", "--no-progress", "--no-cache"]
COMPARE = ["compare", "--methods", "random", "--budgets", "3", "--runs", "2", "--horizon", "20",
           "--oracle-episodes", "3", "--no-progress"]


def run(argv, capsys) -> tuple[int, str]:
    code = cli(argv)
    return code, capsys.readouterr().err


def one_line(err: str) -> bool:
    return err.count("\n") == 1 and "Traceback" not in err


# --------------------------------------------------------------------------- 1. rank without --out
def test_rank_without_out_is_guarded_like_any_other_command(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert run(RANK, capsys)[0] == 0
    default = tmp_path / "results" / "rank"
    before = {p.name: p.read_bytes() for p in default.iterdir() if p.is_file()}
    code, err = run([*RANK[:2], "3", *RANK[3:]], capsys)
    assert code == 2 and one_line(err) and "already holds results" in err and "results/rank" in err
    assert {p.name: p.read_bytes() for p in default.iterdir() if p.is_file()} == before
    with claim_out_dir(default, force=True):  # a run in progress there: a second one stops at once
        code, err = run([*RANK, "--force"], capsys)
        assert code == 2 and one_line(err) and "another run" in err
    assert not (default / LOCK_NAME).exists()


def test_rank_of_another_task_without_out_is_guarded_in_the_shared_default_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["rank", "--task", "synthetic", "--oracle-episodes", "2", "--no-progress", "--no-cache"]
    assert run(argv, capsys)[0] == 0
    assert (tmp_path / "results" / "rank" / "rank.csv").exists()
    code, err = run(argv, capsys)
    assert code == 2 and "already holds results" in err


# --------------------------------------------------------------------------- 2. --resume over another command
def test_resume_over_another_commands_results_is_refused_naming_them(tmp_path, capsys):
    out = tmp_path / "x"
    out.mkdir()
    (out / "summary.json").write_text('{"reproduce": true}\n')  # what reproduce leaves, without a ledger
    (out / "curves.csv").write_text("run,episode\n")
    code, err = run([*COMPARE, "--out", str(out), "--cache-dir", str(tmp_path / "c"), "--resume"], capsys)
    assert code == 2 and one_line(err)
    assert "progress.jsonl" in err and "summary.json" in err and "curves.csv" in err
    assert (out / "summary.json").read_text() == '{"reproduce": true}\n'
    assert sorted(p.name for p in out.iterdir()) == ["curves.csv", "summary.json"]


def test_resume_into_an_empty_folder_still_starts_afresh(tmp_path, capsys):
    assert run([*COMPARE, "--out", str(tmp_path / "new"), "--cache-dir", str(tmp_path / "c"), "--resume"],
               capsys)[0] == 0


# --------------------------------------------------------------------------- 3. an atomic lock
def _contend(out: str, barrier, entered, tried, widen: bool) -> None:
    if widen:  # a slow file system or a preempted run: removing a file takes a while
        import pathlib

        def slow(unlink):
            def wrapper(*args, **kwargs):
                time.sleep(0.05)
                return unlink(*args, **kwargs)
            return wrapper

        pathlib.Path.unlink = slow(pathlib.Path.unlink)
        os.unlink = slow(os.unlink)
    barrier.wait()
    try:
        with claim_out_dir(out, force=True):
            entered.put(os.getpid())
            with tried.get_lock():
                tried.value += 1
            deadline = time.monotonic() + 30
            while tried.value < barrier.parties and time.monotonic() < deadline:
                time.sleep(0.01)  # hold the folder until every other run has tried
    except OutputDirError:
        with tried.get_lock():
            tried.value += 1


@pytest.mark.parametrize("leftover", ["none", "empty", "stale"])
def test_of_many_runs_started_at_once_exactly_one_gets_in(tmp_path, leftover):
    context = multiprocessing.get_context("fork")
    for attempt in range(4):
        out = tmp_path / f"race{attempt}"
        out.mkdir()
        if leftover == "empty":
            (out / LOCK_NAME).write_text("")
        elif leftover == "stale":
            dead = subprocess.Popen([sys.executable, "-c", "pass"])
            dead.wait()
            (out / LOCK_NAME).write_text(str(dead.pid))
        barrier, entered, tried = context.Barrier(12), context.Queue(), context.Value("i", 0)
        runs = [context.Process(target=_contend, args=(str(out), barrier, entered, tried, leftover != "none"))
                for _ in range(12)]
        for process in runs:
            process.start()
        for process in runs:
            process.join(30)
        winners = []
        while not entered.empty():
            winners.append(entered.get())
        assert len(winners) == 1, f"attempt {attempt}: {len(winners)} runs got in together"
        assert not (out / LOCK_NAME).exists()


def test_a_lock_that_is_a_folder_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / "out"
    (out / LOCK_NAME).mkdir(parents=True)
    code, err = run([*COMPARE, "--out", str(out), "--cache-dir", str(tmp_path / "c")], capsys)
    assert code == 2 and one_line(err) and LOCK_NAME in err and "folder" in err


# --------------------------------------------------------------------------- 6. checked before the work
def test_a_synthetic_ranking_with_six_behaviours_completes(tmp_path, capsys):
    out = tmp_path / "six"
    argv = ["rank", "--task", "synthetic", "--task-arg", "n_behaviors=6", "--oracle-episodes", "2", "--no-progress",
            "--no-cache", "--out", str(out)]
    code, err = run(argv, capsys)
    assert code == 0, err
    assert len((out / "rank.csv").read_text().splitlines()) == 1 + 720


def test_an_unknown_task_arg_is_refused_before_the_oracle(tmp_path, capsys):
    argv = ["rank", "--task", "synthetic", "--task-arg", "n_behaviours=6", "--no-progress", "--out", str(tmp_path / "o")]
    code, err = run(argv, capsys)
    assert code == 2 and one_line(err) and "n_behaviours" in err and "n_behaviors" in err
    assert not (tmp_path / "o" / "cache").exists()


# --------------------------------------------------------------------------- 7. non-finite float options
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_throughput_min_time_must_be_finite(tmp_path, value):
    done = subprocess.run([sys.executable, "-m", "benchmarks", "throughput", f"--min-time={value}", "--repeats", "1",
                           "--env-steps", "10", "--batch-sizes", "1", "--out", str(tmp_path / "t")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 2 and "--min-time" in done.stderr and value in done.stderr
    assert "Traceback" not in done.stderr


# --------------------------------------------------------------------------- 9. cache-dir leftovers
@pytest.mark.parametrize("command", ["compare", "reproduce"])
@pytest.mark.parametrize("kind", ["file", "read_only", "too_long"])
def test_a_bad_cache_dir_is_a_one_line_error(tmp_path, capsys, command, kind):
    if kind == "file":
        cache = tmp_path / "file"
        cache.write_text("not a folder")
    elif kind == "read_only":
        cache = Path("/proc")  # a folder no one can write in, root included
    else:
        cache = tmp_path / ("x" * 300)
    argv = COMPARE if command == "compare" else ["reproduce", "--runs", "2", "--episodes", "3", "--no-sensitivity",
                                                 "--eval-episodes", "2", "--oracle-episodes", "2", "--no-progress"]
    code, err = run([*argv, "--out", str(tmp_path / "out"), "--cache-dir", str(cache)], capsys)
    assert code == 2 and one_line(err) and "--cache-dir" in err and str(cache)[:50] in err


# --------------------------------------------------------------------------- 10. derived seeds
def test_the_largest_seed_runs_reproduce(tmp_path, capsys):
    argv = ["reproduce", "--runs", "2", "--episodes", "3", "--no-sensitivity", "--eval-episodes", "2",
            "--oracle-episodes", "2", "--no-progress", "--seed", str(2**63 - 1), "--out", str(tmp_path / "r"),
            "--cache-dir", str(tmp_path / "c")]
    code, err = run(argv, capsys)
    assert code == 0, err


def test_a_large_seed_runs_synthetic(tmp_path, capsys):
    argv = ["synthetic", "--sizes", "4", "--instances", "1", "--runs", "1", "--episodes", "3", "--horizon", "5",
            "--methods", "fo-conditional", "--timing-repeats", "1", "--no-progress", "--seed", str(2**62),
            "--out", str(tmp_path / "s")]
    code, err = run(argv, capsys)
    assert code == 0, err


def test_derived_seeds_stay_in_range_and_keep_the_small_ones():
    from ppssa_envs.core.seeding import derived_seed
    from ppssa_envs.core.validation import SEED_MAX

    assert derived_seed(0, 100_003, 7) == 7 and derived_seed(3, 1, 1_000_003) == 1_000_006
    for seed in (SEED_MAX, SEED_MAX - 1, 2**62):
        assert 0 <= derived_seed(seed, 100_003, 99) <= SEED_MAX
    assert len({derived_seed(s, 100_003, 0) for s in range(SEED_MAX - 50, SEED_MAX + 1)}) == 51  # a bijection
    with pytest.raises(ValueError, match="seed"):
        derived_seed(-1)


def test_a_failed_unit_of_a_command_without_resume_does_not_recommend_it():
    from benchmarks.executor import UnitResult, UnitsFailedError, raise_for_failures

    failed = [UnitResult(unit=("n", 1), error="ValueError: boom")]
    with pytest.raises(UnitsFailedError) as error:
        raise_for_failures(failed, "instances")
    assert "--resume" not in str(error.value)
    with pytest.raises(UnitsFailedError, match="--resume"):
        raise_for_failures(failed, "batches of runs", resumable=True)


# --------------------------------------------------------------------------- 13. interrupts, start-up failures
@pytest.fixture(scope="module")
def interpreter_start_s() -> float:
    """How long Python itself takes to start here (site and .pth files): a Ctrl-C before that
    is the interpreter's, before any code of ours runs."""
    times = []
    for _ in range(3):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        times.append(time.perf_counter() - started)
    return max(times)


@pytest.mark.parametrize("delay", [0.1, 0.6, 1.5, 3.0])
def test_ctrl_c_at_any_moment_is_one_line_and_exit_130(tmp_path, delay, interpreter_start_s):
    delay += 1.5 * interpreter_start_s  # from the imports of the command on (they take seconds)
    process = subprocess.Popen([sys.executable, "-m", "benchmarks", *COMPARE, "--runs", "40", "--out",
                                str(tmp_path / "o"), "--cache-dir", str(tmp_path / "c")],
                               cwd=ROOT, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    if process.returncode == 0:
        pytest.skip("the run finished before the interrupt")
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err and err.strip().count("\n") == 0, err


@pytest.mark.skipif(not hasattr(os, "killpg") or shutil.which("pgrep") is None,
                    reason="process groups are POSIX; pgrep lists a group's processes")
def test_ctrl_c_to_reproduce_on_its_pool_stops_every_worker(tmp_path, interpreter_start_s):
    """Ctrl-C in a terminal reaches the whole process group, the pool's workers too: one line,
    exit 130, the finished chunks kept, and no worker left behind."""
    process = subprocess.Popen([sys.executable, "-m", "benchmarks", "reproduce", "--runs", "200", "--chunk", "25",
                                "--oracle-episodes", "10", "--eval-episodes", "2", "--no-progress",
                                "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "c")],
                               cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                               env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True)
    deadline = time.monotonic() + 60 + 10 * interpreter_start_s
    while not (tmp_path / "o" / "curves.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # the hand-designed rows are written: the chunks are about to start
    time.sleep(1.0)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=120)
    if process.returncode == 0:
        pytest.skip("the run finished before the interrupt")
    assert process.returncode == 130, err
    assert "Traceback" not in err and err.strip().endswith("interrupted") and err.strip().count("\n") == 0, err
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-g", str(process.pid)], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes left in the group: {left}"
    assert (tmp_path / "o" / "curves.csv").read_text().startswith("method,")


def test_ctrl_c_after_the_command_ended_changes_nothing(tmp_path):
    """A Ctrl-C during the interpreter's teardown (here from an exit handler) after a command
    returned: the command's own status and no traceback (the compare run of the test above
    finished once just before its 3 s interrupt and ended by the signal, status -2)."""
    script = tmp_path / "late.py"
    script.write_text("import atexit, os, signal, time\n"
                      "import benchmarks.__main__ as cli\n"
                      "def late():\n"
                      "    os.kill(os.getpid(), signal.SIGINT)\n"
                      "    time.sleep(0.2)\n"
                      "atexit.register(late)\n"
                      "cli._exit(0)\n")
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr


def test_a_local_ray_start_up_failure_is_one_line(monkeypatch):
    pytest.importorskip("ray")
    from benchmarks.executor import ExecutorError, make_executor

    executor = make_executor("ray", workers=1)
    monkeypatch.setattr(executor._ray, "is_initialized", lambda: False)

    def fail(**_):
        raise RuntimeError("Failed to start the GCS server.\nmore lines")

    monkeypatch.setattr(executor._ray, "init", fail)
    with pytest.raises(ExecutorError, match="cannot start a local Ray instance: .*GCS"):
        executor.start()


def test_an_optuna_storage_without_its_driver_is_one_line(tmp_path, capsys):
    pytest.importorskip("optuna")
    code, err = run(["compare", "--methods", "optuna", "--budgets", "3", "--runs", "1", "--horizon", "20",
                     "--oracle-episodes", "3", "--no-progress", "--optuna-storage", "mysql://user@localhost/db",
                     "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "c")], capsys)
    assert code == 2 and one_line(err) and "mysql" in err and "driver" in err

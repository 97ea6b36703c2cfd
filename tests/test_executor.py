"""``benchmarks.executor``: the local, process-pool and Ray executors give the same results;
failures, retries, interrupts.

The process-pool tests start pools of 2 workers (forked on Linux; one test spawns). The Ray tests share one local Ray instance of 2 workers (started once for the module, shut down at
its end) and are skipped when Ray is not installed.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks import executor as ex
from benchmarks.common import BenchmarkError
from benchmarks.compare import learner_seed
from benchmarks.executor import (ExecutorError, LocalExecutor, ProcessExecutor, RayMissingError, UnitsFailedError,
                                 make_executor, raise_for_failures, resolve_address)
from ppssa_envs import LiftingParams
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning

try:
    import ray
except ImportError:
    ray = None

needs_ray = pytest.mark.skipif(ray is None, reason="ray is not installed (pip install -e .[ray])")


# --------------------------------------------------------------------------- unit functions
def toy_unit(unit: int, offset: float, delays: dict[int, float] | None = None) -> dict:
    """A deterministic unit: a few numbers from a generator seeded by the unit alone."""
    if delays:
        time.sleep(delays.get(unit, 0.0))  # shuffles the finishing order, never the values
    draws = np.random.default_rng([7, unit]).standard_normal(3)
    return {"unit": unit, "draws": draws + offset}


def failing_unit(unit: int) -> int:
    if unit == 2:
        raise ValueError(f"unit {unit} cannot be run")
    return unit * 10


def dying_unit(unit: int, marker_dir: str, die_always: bool) -> int:
    """Unit 3's worker process dies: every time, or only on the first attempt (a marker file)."""
    if unit == 3:
        marker = Path(marker_dir) / "died-once"
        if die_always or not marker.exists():
            marker.touch()
            os._exit(3)
    return unit * 10


def interrupting_unit(unit: int) -> int:
    if unit == 2:
        raise KeyboardInterrupt
    return unit


PARAMS = LiftingParams(horizon=30)
LEARNING_METHODS = ["zo", "fo", "ucb1", "thompson"]
try:
    import optuna  # noqa: F401

    LEARNING_METHODS.append("optuna")
except ImportError:
    pass
N_EPISODES = 5


def learning_unit(unit: tuple[str, int], params: LiftingParams, seed: int) -> dict[str, np.ndarray]:
    """A real unit of the project: one learning run through the harness (as ``compare`` seeds it)."""
    import ppssa_learners

    method, index = unit
    learner = ppssa_learners.make(method, n_behaviors=lifting_task.N_BEHAVIORS,
                                  seed=learner_seed(seed, method, index))
    seeds = episode_seed_table(seed, 1, N_EPISODES, first_run=index)
    result = run_learning(LiftingTask(params=params), [learner], seeds)
    return {"rewards": result.rewards[0], "chosen": result.chosen[0], "greedy": result.greedy[0]}


def module_file(unit: int) -> str:
    import benchmarks.executor

    return benchmarks.executor.__file__


def collect(executor, function, units, **options) -> tuple[list, dict]:
    """Run every unit; the results in completion order and, by unit, the successful values."""
    results = list(executor.run(function, units, **options))
    return results, {r.unit: r.value for r in results if r.ok}


def same_values(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    return all(all(np.asarray(a[k][f]).tobytes() == np.asarray(b[k][f]).tobytes() for f in a[k]) for k in a)


@pytest.fixture(scope="module")
def ray_executor():
    """One local Ray instance of 2 workers for the module; shut down (and checked) at the end."""
    if ray is None:
        pytest.skip("ray is not installed (pip install -e .[ray])")
    # this module's unit functions travel by value: the workers cannot import the tests folder
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    executor = make_executor("ray", workers=2, max_retries=1, progress=False)
    with executor:
        assert executor.started_instance and executor.workers == 2
        yield executor
    assert not ray.is_initialized()  # the instance this executor started is shut down


# --------------------------------------------------------------------------- options, no Ray needed
def test_bad_options_are_clear_value_errors():
    with pytest.raises(ValueError, match="executor must be one of local, processes, ray, got 'dask'"):
        make_executor("dask")
    for workers in (0, -1, 1.5, True, "2"):
        with pytest.raises(ExecutorError, match="workers must be an integer >= 1"):
            ex._check_workers(workers)
    with pytest.raises(ExecutorError, match="ray address must be a string"):
        resolve_address(6379)
    assert issubclass(ExecutorError, BenchmarkError) and issubclass(ExecutorError, ValueError)


def test_address_comes_from_the_argument_then_ray_address(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert resolve_address(None) is None and resolve_address("") is None
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.5:6379")
    assert resolve_address(None) == "10.0.0.5:6379"
    assert resolve_address(" auto ") == "auto"


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(RayMissingError, match=r"pip install -e \.\[ray\]") as caught:
        make_executor("ray")
    assert isinstance(caught.value, ImportError) and "\n" not in str(caught.value)
    make_executor("local")  # the local executor never needs Ray


def test_command_line_options():
    parser = argparse.ArgumentParser()
    ex.add_executor_arguments(parser)
    args = parser.parse_args([])
    assert (args.executor, args.ray_address, args.ray_workers) == ("local", None, None)
    assert isinstance(ex.executor_from_args(args), LocalExecutor)
    args = parser.parse_args(["--executor", "ray", "--ray-address", "auto", "--ray-workers", "3"])
    assert (args.executor, args.ray_address, args.ray_workers) == ("ray", "auto", 3)
    args = parser.parse_args(["--executor", "processes", "--workers", "3", "--ray-retries", "0"])
    executor = ex.executor_from_args(args)
    assert isinstance(executor, ProcessExecutor) and (executor.workers, executor.max_retries) == (3, 0)
    with pytest.raises(SystemExit):
        parser.parse_args(["--executor", "dask"])
    with pytest.raises(SystemExit):
        parser.parse_args(["--workers", "0"])
    parser = argparse.ArgumentParser()
    ex.add_executor_arguments(parser, default="processes")  # a command whose default is the pool
    assert parser.parse_args([]).executor == "processes"
    with pytest.raises(ExecutorError, match="default must be one of local, processes, ray, got 'dask'"):
        ex.add_executor_arguments(argparse.ArgumentParser(), default="dask")


# --------------------------------------------------------------------------- local executor
def test_local_runs_in_order_reports_failures_and_one_progress_bar(capsys):
    executor = make_executor("local", progress=True)
    with executor:
        results = list(executor.run(failing_unit, [0, 1, 2, 3], desc="toy"))
    assert [r.unit for r in results] == [0, 1, 2, 3]
    assert [r.value for r in results if r.ok] == [0, 10, 30]
    bad = results[2]
    assert not bad.ok and bad.error == "ValueError: unit 2 cannot be run" and "Traceback" in bad.detail
    report = executor.report()
    assert report["executor"] == "local" and report["workers"] == 1 and report["worker_processes"] == 1
    assert report["units"] == 4 and report["failed_units"] == 1 and report["wall_s"] >= 0
    assert "toy" in capsys.readouterr().err  # the one tqdm bar
    with pytest.raises(UnitsFailedError, match=r"1 of the units failed \(2: ValueError: unit 2 cannot be run\)"):
        raise_for_failures(results)
    raise_for_failures(results[:2])  # nothing failed: no error


def test_local_keyboard_interrupt_stops_the_run_and_keeps_what_was_yielded():
    seen = []
    with pytest.raises(KeyboardInterrupt):
        for result in make_executor("local", progress=False).run(interrupting_unit, range(5)):
            seen.append(result.value)
    assert seen == [0, 1]


# --------------------------------------------------------------------------- process pool against local
def pool(**options) -> ProcessExecutor:
    return make_executor("processes", progress=False, **{"workers": 2, "max_retries": 1, **options})


def test_processes_give_the_local_results_in_any_finishing_order():
    units = list(range(6))
    delays = {0: 0.4, 1: 0.0, 2: 0.2, 3: 0.0, 4: 0.1, 5: 0.0}  # unit 0 finishes late
    _, local_values = collect(make_executor("local", progress=False), toy_unit, units, common=(0.5, delays))
    executor = pool()
    with executor:
        results, values = collect(executor, toy_unit, units, common=(0.5, delays))
    assert sorted(r.unit for r in results) == units and [r.unit for r in results] != units
    assert same_values(local_values, values)
    assert all(r.ok for r in results) and len({r.worker for r in results}) == 2  # both workers ran units
    assert all(r.worker[1] != os.getpid() for r in results)
    report = executor.report()
    assert report["executor"] == "processes" and report["workers"] == 2 and report["worker_processes"] == 2
    assert report["units"] == 6 and report["failed_units"] == 0 and report["unit_cpu_s"] >= 0


def test_processes_run_real_learning_units_bit_for_bit_as_locally():
    units = [(method, index) for method in LEARNING_METHODS for index in range(2)]
    _, local = collect(make_executor("local", progress=False), learning_unit, units, common=(PARAMS, 3))
    results, values = collect(pool(), learning_unit, units, common=(PARAMS, 3))
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    assert same_values(local, values)


def test_spawned_workers_give_the_same_results():
    # the start method of platforms without fork (macOS, Windows): the workers import the project
    units = [("zo", 0), ("thompson", 1)]
    _, local = collect(make_executor("local", progress=False), learning_unit, units, common=(PARAMS, 3))
    results, values = collect(ProcessExecutor(workers=2, progress=False, start_method="spawn"), learning_unit, units,
                              common=(PARAMS, 3))
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    assert same_values(local, values)


def test_processes_unit_that_raises_is_reported_with_its_traceback_and_not_retried():
    results, values = collect(pool(), failing_unit, [0, 1, 2, 3])
    assert values == {0: 0, 1: 10, 3: 30}
    (bad,) = [r for r in results if not r.ok]
    assert bad.unit == 2 and bad.error == "ValueError: unit 2 cannot be run"
    assert "failing_unit" in bad.detail  # the worker's own traceback
    with pytest.raises(UnitsFailedError, match=r"\(2: ValueError: unit 2 cannot be run\)"):
        raise_for_failures(results)


def test_processes_worker_that_dies_is_retried(tmp_path):
    results, values = collect(pool(), dying_unit, [1, 2, 3, 4], common=(str(tmp_path), False))
    assert (tmp_path / "died-once").exists()  # unit 3's first worker died ...
    assert values == {1: 10, 2: 20, 3: 30, 4: 40} and all(r.ok for r in results)  # ... its retry succeeded


def test_processes_worker_that_keeps_dying_loses_only_its_unit(tmp_path):
    # the units that ran beside it in the broken pool are rerun and finish
    results, values = collect(pool(), dying_unit, [1, 2, 3, 4, 5], common=(str(tmp_path), True))
    assert values == {1: 10, 2: 20, 4: 40, 5: 50}
    (lost,) = [r for r in results if not r.ok]
    assert lost.unit == 3 and lost.error.startswith("WorkerDied after 1 retry") and lost.worker is None
    _, values = collect(pool(max_retries=0), dying_unit, [3, 4], common=(str(tmp_path), True))
    assert values == {4: 40}


def test_processes_interrupt_stops_the_workers_and_keeps_what_was_yielded():
    import multiprocessing

    seen = []
    with pytest.raises(KeyboardInterrupt):  # a unit's KeyboardInterrupt stops the run, as locally
        for result in pool(workers=1).run(interrupting_unit, range(5)):
            seen.append(result.value)
    assert seen == [0, 1]
    units = list(range(8))
    recorded = {}
    run = pool().run(toy_unit, units, common=(1.0, {u: 60.0 for u in units[2:]}))  # the rest take a minute
    for result in run:
        recorded[result.unit] = result.value
        if len(recorded) == 2:
            break  # e.g. Ctrl-C between two units, while units 2 and 3 run
    run.close()
    deadline = time.monotonic() + 10
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not multiprocessing.active_children()  # the running workers were stopped, not waited for
    _, rest = collect(pool(), toy_unit, [u for u in units if u not in recorded], common=(1.0,))
    _, expected = collect(make_executor("local", progress=False), toy_unit, units, common=(1.0,))
    assert same_values({**recorded, **rest}, expected)


def test_processes_survive_a_pool_that_breaks_between_units(monkeypatch):
    from concurrent.futures.process import BrokenProcessPool

    executor = pool()
    real = ProcessExecutor._pool
    breaks = {"left": 2}

    def flaky(self, workers):  # the first two pools break at their first submit (no unit to blame)
        made = real(self, workers)
        if breaks["left"] > 0:
            breaks["left"] -= 1
            made.submit = lambda *args, **kwargs: (_ for _ in ()).throw(BrokenProcessPool("a worker died"))
        return made

    monkeypatch.setattr(ProcessExecutor, "_pool", flaky)
    results, values = collect(executor, failing_unit, [0, 1, 3, 4])
    assert values == {0: 0, 1: 10, 3: 30, 4: 40} and all(r.ok for r in results)
    breaks["left"] = 10**6  # pools that never take a unit: one clear error, not a loop
    with pytest.raises(ExecutorError, match="worker processes keep dying before they run a unit"):
        collect(pool(), failing_unit, [0, 1])


def apply_unit(unit: int, function) -> int:
    return function(unit)


def test_processes_take_lambdas_and_local_functions_by_value(tmp_path):
    # a user's BehaviorTask holds lambdas; pickle alone refuses them, cloudpickle (as Ray) sends them
    offset = 7
    _, values = collect(pool(), apply_unit, [1, 2, 3], common=(lambda x: x * 10 + offset,))
    assert values == {1: 17, 2: 27, 3: 37}

    def local_unit(unit: int) -> int:
        return unit - offset

    _, values = collect(pool(), local_unit, [10, 20])
    assert values == {10: 3, 20: 13}
    from benchmarks.__main__ import main as cli

    # CartPole's behaviours (the README's, a BehaviorTask) are lambdas: its oracle and runs on the pool
    argv = ["suite", "--worlds", "cartpole", "--methods", "zo,thompson", "--runs", "2", "--budgets", "3",
            "--oracle-episodes", "2", "--bootstrap-reps", "20", "--no-progress"]
    assert cli([*argv, "--cache-dir", str(tmp_path / "c1"), "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--cache-dir", str(tmp_path / "c2"), "--executor", "processes", "--out", str(tmp_path / "pool")]) == 0
    assert (tmp_path / "pool" / "runs.csv").read_bytes() == (tmp_path / "local" / "runs.csv").read_bytes()


def test_process_options_are_checked():
    with pytest.raises(ExecutorError, match="start_method must be one of .* got 'thread'"):
        ProcessExecutor(start_method="thread")
    with pytest.raises(ExecutorError, match="max_retries must be an integer >= 0, got -1"):
        ProcessExecutor(max_retries=-1)
    with pytest.raises(ExecutorError, match="workers must be an integer >= 1"):
        ProcessExecutor(workers=0)
    assert ProcessExecutor().workers >= 1


def test_reproduce_on_processes_writes_the_local_curves(tmp_path):
    import json

    from benchmarks.__main__ import main as cli

    argv = ["reproduce", "--runs", "4", "--episodes", "3", "--chunk", "2", "--oracle-episodes", "4", "--eval-episodes",
            "2", "--horizon", "30", "--no-sensitivity", "--no-progress", "--cache-dir", str(tmp_path / "cache")]
    assert cli([*argv, "--executor", "local", "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--executor", "processes", "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    assert (tmp_path / "local" / "curves.csv").read_bytes() == (tmp_path / "pool" / "curves.csv").read_bytes()
    local, pooled = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("local", "pool"))
    assert local["methods"] == pooled["methods"] and pooled["execution"]["executor"] == "processes"
    assert local["execution"]["executor"] == "local" and pooled["execution"]["worker_processes"] == 2


# --------------------------------------------------------------------------- Ray against local
@needs_ray
def test_ray_gives_the_local_results_in_any_finishing_order(ray_executor):
    units = list(range(6))
    delays = {0: 0.4, 1: 0.0, 2: 0.2, 3: 0.0, 4: 0.1, 5: 0.0}  # unit 0 finishes late
    local, local_values = collect(make_executor("local", progress=False), toy_unit, units,
                                  common=(0.5, delays))
    remote, remote_values = collect(ray_executor, toy_unit, units, common=(0.5, delays))
    assert [r.unit for r in local] == units
    assert sorted(r.unit for r in remote) == units and [r.unit for r in remote] != units
    assert same_values(local_values, remote_values)
    assert all(r.ok and r.worker is not None for r in remote)
    assert len({r.worker for r in remote}) == 2  # both workers ran units


@needs_ray
def test_ray_runs_real_learning_units_bit_for_bit_as_locally(ray_executor):
    units = [(method, index) for method in LEARNING_METHODS for index in range(2)]
    _, local = collect(make_executor("local", progress=False), learning_unit, units, common=(PARAMS, 3))
    results, remote = collect(ray_executor, learning_unit, units, common=(PARAMS, 3))
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    assert same_values(local, remote)
    report = ray_executor.report()
    assert report["executor"] == "ray" and report["workers"] == 2 and 1 <= report["worker_processes"]
    assert report["nodes"] == 1 and report["startup_s"] > 0 and report["wall_s"] > 0
    assert all(r.seconds >= 0 and r.cpu_seconds >= 0 for r in results) and report["unit_cpu_s"] > 0
    # the workers import this checkout's code, not another copy of the project
    _, files = collect(ray_executor, module_file, [0, 1])
    assert set(files.values()) == {ex.__file__}


@needs_ray
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(units=st.lists(st.integers(0, 10**6), min_size=1, max_size=8, unique=True),
       offset=st.floats(-1e3, 1e3))
def test_every_unit_is_delivered_once_with_its_own_value(ray_executor, units, offset):
    results, values = collect(ray_executor, toy_unit, units, common=(offset,))
    assert sorted(r.unit for r in results) == sorted(units)
    assert same_values(values, {u: toy_unit(u, offset) for u in units})


# --------------------------------------------------------------------------- Ray failures
@needs_ray
def test_ray_unit_that_raises_is_reported_by_name_and_not_retried(ray_executor):
    results, values = collect(ray_executor, failing_unit, [0, 1, 2, 3])
    assert values == {0: 0, 1: 10, 3: 30}
    (bad,) = [r for r in results if not r.ok]
    assert bad.unit == 2 and bad.error == "ValueError: unit 2 cannot be run"
    with pytest.raises(UnitsFailedError, match=r"\(2: ValueError: unit 2 cannot be run\)"):
        raise_for_failures(results)


@needs_ray
def test_ray_worker_that_dies_is_retried(ray_executor, tmp_path):
    results, values = collect(ray_executor, dying_unit, [1, 2, 3, 4], common=(str(tmp_path), False))
    assert (tmp_path / "died-once").exists()  # unit 3's first worker died ...
    assert values == {1: 10, 2: 20, 3: 30, 4: 40}  # ... and its retry succeeded


@needs_ray
def test_ray_worker_that_keeps_dying_loses_only_its_unit(ray_executor, tmp_path):
    results, values = collect(ray_executor, dying_unit, [1, 2, 3, 4, 5], common=(str(tmp_path), True))
    assert values == {1: 10, 2: 20, 4: 40, 5: 50}
    (lost,) = [r for r in results if not r.ok]
    assert lost.unit == 3 and lost.error.startswith("WorkerCrashedError after 1 retry")
    assert lost.worker is None


@needs_ray
def test_ray_interrupt_keeps_the_yielded_results_and_the_rest_can_be_resumed(ray_executor):
    units = list(range(8))
    _, expected = collect(make_executor("local", progress=False), toy_unit, units, common=(1.0,))

    class Interrupt(Exception):
        pass

    recorded = {}  # what a benchmark writes per finished unit
    with pytest.raises(Interrupt):
        for result in ray_executor.run(toy_unit, units, common=(1.0, {u: 0.05 for u in units})):
            recorded[result.unit] = result.value
            if len(recorded) == 3:
                raise Interrupt  # e.g. Ctrl-C between two units: pending tasks are cancelled
    assert len(recorded) == 3
    assert ray_executor._active == []  # the interrupted run cancelled its tasks and let go of them
    rest = [u for u in units if u not in recorded]
    _, resumed = collect(ray_executor, toy_unit, rest, common=(1.0,))  # the same instance goes on
    assert same_values({**recorded, **resumed}, expected)


# --------------------------------------------------------------------------- the compare command
def _compare_has_executor() -> bool:
    from benchmarks.compare import CompareConfig

    return "executor" in inspect.signature(CompareConfig).parameters


@needs_ray
@pytest.mark.skipif(not _compare_has_executor(), reason="benchmarks.compare is not wired to the executor yet")
def test_compare_on_ray_writes_the_local_files_and_resumes(ray_executor, tmp_path):
    import json

    from benchmarks.compare import CompareConfig, run_compare
    from benchmarks.options import ExecutorOptions, TaskChoice

    METHODS = ("zo", "fo", "random", "optuna") if "optuna" in LEARNING_METHODS else ("zo", "fo", "random", "ucb1")
    storage = {}  # the optuna runs keep their studies in a journal file shared by the workers
    if "optuna" in METHODS and "optuna_storage" in inspect.signature(CompareConfig).parameters:
        storage = {"optuna_storage": str(tmp_path / "optuna.log")}

    def tiny(name: str, **changes) -> CompareConfig:
        options = dict(methods=METHODS, budgets=(3, 6), runs=3, oracle_episodes=4,
                       task=TaskChoice("lifting", {"horizon": PARAMS.horizon}), out=tmp_path / name, cache_dir=tmp_path / "cache",
                       batch=2, progress=False, executor=ExecutorOptions("ray", workers=2))
        options.update(changes)
        return CompareConfig(**options)

    run_compare(tiny("local", executor=ExecutorOptions("local")))
    whole = (tmp_path / "local" / "runs.csv").read_bytes()
    summary = run_compare(tiny("ray", **storage))  # uses the module's Ray instance, leaves it running
    assert (tmp_path / "ray" / "runs.csv").read_bytes() == whole
    assert summary["execution"]["executor"] == "ray" and summary["execution"]["workers"] == 2
    stored = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert stored["execution"]["workers"] == 2

    class Interrupt(Exception):
        pass

    finished = []

    def stop_after_three(unit):
        finished.append(unit)
        if len(finished) == 3:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_compare(tiny("cut", **storage), on_unit=stop_after_three)
    redone = []
    run_compare(tiny("cut", resume=True, **storage), on_unit=redone.append)
    assert (tmp_path / "cut" / "runs.csv").read_bytes() == whole
    assert len(redone) == 4 * 3 - 3 and not set(redone) & set(finished)


def test_compare_and_suite_on_processes_write_the_local_files(tmp_path):
    from benchmarks.__main__ import main as cli
    from benchmarks.compare import CompareConfig, run_compare
    from benchmarks.options import ExecutorOptions, TaskChoice

    def tiny(name: str, executor: ExecutorOptions) -> CompareConfig:
        return CompareConfig(methods=("zo", "trace", "ucb1", "cts-zo"), budgets=(3, 6), runs=3, oracle_episodes=4,
                             task=TaskChoice("lifting", {"horizon": PARAMS.horizon}), out=tmp_path / name,
                             cache_dir=tmp_path / "cache", batch=2, progress=False, executor=executor)

    run_compare(tiny("local", ExecutorOptions("local")))
    summary = run_compare(tiny("pool", ExecutorOptions("processes", workers=2)))
    assert (tmp_path / "pool" / "runs.csv").read_bytes() == (tmp_path / "local" / "runs.csv").read_bytes()
    assert summary["execution"]["executor"] == "processes" and summary["execution"]["worker_processes"] == 2
    argv = ["suite", "--worlds", "synthetic-zo-n5-noise0.5,higher-order-n5", "--methods", "zo,cts-fo,thompson",
            "--runs", "2", "--budgets", "5,10", "--bootstrap-reps", "20", "--no-progress",
            "--cache-dir", str(tmp_path / "cache")]
    assert cli([*argv, "--out", str(tmp_path / "suite_local")]) == 0
    assert cli([*argv, "--executor", "processes", "--workers", "2", "--out", str(tmp_path / "suite_pool")]) == 0
    assert (tmp_path / "suite_pool" / "runs.csv").read_bytes() == (tmp_path / "suite_local" / "runs.csv").read_bytes()


@needs_ray
def test_speedup_benchmark_writes_its_json(ray_executor, tmp_path):
    import json

    from benchmarks.__main__ import main as cli

    argv = ["--methods", "zo,ucb1", "--runs", "2", "--budget", "3", "--out", str(tmp_path), "--no-progress"]
    assert cli(["executor_speedup", *argv]) == 0
    stored = json.loads((tmp_path / "speedup.json").read_text())
    assert stored["identical_results"] and stored["workload"]["runs"] == 4
    assert stored["trials"][0]["ray"]["workers"] == 2 and stored["median"]["local_wall_s"] > 0


def test_an_address_nobody_listens_on_fails_at_once(monkeypatch):
    import socket

    with socket.socket() as probe:  # a port that was free a moment ago
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    if ray is None:
        pytest.skip("ray is not installed (pip install -e .[ray])")
    with pytest.raises(ExecutorError, match=f"cannot reach the Ray cluster at '127.0.0.1:{port}'"):
        make_executor("ray")
    ex.check_reachable("auto")  # left to Ray


@given(n=st.integers(0, 200), max_size=st.integers(1, 50), workers=st.integers(1, 8), kinds=st.integers(1, 3))
def test_balanced_batches_keep_order_size_and_groups(n, max_size, workers, kinds):
    units = [(u % kinds, u) for u in range(n)]
    batches = ex.balanced_batches(units, max_size, workers, group=lambda u: u[0])
    for kind in range(kinds):
        mine = [b for b in batches if b[0][0] == kind]
        members = [u for u in units if u[0] == kind]
        assert [u for b in mine for u in b] == members  # every unit once, in order, groups apart
        if members:
            sizes = [len(b) for b in mine]
            assert max(sizes) <= max_size and max(sizes) - min(sizes) <= 1
            assert len(mine) % workers == 0 or len(mine) == len(members)  # rounds of `workers` batches
            assert len(mine) < -(-len(members) // max_size) + workers  # as few as that allows
    # compare's 200 runs of 1000 episodes at --batch 40 on 2 workers: 6 batches (3 rounds), not 5
    default = ex.balanced_batches(list(range(200)), 40, 2)
    assert [len(b) for b in default] == [34, 34, 33, 33, 33, 33] and sum(default, []) == list(range(200))


def test_synthetic_on_ray_gives_the_local_runs(ray_executor, tmp_path):
    import json

    from benchmarks.__main__ import main as cli

    argv = ["synthetic", "--sizes", "4,5", "--instances", "2", "--runs", "2", "--episodes", "4", "--horizon", "6",
            "--methods", "fo-conditional,zo-pooled,random-search", "--timing-repeats", "1", "--no-progress"]
    assert cli([*argv, "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    local, remote = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("local", "ray"))
    assert remote["execution"]["executor"] == "ray" and local["execution"]["executor"] == "local"

    def outcomes(summary):  # everything but the timings
        return [{k: v for k, v in r.items() if "ms" not in k and "seconds" not in k} for r in summary["results"]]

    assert outcomes(local) == outcomes(remote)
    assert [{k: v for k, v in i.items() if k != "exact_seconds"} for i in local["instances"]] == \
        [{k: v for k, v in i.items() if k != "exact_seconds"} for i in remote["instances"]]


def test_reproduce_on_ray_writes_the_local_curves(ray_executor, tmp_path):
    import json

    from benchmarks.__main__ import main as cli

    argv = ["reproduce", "--runs", "4", "--episodes", "3", "--chunk", "2", "--oracle-episodes", "4", "--eval-episodes",
            "2", "--horizon", "30", "--no-sensitivity", "--no-progress", "--cache-dir", str(tmp_path / "cache")]
    assert cli([*argv, "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert (tmp_path / "local" / "curves.csv").read_bytes() == (tmp_path / "ray" / "curves.csv").read_bytes()
    local, remote = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("local", "ray"))
    assert local["methods"] == remote["methods"] and remote["execution"]["executor"] == "ray"


def test_flat_on_ray_gives_the_local_results(ray_executor, tmp_path):
    pytest.importorskip("stable_baselines3")
    import json

    from benchmarks.__main__ import main as cli

    argv = ["flat", "--budget", "193", "--runs", "1", "--oracle-episodes", "6", "--checkpoints", "2", "--horizon", "30",
            "--num-copies", "2", "--n-steps", "16", "--methods", "flat,arbiter", "--no-progress",
            "--cache-dir", str(tmp_path / "cache")]
    assert cli([*argv, "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    local, remote = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("local", "ray"))

    def outcomes(summary):  # every reward and rate, not the wall times
        return {m: [{k: v for k, v in run.items() if "wall" not in k and "_s" not in k} for run in s["runs"]]
                for m, s in summary["methods"].items()}

    assert outcomes(local) == outcomes(remote) and remote["execution"]["executor"] == "ray"


def test_rank_on_ray_writes_the_local_ranking(ray_executor, tmp_path):
    from benchmarks.__main__ import main as cli

    argv = ["rank", "--oracle-episodes", "6", "--horizon", "30", "--no-progress", "--no-cache"]
    assert cli([*argv, "--out", str(tmp_path / "local")]) == 0
    assert cli([*argv, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert (tmp_path / "local" / "rank.csv").read_bytes() == (tmp_path / "ray" / "rank.csv").read_bytes()

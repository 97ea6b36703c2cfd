"""``python -m benchmarks throughput``: the shape of its JSON and Markdown, the yardstick ratios
beside every target, the profile's buckets, and its errors for bad arguments. No timed
assertions: the figures themselves are the benchmark's to measure."""

from __future__ import annotations

import cProfile
import json
import math
import pstats

import numpy as np
import pytest

from benchmarks import throughput
from benchmarks.__main__ import main as cli
from benchmarks import run_profile
from benchmarks.run_profile import BUCKETS, WAITING, bucket_of, bucket_profile


@pytest.fixture(scope="module")
def quick_result(tmp_path_factory):
    """One ``--quick`` run without the profiled runs (they are tested below, on their own)."""
    out = tmp_path_factory.mktemp("throughput")
    assert cli(["throughput", "--quick", "--no-run-profile", "--no-pin", "--out", str(out)]) == 0
    return out, json.loads((out / "throughput.json").read_text())


def test_the_json_has_every_measurement_and_the_settings_quick_chose(quick_result):
    _, result = quick_result
    for key in ("single_env", "cartpole_single", "single_env_vs_cartpole", "batch_core", "compiled_core",
                "cartpole_vector", "compiled_vs_cartpole", "targets", "profile", "load", "machine", "settings",
                "wall_s", "finished_utc"):
        assert key in result, key
    settings = result["settings"]
    assert settings["quick"] is True and settings["profiled_runs"] is None
    assert (settings["repeats"], settings["env_steps"], settings["pairs"]) == (1, 300, 2)
    assert settings["command"] == "python -m benchmarks throughput --quick --no-pin --no-run-profile"
    assert result["profile"] is None
    assert len(result["single_env_vs_cartpole"]["pairs"]) == 1
    for key in ("before", "after"):
        load = result["load"][key]
        assert load is None or (len(load) == 3 and all(x >= 0 for x in load))
    batches = {(r["backend"], r["batch"], r["record"], r["workload"]) for r in result["batch_core"]}
    assert ("numpy", 4096, "none", "random") in batches  # the targets' batch, although not asked for
    assert {("numpy", 1, "none", "random"), ("numpy", 64, "none", "random")} <= batches
    for row in result["batch_core"]:
        assert row["robot_steps_per_s"] > 0 and math.isclose(row["env_steps_per_s"] * 3, row["robot_steps_per_s"])


def test_every_target_has_its_yardstick_of_the_same_run_beside_it(quick_result):
    _, result = quick_result
    targets = result["targets"]
    single, cartpole = result["single_env"], result["cartpole_single"]
    assert targets["single_env"]["measured"] == single["env_steps_per_s"]
    assert targets["single_env"]["yardstick"] == "CartPole-v1"
    assert targets["single_env"]["yardstick_measured"] == cartpole["env_steps_per_s"]
    assert targets["single_env"]["ratio_target"] == 0.38
    ratios = [p["ratio"] for p in result["single_env_vs_cartpole"]["pairs"]]
    assert targets["single_env"]["ratio"] == result["single_env_vs_cartpole"]["ratio"] == float(np.median(ratios))
    for pair in result["single_env_vs_cartpole"]["pairs"]:
        assert math.isclose(pair["ratio"], pair["single_env"] / pair["cartpole"])
    for name, target in targets.items():
        assert target["met"] in (True, False, None), name
        assert target["yardstick"] is not None and target["ratio"] > 0, name
        assert target["ratio_met"] is None or target["ratio_met"] == (target["ratio"] >= target["ratio_target"])
        assert target["met"] is None or target["met"] == (target["measured"] >= target["target"]), name
    if result["compiled_core"]["available"]:
        versus = result["compiled_vs_cartpole"]
        assert len(versus["pairs"]) == 2 and [p["first"] for p in versus["pairs"]] == ["compiled", "cartpole"]
        assert versus["ratio"] == float(np.median([p["ratio"] for p in versus["pairs"]]))
        assert versus["ratio_min"] <= versus["ratio"] <= versus["ratio_max"]
        assert targets["compiled_vs_cartpole_vector"]["measured"] == versus["ratio"]
        assert result["cartpole_vector"]["env_steps_per_s"] == versus["cartpole_env_steps_per_s"]


def test_the_markdown_report_gives_the_targets_pairs_and_load(quick_result):
    out, result = quick_result
    text = (out / "throughput.md").read_text()
    assert text.startswith("# Throughput")
    assert "--quick: a smoke run" in text and str(result["load"]["before"]) in text
    for heading in ("## Targets", "## Measurements", "## Where a reproduce and a compare run spend their time"):
        assert heading in text
    assert "single PettingZoo env" in text and "CartPole-v1" in text
    assert "Not profiled in this run" in text


# --------------------------------------------------------------------------- the profile's buckets
def _stats(entries):
    """pstats-like stats: {function: (cc, nc, own, cumulative, {caller: (cc, nc, own, cumulative)})}."""
    return {f: (nc, nc, own, cum, callers) for f, (nc, own, cum, callers) in entries.items()}


LOOP = ("/repo/ppssa_learners/common/loop.py", 10, "run_learning")
PROPOSE = ("/repo/ppssa_learners/zo.py", 5, "propose")
GREEDY = ("/repo/ppssa_learners/zo.py", 9, "greedy")
SIMULATE = ("/repo/ppssa_envs/lifting/simulator.py", 130, "simulate")
ARGMAX = ("/site-packages/numpy/core/fromnumeric.py", 1, "argmax")
ROOT = ("/repo/benchmarks/__main__.py", 1, "main")


def test_buckets_follow_the_callers_and_the_innermost_named_function():
    stats = _stats({
        ROOT: (1, 0.5, 10.0, {}),
        LOOP: (1, 1.0, 9.5, {ROOT: (1, 1, 1.0, 9.5)}),
        PROPOSE: (10, 0.5, 3.5, {LOOP: (10, 10, 0.5, 3.5)}),
        GREEDY: (10, 1.0, 2.0, {PROPOSE: (10, 10, 1.0, 2.0)}),  # greedy inside propose: greedy
        SIMULATE: (10, 2.0, 5.0, {LOOP: (10, 10, 2.0, 5.0)}),
        # argmax: 1 s from greedy, 3 s from simulate: its own time shared by the edges
        ARGMAX: (20, 4.0, 4.0, {GREEDY: (10, 10, 1.0, 1.0), SIMULATE: (10, 10, 3.0, 3.0)}),
    })
    profile = bucket_profile(stats)
    buckets = profile["buckets"]
    assert math.isclose(sum(buckets.values()), profile["total_s"]) and math.isclose(profile["total_s"], 9.0)
    assert math.isclose(buckets["simulator"], 2.0 + 3.0)
    assert math.isclose(buckets["learner_greedy"], 1.0 + 1.0)
    assert math.isclose(buckets["learner_propose"], 0.5)
    assert math.isclose(buckets["other"], 0.5 + 1.0)  # the root and the loop
    assert set(buckets) == set(BUCKETS) and math.isclose(sum(profile["shares"].values()), 1.0)
    assert profile["top"]["simulator"][0][0].endswith("(argmax)")


def test_what_runs_during_an_import_stays_import_time_and_waits_are_left_out():
    bootstrap = ("<frozen importlib._bootstrap>", 1, "_find_and_load")
    torch_module = ("/site-packages/torch/__init__.py", 1, "<module>")
    lock = ("~", 0, "<method 'acquire' of '_thread.lock' objects>")
    sb3_learn = ("/site-packages/stable_baselines3/ppo/ppo.py", 200, "learn")
    stats = _stats({
        ROOT: (1, 1.0, 8.0, {}),
        bootstrap: (1, 0.5, 3.5, {ROOT: (1, 1, 0.5, 3.5)}),
        torch_module: (1, 3.0, 3.0, {bootstrap: (1, 1, 3.0, 3.0)}),  # named sb3, but imported: imports
        PROPOSE: (1, 0.0, 2.0, {ROOT: (1, 1, 0.0, 2.0)}),
        lock: (5, 2.0, 2.0, {PROPOSE: (5, 5, 2.0, 2.0)}),  # the main thread waits for SB3's thread
        sb3_learn: (1, 1.5, 1.5, {}),  # the worker thread's work
    })
    profile = bucket_profile(stats)
    assert math.isclose(profile["buckets"]["imports"], 3.5)
    assert math.isclose(profile["buckets"]["sb3"], 1.5)
    assert math.isclose(profile["waiting_s"], 2.0) and math.isclose(profile["threads_total_s"], 8.0)
    assert math.isclose(profile["total_s"], 6.0) and math.isclose(sum(profile["buckets"].values()), 6.0)


@pytest.mark.parametrize("function, bucket", [
    (SIMULATE, "simulator"),
    (("/repo/ppssa_envs/lifting/simulator.py", 300, "_load_compiled_core"), "kernel_load"),
    (("/site-packages/numba/core/dispatcher.py", 1, "compile"), "kernel_load"),
    (("/repo/ppssa_learners/trace/learner.py", 1, "learn"), "learner_learn"),
    (("/repo/ppssa_learners/trace/learner.py", 1, "greedy_batch"), "learner_greedy"),
    (("/repo/ppssa_learners/common/loop.py", 1, "learning_curve"), None),  # not learn()
    (("/site-packages/stable_baselines3/common/base_class.py", 1, "learn"), "sb3"),
    (("/site-packages/matplotlib/figure.py", 1, "savefig"), "plots"),
    (("/usr/lib/python3.11/json/encoder.py", 1, "iterencode"), "io"),
    (("/repo/benchmarks/common.py", 1, "atomic_write"), "io"),
    (("/repo/benchmarks/common.py", 1, "write_csv_atomic"), None),  # its conversions are not I/O
    (("/repo/benchmarks/common.py", 1, "machine_info"), None),
    (("~", 0, "<built-in method posix.fsync>"), "io"),
    (("~", 0, "<built-in method marshal.loads>"), "imports"),
    (("~", 0, "<method 'acquire' of '_thread.lock' objects>"), WAITING),
    (("~", 0, "<built-in method numpy.array>"), None),
])
def test_bucket_of(function, bucket):
    assert bucket_of(function) == bucket


def test_a_real_profile_adds_up_and_finds_the_simulator():
    from ppssa_envs.lifting import simulator

    simulator.simulate((0, 1, 2, 3, 4), np.arange(8), record="none")  # the kernel loaded before
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(3):
        simulator.simulate((0, 1, 2, 3, 4), np.arange(256), record="trace")
    profiler.disable()
    profile = bucket_profile(pstats.Stats(profiler).stats)
    assert math.isclose(sum(profile["buckets"].values()), profile["total_s"], rel_tol=1e-9)
    assert profile["buckets"]["simulator"] > 0.9 * profile["total_s"]


def test_a_profiled_run_in_its_own_process_adds_up(tmp_path):
    """The real path: a tiny reproduce run under cProfile in a fresh process."""
    profile = run_profile.profile_command(throughput.QUICK_PROFILED_RUNS["reproduce"], tmp_path)
    assert profile["command"].startswith("python -m benchmarks reproduce --runs 2")
    assert math.isclose(sum(profile["buckets"].values()), profile["total_s"], rel_tol=1e-9)
    assert math.isclose(profile["total_s"] + profile["waiting_s"], profile["threads_total_s"], rel_tol=1e-9)
    assert 0 < profile["total_s"] <= profile["wall_s"]
    for bucket in ("simulator", "learner_propose", "learner_learn", "learner_greedy", "imports", "plots"):
        assert profile["buckets"][bucket] > 0, bucket
    assert (tmp_path / "out" / "summary.json").exists()


def test_a_failing_profiled_run_names_the_command(tmp_path):
    with pytest.raises(throughput.BenchmarkError, match=r"reproduce --runs 0.*exit status 2"):
        run_profile.profile_command(("reproduce", "--runs", "0"), tmp_path)


def test_sb3_methods_are_left_out_where_sb3_is_missing():
    argv, dropped = run_profile._without_sb3(("compare", "--methods", "zo,ppo,fo,dqn", "--runs", "1"))
    assert argv == ("compare", "--methods", "zo,fo", "--runs", "1") and dropped == ["ppo", "dqn"]
    assert run_profile._without_sb3(("reproduce", "--runs", "1")) == (("reproduce", "--runs", "1"), [])


# --------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize("argv, named", [
    (["--repeats", "0"], "--repeats"),
    (["--env-steps", "-5"], "--env-steps"),
    (["--pairs", "0"], "--pairs"),
    (["--cartpole-batch", "0"], "--cartpole-batch"),
    (["--batch-sizes", "64", "0"], "--batch-sizes"),
    (["--min-time", "nan"], "--min-time"),
    (["--min-time", "-1"], "--min-time"),
    (["--action", "200"], "200"),
    (["--action", "-0.5"], "--action"),
])
def test_bad_arguments_are_one_line_errors_before_any_work(tmp_path, capsys, argv, named):
    out = tmp_path / "out"
    assert cli(["throughput", *argv, "--quick", "--no-run-profile", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert named in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (out / "throughput.json").exists()


def test_the_markdown_report_has_a_table_per_profiled_run(quick_result):
    _, result = quick_result
    profile = bucket_profile(_stats({
        ROOT: (1, 0.5, 3.0, {}),
        SIMULATE: (2, 2.5, 2.5, {ROOT: (2, 2, 2.5, 2.5)}),
    }))
    result = {**result, "profile": {"reproduce": {**profile, "command": "python -m benchmarks reproduce --runs 1",
                                                  "wall_s": 3.5}}}
    text = throughput.render_markdown(result)
    section = text.split("### reproduce", 1)[1]
    assert "`python -m benchmarks reproduce --runs 1`: 3.5 s wall" in section
    assert "| simulator | 2.50 | 83.3% | `ppssa_envs/lifting/simulator.py:130(simulate)` 2.50 s |" in section
    assert all(f"| {bucket} |" in section for bucket in BUCKETS)
    assert "threads waiting" not in section  # no waits in this profile

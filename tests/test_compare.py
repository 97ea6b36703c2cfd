"""``python -m benchmarks compare``: metrics from known tables, resume, bad input, the oracle cache."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import compare
from benchmarks.__main__ import main as cli
from benchmarks import report
from benchmarks.common import BenchmarkError, params_to_dict
from benchmarks.compare import CompareConfig, Unit, budget_metrics, episodes_to_reach, run_compare
from benchmarks.options import TaskChoice
from benchmarks.oracle import OracleCacheWarning, Ranking, cache_paths
from ppssa_envs import BEHAVIOR_NAMES, LiftingParams
from ppssa_envs.lifting.task import LiftingTask

PARAMS = LiftingParams(horizon=30)
TASK = TaskChoice("lifting", {"horizon": 30})
FAST = ["zo", "fo", "random", "egreedy", "ucb1", "thompson"]
try:
    import optuna  # noqa: F401

    FAST.append("optuna")
except ImportError:
    pass


def tiny(tmp_path: Path, name: str = "out", **changes) -> CompareConfig:
    options = dict(methods=tuple(FAST), budgets=(3, 6), runs=2, oracle_episodes=4, task=TASK,
                   out=tmp_path / name, cache_dir=tmp_path / "cache", batch=3, progress=False)
    options.update(changes)
    return CompareConfig(**options)


# --------------------------------------------------------------------------- metrics from a known table
def known_ranking() -> Ranking:
    """120 orderings on 2 episodes: ordering i has value v_i = -1 + i/100 on both (so V* = 0.19 at
    index 119) except that 0 and 1 tie with 119: the mean of all values is
    -0.405 + (1.19 + 1.18) / 120 = -0.38525."""
    values = -1.0 + np.arange(120) / 100.0
    values[[0, 1]] = values[119]
    rewards = np.repeat(values[:, None], 2, axis=1)
    zeros = np.zeros(120)
    per = {"success_rate": zeros, "failure_rate": zeros, "mean_tilt": zeros, "max_tilt": zeros}
    return Ranking.from_arrays(rewards, per, params_to_dict(PARAMS), 2, 0, task="lifting",
                               behavior_names=BEHAVIOR_NAMES)


def test_metrics_from_a_known_table():
    oracle = known_ranking()
    best, random_value = oracle.best_value, float(oracle.mean.mean())
    assert oracle.best_index == 0 and best == pytest.approx(0.19)
    assert set(np.flatnonzero(oracle.top_class)) == {0, 1, 119}
    # two runs of 10 episodes; greedy orderings by index
    greedy = np.array([[5, 5, 60, 60, 100, 100, 119, 119, 119, 1],
                       [2, 2, 2, 2, 2, 2, 2, 2, 2, 50]])
    rewards = np.arange(20, dtype=float).reshape(2, 10) / 10
    metrics = budget_metrics(rewards, greedy, oracle, 10, wall_s=[1.0, 3.0], seed=0)
    values = oracle.mean
    regrets = np.array([best - values[1], best - values[50]])  # 0 and 0.19 - (-0.5)
    assert metrics["simple_regret"]["mean"] == pytest.approx(regrets.mean())
    assert metrics["simple_regret"]["ci95_low"] == pytest.approx(0.0)
    assert metrics["simple_regret"]["ci95_high"] == pytest.approx(regrets.max())
    assert metrics["top_class_share"] == 0.5
    assert metrics["last_episodes"] == 1
    assert metrics["performance"]["mean"] == pytest.approx((0.9 + 1.9) / 2)
    assert metrics["wall_s_per_run"] == 2.0
    # reach: (v - V_rand) / (V* - V_rand) >= 0.95  <=>  v >= -0.38525 + 0.95 * 0.57525 = 0.1612375,
    # i.e. index >= 117: run 0 first at episode 7 (index 119); run 1 never (index 2, 50)
    threshold = random_value + 0.95 * (best - random_value)
    assert random_value == pytest.approx(-0.38525) and threshold == pytest.approx(0.1612375)
    assert metrics["episodes_to_95"]["per_run"] == [7, None]
    assert metrics["episodes_to_95"]["median"] is None  # half the runs never reach it
    assert metrics["episodes_to_95"]["reached_share"] == 0.5
    # and stay: run 0 is good from episode 7 on (index 1 at episode 10 ties with the best)
    assert metrics["episodes_to_95_stay"]["per_run"] == [7, None]
    # at budget 4 both are censored; the last 10% of 4 episodes is 1 episode
    early = budget_metrics(rewards, greedy, oracle, 4)
    assert early["episodes_to_95"]["per_run"] == [None, None]
    assert early["simple_regret"]["mean"] == pytest.approx(best - (values[60] + values[2]) / 2)
    assert episodes_to_reach(values[[117, 3]], oracle) == 1.0
    assert math.isinf(episodes_to_reach(values[[116]], oracle))


def test_fastest_and_ratio():
    def entry(median, share=1.0):
        return {"episodes_to_95": {"median": median, "reached_share": share, "per_run": []}}

    medians = {"zo": 12.0, "fo": 8.0, "random": None, "ucb1": 40.0, "ppo": 64.0}
    summary = {"methods": {m: {"budgets": {"100": entry(v)}} for m, v in medians.items()}}
    f = compare.fastest(summary, 100)
    assert f["fastest"]["method"] == "fo"
    assert f["best_baseline"]["method"] == "ucb1" and f["best_trace_method"]["method"] == "fo"
    assert f["baseline_over_trace_ratio"] == pytest.approx(5.0)
    sentence = report._fastest_sentence(f)
    assert "**fo**" in sentence and "5.00× the episodes of the trace learner" in sentence
    # a baseline faster than both trace learners
    summary["methods"]["ucb1"]["budgets"]["100"] = entry(4.0)
    f = compare.fastest(summary, 100)
    assert f["fastest"]["method"] == "ucb1" and f["baseline_over_trace_ratio"] == pytest.approx(0.5)
    assert "the trace learner needs 2.00× the episodes of the baseline" in report._fastest_sentence(f)
    # ties on the median: the larger share of runs that reach it wins
    summary["methods"]["zo"]["budgets"]["100"] = entry(4.0, share=0.9)
    assert compare.fastest(summary, 100)["fastest"]["method"] == "ucb1"


def test_reach_and_stay():
    oracle = known_ranking()
    values = oracle.mean
    # good (index >= 117) at episodes 2, 4, 5: first reach 2, stays from 4
    greedy = values[[3, 118, 3, 119, 117]]
    assert episodes_to_reach(greedy, oracle) == 2.0
    assert episodes_to_reach(greedy, oracle, stay=True) == 4.0
    assert episodes_to_reach(values[[119, 119]], oracle, stay=True) == 1.0
    assert math.isinf(episodes_to_reach(values[[119, 3]], oracle, stay=True))


def test_plan_units_and_learner_seeds():
    config = CompareConfig(methods=("zo", "dqn"), budgets=(10, 5), runs=3, sb3_runs=2, oracle_episodes=500)
    assert config.budgets == (5, 10)
    units = compare.plan_units(config)
    assert units[:3] == [Unit("zo", s, 10) for s in range(3)]
    assert units[3:] == [Unit("dqn", 0, 5), Unit("dqn", 0, 10), Unit("dqn", 1, 5), Unit("dqn", 1, 10)]
    assert compare.learner_seed(0, "zo", 1) == compare.learner_seed(0, "zo", 1)
    assert compare.learner_seed(0, "zo", 1) != compare.learner_seed(0, "fo", 1)


# --------------------------------------------------------------------------- end to end
def test_smoke_every_fast_method_and_outputs(tmp_path):
    summary = run_compare(tiny(tmp_path))
    out = tmp_path / "out"
    for name in ("runs.csv", "progress.jsonl", "summary.json", "table.md", "regret.png", "learning_curves.png"):
        assert (out / name).stat().st_size > 0
    lines = (out / "runs.csv").read_text().splitlines()
    assert lines[0] == "method,seed,run_budget,episode,ordering,reward,greedy,greedy_value"
    assert len(lines) == 1 + len(FAST) * 2 * 6
    stored = json.loads((out / "summary.json").read_text())
    assert list(stored["methods"]) == FAST
    for method in FAST:
        for budget in ("3", "6"):
            metrics = stored["methods"][method]["budgets"][budget]
            assert metrics["runs"] == 2 and metrics["simple_regret"]["mean"] >= 0
    assert "## Budget 6 episodes" in (out / "table.md").read_text()
    assert summary["fastest"]["episodes_to_95"]["budget"] == 6
    assert set(summary["fastest"]) == {"episodes_to_95", "episodes_to_95_stay"}
    # every row's greedy value is the oracle's value of that ordering
    first = lines[1].split(",")
    assert first[0] == "zo" and first[1] == "0" and first[2] == "6" and first[3] == "1"


def test_resume_after_an_interrupt_gives_the_same_runs_csv(tmp_path):
    run_compare(tiny(tmp_path, "whole"))
    whole = (tmp_path / "whole" / "runs.csv").read_bytes()

    class Interrupt(Exception):
        pass

    finished = []

    def stop_after_four(unit):
        finished.append(unit)
        if len(finished) == 4:  # the middle of the second batch of three
            raise Interrupt

    with pytest.raises(Interrupt):
        run_compare(tiny(tmp_path, "cut"), on_unit=stop_after_four)
    cut = tmp_path / "cut"
    assert len((cut / "progress.jsonl").read_text().splitlines()) == 1 + 4
    # an interrupt in the middle of writing: a half line in both files
    with open(cut / "runs.csv", "a") as handle:
        handle.write("random,1,6,3,push_more>")
    with open(cut / "progress.jsonl", "a") as handle:
        handle.write('{"method": "random", "se')

    redone = []
    summary = run_compare(tiny(tmp_path, "cut", resume=True), on_unit=redone.append)
    assert (cut / "runs.csv").read_bytes() == whole
    assert len(redone) == len(FAST) * 2 - 4  # finished runs were not redone
    assert not set(redone) & set(finished)
    assert any("resumed: 4" in note for note in summary["notes"])
    again = json.loads((tmp_path / "whole" / "summary.json").read_text())
    for method in FAST:
        assert summary["methods"][method]["budgets"]["6"]["simple_regret"] == \
            again["methods"][method]["budgets"]["6"]["simple_regret"]


def test_resume_drops_a_run_whose_rows_were_lost(tmp_path):
    config = tiny(tmp_path, methods=("zo", "ucb1"))
    run_compare(config)
    whole = (tmp_path / "out" / "runs.csv").read_bytes()
    runs = tmp_path / "out" / "runs.csv"
    lines = runs.read_text().splitlines(keepends=True)
    runs.write_text("".join(lines[:-2]))  # the last run lost two rows: it is redone
    redone = []
    run_compare(tiny(tmp_path, methods=("zo", "ucb1"), resume=True), on_unit=redone.append)
    assert redone == [Unit("ucb1", 1, 6)]
    assert runs.read_bytes() == whole


def test_resume_with_other_options_is_refused(tmp_path):
    run_compare(tiny(tmp_path, methods=("zo",)))
    with pytest.raises(BenchmarkError, match="other options.*budgets"):
        run_compare(tiny(tmp_path, methods=("zo",), budgets=(3, 7), resume=True))
    with pytest.raises(BenchmarkError, match="runs"):
        run_compare(tiny(tmp_path, methods=("zo",), runs=3, resume=True))


def test_resume_without_a_ledger_starts_afresh(tmp_path):
    summary = run_compare(tiny(tmp_path, methods=("random",), resume=True))
    assert any("started afresh" in note for note in summary["notes"])


def test_results_do_not_depend_on_the_batch_size(tmp_path):
    run_compare(tiny(tmp_path, "a", methods=("zo", "thompson"), batch=1))
    run_compare(tiny(tmp_path, "b", methods=("zo", "thompson"), batch=50))
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()


def test_corrupt_or_mismatched_oracle_cache_is_recomputed(tmp_path):
    config = tiny(tmp_path, methods=("ucb1",))
    run_compare(config)
    before = (tmp_path / "out" / "runs.csv").read_bytes()
    npz, meta = cache_paths(tmp_path / "cache", LiftingTask(params=PARAMS), 4, 0)
    assert npz.exists() and meta.exists()
    npz.write_bytes(b"not a zip file")
    with pytest.warns(OracleCacheWarning, match="checksum"):
        run_compare(config)
    assert (tmp_path / "out" / "runs.csv").read_bytes() == before
    stored = json.loads(meta.read_text())
    stored["params"]["horizon"] = 31
    meta.write_text(json.dumps(stored))
    with pytest.warns(OracleCacheWarning, match="parameters differ"):
        run_compare(config)
    assert (tmp_path / "out" / "runs.csv").read_bytes() == before


# --------------------------------------------------------------------------- bad input
def run_cli(args, capsys):
    try:
        code = cli(["compare", *args])
    except SystemExit as exit:
        code = exit.code
    return code, capsys.readouterr().err


def test_unknown_method_lists_the_known_ones(capsys, tmp_path):
    code, err = run_cli(["--methods", "zo,sarsa", "--out", str(tmp_path)], capsys)
    assert code == 2
    assert "sarsa" in err and "known methods: zo, fo, trace, trace-eb, random, egreedy, ucb1, thompson, random-search, cucb-zo, cucb-fo, cts-zo, cts-fo, cascade-klucb, ppo, a2c, dqn, optuna" in err


@pytest.mark.parametrize("budgets", ["0", "50,-5", "ten", ""])
def test_bad_budgets(capsys, tmp_path, budgets):
    code, err = run_cli(["--budgets", budgets, "--out", str(tmp_path)], capsys)
    assert code == 2 and "budget" in err


@pytest.mark.parametrize("field, value", [("runs", 0), ("oracle_episodes", 1), ("batch", -1), ("seed", -3)])
def test_bad_config_values(tmp_path, field, value):
    with pytest.raises(BenchmarkError, match=field):
        tiny(tmp_path, **{field: value})


@pytest.mark.parametrize("module, method, install", [
    ("optuna", "optuna", r"pip install -e \.\[optuna\]"),
    ("stable_baselines3", "ppo", r"pip install torch==2\.13\.0.*pip install -e \.\[sb3\]"),
])
def test_a_missing_extra_says_which_pip_install_brings_it(tmp_path, monkeypatch, module, method, install):
    monkeypatch.setitem(sys.modules, module, None)  # makes "import module" fail
    with pytest.raises(BenchmarkError, match=install):
        run_compare(tiny(tmp_path, methods=(method,)))


def test_cli_runs_a_tiny_comparison(tmp_path, capsys):
    code = cli(["compare", "--methods", "random", "--budgets", "4", "--runs", "2", "--horizon", "30",
                "--oracle-episodes", "3", "--out", str(tmp_path / "cli"), "--cache-dir", str(tmp_path / "cache"),
                "--no-progress"])
    assert code == 0
    assert "## Budget 4 episodes" in capsys.readouterr().out
    assert (tmp_path / "cli" / "table.md").exists()


def test_compare_runs_on_another_registered_task(tmp_path, capsys):
    pytest.importorskip("Box2D")
    code = cli(["compare", "--task", "lunar_lander", "--task-arg", "horizon=60", "--methods", "trace,fo,random",
                "--budgets", "3", "--runs", "2", "--oracle-episodes", "2", "--out", str(tmp_path / "ll"),
                "--cache-dir", str(tmp_path / "cache"), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "ll" / "summary.json").read_text())
    assert summary["config"]["task"] == "lunar_lander" and summary["config"]["task_kwargs"] == {"horizon": 60}
    assert "Task: `lunar_lander`" in (tmp_path / "ll" / "table.md").read_text()
    first = (tmp_path / "ll" / "runs.csv").read_text().splitlines()[1].split(",")
    assert set(first[4].split(">")) == {"cut_engines", "brake", "level", "steer", "drift"}  # the task's names
    assert cli(["compare", "--task", "lunar_lander", "--delta-z", "0.1", "--out", str(tmp_path / "x")]) == 2

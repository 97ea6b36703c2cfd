"""``python -m benchmarks suite``: the quick form end to end, resume, Ray, bad input, the aggregates."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import suite, suite_report
from benchmarks.__main__ import main as cli
from benchmarks.common import BenchmarkError

try:
    import ray
except ImportError:  # pragma: no cover - ray is an optional extra
    ray = None

needs_ray = pytest.mark.skipif(ray is None, reason="ray is not installed (pip install -e .[ray])")
rliable = pytest.importorskip("rliable", reason="the suite extra is not installed (pip install -e .[suite])")

OUTPUTS = ("summary.json", "table.md", "table.csv", "runs.csv", "curves.csv", "progress.jsonl", "curves.png",
           "performance_profile.png")
SMALL = dict(worlds=("synthetic-zo-n5-noise0.5", "synthetic-fo-n5-noise0.5"), methods=("zo", "trace", "ucb1", "random"),
             runs=3, budgets=(4, 12), bootstrap_reps=20, progress=False)


def small(tmp_path: Path, name: str, **changes) -> suite.SuiteConfig:
    options = {**SMALL, "out": str(tmp_path / name), "cache_dir": str(tmp_path / "cache"), **changes}
    return suite.SuiteConfig(**options)


def test_quick_form_end_to_end(tmp_path, capsys):
    out = tmp_path / "quick"
    assert cli(["suite", "--quick", "--bootstrap-reps", "20", "--no-progress", "--out", str(out),
                "--cache-dir", str(tmp_path / "cache")]) == 0
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    quick = [w.name for w in suite.WORLDS if w.quick]
    assert list(summary["worlds"]) == quick and len(quick) >= 3
    methods = summary["protocol"]["methods"]
    assert "sb3" not in {suite.ppssa_learners.spec(m).group for m in methods}  # no extra in the quick form
    # one row per (world, method, budget), every seed in runs.csv
    assert len(summary["table"]) == len(quick) * len(methods) * 2
    assert len((out / "runs.csv").read_text().splitlines()) == 1 + len(quick) * len(methods) * 2 * 3
    assert summary["worlds"]["synthetic-zo-n5-noise0.5"]["oracle"]["kind"] == "exact"
    assert summary["worlds"]["lifting-dz0.2"]["oracle"]["kind"] == "ranking"
    assert set(summary["aggregates"]) == {"10", "30"} and set(summary["aggregates"]["30"]["iqm"]) == set(methods)
    assert "Best method per world" in capsys.readouterr().out


def test_values_are_the_oracles(tmp_path):
    """The recorded greedy values are the exact values of the recorded greedy orderings."""
    summary = suite.run_suite(small(tmp_path, "values", worlds=("synthetic-fo-n5-noise0.5",)))
    task = suite.build_task(suite.world("synthetic-fo-n5-noise0.5"))
    oracle = summary["worlds"]["synthetic-fo-n5-noise0.5"]["oracle"]
    rows = (tmp_path / "values" / "runs.csv").read_text().splitlines()[1:]
    for row in rows:
        parts = row.split(",")
        ordering = [int(b[1:]) for b in parts[11].split(">")]
        value = float(task.value(np.array([ordering]))[0])
        assert float(parts[12]) == value
        regret = (oracle["best_value"] - value) / (oracle["best_value"] - oracle["random_value"])
        assert float(parts[4]) == pytest.approx(regret, abs=1e-12)
        assert (parts[6] == "true") == (abs(value - oracle["best_value"]) < 1e-9)


def test_resume_after_an_interrupt_gives_byte_identical_files(tmp_path):
    suite.run_suite(small(tmp_path, "whole"))
    whole = {name: (tmp_path / "whole" / name).read_bytes() for name in OUTPUTS}

    seen = []

    def stop_after_three(unit):
        seen.append(unit)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        suite.run_suite(small(tmp_path, "cut"), on_unit=stop_after_three)
    ledger = tmp_path / "cut" / suite.LEDGER
    with open(ledger, "a") as handle:  # an interrupt in the middle of writing a line
        handle.write('{"world": "synthetic-zo-n5-noise0.5", "met')
    redone = []
    suite.run_suite(small(tmp_path, "cut", resume=True), on_unit=redone.append)
    assert len(redone) == 8 - 3  # 2 worlds x 4 methods, 3 of them kept
    for name in OUTPUTS:
        assert (tmp_path / "cut" / name).read_bytes() == whole[name], name


def test_resume_with_other_options_is_refused(tmp_path):
    suite.run_suite(small(tmp_path, "a", methods=("ucb1",), worlds=("synthetic-zo-n5-noise0.5",)))
    with pytest.raises(BenchmarkError, match="other options .*runs"):
        suite.run_suite(small(tmp_path, "a", methods=("ucb1",), worlds=("synthetic-zo-n5-noise0.5",), runs=2,
                              resume=True))



def test_a_ledger_whose_configuration_line_is_not_a_table_is_one_error(tmp_path):
    """The ledger's header is read by the same function as compare's (``{"config": [1]}`` was a
    traceback in the suite's own copy)."""
    out = tmp_path / "a"
    out.mkdir()
    (out / "progress.jsonl").write_text('{"config": [1]}\n', encoding="utf-8")
    with pytest.raises(BenchmarkError, match="no readable configuration line"):
        suite.run_suite(small(tmp_path, "a", methods=("ucb1",), worlds=("synthetic-zo-n5-noise0.5",), resume=True))

@needs_ray
def test_ray_executor_gives_the_local_results(tmp_path):
    config = dict(worlds=("synthetic-fo-n5-noise0.5",), methods=("fo", "ucb1", "thompson"))
    suite.run_suite(small(tmp_path, "local", **config))
    args = argparse.Namespace(executor="ray", ray_address=None, ray_workers=2, ray_retries=1)
    suite.run_suite(small(tmp_path, "ray", **config), executor_args=args)
    for name in ("summary.json", "table.md", "runs.csv", "curves.csv", "progress.jsonl"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "local" / name).read_bytes(), name
    assert json.loads((tmp_path / "ray" / "execution.json").read_text())["executor"] == "ray"


# --------------------------------------------------------------------------- bad input
def _error(capsys, argv) -> str:
    assert cli(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_an_unknown_world_or_method_is_one_line_naming_the_known(tmp_path, capsys):
    message = _error(capsys, ["suite", "--worlds", "moon", "--out", str(tmp_path / "x")])
    assert "unknown world(s) moon" in message and "lifting-dz0.2" in message
    message = _error(capsys, ["suite", "--methods", "zo,telepathy", "--out", str(tmp_path / "y")])
    assert "unknown method(s) telepathy" in message and "ucb1" in message


def test_a_world_whose_extra_is_missing_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "Box2D", None)  # import Box2D now raises ImportError
    message = _error(capsys, ["suite", "--worlds", "lunar_lander", "--methods", "ucb1", "--out", str(tmp_path / "x")])
    assert "lunar_lander" in message and "pip install -e .[box2d]" in message
    assert not (tmp_path / "x" / "summary.json").exists()


def test_a_world_not_registered_is_skipped_by_default_and_refused_when_named(tmp_path, monkeypatch):
    from ppssa_envs.core.task import TASKS

    missing = suite.World("unregistered", "no-such-task")
    monkeypatch.setattr(suite, "_BY_NAME", {**suite._BY_NAME, missing.name: missing})
    assert "no-such-task" not in TASKS and "not registered" in suite.world_problem(missing)
    named = small(tmp_path, "named", worlds=("unregistered", "synthetic-zo-n5-noise0.5"), methods=("ucb1",),
                  explicit_worlds=True)
    with pytest.raises(BenchmarkError, match="'no-such-task' is not registered"):
        suite.run_suite(named)
    summary = suite.run_suite(small(tmp_path, "default", worlds=named.worlds, methods=("ucb1",)))
    assert list(summary["worlds"]) == ["synthetic-zo-n5-noise0.5"]
    assert "not registered" in summary["skipped"]["worlds"]["unregistered"]
    assert "not registered" in (tmp_path / "default" / "table.md").read_text()


def test_a_method_that_cannot_run_on_a_world(tmp_path, capsys):
    big = "synthetic-zo-n10-noise0.5"  # 10! orderings: more arms than a bandit takes
    message = _error(capsys, ["suite", "--worlds", big, "--methods", "ucb1", "--out", str(tmp_path / "x")])
    assert "ucb1 cannot run with n = 10" in message and "drop ucb1 from --methods" in message
    units, skipped = suite.plan(small(tmp_path, "p", worlds=(big,), methods=("zo", "ucb1")), {big: 10})
    assert [u.method for u in units] == ["zo"] and "ucb1 cannot run" in skipped[f"{big}/ucb1"]


def test_bad_budgets_and_missing_rliable(tmp_path, capsys, monkeypatch):
    assert "budgets must be positive" in _error(capsys, ["suite", "--budgets", "50,x", "--out", str(tmp_path / "b")])
    monkeypatch.setitem(sys.modules, "rliable", None)
    message = _error(capsys, ["suite", "--quick", "--out", str(tmp_path / "r")])
    assert "rliable 1.2.0" in message and "pip install -e .[suite]" in message


# --------------------------------------------------------------------------- metrics and aggregates
class _Oracle:
    best_value, random_value = 1.0, 0.0


def test_run_record_by_hand():
    greedy = np.array([0.0, 0.5, 0.97, 0.9, 1.0, 1.0])
    top = greedy == 1.0
    played = np.array([0.0, 0.0, 0.5, 1.0, 1.0, 0.5])
    record = suite_report.run_record(greedy, top, played, _Oracle(), [3, 6], ["a", "b"])
    at3, at6 = record["budgets"]["3"], record["budgets"]["6"]
    assert at3["simple_regret"] == pytest.approx(0.03) and at3["within_5pct"] and not at3["in_top_class"]
    assert (at3["episodes_to_95"], at3["episodes_to_95_stay"], at3["episodes_to_top_stay"]) == (3, 3, None)
    assert (at6["episodes_to_95"], at6["episodes_to_95_stay"], at6["episodes_to_top_stay"]) == (3, 5, 5)
    assert at3["cumulative_regret"] == pytest.approx(2.5) and at6["cumulative_regret"] == pytest.approx(3.0)
    assert suite_report.first_stay(np.array([True, False, True, True])) == 3
    assert suite_report.first_stay(np.array([True, True, False])) is None


def _records(scores: dict[str, np.ndarray]) -> list[dict]:
    """Unit records with simple regret 1 - score: ``scores[method]`` is (runs, worlds)."""
    records = []
    for method, matrix in scores.items():
        for w in range(matrix.shape[1]):
            runs = [{"budgets": {"10": {"simple_regret": 1.0 - float(matrix[r, w])}}} for r in range(matrix.shape[0])]
            records.append({"world": f"w{w}", "method": method, "run_budget": 10, "runs": runs})
    return records


def test_rliable_iqm_against_a_hand_computation():
    # 4 runs x 2 worlds: scores 0..7; the IQM drops the lowest and highest quarter (0, 1 and 6, 7)
    trace = np.arange(8.0).reshape(4, 2)
    ucb1 = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    result = suite_report.aggregates(_records({"trace": trace, "ucb1": ucb1}), ["trace", "ucb1"], [10], reps=200)
    entry = result["10"]
    assert entry["worlds"] == ["w0", "w1"] and entry["runs"] == 4
    assert entry["iqm"]["trace"]["value"] == pytest.approx((2 + 3 + 4 + 5) / 4)
    assert entry["iqm"]["ucb1"]["value"] == pytest.approx((0 + 1 + 1 + 1) / 4)  # sorted 0,0,0,1,1,1,1,1
    low, high = entry["iqm"]["trace"]["ci95"]
    assert low <= 3.5 <= high and low < high
    # P(trace > ucb1): world 0 runs 0,2,4,6 vs 0,0,1,1 -> (0.5*2 + 4*3 + ... ) by hand below
    by_hand = np.mean([np.mean([(x > y) + 0.5 * (x == y) for x in trace[:, w] for y in ucb1[:, w]]) for w in (0, 1)])
    assert entry["probability_of_improvement"]["trace,ucb1"]["value"] == pytest.approx(by_hand)
    assert "ucb1,trace" not in entry["probability_of_improvement"]  # only trace-reading methods as X
    profile = entry["performance_profile"]
    assert profile["trace"]["share"][0] == pytest.approx(7 / 8)  # score > 0: every score but the 0
    again = suite_report.aggregates(_records({"trace": trace, "ucb1": ucb1}), ["trace", "ucb1"], [10], reps=200)
    assert again == result  # seeded bootstrap


def test_fast_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 4, (7, 5)).astype(float), rng.integers(0, 4, (6, 5)).astype(float)
    assert suite_report.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))


def test_declared_worlds():
    names = [w.name for w in suite.WORLDS]
    assert len(names) == len(set(names))
    for task in ("lifting", "synthetic", "lunar_lander", "synthetic-higher-order", "synthetic-state-feedback",
                 "cartpole", "mountaincar", "simple-spread"):
        assert task in {w.task for w in suite.WORLDS}
    shifted = [w for w in suite.WORLDS if w.shift]
    assert shifted and all(w.name.endswith(f"+shift{suite.SHIFT:g}") for w in shifted)


def test_bad_configuration_values_are_refused(tmp_path):
    for changes, message in (({"runs": 0}, "runs must be an integer >= 1"), ({"runs": True}, "runs must be"),
                             ({"bootstrap_reps": 2.5}, "bootstrap_reps"), ({"seed": -1}, "seed must be"),
                             ({"budgets": (0,)}, "budgets must be positive"), ({"worlds": ()}, "no world given"),
                             ({"methods": ("zo", "nope")}, "unknown method")):
        with pytest.raises(BenchmarkError, match=message):
            small(tmp_path, "bad", **changes)


def test_the_progress_bar_counts_integers(monkeypatch):
    import tqdm.auto

    from benchmarks.executor import LocalExecutor

    seen = []

    class Bar:
        def __init__(self, total, **_):
            seen.append(total)

        def update(self, n):
            seen.append(n)

        def set_postfix_str(self, _):
            pass

        def close(self):
            pass

    monkeypatch.setattr(tqdm.auto, "tqdm", Bar)
    results = list(LocalExecutor(progress=False).run(abs, [-2, 3], weight=lambda u: 10 * abs(u)))
    assert [r.value for r in results] == [2, 3]
    assert seen == [50, 20, 30] and all(type(x) is int for x in seen)


def test_runs_option_and_its_deprecated_seeds_spelling(capsys):
    parser = argparse.ArgumentParser(prog="suite")
    suite.add_arguments(parser)
    assert suite.config_from_args(parser.parse_args(["--runs", "4"])).runs == 4
    assert capsys.readouterr().err == ""
    old = suite.config_from_args(parser.parse_args(["--seeds", "4"]))
    assert old.runs == 4
    assert "--seeds is deprecated, use --runs" in capsys.readouterr().err
    assert suite.config_from_args(parser.parse_args([])).runs == suite.DEFAULT_RUNS
    assert suite.config_from_args(parser.parse_args(["--quick"])).runs == suite.QUICK["runs"]


def test_the_eight_behaviour_lifting_worlds():
    from ppssa_envs.lifting.model import LIFTING8_BEHAVIORS, LIFTING8_HAND_DESIGNED

    base, shifted = suite.world("lifting8-dz0.2"), suite.world("lifting8-dz0.2+shift2")
    assert shifted.kwargs == base.kwargs and shifted.shift == suite.SHIFT
    task = suite.build_task(base)
    assert task.n_behaviors == 8 and task.behavior_names == LIFTING8_BEHAVIORS
    assert task.hand_designed == LIFTING8_HAND_DESIGNED and task.params.delta_z == 0.2
    assert suite.build_task(shifted).behavior_names == LIFTING8_BEHAVIORS
    assert suite.build_task(suite.world("lifting8-dz0.05")).params.delta_z == 0.05
    assert json.loads(json.dumps(base.declaration())) == base.declaration()  # the ledger's identity
    # its oracle is the exhaustive ranking of all 8! orderings (two episodes each here: a second)
    oracle = suite.build_oracle(base, task, 2, 0, None, False)
    assert oracle.kind == "ranking" and oracle.n_orderings == 40320 and oracle.mean.shape == (40320,)
    info = oracle.info(task.behavior_names)
    assert 1 <= info["top_class_behaviours"] <= info["top_class_size"] == int(oracle.top.sum())
    regret = (oracle.best_value - oracle.mean) / (oracle.best_value - oracle.random_value)
    assert info["within_5pct"] == int((regret <= 0.05).sum()) and 1 <= info["within_5pct"] < 40320

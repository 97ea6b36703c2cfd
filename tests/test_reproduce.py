"""``python -m benchmarks reproduce``: the paper's experiment on tiny settings (issue 3, item 4).

The CLI's own options shorten everything: 2 runs × 3 episodes, a 40-step horizon, 20 episodes per
ordering for the exhaustive ranking (cached in one folder for the whole module), 2 evaluation
episodes.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import benchmarks.reproduce as reproduce
from benchmarks.__main__ import main as cli_main
from benchmarks.common import ordering_from_str
from ppssa_envs import HAND_DESIGNED

ROOT = Path(__file__).resolve().parents[1]
RUNS, EPISODES = 2, 3
TINY = ["--runs", str(RUNS), "--episodes", str(EPISODES), "--oracle-episodes", "20", "--eval-episodes", "2",
        "--horizon", "40", "--no-progress"]
FIELDS = ["method", "learner", "variant", "delta_z", "run", "episode", "performance", "ordering", "greedy"]
METHOD_KEYS = ["final_performance", "greedy_final_performance", "optimal_class_fraction",
               "hand_designed_fraction", "hand_designed_performance"]
ALL_KEYS = [(m.learner, m.variant, m.delta_z) for m in reproduce._methods(sensitivity=True)]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "benchmarks", "reproduce", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def read_curves(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and rows of curves.csv, read with the csv module."""
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def read_records(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """curves.csv as dicts, tolerating the known bug (see test_curves_csv_is_well_formed): method
    labels such as ``zo[dz=0.2,conditional]`` are written unquoted, so their comma splits them into
    two fields. Rejoining them keeps the checks below meaningful before and after a fix."""
    header, rows = read_curves(path)
    records = []
    for row in rows:
        if len(row) == len(header) + 1 and row[0].count("[") == 1 and row[1].endswith("]"):
            row = [row[0] + "," + row[1]] + row[2:]
        assert len(row) == len(header), row
        records.append(dict(zip(header, row)))
    return header, records


def key_of(record: dict) -> tuple[str, str, float]:
    """A learning method as (learner, variant, δz), independent of how its label is spelled."""
    return record["learner"], record["variant"], float(record["delta_z"])


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("oracle-cache")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, cache_dir) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "out"
    done = run_cli(*TINY, "--seed", "3", "--out", str(out), "--cache-dir", str(cache_dir))
    assert done.returncode == 0, done.stderr
    return out


# --------------------------------------------------------------------------- outputs
def test_writes_every_output(tiny_run):
    for name in ("curves.csv", "summary.json", "fig3.png", "fig4.png", "fig5.png", "report.md"):
        path = tiny_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in ("fig3.png", "fig4.png", "fig5.png"):
        assert (tiny_run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    report = (tiny_run / "report.md").read_text(encoding="utf-8")
    assert report.startswith("#")
    summary = json.loads((tiny_run / "summary.json").read_text(encoding="utf-8"))
    for label, method in summary["methods"].items():
        if method["variant"] == "default":
            assert label in report
        else:  # a row of the sensitivity table
            assert f"| {method['delta_z']:g} | {method['variant']} |" in report, label
    assert "## Sensitivity" in report and "## The paper's claims" in report
    assert not list(tiny_run.glob(".*.tmp"))  # no temporary files left behind


def test_summary_has_the_keys_per_method(tiny_run):
    summary = json.loads((tiny_run / "summary.json").read_text(encoding="utf-8"))
    keys = [(m["learner"], m["variant"], m["delta_z"]) for m in summary["methods"].values()]
    assert sorted(keys) == sorted(ALL_KEYS)
    assert summary["protocol"]["runs"] == RUNS and summary["protocol"]["episodes"] == EPISODES
    assert summary["protocol"]["alpha0"] == 0.1 and summary["protocol"]["decay"] == 0.99
    for label, method in summary["methods"].items():
        for key in METHOD_KEYS:
            assert key in method, (label, key)
            assert isinstance(method[key], (int, float)) and math.isfinite(method[key]), (label, key)
        for key in ("optimal_class_fraction", "hand_designed_fraction"):
            assert 0.0 <= method[key] <= 1.0
    paper = {(m["learner"], m["variant"], m["delta_z"]) for m in summary["methods"].values() if m["paper_setting"]}
    assert paper == {("zo", "default", 0.2), ("fo", "default", 0.05)}  # the paper's δz per method


def test_curves_csv_is_well_formed(tiny_run):
    header, rows = read_curves(tiny_run / "curves.csv")
    assert header == FIELDS
    bad = [row for row in rows if len(row) != len(header)]
    assert not bad, f"{len(bad)} of {len(rows)} rows do not have {len(header)} fields, e.g. {bad[0]}"


def test_curves_csv_rows_and_summary_agree(tiny_run):
    header, records = read_records(tiny_run / "curves.csv")
    assert header == FIELDS
    by_method: dict[tuple, list[dict]] = {}
    labels = {}
    for record in records:
        key = ("hand_designed",) if record["method"] == "hand_designed" else key_of(record)
        by_method.setdefault(key, []).append(record)
        labels.setdefault(key, set()).add(record["method"])
        assert math.isfinite(float(record["performance"]))
        ordering_from_str(record["ordering"]), ordering_from_str(record["greedy"])  # valid orderings
    assert sorted(k for k in by_method if len(k) == 3) == sorted(ALL_KEYS)
    assert all(len(v) == 1 for v in labels.values())  # one label per method
    assert len(by_method[("hand_designed",)]) == 2 * RUNS * EPISODES  # one reference per δz
    for key in ALL_KEYS:
        assert sorted((int(r["run"]), int(r["episode"])) for r in by_method[key]) == [
            (r, e) for r in range(RUNS) for e in range(EPISODES)]
    assert all(ordering_from_str(r["ordering"]) == HAND_DESIGNED for r in by_method[("hand_designed",)])

    summary = json.loads((tiny_run / "summary.json").read_text(encoding="utf-8"))
    last = min(5, EPISODES)
    for label, method in summary["methods"].items():
        key = (method["learner"], method["variant"], method["delta_z"])
        assert labels[key] == {label}  # the CSV's method column is the summary's key
        perf = np.zeros((RUNS, EPISODES))
        for r in by_method[key]:
            perf[int(r["run"]), int(r["episode"])] = float(r["performance"])
        assert method["final_performance"] == pytest.approx(perf[:, -last:].mean(), rel=1e-9, abs=1e-12)
        hand = np.zeros((RUNS, EPISODES))
        for r in by_method[("hand_designed",)]:
            if float(r["delta_z"]) == method["delta_z"]:
                hand[int(r["run"]), int(r["episode"])] = float(r["performance"])
        assert method["hand_designed_performance"] == pytest.approx(hand[:, -last:].mean(), rel=1e-9, abs=1e-12)
        final_greedy = [ordering_from_str(r["greedy"]) for r in by_method[key] if int(r["episode"]) == EPISODES - 1]
        expected_fraction = np.mean([g == HAND_DESIGNED for g in final_greedy])
        assert method["hand_designed_fraction"] == pytest.approx(expected_fraction)


def test_same_seed_gives_identical_curves(tiny_run, tmp_path, cache_dir):
    again = tmp_path / "again"
    done = run_cli(*TINY, "--seed", "3", "--out", str(again), "--cache-dir", str(cache_dir))
    assert done.returncode == 0, done.stderr
    assert (again / "curves.csv").read_bytes() == (tiny_run / "curves.csv").read_bytes()


def test_unwritable_out_exits_nonzero_naming_the_path(tmp_path, cache_dir):
    blocker = tmp_path / "a-regular-file"
    blocker.write_text("not a folder\n")
    out = blocker / "out"
    done = run_cli(*TINY, "--out", str(out), "--cache-dir", str(cache_dir))
    assert done.returncode != 0
    assert str(out) in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert blocker.read_text() == "not a folder\n"


# --------------------------------------------------------------------------- interruption
def interrupt_on_call(monkeypatch, call: int) -> list[int]:
    """Make the ``call``-th run_learning call (1-based) raise KeyboardInterrupt (in this process:
    the runs that use it pass ``--executor local``)."""
    calls = []
    real = reproduce.run_learning

    def patched(*args, **kwargs):
        calls.append(len(calls) + 1)
        if len(calls) == call:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(reproduce, "run_learning", patched)
    return calls


def test_interrupted_run_leaves_finished_group_readable(monkeypatch, tmp_path, cache_dir, capsys):
    """Interrupted in the second δz group: curves.csv holds the hand-designed reference and every
    complete row of the first group (δz = 0.05), and nothing of the second."""
    calls = interrupt_on_call(monkeypatch, 2)
    out = tmp_path / "interrupted"
    status = cli_main(["reproduce", *TINY, "--no-sensitivity", "--executor", "local", "--out", str(out),
                       "--cache-dir", str(cache_dir)])
    assert status == 130 and calls == [1, 2]
    assert "interrupted" in capsys.readouterr().err
    header, records = read_records(out / "curves.csv")  # every row complete (asserted there)
    assert header == FIELDS
    methods: dict[tuple, list[dict]] = {}
    for record in records:
        float(record["performance"])
        ordering_from_str(record["greedy"])
        key = ("hand_designed",) if record["method"] == "hand_designed" else key_of(record)
        methods.setdefault(key, []).append(record)
    first_group = [("fo", "default", 0.05), ("zo", "default", 0.05)]
    assert sorted(methods) == sorted(first_group + [("hand_designed",)])
    for key in first_group:
        assert sorted((int(r["run"]), int(r["episode"])) for r in methods[key]) == [
            (r, e) for r in range(RUNS) for e in range(EPISODES)]
    assert len(methods[("hand_designed",)]) == 2 * RUNS * EPISODES
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert sorted((m["learner"], m["variant"], m["delta_z"]) for m in summary["methods"].values()) == first_group
    assert not (out / "report.md").exists()


def test_interrupted_mid_group_keeps_finished_chunks(monkeypatch, tmp_path, cache_dir):
    """With one run per chunk, an interrupt in the second chunk keeps run 0 of the first group."""
    interrupt_on_call(monkeypatch, 2)
    out = tmp_path / "chunked"
    status = cli_main(["reproduce", *TINY, "--no-sensitivity", "--chunk", "1", "--executor", "local", "--out", str(out),
                       "--cache-dir", str(cache_dir)])
    assert status == 130
    _, records = read_records(out / "curves.csv")
    learned = [r for r in records if r["method"] != "hand_designed"]
    assert len(learned) == 2 * EPISODES
    assert {(key_of(r), r["run"]) for r in learned} == {(("fo", "default", 0.05), "0"), (("zo", "default", 0.05), "0")}

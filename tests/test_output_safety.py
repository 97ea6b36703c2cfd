"""Nothing already written is lost: reruns, concurrent runs and corrupt files get one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.__main__ import main as cli
from benchmarks.common import LOCK_NAME, OutputDirError, claim_out_dir

COMPARE = ["compare", "--methods", "random", "--budgets", "3", "--runs", "2", "--horizon", "20",
           "--oracle-episodes", "3", "--no-progress"]


def run(argv, capsys) -> tuple[int, str]:
    code = cli(argv)
    err = capsys.readouterr().err
    return code, err


def test_a_folder_with_results_is_never_overwritten_silently(tmp_path, capsys):
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert run([*COMPARE, "--out", str(out), "--cache-dir", str(cache)], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, err = run([*COMPARE, "--out", str(out), "--cache-dir", str(cache)], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "already holds results" in err and "--resume" in err and "--force" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert run([*COMPARE, "--out", str(out), "--cache-dir", str(cache), "--resume"], capsys)[0] == 0
    assert run([*COMPARE, "--out", str(out), "--cache-dir", str(cache), "--force"], capsys)[0] == 0
    assert not (out / LOCK_NAME).exists()


def test_the_same_rule_for_every_command(tmp_path, capsys):
    out = tmp_path / "synthetic"
    argv = ["synthetic", "--sizes", "4", "--instances", "1", "--runs", "1", "--episodes", "3", "--horizon", "5",
            "--methods", "fo-conditional", "--timing-repeats", "1", "--no-progress", "--out", str(out)]
    assert run(argv, capsys)[0] == 0
    code, err = run(argv, capsys)
    assert code == 2 and "already holds results" in err
    assert run([*argv, "--force"], capsys)[0] == 0


def test_a_second_run_into_a_locked_folder_stops_at_once(tmp_path):
    out = tmp_path / "busy"
    with claim_out_dir(out):
        assert (out / LOCK_NAME).read_text() == str(os.getpid())
        with pytest.raises(OutputDirError, match=f"process {os.getpid()}"):
            with claim_out_dir(out):
                pass
        # and from another process, through the CLI
        done = subprocess.run([sys.executable, "-m", "benchmarks", *COMPARE, "--out", str(out)],
                              cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "another run" in done.stderr
    assert not (out / LOCK_NAME).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    out = tmp_path / "stale"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(str(dead.pid))
    with claim_out_dir(out):
        assert (out / LOCK_NAME).read_text() == str(os.getpid())


@pytest.mark.parametrize("damage", ["ledger_line_missing_a_field", "ledger_line_missing_wall_s", "binary_runs_csv",
                                    "runs_csv_is_a_folder", "ledger_is_garbage"])
def test_corrupt_files_get_a_one_line_error_naming_the_file(tmp_path, capsys, damage):
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert run([*COMPARE, "--out", str(out), "--cache-dir", str(cache)], capsys)[0] == 0
    runs, ledger = out / "runs.csv", out / "progress.jsonl"
    if damage == "ledger_line_missing_a_field":
        lines = ledger.read_text().splitlines(keepends=True)
        ledger.write_text(lines[0] + '{"method": "random", "seed": 0}\n' + "".join(lines[1:]))
        name = "progress.jsonl"
    elif damage == "ledger_line_missing_wall_s":
        lines = ledger.read_text().splitlines(keepends=True)
        ledger.write_text("".join(lines[:-1]) + lines[-1].replace('"wall_s"', '"wall"'))
        name = "progress.jsonl"
    elif damage == "binary_runs_csv":
        runs.write_bytes(os.urandom(300) + b"\xff\xfe")
        name = "runs.csv"
    elif damage == "runs_csv_is_a_folder":
        runs.unlink()
        runs.mkdir()
        name = "runs.csv"
    else:
        ledger.write_bytes(b"\x00\x01garbage")
        name = "progress.jsonl"
    code, err = run([*COMPARE, "--out", str(out), "--cache-dir", str(cache), "--resume"], capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert name in err


@pytest.mark.parametrize("out, match", [("", "empty"), ("x" * 300, "cannot create")])
def test_bad_output_folder_names(tmp_path, capsys, out, match):
    code, err = run([*COMPARE, "--out", str(tmp_path / out) if out else out], capsys)
    assert code == 2 and match in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, match", [
    (["rank", "--seed", "-1"], "--seed"),
    (["reproduce", "--seed", "-1"], "--seed"),
    (["reproduce", "--oracle-episodes", "1"], "--oracle-episodes"),
    (["synthetic", "--noise", "nan"], "--noise"),
    (["throughput", "--action", "200"], "200"),
])
def test_bad_cli_values_are_one_line_errors(tmp_path, capsys, argv, match):
    with pytest.raises(SystemExit) if argv[1] in ("--seed", "--oracle-episodes") else _no_exit():
        code = cli([*argv, "--out", str(tmp_path / "out")])
        assert code == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


class _no_exit:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_a_cache_dir_that_is_a_file_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, err = run(["rank", "--oracle-episodes", "2", "--horizon", "5", "--no-progress", "--cache-dir", str(blocker),
                     "--out", str(tmp_path / "r")], capsys)
    assert code == 2 and err.count("\n") == 1 and str(blocker) in err

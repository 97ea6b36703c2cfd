"""The resumable ledger of ``compare``: ``runs.csv`` and ``progress.jsonl`` in its ``--out`` folder.

``runs.csv`` holds one line per method, seed index, run budget and episode (:data:`RUNS_FIELDS`);
``progress.jsonl`` (:data:`LEDGER`) holds the configuration's identity on its first line, then one
JSON line per finished run (its rows and their SHA-256, its wall times). Rows are appended per
finished run and the ledger line after them (each ``fsync``-ed), so an interrupted comparison
resumes without redoing finished runs: :func:`recover` keeps a run only when its rows are
complete and match the ledger, and rewrites both files. A truncated last line (an interrupt) is
dropped; anything else that does not parse is one :class:`BenchmarkError` line.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError, is_wall_time_table, write_text_atomic

__all__ = ["RUNS_FIELDS", "RUNS_HEADER", "LEDGER", "run_lines", "sha256_text", "append_synced", "read_runs",
           "load_ledger", "start_fresh", "recover", "parse_lines", "read_text"]

RUNS_FIELDS = ("method", "seed", "run_budget", "episode", "ordering", "reward", "greedy", "greedy_value")
RUNS_HEADER = ",".join(RUNS_FIELDS) + "\n"
LEDGER = "progress.jsonl"

Key = tuple[str, int, int]  # (method, seed index, run budget)


def run_lines(key: Key, rewards: np.ndarray, chosen: np.ndarray, greedy: np.ndarray, oracle: Any) -> str:
    """The ``runs.csv`` lines of one run: per episode the chosen ordering, its reward, the greedy
    ordering after it and the greedy ordering's true value (``oracle``: a
    :class:`~benchmarks.oracle.Ranking`)."""
    method, seed, run_budget = key
    labels = oracle.labels()
    chosen_rows, greedy_rows = oracle.indices_of(chosen), oracle.indices_of(greedy)
    prefix = f"{method},{seed},{run_budget},"
    return "".join(f"{prefix}{e + 1},{labels[c]},{float(r)!r},{labels[g]},{float(oracle.mean[g])!r}\n"
                   for e, (c, r, g) in enumerate(zip(chosen_rows.tolist(), rewards.tolist(), greedy_rows.tolist())))


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def append_synced(path: Path, text: str) -> None:
    """Append ``text`` to ``path`` and ``fsync`` it (a finished run survives a crash)."""
    with open(path, "a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def read_text(path: Path) -> str:
    """A ledger or CSV file's text; what cannot be read is one line naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else type(error).__name__
        raise BenchmarkError(f"{path} cannot be read ({reason}); it is not a file this command wrote: "
                             "remove it, or rerun with --force to start afresh") from None


def read_runs(path: Path) -> dict[tuple[str, int, int], list[str]]:
    """The lines of ``runs.csv`` grouped by run; a truncated last line is dropped."""
    groups: dict[tuple[str, int, int], list[str]] = {}
    if not path.exists():
        return groups
    text = read_text(path)
    lines = text.splitlines(keepends=True)
    if lines and lines[0] == RUNS_HEADER:
        lines = lines[1:]
    elif lines:
        raise BenchmarkError(f"{path} does not start with the runs.csv header; rerun with --force to start afresh")
    for line in lines:
        parts = line.rstrip("\n").split(",")
        if not line.endswith("\n") or len(parts) != len(RUNS_FIELDS):
            continue  # a line cut short by an interrupt
        try:
            key = (parts[0], int(parts[1]), int(parts[2]))
        except ValueError:
            continue
        groups.setdefault(key, []).append(line)
    return groups


def ledger_lines(out: Path, identity: dict[str, Any], what: str = "comparison") -> list[str] | None:
    """The lines of the ledger of ``out`` (None when there is none), its configuration line
    checked: unreadable, or started with another ``identity``, is an error naming the ``what``."""
    path = out / LEDGER
    if not path.exists():
        return None
    lines = read_text(path).splitlines(keepends=True)
    try:
        header = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or not isinstance(header.get("config"), dict):
        raise BenchmarkError(f"{path} has no readable configuration line; rerun with --force to start afresh")
    expected = json.loads(json.dumps(identity))
    if header["config"] != expected:
        differ = sorted(k for k in set(expected) | set(header["config"])
                        if header["config"].get(k) != expected.get(k))
        raise BenchmarkError(
            f"the {what} in {out} was started with other options (they differ in {', '.join(differ)}: "
            f"{ {k: header['config'].get(k) for k in differ} }); resume with the same options or use another --out")
    return lines


def load_ledger(out: Path, identity: dict[str, Any]) -> dict[Key, dict[str, Any]] | None:
    """Finished runs recorded in the ledger of ``out`` (None when there is none); a ledger
    started with another ``identity`` is an error."""
    lines = ledger_lines(out, identity)
    if lines is None:
        return None
    path = out / LEDGER
    done = {}
    for number, line in enumerate(lines[1:], start=2):
        try:
            entry = json.loads(line)
            key = (entry["method"], int(entry["seed"]), int(entry["run_budget"]))
            if not (isinstance(entry["rows"], int) and isinstance(entry["sha256"], str)
                    and (is_wall_time_table(entry["wall_s"], identity["budgets"], key[2]) if "budgets" in identity
                         else isinstance(entry["wall_s"], dict))
                    and isinstance(entry["learner_s"], (int, float))):
                raise TypeError("a field of the wrong type")
            done[key] = entry
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if number == len(lines) and not line.endswith("\n"):
                break  # the last line, cut short by an interrupt
            raise BenchmarkError(f"{path} line {number} is corrupt; rerun with --force to start afresh") from None
    return done


def start_fresh(out: Path, identity: dict[str, Any]) -> None:
    """An empty ``runs.csv`` (its header) and a ledger holding ``identity``."""
    write_text_atomic(out / "runs.csv", RUNS_HEADER)
    write_text_atomic(out / LEDGER, json.dumps({"config": identity}) + "\n")


def recover(out: Path, identity: dict[str, Any], planned: Sequence[Key], done: dict[Key, dict[str, Any]]) -> dict:
    """Keep the finished runs whose rows in runs.csv are complete and match the ledger (and that
    are ``planned``, in that order); rewrite both files."""
    groups = read_runs(out / "runs.csv")
    wanted = set(planned)
    kept = {}
    for key, entry in done.items():
        lines = groups.get(key, [])
        if key in wanted and len(lines) == entry["rows"] and sha256_text("".join(lines)) == entry["sha256"]:
            kept[key] = entry
    order = [key for key in planned if key in kept]
    write_text_atomic(out / "runs.csv", RUNS_HEADER + "".join("".join(groups[k]) for k in order))
    write_text_atomic(out / LEDGER, json.dumps({"config": identity}) + "\n"
                      + "".join(json.dumps(kept[k]) + "\n" for k in order))
    return kept


def parse_lines(lines: list[str], oracle: Any) -> dict[str, np.ndarray]:
    """A run's ``runs.csv`` lines as arrays: ``reward``, ``chosen`` and ``greedy`` (ordering indices)."""
    index = {label: i for i, label in enumerate(oracle.labels())}
    parts = [line.rstrip("\n").split(",") for line in lines]
    return {"reward": np.array([float(p[5]) for p in parts]),
            "chosen": np.array([index[p[4]] for p in parts], dtype=np.int64),
            "greedy": np.array([index[p[6]] for p in parts], dtype=np.int64)}

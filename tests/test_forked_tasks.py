"""``benchmarks.common.run_forked_alongside``: the tasks run here and in forked children (the
plots of ``reproduce``); every task's file is written, and a task that fails in its child fails
here, with its own error."""

from __future__ import annotations

import os
import sys

import pytest

from benchmarks.common import run_forked_alongside, write_text_atomic


def _writer(path, text):
    return lambda: write_text_atomic(path, f"{text} {os.getpid()}")


def test_every_task_writes_its_file(tmp_path):
    paths = [tmp_path / f"{i}.txt" for i in range(3)]
    run_forked_alongside([_writer(p, i) for i, p in enumerate(paths)])
    texts = [p.read_text().split() for p in paths]
    assert [t[0] for t in texts] == ["0", "1", "2"]
    assert texts[0][1] == str(os.getpid())  # the first runs here
    if sys.platform == "linux":  # the others each in a child of its own
        assert len({t[1] for t in texts}) == 3


def test_a_task_that_fails_in_its_child_raises_its_error_here(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()

    def fails():
        (runs / str(os.getpid())).touch()
        raise ValueError("figure 2 could not be drawn")

    with pytest.raises(ValueError, match="figure 2 could not be drawn"):
        run_forked_alongside([_writer(tmp_path / "a.txt", "a"), fails])
    assert (tmp_path / "a.txt").is_file()
    pids = {p.name for p in runs.iterdir()}
    assert str(os.getpid()) in pids  # rerun here after its child failed
    if sys.platform == "linux":
        assert len(pids) == 2


def test_one_task_runs_here():
    seen = []
    run_forked_alongside([lambda: seen.append(os.getpid())])
    assert seen == [os.getpid()]

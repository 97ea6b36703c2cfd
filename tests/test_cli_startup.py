"""The CLI's garbage collection: off while ``python -m benchmarks`` loads a command (its imports'
long-lived objects are then frozen), on while the command runs; an in-process call leaves the
caller's setting as it is."""

from __future__ import annotations

import gc

import benchmarks.__main__ as cli_module

ARGV = ["rank", "--no-progress"]


def test_the_command_runs_with_garbage_collection_on(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(cli_module, "_run", lambda args: seen.append(gc.isenabled()) or 0)
    monkeypatch.setattr(cli_module, "_LOADING_WITHOUT_GC", True)
    gc.disable()  # as the CLI leaves it while the command loads
    try:
        assert cli_module.main([*ARGV, "--out", str(tmp_path / "out")]) == 0
    finally:
        gc.enable()
        gc.unfreeze()
    assert seen == [True]  # a long suite run must not pile up its cyclic garbage


def test_an_in_process_call_freezes_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr(cli_module, "_run", lambda args: 0)
    before = gc.get_freeze_count()
    gc.disable()  # the caller's own choice, which main() leaves as it is
    try:
        assert cli_module.main([*ARGV, "--out", str(tmp_path / "out")]) == 0
        assert gc.get_freeze_count() == before and not gc.isenabled()
    finally:
        gc.enable()

"""Shared test set-up."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_a_test_folder(tmp_path_factory):
    # A model a test builds the way a user would (``PPO(...).learn()``, verbose 0) makes an empty
    # SB3-<timestamp> folder in the system's temporary directory per learn(); SB3 puts them in
    # $SB3_LOGDIR instead, here the session's own temporary folder, which pytest prunes.
    previous = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3_logs"))
    yield
    if previous is None:
        os.environ.pop("SB3_LOGDIR", None)
    else:
        os.environ["SB3_LOGDIR"] = previous

"""The Optuna baseline's ``storage`` / ``study_name``: one study shared by several learners and processes."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

import ppssa_learners  # noqa: E402
from ppssa_learners.baselines.optuna_search import OptunaLearner, make_storage  # noqa: E402

N = 5


def reward_of(ordering: tuple[int, ...]) -> float:
    """A deterministic reward: how close the ordering is to (4, 3, 2, 1, 0)."""
    return float(sum(b == 4 - i for i, b in enumerate(ordering)))


def play(learner: OptunaLearner, episodes: int) -> list[tuple[int, ...]]:
    proposals = []
    for _ in range(episodes):
        ordering = learner.propose()
        learner.learn(ordering, reward_of(ordering))
        proposals.append(ordering)
    return proposals


def test_two_learners_share_one_sqlite_study(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    first = ppssa_learners.make("optuna", n_behaviors=N, seed=1, storage=url, study_name="shared")
    played = play(first, 3)
    second = ppssa_learners.make("optuna", n_behaviors=N, seed=2, storage=url, study_name="shared")
    assert len(second.study.trials) == 3  # it joined the study and sees the first learner's trials
    assert reward_of(second.greedy()) == max(reward_of(o) for o in played)
    # a trial the second learner tells is the first learner's best once it is better
    second.learn((4, 3, 2, 1, 0), reward_of((4, 3, 2, 1, 0)))
    assert first.greedy() == (4, 3, 2, 1, 0)
    assert len(first.study.trials) == len(second.study.trials) == 4
    assert first.study.user_attrs["ppssa"] == {"space": "layers", "n_behaviors": N, "n_layers": N}


def test_another_process_joins_a_journal_study(tmp_path):
    journal = tmp_path / "optuna.log"
    here = ppssa_learners.make("optuna", n_behaviors=N, seed=1, storage=journal, study_name="s")
    play(here, 2)
    script = textwrap.dedent(f"""
        import ppssa_learners
        learner = ppssa_learners.make("optuna", n_behaviors={N}, seed=2, storage={str(journal)!r}, study_name="s")
        assert len(learner.study.trials) == 2, learner.study.trials
        for _ in range(3):
            o = learner.propose()
            learner.learn(o, 0.5)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, timeout=120)
    assert len(here.study.trials) == 5
    assert sum(t.value == 0.5 for t in here.study.trials) == 3


@pytest.mark.parametrize("space", ["layers", "index"])
def test_a_learner_alone_in_a_fresh_study_proposes_as_in_memory(tmp_path, space):
    # 14 episodes: past the 10 random start-up trials, so TPE itself reads the storage
    in_memory = play(OptunaLearner(N, seed=7, space=space), 14)
    stored = play(OptunaLearner(N, seed=7, space=space, storage=f"sqlite:///{tmp_path / 'a.db'}",
                                study_name="run"), 14)
    journal = play(OptunaLearner(N, seed=7, space=space, storage=tmp_path / "a.log", study_name="run"), 14)
    assert in_memory == stored == journal


def test_no_study_name_makes_a_new_study_per_learner(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    first, second = OptunaLearner(N, seed=1, storage=url), OptunaLearner(N, seed=1, storage=url)
    assert first.study.study_name != second.study.study_name
    play(first, 2)
    assert len(second.study.trials) == 0


@pytest.mark.parametrize("storage, message", [
    ("sqlite://", "in memory"),
    ("sqlite:///:memory:", "in memory"),
    ("sqlite:///{tmp}/missing/x.db", "does not exist"),
    ("sqlite:/x.db", "looks like a URL"),
    ("nosuchdb://host/db", "unknown database 'nosuchdb'"),
    ("{tmp}", "is a folder"),
    ("{tmp}/missing/optuna.log", "does not exist"),
    ("", "got ''"),
])
def test_bad_storage_is_a_clear_value_error(tmp_path, storage, message):
    storage = storage.format(tmp=tmp_path)
    with pytest.raises(ValueError, match=message):
        OptunaLearner(N, seed=0, storage=storage)


def test_bad_types_and_names():
    with pytest.raises(TypeError, match="storage must be a database URL, a journal file path"):
        make_storage(42)
    for name in ("", "  ", 3):
        with pytest.raises(ValueError, match="study_name must be None or a non-empty string"):
            OptunaLearner(N, seed=0, study_name=name)


def test_refuses_a_study_of_another_space_or_direction(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    OptunaLearner(N, seed=0, space="index", storage=url, study_name="index-study")
    with pytest.raises(ValueError, match="was made for"):
        OptunaLearner(N, seed=0, space="layers", storage=url, study_name="index-study")
    optuna.create_study(storage=url, study_name="minimising", direction="minimize")
    with pytest.raises(ValueError, match="minimises"):
        OptunaLearner(N, seed=0, storage=url, study_name="minimising")
    foreign = optuna.create_study(storage=url, study_name="foreign", direction="maximize")
    foreign.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=1)
    with pytest.raises(ValueError, match="no OptunaLearner made"):
        OptunaLearner(N, seed=0, storage=url, study_name="foreign")


def test_state_dict_is_not_supported_with_a_storage(tmp_path):
    learner = OptunaLearner(N, seed=0, storage=tmp_path / "a.log", study_name="s")
    with pytest.raises(NotImplementedError, match="same storage and study_name"):
        learner.state_dict()
    with pytest.raises(NotImplementedError):
        learner.load_state_dict(OptunaLearner(N, seed=0).state_dict())
    OptunaLearner(N, seed=0).state_dict()  # in memory: as before


def test_if_exists_replace_reruns_a_seeded_run_identically_and_error_refuses(tmp_path):
    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    first = play(OptunaLearner(N, seed=3, storage=url, study_name="run", if_exists="replace"), 12)
    interrupted = OptunaLearner(N, seed=3, storage=url, study_name="run", if_exists="replace")
    play(interrupted, 4)  # a rerun cut short leaves 4 trials behind
    again = OptunaLearner(N, seed=3, storage=url, study_name="run", if_exists="replace")
    assert len(again.study.trials) == 0 and play(again, 12) == first
    with pytest.raises(ValueError, match="already exists"):
        OptunaLearner(N, seed=3, storage=url, study_name="run", if_exists="error")
    OptunaLearner(N, seed=3, storage=url, study_name="new", if_exists="error")
    with pytest.raises(ValueError, match="if_exists must be one of"):
        OptunaLearner(N, seed=3, storage=url, study_name="run", if_exists="overwrite")

"""The Optuna baseline on Rustuna (``backend="rustuna"``): reproducible, its state saved and
continued bit for bit, best trial as Optuna reports it, clear errors; and compare's flag."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("optuna")
rustuna = pytest.importorskip("rustuna")

import ppssa_learners  # noqa: E402
from ppssa_learners.baselines.optuna_search import OptunaLearner, require_rustuna  # noqa: E402

N = 5


def play(learner: OptunaLearner, episodes: int, rng: np.random.Generator) -> list[tuple]:
    """Proposals and greedy orderings; every fifth episode one the study did not ask for."""
    out = []
    for e in range(episodes):
        ordering = learner.propose()
        if e % 5 == 2:
            ordering = tuple(int(b) for b in rng.permutation(N))
        learner.learn(ordering, float(rng.normal()))
        out.append((ordering, learner.greedy()))
    return out


@pytest.mark.parametrize("space", ["layers", "index"])
def test_a_seeded_rustuna_run_is_reproducible_and_the_seed_matters(space):
    runs = [play(ppssa_learners.make("optuna", N, seed=seed, backend="rustuna", space=space), 40,
                 np.random.default_rng(0)) for seed in (7, 7, 8)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_state_round_trip_continues_bit_for_bit_also_through_a_state_file(tmp_path):
    learner = ppssa_learners.make("optuna", N, seed=3, backend="rustuna")
    play(learner, 30, np.random.default_rng(1))
    pending = learner.propose()  # a trial asked and not yet told is part of the state
    state = learner.state_dict()
    path = learner.save(tmp_path / "state")
    restored = [ppssa_learners.make("optuna", N, seed=99, backend="rustuna") for _ in range(2)]
    restored[0].load_state_dict(state)
    restored[1].load(path)
    expected = play(learner, 30, np.random.default_rng(2))
    for other in restored:
        assert other.propose() == pending
        assert play(other, 30, np.random.default_rng(2)) == expected


def test_a_bad_state_is_refused_and_leaves_the_learner_as_it_was():
    learner = ppssa_learners.make("optuna", N, seed=3, backend="rustuna")
    play(learner, 12, np.random.default_rng(1))
    state = learner.state_dict()
    other = ppssa_learners.make("optuna", N, seed=5, backend="rustuna")
    play(other, 4, np.random.default_rng(4))
    before = other.state_dict()
    asks = np.flatnonzero(state["events"] == 0)
    tampered = {**state, "event_params": state["event_params"].copy()}
    tampered["event_params"][asks[-1], 0] = (tampered["event_params"][asks[-1], 0] + 1) % N
    for bad, message in [(tampered, "not what this seed's sampler asks"),
                         ({**state, "events": np.r_[1, state["events"][1:]],
                           "event_values": np.r_[0.5, state["event_values"][1:]]}, "never asked"),
                         ({**state, "event_values": state["event_values"][:-1]}, "event_values"),
                         ({**state, "options": {**state["options"], "backend": "optuna"}}, "backend='rustuna'"),
                         ({k: v for k, v in state.items() if k != "events"}, "lacks")]:
        with pytest.raises(ValueError, match=message):
            other.load_state_dict(bad)
        after = other.state_dict()
        assert after.keys() == before.keys()
        assert all(np.array_equal(after[k], before[k], equal_nan=True) if isinstance(before[k], np.ndarray) else after[k] == before[k]
                   for k in before)


def test_greedy_is_the_study_best_trial_first_on_ties():
    learner = ppssa_learners.make("optuna", N, seed=2, backend="rustuna")
    rng = np.random.default_rng(3)
    for _ in range(60):
        ordering = learner.propose()
        learner.learn(ordering, float(rng.integers(0, 3)))  # many ties
        assert learner.greedy() == learner.ordering_from_params(learner.study.best_trial.params)


def test_rustuna_errors_name_the_bad_value(monkeypatch):
    with pytest.raises(ValueError, match="backend must be one of \\('optuna', 'rustuna'\\), got 'rust'"):
        ppssa_learners.make("optuna", N, backend="rust")
    with pytest.raises(ValueError, match="storage='x.log' needs backend='optuna'"):
        ppssa_learners.make("optuna", N, backend="rustuna", storage="x.log")
    monkeypatch.setitem(sys.modules, "rustuna", None)
    with pytest.raises(ImportError, match=r"pip install -e \.\[optuna\]"):
        require_rustuna()


def test_compare_runs_the_optuna_method_on_rustuna_and_records_it(tmp_path):
    from benchmarks.compare import CompareConfig, make_learner, plan_units
    from benchmarks.common import BenchmarkError

    config = CompareConfig(methods=("optuna",), budgets=(5,), runs=1, oracle_episodes=3, optuna_backend="rustuna",
                           out=tmp_path)
    unit = plan_units(config)[0]
    assert make_learner(unit, config, N).backend == "rustuna"
    assert config.identity()["optuna_backend"] == "rustuna"
    assert "optuna_backend" not in CompareConfig(methods=("optuna",), budgets=(5,), runs=1, oracle_episodes=3).identity()
    with pytest.raises(BenchmarkError, match="--optuna-storage needs --optuna-backend optuna"):
        CompareConfig(methods=("optuna",), budgets=(5,), runs=1, oracle_episodes=3, optuna_backend="rustuna",
                      optuna_storage=str(tmp_path / "j.log"))


def test_the_suite_runs_the_optuna_method_on_rustuna_and_records_it(tmp_path):
    pytest.importorskip("rliable")
    from benchmarks import suite

    options = dict(worlds=("synthetic-zo-n5-noise0.5",), methods=("optuna",), runs=2, budgets=(4, 12),
                   bootstrap_reps=20, progress=False, cache_dir=str(tmp_path / "cache"))
    config = suite.SuiteConfig(out=str(tmp_path / "rustuna"), optuna_backend="rustuna", **options)
    assert config.learner_options("optuna") == {"backend": "rustuna"} and config.learner_options("zo") == {}
    assert config.identity()["optuna_backend"] == "rustuna"
    assert "optuna_backend" not in suite.SuiteConfig(out=str(tmp_path / "optuna"), **options).identity()
    summary = suite.run_suite(config)
    assert not summary["skipped"]["pairs"] and summary["protocol"]["worlds"] == ["synthetic-zo-n5-noise0.5"]
    suite.run_suite(suite.SuiteConfig(out=str(tmp_path / "optuna"), **options))
    # the backend reaches the learners: the two draw other orderings from the same seeds
    runs = {name: (tmp_path / name / "runs.csv").read_text() for name in ("rustuna", "optuna")}
    assert runs["rustuna"].count("\n") == runs["optuna"].count("\n") > 1
    assert runs["rustuna"] != runs["optuna"]


def test_an_unseeded_rustuna_learner_draws_a_seed_of_its_own_and_its_state_continues_it():
    learner = ppssa_learners.make("optuna", N, backend="rustuna")
    assert isinstance(learner.sampler_seed, int)
    play(learner, 15, np.random.default_rng(1))
    other = ppssa_learners.make("optuna", N, backend="rustuna")
    other.load_state_dict(learner.state_dict())
    assert play(other, 15, np.random.default_rng(2)) == play(learner, 15, np.random.default_rng(2))


def test_a_deep_copy_of_a_rustuna_learner_continues_as_the_original():
    import copy

    learner = ppssa_learners.make("optuna", N, seed=4, backend="rustuna")
    play(learner, 20, np.random.default_rng(1))
    learner.propose()
    twin = copy.deepcopy(learner)
    assert twin.study is not learner.study
    assert play(twin, 20, np.random.default_rng(2)) == play(learner, 20, np.random.default_rng(2))

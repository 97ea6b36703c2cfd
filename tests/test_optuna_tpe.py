"""The Optuna baseline's sampler (``optuna_tpe.IncrementalTPESampler``) proposes what Optuna's own
``TPESampler`` proposes for the same seed, trial by trial: through the learner (ties, episodes the
study did not ask for, both search spaces, a single start-up trial) and in plain Optuna studies
with pruned, failed and constrained trials, which take Optuna's own path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

optuna = pytest.importorskip("optuna")

import ppssa_learners  # noqa: E402
from ppssa_learners.baselines.optuna_tpe import TESTED_OPTUNA, IncrementalTPESampler  # noqa: E402

N = 5
optuna.logging.set_verbosity(optuna.logging.WARNING)


def _play(learner, rewards, unasked) -> list[tuple]:
    out = []
    for e, reward in enumerate(rewards):
        ordering = learner.propose()
        if e in unasked:  # an episode the study did not ask for: added as a finished trial
            ordering = tuple(reversed(ordering))
        learner.learn(ordering, float(reward))
        out.append((ordering, learner.greedy()))
    return out


def _pair(seed, **options):
    """The learner as it is, and one whose study samples with Optuna's own TPESampler."""
    fast = ppssa_learners.make("optuna", N, seed=seed, **options)
    plain = ppssa_learners.make("optuna", N, seed=seed, **options)
    assert type(fast.study.sampler) is IncrementalTPESampler
    plain.study.sampler = optuna.samplers.TPESampler(seed=plain.sampler_seed, n_startup_trials=plain.n_startup_trials,
                                                     multivariate=False)
    return fast, plain


def test_the_tested_optuna_is_the_one_installed():
    # the arrays reproduce Optuna 5.1.0's _sample; another version takes Optuna's own path
    # (still correct, not faster): pin the extra and re-test before moving it
    assert optuna.__version__ in TESTED_OPTUNA


@pytest.mark.parametrize("space, n_startup_trials", [("layers", 10), ("index", 10), ("layers", 1)])
def test_the_learner_proposes_what_optunas_tpe_proposes(space, n_startup_trials):
    rng = np.random.default_rng(4)
    rewards = np.round(rng.normal(size=160), 1)  # rounded: many ties in the below/above split
    unasked = set(range(3, 160, 7))
    fast, plain = _pair(11, space=space, n_startup_trials=n_startup_trials)
    assert _play(fast, rewards, unasked) == _play(plain, rewards, unasked)
    assert fast.study.sampler._split[0] == 159  # its own path, to the last trial


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(-3, 3), min_size=12, max_size=45), st.integers(0, 2**31 - 1),
       st.integers(1, 12))
def test_any_reward_sequence_gives_the_same_proposals(values, seed, n_startup_trials):
    fast, plain = _pair(seed, n_startup_trials=n_startup_trials)
    assert _play(fast, values, {5, 9}) == _play(plain, values, {5, 9})


def _study_run(sampler, trials: int, troubles: bool = True) -> list[dict]:
    study = optuna.create_study(direction="minimize", sampler=sampler)

    def objective(trial):
        x = trial.suggest_categorical("x", [0, 1, 2, 3])
        y = trial.suggest_categorical("y", ["a", "b", "c"])
        if not troubles:
            return float(round((x - 1.5) ** 2) + (y == "b"))
        if trial.number % 9 == 4:
            raise optuna.TrialPruned()
        if trial.number % 11 == 6:
            return float("nan")  # a failed trial
        if trial.number % 13 == 8:
            trial.set_constraint("c", 1.0)
        return float((x - 1.5) ** 2 + (y == "b"))

    study.optimize(objective, n_trials=trials, catch=())
    return [t.params for t in study.trials]


def test_a_minimising_study_of_other_choices_gives_the_same_trials():
    kwargs = {"seed": 9, "n_startup_trials": 3, "multivariate": False}
    fast = IncrementalTPESampler(**kwargs)
    assert _study_run(fast, 50, troubles=False) == _study_run(optuna.samplers.TPESampler(**kwargs), 50, troubles=False)
    assert fast._split[0] == 49


def test_studies_with_pruned_failed_and_constrained_trials_take_optunas_path():
    kwargs = {"seed": 5, "n_startup_trials": 4, "multivariate": False}
    assert _study_run(IncrementalTPESampler(**kwargs), 60) == _study_run(optuna.samplers.TPESampler(**kwargs), 60)


def test_multivariate_tpe_is_optunas_own():
    kwargs = {"seed": 2, "n_startup_trials": 5, "multivariate": True}
    assert _study_run(IncrementalTPESampler(**kwargs), 30) == _study_run(optuna.samplers.TPESampler(**kwargs), 30)


def test_a_saved_learner_continues_identically():
    rng = np.random.default_rng(8)
    rewards = rng.normal(size=80)
    learner = ppssa_learners.make("optuna", N, seed=3)
    _play(learner, rewards[:40], set())
    copy = ppssa_learners.make("optuna", N, seed=3)
    copy.load_state_dict(learner.state_dict())
    assert _play(copy, rewards[40:], set()) == _play(learner, rewards[40:], set())

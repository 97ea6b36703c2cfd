"""The empirical-Bayes trace learner ``"trace-eb"`` (``ppssa_learners/trace/empirical_bayes.py``).

Invariances (``docs/trace_learner.md``): the same seed on the task with a constant added to every
step reward, or every step reward multiplied by a positive factor, proposes exactly the same
orderings; each check is run on a mutant that must fail it (no normalisation by the running
spread; the FO table read by (22)'s unweighted sum), so the check has the power to fail. The
relabelling checks (in distribution) are in ``tests/test_relabelling.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs import all_orderings, encode
from ppssa_envs.core.task import make_task
from ppssa_envs.core.wrappers import ScaledTask, ShiftedTask
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.trace import empirical_bayes
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace

EPISODES = 60
WORLDS = [("synthetic", {"shape": "zo"}), ("synthetic", {"shape": "fo"}), ("synthetic-state-feedback", {}),
          ("synthetic-higher-order", {})]


def task_of(name, options, n=5):
    return make_task(name, n_behaviors=n, instance_seed=0, noise=0.5, horizon=20, **options)


def proposals(task, name="trace-eb", episodes=EPISODES, runs=2, **options):
    learners = [ppssa_learners.make(name, n_behaviors=task.n_behaviors, seed=100 + r, **options) for r in range(runs)]
    return run_learning(task, learners, episode_seed_table(3, runs, episodes)).chosen


def test_registered_in_the_trace_group():
    spec = ppssa_learners.spec("trace-eb")
    assert spec.group == "trace" and spec.uses_trace
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    assert isinstance(learner, EmpiricalBayesTrace)
    assert learner.options() == {"tau0": 0.1, "ties": "random"}
    assert "trace" in ppssa_learners.available("trace")  # the old learner stays reachable


@pytest.mark.parametrize("option, value", [("tau0", 0.0), ("tau0", -1.0), ("ties", "first")])
def test_bad_options_are_refused_by_name(option, value):
    with pytest.raises(ValueError, match=option):
        ppssa_learners.make("trace-eb", n_behaviors=5, seed=0, **{option: value})


def test_seeded_runs_are_identical():
    task = task_of("synthetic", {"shape": "fo"})
    np.testing.assert_array_equal(proposals(task, episodes=30), proposals(task, episodes=30))


@pytest.mark.parametrize("name, options", WORLDS)
def test_a_reward_shift_changes_no_proposal(name, options):
    base = task_of(name, options)
    shifted = ShiftedTask(task_of(name, options), 2.0)
    np.testing.assert_array_equal(proposals(base), proposals(shifted))


@pytest.mark.parametrize("name, options", WORLDS[:3])
@pytest.mark.parametrize("scale", [2.0, 3.7, 0.01])
def test_a_positive_scaling_changes_no_proposal(name, options, scale):
    np.testing.assert_array_equal(proposals(task_of(name, options)), proposals(ScaledTask(task_of(name, options), scale)))


def test_the_shift_check_detects_an_unweighted_sum(monkeypatch):
    """Mutant: the FO table read by (22)'s unweighted sum (``fo_conditional``: every behaviour
    below the controlling one adds its entry) instead of the weighted reading."""
    from ppssa_learners.common.scores import direct_scores

    def unweighted(self, candidates, tables):
        patterns = ((self.pattern_keys[:, None] >> np.arange(self.n_behaviors)) & 1).astype(bool)
        orderings = self._cells.orderings if candidates is None else candidates
        probs = self.pattern_probs()
        return np.stack([direct_scores(orderings, patterns, probs, tables[0], "zo_conditional"),
                         direct_scores(orderings, patterns, probs, tables[1], "fo_conditional")])

    monkeypatch.setattr(EmpiricalBayesTrace, "_predictions", unweighted)
    name, options = WORLDS[1]
    assert not np.array_equal(proposals(task_of(name, options)), proposals(ShiftedTask(task_of(name, options), 2.0)))


def test_the_scale_check_detects_a_missing_normalisation(monkeypatch):
    """Mutant: the spread ``s`` (and with it τ's prior and the noise's pseudo-episode) fixed at 1."""
    monkeypatch.setattr(EmpiricalBayesTrace, "_spread2", lambda self: 1.0)
    name, options = WORLDS[0]
    assert not np.array_equal(proposals(task_of(name, options)), proposals(ScaledTask(task_of(name, options), 0.01)))


def test_ties_are_broken_by_a_seeded_priority_not_by_index():
    firsts = {ppssa_learners.make("trace-eb", n_behaviors=5, seed=s).greedy() for s in range(20)}
    assert len(firsts) > 10  # no data: every ordering ties
    lowest = {ppssa_learners.make("trace-eb", n_behaviors=5, seed=s, ties="lowest").greedy() for s in range(5)}
    assert lowest == {(0, 1, 2, 3, 4)}


def test_played_orderings_keep_their_returns_and_the_fit_follows_the_models():
    task = task_of("synthetic", {"shape": "zo"})
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    result = run_learning(task, [learner], episode_seed_table(1, 1, 40))
    for ordering, slot in learner.played.items():
        mask = (result.chosen[0] == ordering).all(axis=1)
        assert learner.counts[slot] == mask.sum()
        assert learner.sums[slot] == pytest.approx(result.rewards[0, mask].sum())
    beta, tau2, sigma2 = learner.fit()
    assert beta[1] > 0.5  # the ZO-shaped world: the ZO model carries the fit
    assert tau2 < sigma2  # and it fits the returns better than one episode's noise


def test_the_models_cells_are_the_score_weights():
    """The pattern-cell gather equals the semi-bandits' own scores (11) and weighted (22)."""
    from ppssa_learners.common.scores import direct_scores

    task = task_of("synthetic-state-feedback", {})
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    run_learning(task, [learner], episode_seed_table(1, 1, 10))
    zo, fo = learner._mean_tables()
    patterns = ((learner.pattern_keys[:, None] >> np.arange(5)) & 1).astype(bool)
    orderings = all_orderings(5)
    full = learner._full_means()
    np.testing.assert_allclose(full[0], direct_scores(orderings, patterns, learner.pattern_probs(), zo, "zo_conditional"))
    np.testing.assert_allclose(full[1], direct_scores(orderings, patterns, learner.pattern_probs(), fo, "fo_weighted"))


def test_saved_and_loaded_learner_continues_identically(tmp_path):
    task = task_of("synthetic", {"shape": "fo"})
    seeds = episode_seed_table(5, 1, 30)
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=4)
    run_learning(task, [learner], seeds[:, :15])
    path = learner.save(tmp_path / "eb")
    clone = ppssa_learners.make("trace-eb", n_behaviors=5, seed=99)
    clone.load(path)
    a = run_learning(task, [learner], seeds[:, 15:]).chosen
    b = run_learning(task, [clone], seeds[:, 15:]).chosen
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="trace-eb"):
        ppssa_learners.make("cts-zo", n_behaviors=5, seed=0).load_state_dict(learner.state_dict())


def test_beyond_enumeration_it_proposes_from_the_played_and_the_oracles_orderings(monkeypatch):
    monkeypatch.setattr(empirical_bayes, "ENUMERATED", 100)  # n = 5 (120 orderings) is then "large"
    task = task_of("synthetic", {"shape": "zo"})
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    assert not learner.enumerated
    result = run_learning(task, [learner], episode_seed_table(1, 1, 40))
    values = task.value(all_orderings(5))
    best, mean = values.max(), values.mean()
    final = values[encode(tuple(result.greedy[0, -1]), 5)]
    assert (best - final) / (best - mean) < 0.2

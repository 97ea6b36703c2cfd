"""Batched learners (ppssa_learners.common.batch): bit for bit the run-by-run learners.

``run_learning(..., batched=False)`` runs every learner's own propose / learn / greedy (the
reference); the default runs learners of one class and options as one batch. Both must give the
same proposals, greedy orderings and final states, exactly, for the same seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.batch import batch_groups, best_indices
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.common.scores import best_index

# the reproduction's defaults and every one of its sensitivity variants (benchmarks/reproduce.py)
DEFAULTS = {"ties": "random", "selection": "conditional", "schedule": "paper", "lost_steps": "per_step",
            "initial_value": 0.0, "explore": 0.2}
VARIANTS = [{}, {"ties": "lowest"}, {"selection": "pooled"}, {"selection": "weighted"}, {"schedule": "count"},
            {"schedule": "per_episode"}, {"lost_steps": "lump"}, {"lost_steps": "none"}, {"initial_value": 1.0},
            {"initial_value": -2.0}, {"explore": 0.05}, {"explore": 0.5}]


def _state(learner) -> dict:
    state = learner.state_dict()
    state.pop("rng")
    return state


def _assert_same_state(a, b) -> None:
    sa, sb = _state(a), _state(b)
    assert sa.keys() == sb.keys()
    for key in sa:
        if isinstance(sa[key], dict):
            assert sa[key].keys() == sb[key].keys(), key
            for inner in sa[key]:
                np.testing.assert_array_equal(sa[key][inner], sb[key][inner], err_msg=f"{key}.{inner}")
        elif isinstance(sa[key], np.ndarray):
            assert sa[key].dtype == sb[key].dtype, key
            np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)  # exact, not approximate
        else:
            assert sa[key] == sb[key], key
    assert a.rng.bit_generator.state == b.rng.bit_generator.state  # every draw made, in order


def _both(make, task, n_runs, n_episodes, seed):
    seeds = episode_seed_table(seed, n_runs, n_episodes)
    reference = run_learning(task, make(), seeds, batched=False)
    batched = run_learning(task, make(), seeds)
    return reference, batched


def _assert_same(reference, batched) -> None:
    np.testing.assert_array_equal(reference.chosen, batched.chosen)
    np.testing.assert_array_equal(reference.greedy, batched.greedy)
    np.testing.assert_array_equal(reference.rewards, batched.rewards)
    for a, b in zip(reference.learners, batched.learners):
        _assert_same_state(a, b)


@pytest.mark.parametrize("delta_z", [0.2, 0.05])
def test_reproduction_methods_bit_for_bit(delta_z):
    """ZO and FO under the reproduction's defaults and each sensitivity variant, all in one call
    (as benchmarks/reproduce.py runs them: one batch per method)."""
    task = LiftingTask(params=LiftingTask().params.replace(delta_z=delta_z))
    methods = [(name, {**DEFAULTS, **change}) for change in VARIANTS for name in ("zo", "fo")]

    def make():
        return [ppssa_learners.make(name, n_behaviors=5, seed=[7, r], **options)
                for name, options in methods for r in range(3)]

    reference, batched = _both(make, task, 3 * len(methods), 12, seed=3)
    groups, singles = batch_groups(make())
    assert not singles  # every method batched (initial values differ only in the starting tables)
    assert len(groups) == len(methods) - 4  # the two initial_value variants join the defaults
    _assert_same(reference, batched)


@pytest.mark.parametrize("name", ["cucb-zo", "cucb-fo", "cts-zo", "cts-fo"])
def test_semi_bandits_bit_for_bit(name):
    task = LiftingTask()

    def make():
        return ([ppssa_learners.make(name, n_behaviors=5, seed=s) for s in range(4)]
                + [ppssa_learners.make(name, n_behaviors=5, seed=s, lost_steps="lump", ties="lowest") for s in range(2)])

    reference, batched = _both(make, task, 6, 10, seed=11)
    _assert_same(reference, batched)


def test_fewer_layers_and_a_batch_of_one():
    """m < n (unused behaviours, replacement moves) and a batch of one run."""
    task = LiftingTask()
    for m in (3, 5):
        for name in ("zo", "fo"):
            def make():
                return [ppssa_learners.make(name, n_behaviors=5, n_layers=m, seed=5)]

            reference, batched = _both(make, task, 1, 8, seed=2) if m == 5 else (None, None)
            if reference is not None:
                _assert_same(reference, batched)


def test_continuing_learners_batch_from_their_state():
    """A batch starts from the learners' current state (here: after a run-by-run stretch), and
    learners whose episode counts differ are not batched together."""
    task = LiftingTask()
    seeds = episode_seed_table(1, 4, 12)

    def trained():
        learners = [ppssa_learners.make("fo", n_behaviors=5, seed=r) for r in range(4)]
        run_learning(task, learners, seeds[:, :5], batched=False)
        return learners

    reference = run_learning(task, trained(), seeds[:, 5:], batched=False)
    batched = run_learning(task, trained(), seeds[:, 5:])
    _assert_same(reference, batched)
    mixed = trained()[:2] + [ppssa_learners.make("fo", n_behaviors=5, seed=9)]
    groups, singles = batch_groups(mixed)
    assert sorted(len(rows) for rows, _ in groups) == [1, 2] and not singles


def test_unbatchable_learners_run_alone():
    """Learners without a batched form, local search, and the same object twice run one by one."""
    zo = ppssa_learners.make("zo", n_behaviors=5, seed=0)
    local = ppssa_learners.make("zo", n_behaviors=5, seed=0, search="local")
    groups, singles = batch_groups([zo, zo, local, ppssa_learners.make("random-search", n_behaviors=5, seed=0)])
    assert not groups and singles == [0, 1, 2, 3]


def test_best_indices_is_best_index_per_row():
    rng = np.random.default_rng(0)
    for _ in range(50):
        scores = rng.integers(0, 3, size=(4, 24)).astype(float)  # many exact ties
        priority = np.stack([rng.permutation(24) for _ in range(4)])
        got = best_indices(scores, priority)
        assert [best_index(scores[g], priority[g]) for g in range(4)] == got.tolist()
        assert [best_index(scores[g]) for g in range(4)] == best_indices(scores, None).tolist()


@pytest.mark.parametrize("name,options", [("random", {}), ("egreedy", {}), ("egreedy", {"epsilon": 0.5, "ties": "lowest"}),
                                          ("ucb1", {}), ("ucb1", {"c": 0.0}), ("thompson", {}),
                                          ("thompson", {"noise_std": 0.1, "prior_mean": 0.3})])
def test_plain_bandits_bit_for_bit(name, options):
    """The plain bandits over the orderings, past UCB1's round of every arm once (120 arms)."""
    task = LiftingTask()

    def make():
        return [ppssa_learners.make(name, n_behaviors=5, seed=s, **options) for s in range(5)]

    reference, batched = _both(make, task, 5, 130 if name == "ucb1" else 25, seed=4)
    assert not batch_groups(make())[1]
    _assert_same(reference, batched)


def test_a_replaced_method_turns_batching_off(monkeypatch):
    """A learner whose class had a method replaced (a test's mutant) acts alone: the batch would
    not do what the replacement does."""
    from ppssa_learners.decomposition.semi_bandits import SemiBandit

    assert batch_groups([ppssa_learners.make("cucb-fo", n_behaviors=5, seed=0)])[0]
    monkeypatch.setattr(SemiBandit, "shrunk_means", lambda self: self.values.copy())
    groups, singles = batch_groups([ppssa_learners.make("cucb-fo", n_behaviors=5, seed=0)])
    assert not groups and singles == [0]


def test_subclasses_do_not_inherit_the_batched_form():
    from ppssa_learners.decomposition.first_order import FirstOrderLearner

    class Variant(FirstOrderLearner):
        def _entries(self, ordering, trace):  # a different credit: the batch must not stand in
            return super()._entries(ordering, trace)

    assert Variant(5, seed=0).batch_key() is None
    assert FirstOrderLearner(5, seed=0).batch_key() is not None


@pytest.mark.parametrize("m,ties", [(5, "random"), (3, "random"), (3, "lowest")])
def test_cascade_klucb_bit_for_bit(m, ties):
    task = LiftingTask() if m == 5 else None
    if task is None:
        from ppssa_envs.synthetic.paper_shapes import SyntheticTask

        task = SyntheticTask(n_behaviors=5, n_layers=m, shape="zo", horizon=15)

    def make():
        return [ppssa_learners.make("cascade-klucb", n_behaviors=5, n_layers=m, seed=s, ties=ties) for s in range(4)]

    reference, batched = _both(make, task, 4, 12, seed=6)
    assert not batch_groups(make())[1]
    _assert_same(reference, batched)

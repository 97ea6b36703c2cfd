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
    assert learner.options() == {"tau0": 0.1, "ties": "random", "pool": None}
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


# --------------------------------------------------------------------------- pooling
def test_pooling_follows_the_tasks_declaration_unless_the_option_says():
    for name, kwargs, declared in [("lifting", {}, True), ("synthetic", {"n_behaviors": 5, "shape": "zo"}, False)]:
        task = make_task(name, **kwargs)
        assert task.controlling_sequence_reward is declared
        seeds = episode_seed_table(0, 3, 2)
        for pool, expected in [(None, declared), (True, True), (False, False)]:
            learners = [ppssa_learners.make("trace-eb", n_behaviors=5, seed=r, pool=pool) for r in range(3)]
            run_learning(task, learners, seeds)
            assert all(learner.pooling is expected for learner in learners), (name, pool)


def test_the_meta_env_hands_on_the_declaration():
    import gymnasium as gym

    for task, declared in [("lifting", True), ("synthetic", False)]:
        env = gym.make("ppssa/ArchitectureSelection-v1", task=task)
        _, info = env.reset(seed=0)
        assert info["controlling_sequence_reward"] is declared
        *_, info = env.step(0)
        assert info["controlling_sequence_reward"] is declared
        env.close()


def test_a_class_earns_exactly_its_played_episodes_rewards():
    """What pooling rests on: after an episode of ordering A on lifting, every ordering the
    learner puts in A's class earns exactly A's reward on that episode (the same seed); and some
    classes hold more than A (else pooling would do nothing)."""
    task = make_task("lifting")
    orderings = all_orderings(5)
    shared = 0
    for seed in range(3):
        learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=seed)
        rng = np.random.default_rng(seed)
        for episode in range(3):
            a = tuple(int(x) for x in orderings[rng.integers(len(orderings))])
            batch = task.run(np.array([a]), np.array([100 + episode]), record="trace")
            learner.learn(a, float(batch.episode_reward[0]),
                          batch.info(0, controlling_sequence_reward=task.controlling_sequence_reward))
            classes = learner._classes(None)
            members = orderings[classes == classes[encode(a, 5)]]
            shared += len(members) > 1
            again = task.run(members, np.full(len(members), 100 + episode), record="none")
            np.testing.assert_array_equal(again.episode_reward, np.full(len(members), batch.episode_reward[0]))
    assert shared >= 3


def test_pooled_evidence_is_the_class_sum_and_singletons_change_nothing():
    learner = ppssa_learners.make("trace-eb", n_behaviors=3, seed=0)
    learner.counts = np.array([2, 3, 1])
    learner.sums = np.array([1.0, 2.0, 0.5])
    learner.squares = np.array([0.6, 1.5, 0.25])
    slots = np.array([0, -1, 1, 2, -1])
    n, sums, _ = learner._pooled_evidence(slots, np.array([0, 0, 1, 0, 2]), 1.0)
    np.testing.assert_array_equal(n, [3, 3, 3, 3, 0])
    np.testing.assert_array_equal(sums, [1.5, 1.5, 2.0, 1.5, 0.0])
    # every ordering its own class: the posterior is the unpooled one, bit for bit
    prior = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    alone = learner._posterior(prior, slots, 0.05, 1.0, None)
    pooled = learner._posterior(prior, slots, 0.05, 1.0, None, classes=np.arange(5))
    np.testing.assert_array_equal(alone, pooled)


@pytest.mark.parametrize("n,m,seed", [(4, 4, 0), (5, 5, 1), (5, 3, 2)])
def test_classes_are_orderings_that_give_control_to_the_same_behaviour_in_every_seen_pattern(n, m, seed):
    """The classes against a brute-force reading of subsumption (the highest placed active
    behaviour controls), on random sets of seen patterns, all orderings at once."""
    rng = np.random.default_rng(seed)
    learner = ppssa_learners.make("trace-eb", n_behaviors=n, n_layers=m, seed=seed)
    keys = rng.choice(2 ** n, size=4, replace=False).astype(np.int64)
    learner.pattern_keys = keys
    learner._cells.add(keys)
    classes = learner._classes(None)
    orderings = all_orderings(n, m)
    patterns = [[bool(k >> b & 1) for b in range(n)] for k in keys]
    control = [tuple(next((int(b) for b in t if s[b]), -1) for s in patterns) for t in orderings]
    for i in range(len(orderings)):
        for j in range(i + 1, len(orderings)):
            assert (classes[i] == classes[j]) == (control[i] == control[j]), (orderings[i], orderings[j])


def test_beyond_enumeration_the_candidates_classes_are_the_enumerated_ones(monkeypatch):
    """Pooling among the candidates (beyond enumeration) groups them as the enumerated classes do."""
    task = make_task("lifting")
    enumerated = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    run_learning(task, [enumerated], episode_seed_table(2, 1, 15))
    monkeypatch.setattr(empirical_bayes, "ENUMERATED", 100)
    large = ppssa_learners.make("trace-eb", n_behaviors=5, seed=0)
    assert not large.enumerated
    large.load_state_dict(enumerated.state_dict())
    assert large.pooling
    candidates = all_orderings(5)[::7]
    by_candidates = large._classes(candidates)
    by_all = enumerated._classes(None)[[encode(tuple(int(x) for x in c), 5) for c in candidates]]
    same = by_candidates[:, None] == by_candidates[None, :]
    np.testing.assert_array_equal(same, by_all[:, None] == by_all[None, :])
    run_learning(task, [large], episode_seed_table(3, 1, 5))  # and it learns on with them


def test_cells_shared_between_learners_are_those_arbitrated_afresh():
    """A pattern's cells are computed once per process and (n, m) and copied into each learner's
    buffers (``_PatternCells``): they equal the cells of a fresh arbitration of the learner's own
    patterns, in its first-seen order, whichever learner saw a pattern first."""
    from ppssa_learners.trace.empirical_bayes import _PatternCells, _controllers

    task = task_of("synthetic-state-feedback", {})
    learners = [ppssa_learners.make("trace-eb", n_behaviors=5, seed=s) for s in range(3)]
    run_learning(task, learners, episode_seed_table(2, 3, 12))
    orderings = all_orderings(5)
    for learner in learners:
        ctrl, nxt, top = _controllers(orderings, learner.pattern_keys, 5)
        below = np.take_along_axis(orderings, np.maximum(nxt, 0), axis=1)
        np.testing.assert_array_equal(learner._cells.zo, np.where(ctrl >= 0, ctrl * 5 + top, 25))
        np.testing.assert_array_equal(learner._cells.fo, np.where(ctrl >= 0, top * 6 + np.where(nxt >= 0, below + 1, 0), 30))
        np.testing.assert_array_equal(learner._cells.top, top)
    fresh = _PatternCells(orderings, 5)  # patterns added in batches, in another order
    for keys in np.array_split(np.arange(32, dtype=np.int64)[::-1], 5):
        fresh.add(keys)
    assert fresh.top.shape == (120, 32)
    np.testing.assert_array_equal(fresh.top, _controllers(orderings, np.arange(32)[::-1], 5)[2])


@pytest.mark.parametrize("pool", [True, False])
def test_the_kept_evidence_gives_the_posteriors_computed_afresh(pool):
    """greedy() and propose() share one computation of what the returns give each posterior
    (``_all_evidence``): the posterior means and draws equal, bit for bit, the posterior written
    out as the learner computed it before (the reference below)."""
    task = make_task("lifting")
    learner = ppssa_learners.make("trace-eb", n_behaviors=5, seed=1, pool=pool)
    run_learning(task, [learner], episode_seed_table(4, 1, 25))
    beta, tau2, sigma2 = learner.fit()
    prior = beta[0] + beta[1:] @ learner._full_means()
    draws = np.random.default_rng(0).standard_normal(prior.size)
    slots = np.array(learner._slots_all())

    def reference(d):
        precision, mean = np.full(prior.shape, 1.0 / tau2), prior.copy()
        if learner.pooling:
            n, sums, own = learner._pooled_evidence(slots, learner._classes(None), sigma2)
            seen = n > 0
            precision[seen] = 1.0 / tau2 + n[seen] / own[seen]
            mean[seen] = (prior[seen] / tau2 + sums[seen] / own[seen]) / precision[seen]
        else:
            played = slots >= 0
            own = learner.ordering_noise2(sigma2)[slots[played]]
            precision[played] = 1.0 / tau2 + learner.counts[slots[played]] / own
            mean[played] = (prior[played] / tau2 + learner.sums[slots[played]] / own) / precision[played]
        return mean if d is None else mean + d / np.sqrt(precision)

    for d in (None, draws):
        kept = learner._posterior(prior, slots, tau2, sigma2, d, evidence=learner._all_evidence(tau2, sigma2))
        assert kept.tobytes() == reference(d).tobytes()


def test_the_median_of_the_errors_is_numpys_bit_for_bit():
    """τ²'s robust scale reads the median of the squared errors by a partition
    (``empirical_bayes._median``): the same float as ``np.median``, odd and even sizes, ties
    included."""
    rng = np.random.default_rng(0)
    for size in list(range(1, 52)) * 40:
        values = rng.standard_normal(size) ** 2 * 10.0 ** rng.uniform(-6, 6)
        if rng.random() < 0.3:
            values = np.round(values, 1)  # ties
        assert np.float64(empirical_bayes._median(values)).tobytes() == np.float64(np.median(values)).tobytes()

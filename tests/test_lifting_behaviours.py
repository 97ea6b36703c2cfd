"""The lifting task with more behaviours than the paper's five (``LiftingParams(behaviors=...)``).

The default task must stay what it was (tests/test_compiled_core.py and test_reproduce.py check
its results); these tests check the extension: the compiled kernel equals the numpy reference
for other behaviour sets, the new behaviours do what docs/worlds.md says, the paper task's
configuration dict is unchanged, and bad names are errors naming the known ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.common import params_from_dict
from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.task import LiftingTask

#: the paper task's configuration keys before the extra behaviours existed (cache keys and
#: written results depend on this dict)
PAPER_KEYS = ["dt", "horizon", "delta_v", "v_max", "z_goal", "tau0", "delta_z", "hurry_up_literal",
              "contact_radius", "tilt_limit", "v_unloaded", "load_slowdown", "mass_range", "cg_spread",
              "initial_height_max", "v_command_limit"]

BEHAVIOR_SETS = [
    lt.LIFTING8_BEHAVIORS,
    lt.KNOWN_BEHAVIOR_NAMES,  # nine: patterns need more than 8 bits
    ("stop_at_goal", "catch_up", "emergency_stop", "hurry_up"),  # no push_more: idle steps occur
    ("approach_goal", "wait_for_others", "push_more", "catch_up"),  # kinds in another order
]


def _random_orderings(n: int, batch: int, rng: np.random.Generator, layers: int | None = None) -> np.ndarray:
    m = n if layers is None else layers
    return np.array([[rng.permutation(n)[:m] for _ in range(3)] for _ in range(batch)])


@pytest.mark.parametrize("names", BEHAVIOR_SETS, ids=lambda names: f"n{len(names)}-{names[0]}")
def test_compiled_kernel_equals_numpy_reference(names):
    if not lt.compiled_core_available():
        pytest.skip("numba (the fast extra) is not installed")
    params = lt.LiftingParams(behaviors=names, delta_z=0.05)
    rng = np.random.default_rng(len(names))
    batch = 40  # more than the kernel's lanes: lanes are refilled
    for layers in (len(names), 2):
        orderings = _random_orderings(len(names), batch, rng, layers)
        seeds = rng.integers(0, 2**40, size=batch)
        reference = lt.simulate(orderings, seeds, params, record="full", backend="numpy")
        compiled = lt.simulate(orderings, seeds, params, record="full", backend="compiled")
        differing = [f for f in lt.RESULT_FIELDS if not lt._identical(getattr(reference, f), getattr(compiled, f))]
        assert differing == []
        untraced = lt.simulate(orderings, seeds, params, record="none", backend="compiled")
        assert np.array_equal(untraced.episode_reward, reference.episode_reward)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(names=st.lists(st.sampled_from(lt.KNOWN_BEHAVIOR_NAMES), min_size=1, max_size=9, unique=True),
       seed=st.integers(0, 2**32 - 1), gap=st.sampled_from([0.01, 0.05, 0.3]),
       emergency_tilt=st.sampled_from([5.01, 5.5, 9.0]))
def test_any_behaviour_set_compiled_equals_numpy(names, seed, gap, emergency_tilt):
    """Any set of known behaviours, in any index order, with any layers: the kernel is the reference."""
    if not lt.compiled_core_available():
        pytest.skip("numba (the fast extra) is not installed")
    params = lt.LiftingParams(behaviors=tuple(names), gap=gap, emergency_tilt=emergency_tilt)
    rng = np.random.default_rng(seed)
    layers = int(rng.integers(1, len(names) + 1))
    orderings = _random_orderings(len(names), 18, rng, layers)
    seeds = rng.integers(0, 2**40, size=18)
    reference = lt.simulate(orderings, seeds, params, record="trace", backend="numpy")
    compiled = lt.simulate(orderings, seeds, params, record="trace", backend="compiled")
    assert [f for f in lt.RESULT_FIELDS if not lt._identical(getattr(reference, f), getattr(compiled, f))] == []


def test_the_step_wise_controller_plays_what_the_batch_core_plays():
    from ppssa_envs.lifting.controller import PPSSAController, run_episode
    from ppssa_envs.lifting.lifting import parallel_env

    params = lt.LiftingParams(behaviors=lt.KNOWN_BEHAVIOR_NAMES)
    names = params.behaviors
    order = [names.index(n) for n in ("hurry_up", "emergency_stop", "catch_up", "stop_at_goal", "wait_for_others",
                                      "slow_down", "approach_goal", "push_more", "dont_go_fast")]
    out = run_episode(parallel_env(params=params), PPSSAController(order, params=params), seed=5)
    batch = lt.simulate(order, [out["episode_seed"]], params, record="trace")
    n, trace = int(batch.n_steps[0]), out["trace"]
    assert np.array_equal(trace.active, batch.active[0, :n])
    assert np.array_equal(trace.controlling, batch.controlling[0, :n])
    assert np.array_equal(trace.reward, batch.reward[0, :n])


def test_trace_is_the_arbitration_of_its_activations():
    params = lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS)
    rng = np.random.default_rng(3)
    orderings = all_orderings(8)[rng.integers(0, 40320, size=12)]
    batch = lt.simulate(orderings, rng.integers(0, 2**40, size=12), params, record="trace")
    for b in range(12):
        n = int(batch.n_steps[b])
        active = batch.active[b, :n].reshape(-1, 8)
        controlling, next_active = arbitrate(active, orderings[b])
        assert np.array_equal(controlling, batch.controlling[b, :n].ravel())
        assert np.array_equal(next_active, batch.next_active[b, :n].ravel())
    assert batch.active[..., 5:].any()  # the new behaviours do become active


def test_the_paper_task_is_the_default_and_its_dict_is_unchanged():
    default = lt.LiftingParams()
    assert default.behaviors == lt.BEHAVIOR_NAMES and default.n_behaviors == 5
    assert list(default.to_dict()) == PAPER_KEYS
    # an extra behaviour's parameter changed on the paper task is still written (and read back)
    changed = default.replace(gap=0.2)
    assert changed.to_dict()["gap"] == 0.2 and params_from_dict(changed.to_dict()) == changed
    eight = lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS)
    data = eight.to_dict()
    assert data["behaviors"] == list(lt.LIFTING8_BEHAVIORS)
    assert params_from_dict(data) == eight  # the JSON list comes back as the tuple
    assert LiftingTask().config() == {"task": "lifting", **dict(zip(PAPER_KEYS, default.to_dict().values()))}


def test_unknown_and_repeated_behaviours_are_errors_naming_them():
    with pytest.raises(ValueError, match=r"unknown behaviour 'lift_faster'.*known behaviours: push_more, .*approach_goal"):
        lt.LiftingParams(behaviors=("push_more", "lift_faster"))
    with pytest.raises(ValueError, match=r"\['push_more'\] more than once"):
        lt.LiftingParams(behaviors=("push_more", "stop_at_goal", "push_more"))
    with pytest.raises(ValueError, match="non-empty sequence"):
        lt.LiftingParams(behaviors="push_more")
    with pytest.raises(ValueError, match="non-empty sequence"):
        lt.LiftingParams(behaviors=())
    with pytest.raises(ValueError, match="emergency_tilt"):
        lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS, emergency_tilt=12.0)
    lt.LiftingParams(tilt_limit=5.2)  # without emergency_stop its bound is not checked
    with pytest.raises(ValueError, match="gap must be a finite number > 0"):
        lt.LiftingParams(gap=-1.0)


def test_orderings_are_validated_against_the_tasks_behaviours():
    with pytest.raises(ValueError, match="index 7|7"):
        lt.simulate([7, 0], [1])  # the paper task has five behaviours
    params = lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS)
    by_name = lt.simulate(["emergency_stop", "push_more"], [1, 2], params)
    by_index = lt.simulate([6, 0], [1, 2], params)
    assert np.array_equal(by_name.episode_reward, by_index.episode_reward)
    with pytest.raises(ValueError):
        lt.simulate([6, 6, 0], [1], params)


def _obs(z, v, tilt):
    z = np.array([z], dtype=np.float64)
    lowest, highest = lt.extremes(z)
    return {"z": z, "v": np.array([v], dtype=np.float64), "tilt": np.array([[tilt]]), "lowest": lowest,
            "highest": highest}


def test_the_new_behaviours_conditions_and_commands():
    params = lt.LiftingParams(behaviors=lt.KNOWN_BEHAVIOR_NAMES)
    index = {name: j for j, name in enumerate(params.behaviors)}
    obs = _obs([1.0, 1.04, 1.2], [3.0, 6.0, 0.5], tilt=6.0)  # robot 0 lowest, robot 2 highest
    active, command = lt.activations(obs, params)[0], lt.commands(obs, params)[0]
    # catch_up: the lowest, more than gap (0.05) below the highest -> v_max
    assert active[:, index["catch_up"]].tolist() == [True, False, False]
    assert command[0, index["catch_up"]] == params.v_max
    # wait_for_others: the highest, more than gap above the lowest -> stop
    assert active[:, index["wait_for_others"]].tolist() == [False, False, True]
    assert command[2, index["wait_for_others"]] == 0.0
    # emergency_stop: the tilt (every robot's) above emergency_tilt (5.5°) -> stop
    assert active[:, index["emergency_stop"]].tolist() == [True, True, True]
    assert (command[:, index["emergency_stop"]] == 0.0).all()
    assert not lt.activations(_obs([1.0, 1.04, 1.2], [1, 1, 1], tilt=5.0), params)[0][:, index["emergency_stop"]].any()
    # approach_goal: within approach_margin (0.3) below the goal -> min(v, Δv)
    near = _obs([2.69, 2.71, 3.1], [3.0, 3.0, 0.5], tilt=0.0)
    assert lt.activations(near, params)[0][:, index["approach_goal"]].tolist() == [False, True, True]
    assert lt.commands(near, params)[0][:, index["approach_goal"]].tolist() == [1.0, 1.0, 0.5]
    # a gap within the bound activates neither
    close = lt.activations(_obs([1.0, 1.02, 1.04], [1, 1, 1], tilt=6.0), params)[0]
    assert not close[:, [index["catch_up"], index["wait_for_others"]]].any()


def test_emergency_stop_on_top_freezes_the_lift():
    """Every robot stops while the object tilts past emergency_tilt: on top, nothing moves it back,
    so the lift ends away from the goal; below hurry_up the lowest robot still levels it."""
    params = lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS)
    names = params.behaviors
    seeds = np.arange(200)
    on_top = lt.simulate([names.index(n) for n in ("emergency_stop", "hurry_up", "stop_at_goal", "slow_down",
                                                   "push_more")], seeds, params, record="none")
    below = lt.simulate([names.index(n) for n in ("hurry_up", "emergency_stop", "stop_at_goal", "slow_down",
                                                  "push_more")], seeds, params, record="none")
    assert below.success.mean() > on_top.success.mean()
    assert below.episode_reward.mean() > on_top.episode_reward.mean()


def test_lifting_task_takes_its_behaviours_from_the_parameters():
    task = LiftingTask(behaviors=lt.LIFTING8_BEHAVIORS, delta_z=0.2)
    assert task.n_behaviors == 8 and task.behavior_names == lt.LIFTING8_BEHAVIORS
    assert task.hand_designed == lt.LIFTING8_HAND_DESIGNED
    assert sorted(task.hand_designed) == list(range(8))
    assert [task.behavior_names[j] for j in task.hand_designed][:2] == ["emergency_stop", "stop_at_goal"]
    assert LiftingTask().n_behaviors == 5 and LiftingTask().hand_designed == lt.HAND_DESIGNED
    small = LiftingTask(behaviors=("stop_at_goal", "push_more", "approach_goal"))
    assert [small.behavior_names[j] for j in small.hand_designed] == ["stop_at_goal", "approach_goal", "push_more"]
    batch = task.run(all_orderings(8)[:4], np.arange(4))
    assert batch.active.shape[-1] == 8
    a = task.run(all_orderings(8)[:4], np.arange(4), record="none").episode_reward
    b = task.run(all_orderings(8)[:4], np.arange(4), record="none").episode_reward
    assert np.array_equal(a, b)  # seeded runs are reproducible


def test_step_wise_arbiter_refuses_other_behaviours():
    from ppssa_envs.lifting.arbiter import LiftingArbiterVectorEnv

    with pytest.raises(ValueError, match="paper's five behaviours"):
        LiftingArbiterVectorEnv(1, params=lt.LiftingParams(behaviors=lt.LIFTING8_BEHAVIORS))

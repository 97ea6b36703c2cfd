"""load_state_dict validates everything before it assigns anything (a rejected state changes nothing)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import ppssa_learners
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning


@pytest.fixture(scope="module")
def trained():
    task = LiftingTask(horizon=40)
    names = ["zo", "fo", "ucb1", "thompson", "egreedy"]
    learners = [ppssa_learners.make(name, n_behaviors=5, seed=3) for name in names]
    run_learning(task, learners, episode_seed_table(0, len(learners), 6))
    return dict(zip(names, learners))


def snapshot(learner) -> bytes:
    return pickle.dumps(learner.state_dict())


def corrupt(state: dict, path: tuple, value) -> dict:
    bad = copy.deepcopy(state)
    target = bad
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value(target[path[-1]]) if callable(value) else value
    return bad


DECOMPOSITION_DAMAGE = [
    (("values",), lambda v: np.full_like(v, np.nan), "NaN"),
    (("episodes",), -1000, "episodes"),
    (("visits",), lambda v: v - 10**6, "negative"),
    (("values",), lambda v: v[:2], "shape"),
    (("stats", "layer_counts"), lambda v: v[:2], "layer_counts"),
    (("stats", "pattern_counts"), lambda v: -np.ones_like(v), "counts"),
    (("stats", "pattern_keys"), lambda v: v[::-1].copy(), "sorted"),
    (("options",), lambda o: {**o, "alpha0": 7.0}, "alpha0"),
    (("options",), lambda o: {**o, "flavour": "x"}, "options"),
    (("greedy_last",), [0, 0, 1, 2, 3], "repeat"),
    (("rng",), {"bit_generator": "PCG64"}, "rng"),
    (("values",), KeyError, "lacks"),
    (("stats",), None, "stats"),
]


@pytest.mark.parametrize("name", ["zo", "fo"])
@pytest.mark.parametrize("path, value, match", DECOMPOSITION_DAMAGE, ids=lambda x: str(x)[:30])
def test_a_corrupt_decomposition_state_is_rejected_and_changes_nothing(trained, name, path, value, match):
    learner = trained[name]
    state = learner.state_dict()
    before = snapshot(learner)
    with pytest.raises(ValueError, match=match):
        learner.load_state_dict(corrupt(state, path, value))
    assert snapshot(learner) == before


BANDIT_DAMAGE = [
    (("counts",), lambda v: v - 5, "negative"),
    (("sums",), lambda v: v * np.nan, "NaN"),
    (("priority",), lambda v: np.zeros_like(v), "permutation"),
    (("episodes",), -1, "episodes"),
    (("options",), lambda o: {**o, "ties": "sideways"}, "ties"),
    (("counts",), KeyError, "lacks"),
]


@pytest.mark.parametrize("name", ["ucb1", "thompson", "egreedy"])
@pytest.mark.parametrize("path, value, match", BANDIT_DAMAGE, ids=lambda x: str(x)[:30])
def test_a_corrupt_bandit_state_is_rejected_and_changes_nothing(trained, name, path, value, match):
    learner = trained[name]
    before = snapshot(learner)
    with pytest.raises(ValueError, match=match):
        learner.load_state_dict(corrupt(learner.state_dict(), path, value))
    assert snapshot(learner) == before


@pytest.mark.parametrize("state", [None, [], "state"])
def test_a_state_that_is_not_a_mapping_is_rejected(trained, state):
    with pytest.raises(ValueError, match="mapping"):
        trained["zo"].load_state_dict(state)


@pytest.mark.parametrize("name", ["zo", "fo", "ucb1", "thompson"])
def test_a_good_state_still_loads(trained, name):
    fresh = ppssa_learners.make(name, n_behaviors=5, seed=99)
    fresh.load_state_dict(trained[name].state_dict())
    assert fresh.greedy() == trained[name].greedy() and fresh.episodes == trained[name].episodes


# --------------------------------------------------------------------------- every registered learner
# The same checks for every learner in the registry: a learner registered tomorrow is tested here
# without a new test. Each field of its state_dict() (nested mappings included, the generator's
# state as a whole) is damaged in every way that does not leave it equal: removed, of the wrong
# kind (a float or a string for a count, an int for a flag), NaN or negative, reshaped.
#: learners whose state holds other fields under other options (the trace learner beyond enumeration)
try:  # the Optuna baseline on its Rustuna backend too, where rustuna is installed
    import rustuna  # noqa: F401

    _OPTUNA_VARIANTS = [{}, {"backend": "rustuna"}]
except ImportError:
    _OPTUNA_VARIANTS = [{}]
VARIANTS = {"trace": [{}, {"search": "local"}], "optuna": _OPTUNA_VARIANTS}


def _variants():
    for name in ppssa_learners.available():
        for options in VARIANTS.get(name, [{}]):
            yield pytest.param(name, options, id=name + "".join(f"-{k}={v}" for k, v in options.items()))


@pytest.fixture(scope="module")
def every_learner():
    task = LiftingTask(horizon=30)
    made = {}
    for name in ppssa_learners.available():
        for options in VARIANTS.get(name, [{}]):
            spec = ppssa_learners.spec(name)
            extra = {"budget": 8} if spec.needs_budget else {}
            learner = ppssa_learners.make(name, n_behaviors=5, seed=3, **extra, **options)
            if spec.needs_budget:
                made[name, tuple(options.items())] = learner  # SB3: no state to save (see below)
                continue
            run_learning(task, [learner], episode_seed_table(0, 1, 8))
            made[name, tuple(options.items())] = learner
    return made


def _damages(value, path=()):
    """(path, damaged value) pairs for every field under ``value``."""
    if isinstance(value, dict) and path != ("rng",):
        for key, item in value.items():
            yield (*path, key), KeyError
            yield from _damages(item, (*path, key))
        return
    # other values of the right kind (another valid option, a None that is allowed) are no damage
    if isinstance(value, bool):
        bad = ["garbage", 1, None, 0.5]
    elif isinstance(value, int):
        bad = ["3", True, 1.5, -1, None, [0]]
    elif isinstance(value, float):
        bad = ["garbage", True, float("nan"), float("inf"), None, [0.0]]
    elif isinstance(value, (str, bytes)):
        bad = ["not-a-value" if isinstance(value, str) else b"garbage", 1, None]
    else:
        bad = ["garbage", 1.5, True, {"x": 1}, [0, 0]]
    if isinstance(value, np.ndarray):
        bad = [value.astype(object).astype(str), np.stack([value, value])]
        if value.dtype.kind == "f":
            bad += [np.full_like(value, np.nan), value.astype(complex)]
        if value.dtype.kind in "iu":
            bad += [value - 10**6, value + 0.5]
        if value.dtype.kind == "b":
            bad += [value.astype(np.int64) + 2]
    elif isinstance(value, list):
        bad += [[*value, 0], [0] * len(value), ["a"] * len(value)]
        if value and all(isinstance(v, list) for v in value):
            bad += [[value[0]] * (len(value) + 1), [v + [99] for v in value]]
    for item in bad:
        if not _same(item, value):
            yield path, item


def _valid_option(name: str, path: tuple, value) -> bool:
    """Whether ``value`` is one the learner takes for the option at ``path`` (another valid option
    value, e.g. None for a default, is no damage)."""
    if len(path) != 2 or path[0] != "options" or value is KeyError:
        return False
    try:
        ppssa_learners.make(name, n_behaviors=5, seed=0, **{path[1]: value})
    except (TypeError, ValueError):
        return False
    return True


def _same(a, b) -> bool:
    try:
        return type(a) is type(b) and pickle.dumps(a) == pickle.dumps(b)
    except Exception:
        return False


def _damaged(state, path, value):
    bad = copy.deepcopy(state)
    target = bad
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return bad


@pytest.mark.parametrize("name, options", list(_variants()))
def test_every_learner_rejects_every_damaged_field_and_changes_nothing(every_learner, name, options):
    learner = every_learner[name, tuple(options.items())]
    try:
        state = learner.state_dict()
    except NotImplementedError:  # SB3: documented as not savable; loading must refuse just as clearly
        with pytest.raises(NotImplementedError):
            learner.load_state_dict({})
        return
    before = snapshot(learner)
    accepted = []
    damages = [(path, value) for path, value in _damages(state) if not _valid_option(name, path, value)]
    assert len(damages) > 10
    for path, value in damages:
        try:
            learner.load_state_dict(_damaged(state, path, value))
        except ValueError:
            assert snapshot(learner) == before, f"{path} = {value!r} was rejected but changed the learner"
            continue
        accepted.append((path, value))
        learner.load_state_dict(state)
    assert not accepted, f"{name} accepted damaged states: {accepted[:60]}"
    for bad in (None, [], "state", {**state, "name": "other"}):
        with pytest.raises(ValueError):
            learner.load_state_dict(bad)
    assert snapshot(learner) == before


@pytest.mark.parametrize("name, options", list(_variants()))
def test_every_learner_continues_identically_from_its_state(every_learner, name, options):
    learner = every_learner[name, tuple(options.items())]
    if ppssa_learners.spec(name).needs_budget:
        pytest.skip("SB3 learners cannot be saved halfway through model.learn() (documented)")
    fresh = ppssa_learners.make(name, n_behaviors=5, seed=99, **options)
    fresh.load_state_dict(copy.deepcopy(learner.state_dict()))
    original = copy.deepcopy(learner)
    assert fresh.greedy() == original.greedy() and fresh.episodes == original.episodes
    task = LiftingTask(horizon=30)
    seeds = episode_seed_table(1, 2, 4)
    run_learning(task, [original, fresh], seeds[[0, 0]])
    assert [original.propose() for _ in range(3)] == [fresh.propose() for _ in range(3)]
    assert original.greedy() == fresh.greedy()

"""Learner.save / Learner.load: every registered learner's state round-trips through the portable
file (``.npz`` + JSON header, no pickle) and continues identically; bad or foreign files are
refused with one line and change nothing."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppssa_learners
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.common.state_file import FORMAT, VERSION, read_state, write_state

TASK = LiftingTask(horizon=30)
SB3 = [name for name in ppssa_learners.available() if ppssa_learners.spec(name).group == "sb3"]
PORTABLE = [name for name in ppssa_learners.available() if name not in SB3 and name != "optuna"]


def make(name: str, seed: int):
    options = {"budget": 12} if ppssa_learners.spec(name).needs_budget else {}
    return ppssa_learners.make(name, n_behaviors=5, seed=seed, **options)


def same(a, b) -> bool:
    """Exact equality of two state trees (arrays by dtype, shape and value, NaN equal to NaN)."""
    if isinstance(a, (np.ndarray, np.generic)) or isinstance(b, (np.ndarray, np.generic)):
        return (type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape
                and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def test_every_registered_learner_is_covered():
    assert set(PORTABLE) | set(SB3) | {"optuna"} == set(ppssa_learners.available())
    assert {"zo", "fo", "trace", "ucb1"} <= set(PORTABLE)


@pytest.mark.parametrize("name", PORTABLE)
def test_a_saved_learner_continues_identically(name, tmp_path: Path):
    learner = make(name, seed=7)
    run_learning(TASK, [learner], episode_seed_table(0, 1, 6))
    path = learner.save(tmp_path / name)
    assert path == tmp_path / f"{name}.npz" and zipfile.is_zipfile(path)
    restored = make(name, seed=99)  # another seed: everything must come from the file
    restored.load(path)
    assert same(restored.state_dict(), learner.state_dict())
    more = episode_seed_table(1, 1, 5)  # both continue on the same further episodes
    first, second = run_learning(TASK, [learner], more), run_learning(TASK, [restored], more)
    assert same(learner.state_dict(), restored.state_dict())
    assert learner.greedy() == restored.greedy() and learner.propose() == restored.propose()
    assert np.array_equal(first.chosen, second.chosen) and np.array_equal(first.rewards, second.rewards)


def test_the_file_is_an_npz_with_a_json_header_and_no_pickle(tmp_path: Path):
    learner = make("zo", seed=0)
    run_learning(TASK, [learner], episode_seed_table(0, 1, 3))
    path = learner.save(tmp_path / "zo.npz")
    with np.load(path, allow_pickle=False) as archive:  # loads without pickle
        header = json.loads(bytes(archive["header"]).decode("utf-8"))
        assert all(archive[name].dtype != object for name in archive.files)
    assert (header["format"], header["version"], header["learner"]) == (FORMAT, VERSION, "zo")
    assert header["state"]["rng"]["bit_generator"] == "PCG64"  # the generator's state as JSON
    assert header["state"]["values"] == {"__array__": "a0"}


@pytest.mark.parametrize("name", ["optuna", *SB3])
def test_a_learner_whose_state_is_not_portable_refuses_in_one_line(name, tmp_path: Path):
    pytest.importorskip("optuna" if name == "optuna" else "stable_baselines3")
    learner = make(name, seed=0)
    with pytest.raises(ValueError, match=f"learner '{name}' cannot be saved") as error:
        learner.save(tmp_path / name)
    assert "\n" not in str(error.value)
    assert not (tmp_path / f"{name}.npz").exists()
    if name == "optuna":
        assert "state['study'] is bytes" in str(error.value)
    else:
        assert "learner.model.save(path)" in str(error.value)  # SB3's own save is the way


def _npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def _header(**fields) -> np.ndarray:
    return np.frombuffer(json.dumps(fields).encode(), dtype=np.uint8)


def bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    zo = make("zo", seed=0)
    run_learning(TASK, [zo], episode_seed_table(0, 1, 3))
    good = zo.save(tmp_path / "good_zo")
    (tmp_path / "text.npz").write_text("not an archive")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as archive:
        archive.writestr("readme.txt", "hello")
    state = read_state(good)
    state["values"] = state["values"][:2]
    return {
        "missing": (tmp_path / "nowhere.npz", "is not a file"),
        "text": (tmp_path / "text.npz", "is not a PPSSA learner state file"),
        "foreign zip": (tmp_path / "other.zip", "is not a PPSSA learner state file"),
        "no header": (_npz(tmp_path / "plain.npz", x=np.arange(3)), "no 'header' entry"),
        "object array": (_npz(tmp_path / "obj.npz", header=_header(format=FORMAT, version=VERSION, learner="fo",
                                                                    state={}),
                              a0=np.array([{"a": 1}], dtype=object)), "is not a PPSSA learner state file"),
        "other format": (_npz(tmp_path / "fmt.npz", header=_header(format="something-else")), "not a 'ppssa-learner"),
        "other version": (_npz(tmp_path / "ver.npz", header=_header(format=FORMAT, version=VERSION + 1,
                                                                    learner="fo")), f"version {VERSION + 1}"),
        "other learner": (good, "holds the state of learner 'zo', not of 'fo'"),
        "bad contents": (write_state(tmp_path / "short", "fo", {**state, "name": "fo"}), "state\\['values'\\]"),
    }


def test_bad_or_foreign_files_are_refused_in_one_line_and_change_nothing(tmp_path: Path):
    learner = make("fo", seed=1)
    run_learning(TASK, [learner], episode_seed_table(2, 1, 3))
    before = learner.state_dict()
    for case, (path, match) in bad_files(tmp_path).items():
        with pytest.raises(ValueError, match=match) as error:
            learner.load(path)
        assert "\n" not in str(error.value), case
        assert str(path) in str(error.value), case
        assert same(learner.state_dict(), before), case


def test_a_state_holding_something_else_cannot_be_written(tmp_path: Path):
    with pytest.raises(ValueError, match=r"state\['blob'\] is bytes"):
        write_state(tmp_path / "x", "zo", {"blob": b"\x80\x04"})
    with pytest.raises(ValueError, match="object array"):
        write_state(tmp_path / "x", "zo", {"a": np.array([None])})


leaves = (st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=5)
          | st.integers(0, 3).map(np.int64) | st.floats(width=32).map(np.float32)
          | st.lists(st.floats(allow_nan=False), max_size=4).map(np.array)
          | st.lists(st.integers(0, 9), max_size=4).map(lambda xs: np.array(xs, dtype=np.uint8).reshape(-1, 1)))
trees = st.recursive(leaves, lambda children: (
    st.lists(children, max_size=3) | st.tuples(children, children)
    | st.dictionaries(st.text(max_size=8) | st.integers(-3, 3) | st.sampled_from(["__array__", "__tuple__"]),
                      children, max_size=3)), max_leaves=12)


@settings(max_examples=60, deadline=None)
@given(tree=st.dictionaries(st.text(max_size=6), trees, max_size=4))
def test_any_state_tree_round_trips_exactly(tree, tmp_path_factory):
    path = write_state(tmp_path_factory.mktemp("tree") / "state", "any", tree)
    assert same(read_state(path, "any"), tree)

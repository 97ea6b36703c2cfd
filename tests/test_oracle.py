"""Tests of the oracle (exhaustive ranking), its cache, and the ``rank`` CLI command."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from benchmarks import oracle
from benchmarks.__main__ import main as cli_main
from benchmarks.common import (
    OutputDirError,
    ordering_from_str,
    ordering_to_str,
    params_to_dict,
    prepare_out_dir,
    write_json_atomic,
)
from benchmarks.oracle import (
    OracleCacheWarning,
    cache_paths,
    episode_seeds,
    exhaustive_ranking,
    top_equivalence_class,
)
from ppssa_envs.core.registry import Registry
from ppssa_envs import HAND_DESIGNED, LiftingParams, all_orderings, encode
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.task import LiftingTask

REPO = Path(__file__).resolve().parents[1]
SMALL = LiftingParams(horizon=30)
N_EPISODES = 20
ARRAYS = ("rewards", "mean", "ci95", "diff_to_best", "diff_ci95", "top_class", "episode_seeds", "orderings")
OUTCOMES = ("success_rate", "failure_rate", "mean_tilt", "max_tilt")


def small_ranking(cache_dir=None, params=SMALL):
    return exhaustive_ranking(params, n_episodes=N_EPISODES, seed=0, cache_dir=cache_dir, progress=False)


@pytest.fixture(scope="module")
def ranking():
    return small_ranking()


def assert_same(a, b):
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert list(a.outcomes) == list(b.outcomes)
    for name in a.outcomes:
        np.testing.assert_array_equal(a.outcomes[name], b.outcomes[name], err_msg=name)
    assert a.best_index == b.best_index
    assert a.params == b.params


# --------------------------------------------------------------------------- top class
def test_top_class_on_hand_made_matrix():
    best = np.array([1.0, 2.0, 3.0, 4.0])
    rewards = np.array([
        best - np.array([1.0, 1.2, 0.8, 1.0]),  # clearly lower: diff -1, sd 0.163, half 0.26
        best,  # the best (first of the two equal rows)
        best.copy(),  # identical to the best: in
        best + np.array([0.1, -0.1, 0.1, -0.1]),  # paired diff mean 0, CI > 0: in
        best - 0.01,  # constant tiny deficit: CI width 0 and diff != 0, so out
        best + np.array([-0.5, 0.5, -0.4, 0.3]),  # diff mean -0.025, wide CI: in
    ])
    result = top_equivalence_class(rewards)
    assert result["best"] == 1  # highest mean, lowest index on a tie
    np.testing.assert_array_equal(result["mask"], [False, True, True, True, False, True])
    np.testing.assert_allclose(result["diff"], [-1.0, 0.0, 0.0, 0.0, -0.01, -0.025], atol=1e-12)
    # hand-computed half-width of row 0: t(0.975, 3) * sd / sqrt(4)
    sd = np.sqrt((0.0 + 0.2**2 + 0.2**2 + 0.0) / 3)
    np.testing.assert_allclose(result["diff_ci"][0], 3.182446305284263 * sd / 2, rtol=1e-6)
    assert result["diff_ci"][1] == result["diff_ci"][2] == 0.0
    assert result["diff_ci"][4] == pytest.approx(0.0, abs=1e-12)


def test_top_class_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        top_equivalence_class(np.ones(5))
    with pytest.raises(ValueError, match="n_episodes >= 2"):
        top_equivalence_class(np.ones((3, 1)))
    with pytest.raises(ValueError, match="NaN"):
        top_equivalence_class(np.array([[1.0, np.nan], [1.0, 2.0]]))


def test_t_critical_matches_known_values():
    assert oracle.t_critical(3) == pytest.approx(3.182446, rel=1e-5)
    assert oracle.t_critical(19) == pytest.approx(2.093024, rel=1e-5)
    assert oracle.t_critical(499) == pytest.approx(1.964729, rel=1e-5)


# --------------------------------------------------------------------------- the ranking
def test_ranking_uses_common_random_numbers(ranking):
    seeds = episode_seeds(0, N_EPISODES)
    np.testing.assert_array_equal(ranking.episode_seeds, seeds)
    assert ranking.rewards.shape == (120, N_EPISODES)
    assert ranking.orderings.shape == (120, 5)
    for index in (0, encode(HAND_DESIGNED, 5), 119):
        trace = lifting_task.simulate(all_orderings(5)[index], seeds, SMALL, record="none")
        np.testing.assert_allclose(ranking.rewards[index], trace.episode_reward, rtol=0, atol=1e-12)
        assert tuple(ranking.outcomes) == OUTCOMES
        assert ranking.outcomes["failure_rate"][index] == pytest.approx(trace.failed.mean())
        assert ranking.outcomes["success_rate"][index] == pytest.approx(trace.success.mean())
        assert ranking.outcomes["mean_tilt"][index] == pytest.approx(trace.mean_tilt.mean())
        assert ranking.outcomes["max_tilt"][index] == pytest.approx(trace.max_tilt.mean())


def test_ranking_queries(ranking):
    top = top_equivalence_class(ranking.rewards)
    np.testing.assert_array_equal(ranking.top_class, top["mask"])
    assert ranking.best == tuple(all_orderings(5)[top["best"]])
    assert ranking.rank_of(ranking.best) == 1
    assert ranking.in_top_class(ranking.best)
    assert ranking.value_of(ranking.best) == pytest.approx(ranking.rewards.mean(axis=1).max())
    hand_str = ordering_to_str(HAND_DESIGNED)
    assert ranking.value_of(hand_str) == ranking.value_of(HAND_DESIGNED)
    assert ranking.rank_of(hand_str) == 1 + int((ranking.mean > ranking.value_of(HAND_DESIGNED)).sum())
    assert ranking.in_top_class(HAND_DESIGNED) == bool(ranking.top_class[encode(HAND_DESIGNED, 5)])
    assert ranking.regret_of(ranking.best) == 0.0
    assert (ranking.diff_to_best <= 1e-12).all()
    ranks = ranking.ranks()
    assert ranks.min() == 1 and ranks.max() <= 120
    with pytest.raises(ValueError):
        ranking.value_of("push_more>push_more>hurry_up>slow_down>stop_at_goal")


def test_ordering_strings_round_trip():
    text = ordering_to_str(HAND_DESIGNED)
    assert text == "stop_at_goal>slow_down>hurry_up>dont_go_fast>push_more"
    assert ordering_from_str(text) == HAND_DESIGNED
    assert ordering_from_str(" stop_at_goal > slow_down>hurry_up>dont_go_fast>push_more") == HAND_DESIGNED
    with pytest.raises(ValueError, match="unknown behaviour name"):
        ordering_from_str("stop_at_goal>fly")


# --------------------------------------------------------------------------- cache
def test_cache_round_trip_gives_identical_arrays(tmp_path, ranking):
    first = small_ranking(tmp_path)
    assert not first.from_cache
    npz, meta = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    assert npz.exists() and meta.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        second = small_ranking(tmp_path)
    assert second.from_cache
    assert_same(first, second)
    assert_same(ranking, second)


def test_cache_key_covers_task_params_episodes_seed_and_simulator():
    base = params_to_dict(SMALL)
    key = oracle.cache_key("lifting", base, 20, 0, "fingerprint")
    assert key != oracle.cache_key("lifting", params_to_dict(SMALL.replace(delta_z=0.05)), 20, 0, "fingerprint")
    assert key != oracle.cache_key("lifting", base, 21, 0, "fingerprint")
    assert key != oracle.cache_key("lifting", base, 20, 1, "fingerprint")
    assert key != oracle.cache_key("lifting", base, 20, 0, "another")
    assert key != oracle.cache_key("other_task", base, 20, 0, "fingerprint")
    assert key == oracle.cache_key("lifting", dict(base), 20, 0, "fingerprint")


def test_truncated_cache_is_detected_and_recomputed(tmp_path, ranking):
    small_ranking(tmp_path)
    npz, _ = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])
    with pytest.warns(OracleCacheWarning, match="corrupt or truncated"):
        again = small_ranking(tmp_path)
    assert not again.from_cache
    assert_same(ranking, again)
    assert npz.read_bytes() == data  # rewritten
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert small_ranking(tmp_path).from_cache


def test_truncated_metadata_is_detected_and_recomputed(tmp_path, ranking):
    small_ranking(tmp_path)
    _, meta = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    meta.write_text(meta.read_text()[:40])
    with pytest.warns(OracleCacheWarning, match="not readable JSON"):
        again = small_ranking(tmp_path)
    assert not again.from_cache
    assert_same(ranking, again)


def test_non_finite_cache_with_valid_checksum_is_detected(tmp_path, ranking):
    small_ranking(tmp_path)
    npz, meta_path = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    with np.load(npz) as stored:
        arrays = {name: np.array(stored[name]) for name in stored.files}
    arrays["rewards"][3, 4] = np.nan
    np.savez(npz, **arrays)
    meta = json.loads(meta_path.read_text())
    meta["npz_sha256"] = oracle._sha256(npz)
    write_json_atomic(meta_path, meta)
    with pytest.warns(OracleCacheWarning, match="NaN"):
        again = small_ranking(tmp_path)
    assert not again.from_cache
    assert_same(ranking, again)


def test_mismatched_parameter_cache_is_detected_and_recomputed(tmp_path):
    other = SMALL.replace(horizon=25)
    small_ranking(tmp_path)  # cache for horizon 30
    src_npz, src_json = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    dst_npz, dst_json = cache_paths(tmp_path, LiftingTask(params=other), N_EPISODES, 0)
    shutil.copy(src_npz, dst_npz)  # a horizon-30 cache under the horizon-25 name
    shutil.copy(src_json, dst_json)
    with pytest.warns(OracleCacheWarning, match=r"parameters differ in \['horizon'\]"):
        again = small_ranking(tmp_path, params=other)
    assert not again.from_cache
    assert again.params["horizon"] == 25
    assert_same(small_ranking(params=other), again)
    assert json.loads(dst_json.read_text())["params"]["horizon"] == 25  # rewritten


def test_cache_from_another_simulator_version_is_detected(tmp_path, monkeypatch, ranking):
    current = oracle.task_fingerprint
    monkeypatch.setattr(oracle, "task_fingerprint", lambda task: "0000old0000model")
    small_ranking(tmp_path)
    old_npz, old_json = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    monkeypatch.setattr(oracle, "task_fingerprint", current)
    new_npz, new_json = cache_paths(tmp_path, LiftingTask(params=SMALL), N_EPISODES, 0)
    assert new_npz != old_npz  # the fingerprint is part of the key
    shutil.copy(old_npz, new_npz)
    shutil.copy(old_json, new_json)
    with pytest.warns(OracleCacheWarning, match="stored simulator is '0000old0000model'"):
        again = small_ranking(tmp_path)
    assert not again.from_cache
    assert_same(ranking, again)


# --------------------------------------------------------------------------- CLI
def test_rank_cli_writes_the_three_files(tmp_path, capsys):
    out = tmp_path / "rank"
    code = cli_main(["rank", "--oracle-episodes", str(N_EPISODES), "--horizon", "30", "--out", str(out),
                     "--cache-dir", str(tmp_path / "cache"),
                     "--no-progress"])
    assert code == 0
    for name in ("rank.csv", "rank.md", "rank.json", "rank.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    md = (out / "rank.md").read_text()
    hand = ordering_to_str(HAND_DESIGNED)
    assert f"`{hand}` **(hand-designed)**" in md
    assert "Top-class size" in md and "Calibration" in md
    with open(out / "rank.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 120
    assert {r["ordering"] for r in rows} == {ordering_to_str(o) for o in all_orderings(5)}
    values = [float(r["value"]) for r in rows]
    assert values == sorted(values, reverse=True)
    report = json.loads((out / "rank.json").read_text())
    checks = report["checks"]
    assert report["params"]["horizon"] == 30 and report["n_episodes"] == N_EPISODES
    assert checks["hand_designed"]["ordering"] == hand
    assert isinstance(checks["hand_designed_in_top_class"], bool)
    assert checks["groups"]["tilt_blind"]["n_orderings"] == 40
    assert checks["groups"]["push_more_above_dont_go_fast"]["n_orderings"] == 60
    assert checks["calibrated"] is True and isinstance(checks["passed"], bool)  # lifting's own calibration
    assert ("calibration passed" if checks["passed"] else "calibration FAILED") in capsys.readouterr().out
    assert report["top_class_size"] == len(report["top_class"])
    ranking = small_ranking()
    assert report["top_class_size"] == ranking.top_class_size
    assert checks["hand_designed"]["value"] == pytest.approx(ranking.value_of(HAND_DESIGNED))


def test_unwritable_out_names_the_path(tmp_path, capsys):
    blocker = tmp_path / "plain-file"
    blocker.write_text("not a folder")
    out = blocker / "rank"
    code = cli_main(["rank", "--oracle-episodes", "2", "--horizon", "5", "--out", str(out), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert str(out) in err and "error" in err
    with pytest.raises(OutputDirError, match="plain-file"):
        prepare_out_dir(out)
    with pytest.raises(OutputDirError, match="not a folder"):
        prepare_out_dir(blocker)


def test_unwritable_out_from_the_command_line(tmp_path):
    blocker = tmp_path / "plain-file"
    blocker.write_text("x")
    out = blocker / "tp"
    result = subprocess.run([sys.executable, "-m", "benchmarks", "throughput", "--out", str(out)],
                            cwd=REPO, capture_output=True, text=True, timeout=60,
                            env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 2
    assert str(out) in result.stderr
    assert "Traceback" not in result.stderr


# --------------------------------------------------------------------------- any registered task
def _cartpole_task(horizon: int = 25):
    from ppssa_envs.core.behavior_task import Behavior, BehaviorTask

    fall = lambda s: s[:, 2] + 0.5 * s[:, 3]  # noqa: E731
    return BehaviorTask("CartPole-v1", [
        Behavior("catch_left", lambda s: fall(s) < -0.02, lambda s: np.zeros(len(s), np.int64), True),
        Behavior("catch_right", lambda s: fall(s) > 0.02, lambda s: np.ones(len(s), np.int64), True),
        Behavior("recenter", lambda s: np.ones(len(s), bool), lambda s: (s[:, 0] < 0).astype(np.int64), True),
    ], horizon=horizon, name="cartpole_oracle_test", hand_designed=("catch_left", "catch_right", "recenter"))


def test_a_task_other_than_lifting_is_ranked_on_common_episodes(tmp_path):
    task = _cartpole_task()
    first = exhaustive_ranking(n_episodes=4, seed=0, cache_dir=tmp_path, progress=False, task=task)
    assert first.task == "cartpole_oracle_test" and first.orderings.shape == (6, 3)
    assert first.behavior_names == task.behavior_names
    assert list(first.outcomes) == ["mean_return", "terminated_rate", "truncated_rate", "mean_steps"]
    # every cell is that ordering's episode on that seed
    seeds = episode_seeds(0, 4)
    for index in (0, 5):
        batch = task.run(np.repeat(first.orderings[index:index + 1], 4, axis=0), seeds, record="none")
        np.testing.assert_array_equal(first.rewards[index], batch.episode_reward)
    assert first.label(first.best) in ("catch_left>catch_right>recenter", "catch_right>catch_left>recenter")
    assert first.index_of("recenter>catch_left>catch_right") == encode((2, 0, 1), 3)
    with pytest.raises(ValueError, match="not of the lifting task"):
        first.lifting_params()
    # the cache: reloaded as it was, keyed by the task's config
    again = exhaustive_ranking(n_episodes=4, seed=0, cache_dir=tmp_path, progress=False, task=task)
    assert again.from_cache and not first.from_cache
    np.testing.assert_array_equal(again.rewards, first.rewards)
    assert list(again.outcomes) == list(first.outcomes)
    for name in first.outcomes:
        np.testing.assert_array_equal(again.outcomes[name], first.outcomes[name])
    other = exhaustive_ranking(n_episodes=4, seed=0, cache_dir=tmp_path, progress=False, task=_cartpole_task(26))
    assert not other.from_cache
    assert len(list(tmp_path.glob("oracle-*.npz"))) == 2


def test_a_corrupt_task_cache_is_recomputed(tmp_path):
    task = _cartpole_task()
    first = exhaustive_ranking(n_episodes=3, seed=1, cache_dir=tmp_path, progress=False, task=task)
    npz = next(tmp_path.glob("oracle-*.npz"))
    npz.write_bytes(npz.read_bytes()[:50])
    with pytest.warns(OracleCacheWarning, match="does not match its checksum"):
        again = exhaustive_ranking(n_episodes=3, seed=1, cache_dir=tmp_path, progress=False, task=task)
    np.testing.assert_array_equal(again.rewards, first.rewards)


def test_lifting_by_name_is_the_lifting_ranking(ranking):
    by_name = exhaustive_ranking(n_episodes=N_EPISODES, seed=0, progress=False, task="lifting",
                                 task_kwargs={"horizon": 30})
    assert_same(by_name, ranking)
    with pytest.raises(ValueError, match="params= is the lifting task's"):
        exhaustive_ranking(SMALL, task=_cartpole_task())


def test_rank_cli_on_a_registered_task(tmp_path, monkeypatch, capsys):
    from ppssa_envs.core import task as tasks

    fresh = Registry("task")  # a copy of the task registry, with one more task for this test
    for name, factory in tasks.TASKS.items():
        fresh.register(name, factory)
    fresh.register("cartpole_oracle_test", _cartpole_task)
    monkeypatch.setattr(tasks, "TASKS", fresh)
    out = tmp_path / "rank"
    assert cli_main(["rank", "--task", "cartpole_oracle_test", "--oracle-episodes", "3", "--task-arg", "horizon=20",
                     "--cache-dir", str(tmp_path / "cache"),
                     "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "rank.json").read_text())
    assert summary["task"] == "cartpole_oracle_test" and summary["params"]["horizon"] == 20
    # a user's task declares no calibration: its hand-designed ordering's rank is a finding, not a check
    assert summary["checks"]["hand_designed_in_top_class"] is True and summary["checks"]["calibrated"] is False
    assert summary["checks"]["passed"] is None
    printed = capsys.readouterr().out
    rank = summary["checks"]["hand_designed"]["rank"]
    assert f"your hand-designed ordering ranks {rank} of 6, in the top class" in printed
    assert "calibration" not in printed and "FAILED" not in printed
    assert "Finding: your hand-designed ordering ranks" in (out / "rank.md").read_text()
    rows = list(csv.DictReader((out / "rank.csv").open()))
    assert len(rows) == 6 and rows[-1]["ordering"].startswith("recenter>")
    assert "mean_return" in rows[0]
    assert cli_main(["rank", "--task", "no_such_task", "--out", str(out), "--force"]) == 2
    assert "unknown task 'no_such_task'" in capsys.readouterr().err
    # --task-arg reaches the lifting task as it reaches any other (LiftingParams fields)
    assert cli_main(["rank", "--task-arg", "horizon=5", "--oracle-episodes", "2", "--out", str(out), "--force",
                     "--no-cache", "--no-progress"]) == 0
    assert json.loads((out / "rank.json").read_text())["params"]["horizon"] == 5
    assert cli_main(["rank", "--task-arg", "horizon=5", "--horizon", "6", "--out", str(out), "--force"]) == 2
    assert "--horizon and --task-arg both set the task argument 'horizon'" in capsys.readouterr().err

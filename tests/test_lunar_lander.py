"""``task="lunar_lander"``: the behaviours, the hand-designed ordering, the meta-env, ``rank``."""

from __future__ import annotations

import builtins
import functools
import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("Box2D")

import ppssa_envs  # noqa: E402,F401  (registers the meta-env and the task)
import ppssa_learners  # noqa: E402
from benchmarks.__main__ import main as cli  # noqa: E402
from ppssa_envs.worlds import lunar_lander as ll  # noqa: E402
from ppssa_envs.core.task import TASKS, make_task  # noqa: E402

SEEDS = np.arange(6)


@functools.lru_cache(maxsize=None)
def task(**kwargs) -> ll.LunarLanderTask:
    return ll.LunarLanderTask(**kwargs)


def test_registered_with_its_behaviours():
    assert TASKS.get("lunar_lander") is ll.LunarLanderTask
    t = make_task("lunar_lander", horizon=100)
    assert t.behavior_names == ll.BEHAVIOR_NAMES == ("cut_engines", "brake", "level", "steer", "drift")
    assert t.n_robots == 1 and t.horizon == 100 and t.hand_designed == ll.HAND_DESIGNED
    assert t.config() == {"task": "lunar_lander", **{k: v for k, v in ll.LunarLanderParams(horizon=100).__dict__.items()}}


def test_behaviours_on_hand_made_observations():
    behaviors = ll.make_behaviors()
    s = np.array([
        [0.0, 1.0, 0.0, -0.1, 0.0, 0.0, 0, 0],   # high, slow, level: only drift (and steer: no)
        [0.0, 0.2, 0.0, -0.5, 0.0, 0.0, 0, 0],   # low and falling fast: brake
        [0.0, 1.0, 0.0, 0.0, 0.5, 0.0, 0, 0],    # tilted left (angle > 0): level and steer, clockwise
        [0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0, 0],    # right of the pad: steer (tilt right: counter-clockwise)
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 1],    # both legs down: cut_engines
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0],    # one leg: not yet
    ], dtype=np.float32)
    active = np.stack([b.is_active(s) for b in behaviors], axis=1)
    expected = np.array([
        [0, 0, 0, 0, 1],
        [0, 1, 0, 0, 1],
        [0, 0, 1, 1, 1],
        [0, 0, 0, 1, 1],
        [1, 0, 0, 0, 1],
        [0, 0, 0, 0, 1],
    ], dtype=bool)
    assert np.array_equal(active, expected)
    assert behaviors[ll.BRAKE].act(s[1:2])[0] == ll.MAIN_ENGINE
    assert behaviors[ll.LEVEL].act(s[2:3])[0] == ll.RIGHT_ENGINE  # angle > 0: turn clockwise
    assert behaviors[ll.STEER].act(s[3:4])[0] == ll.LEFT_ENGINE


def test_hand_designed_lands_and_drift_on_top_crashes():
    t = task()
    hand = t.run(np.array([ll.HAND_DESIGNED] * len(SEEDS)), SEEDS)
    assert hand.outcome["success"].mean() >= 5 / 6 and not hand.outcome["failed"].any()
    assert (hand.outcome["return"] > 200).all()
    free_fall = t.run(np.array([(ll.DRIFT, 0, 1, 2, 3)] * 3), SEEDS[:3])
    assert free_fall.outcome["failed"].all() and (free_fall.outcome["return"] < -100).all()
    # the episode reward is the return over the horizon
    np.testing.assert_allclose(hand.episode_reward, hand.outcome["return"] / t.horizon)


def test_reproducible_bit_for_bit_and_common_random_numbers():
    t = task(horizon=80)
    orderings = np.array([ll.HAND_DESIGNED, (3, 1, 0, 2, 4)])
    a = t.run(orderings, np.array([11, 11]))
    b = ll.LunarLanderTask(horizon=80).run(orderings, np.array([11, 11]))
    for name in ("episode_reward", "active", "controlling", "reward", "n_steps"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.active[0, 0], a.active[1, 0])  # the same start under both orderings


def test_meta_env_and_a_learner_run_on_it():
    env = gym.make("ppssa/ArchitectureSelection-v0", task="lunar_lander", horizon=120)
    learner = ppssa_learners.make("fo", n_behaviors=5, seed=0)
    env.reset(seed=0)
    for _ in range(3):
        ordering = learner.propose()
        _, reward, terminated, _, info = env.step(env.unwrapped.encode_ordering(ordering))
        learner.learn(ordering, reward, info)
    assert terminated and set(info) >= {"success", "failed", "return", "trace"}
    assert info["trace"].active.shape[1:] == (1, 5)
    assert len(info["trace"].reward) + len(info["trace"].lost_reward) == 120


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"horizon must be an integer in \[1, 1000\]"):
        ll.LunarLanderParams(horizon=2000)
    with pytest.raises(ValueError, match="brake_gain must be a finite number >= 0"):
        ll.LunarLanderParams(brake_gain=-1.0)
    with pytest.raises(ValueError, match=r"unknown LunarLander parameter\(s\) \['gravity'\]"):
        ll.LunarLanderTask(gravity=-5)


def test_missing_box2d_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_box2d(name, *args, **kwargs):
        if name == "Box2D":
            raise ImportError("No module named 'Box2D'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_box2d)
    with pytest.raises(ImportError, match=r"pip install 'ppssa\[box2d\]'"):
        ll.LunarLanderTask()


def test_rank_cli_on_a_short_horizon(tmp_path, capsys):
    out = tmp_path / "rank"
    assert cli(["rank", "--task", "lunar_lander", "--episodes", "2", "--horizon", "40", "--out", str(out),
                "--no-progress"]) == 0
    summary = json.loads((out / "rank.json").read_text())
    assert summary["task"] == "lunar_lander" and summary["n_orderings"] == 120 and summary["params"]["horizon"] == 40
    assert summary["checks"]["hand_designed"]["ordering"] == "cut_engines>steer>brake>level>drift"
    header = (out / "rank.csv").read_text().splitlines()[0]
    assert header.startswith("rank,ordering,index,value,ci95,diff_to_best,diff_ci95,in_top_class,") and "success_rate" in header
    assert "Exhaustive ranking of the `lunar_lander` orderings" in (out / "rank.md").read_text()
    # a second run (--force: the folder holds the first one's results) loads the oracle from the cache
    assert cli(["rank", "--task", "lunar_lander", "--episodes", "2", "--horizon", "40", "--out", str(out),
                "--no-progress", "--force"]) == 0
    assert json.loads((out / "rank.json").read_text())["from_cache"] is True
    assert cli(["rank", "--task", "lunar_lander", "--delta-z", "0.1", "--out", str(out), "--force"]) == 2
    assert "--delta-z set lifting parameters" in capsys.readouterr().err

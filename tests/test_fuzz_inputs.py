"""Bad inputs at every public entry point: a clear error naming the value, or a correct result.

A table of cases, each the reproducer of a class of bad input of issue 20 (the number in its
id), run through the public API or the CLI as a user would. :func:`classify` puts each outcome in
the issue's classes: ``clear`` (a ``ValueError``/``TypeError``/CLI error of one line that names
the bad value or argument), ``unclear`` (another exception, a traceback, or a message that does
not name it), ``silent`` (accepted and wrong), ``coerced`` (accepted after converting it),
``lost`` (results or state dropped), or ``correct`` (a valid input with the right result). The
test asserts that every case is ``clear`` or ``correct``; ``python tests/test_fuzz_inputs.py``
prints the counts per class (the figures of the issue's closing note).
"""

from __future__ import annotations

import collections
import contextlib
import copy
import io
import json
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ppssa_learners
from ppssa_envs import LiftingParams, decode, n_orderings, validate_ordering
from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.lifting.task import LiftingTask
from ppssa_envs.synthetic.paper_shapes import SyntheticTask
from ppssa_envs.worlds.lunar_lander import LunarLanderParams
from ppssa_learners.common.loop import episode_seed_table, run_learning

COMPARE = ["compare", "--methods", "random", "--budgets", "3", "--runs", "2", "--horizon", "20",
           "--oracle-episodes", "3", "--no-progress"]


@dataclass
class Case:
    """``call()`` feeds the bad input; ``names``: what a clear error must mention (any of them);
    ``accepted``: the class of the outcome when no error comes (``"silent"``, ``"coerced"``,
    ``"lost"``), or ``check``: a valid input whose result ``check(result)`` must hold."""

    id: str
    call: Callable[[], Any]
    names: tuple[str, ...] = ()
    accepted: str = "silent"
    check: Callable[[Any], bool] | None = None


class CliResult:
    def __init__(self, code: int, err: str) -> None:
        self.code, self.err = code, err


def cli(argv: list[str]) -> CliResult:
    from benchmarks.__main__ import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as stop:  # argparse's own errors
            code = int(stop.code or 0)
    return CliResult(code, err.getvalue())


def classify(case: Case) -> str:
    try:
        result = case.call()
    except (ValueError, TypeError) as error:
        text = str(error)
        return "clear" if "\n" not in text.strip() and any(n in text for n in case.names) else "unclear"
    except Exception:  # noqa: BLE001 - anything else (inside numpy, Python, a MemoryError) is unclear
        return "unclear"
    if isinstance(result, CliResult):
        if result.code == 0:
            if case.check is not None:
                return "correct" if case.check(result) else case.accepted
            return case.accepted
        one_line = result.err.strip().count("\n") == 0 or result.err.strip().startswith("usage:")
        named = any(n in result.err.strip().splitlines()[-1] for n in case.names) if result.err.strip() else False
        return "clear" if one_line and named and "Traceback" not in result.err else "unclear"
    if case.check is not None:
        try:
            return "correct" if case.check(result) else case.accepted
        except Exception:  # noqa: BLE001
            return "unclear"
    return case.accepted


# --------------------------------------------------------------------------- fixtures built once
_CACHE: dict[str, Any] = {}


def _cartpole(reward_at: dict[int, float] | None = None) -> BehaviorTask:
    """CartPole with three behaviours; ``reward_at``: steps at which the env's reward is replaced."""

    class Rewards(gym.Wrapper):
        def reset(self, **kwargs):
            self.t = 0
            return self.env.reset(**kwargs)

        def step(self, action):
            observation, reward, terminated, truncated, info = self.env.step(action)
            reward = (reward_at or {}).get(self.t, reward)
            self.t += 1
            return observation, reward, terminated, truncated, info

    behaviours = [Behavior("left", lambda o: True, lambda o: 0), Behavior("right", lambda o: o[2] > 0, lambda o: 1),
                  Behavior("hold", lambda o: abs(o[3]) < 0.1, lambda o: 0)]
    return BehaviorTask(lambda: Rewards(gym.make("CartPole-v1")), behaviours, horizon=6)


def _trained(name: str, **options) -> Any:
    key = f"{name}{sorted(options.items())}"
    if key not in _CACHE:
        learner = ppssa_learners.make(name, n_behaviors=5, seed=1, **options)
        run_learning(LiftingTask(horizon=30), [learner], episode_seed_table(0, 1, 6))
        _CACHE[key] = learner
    return copy.deepcopy(_CACHE[key])


def _load_damaged(name: str, key: str, value: Any, **options) -> Any:
    learner = _trained(name, **options)
    state = learner.state_dict()
    state[key] = value(state[key]) if callable(value) else value
    learner.load_state_dict(state)
    return learner


def _reloaded_greedy(name: str) -> bool:
    learner = _trained(name)
    fresh = ppssa_learners.make(name, n_behaviors=5, seed=77)
    fresh.load_state_dict(learner.state_dict())
    return fresh.greedy() == learner.greedy()


def _compare_folder(tmp: Path) -> Path:
    if "compare" not in _CACHE:
        out = tmp / "compare-done"
        assert cli([*COMPARE, "--out", str(out), "--cache-dir", str(tmp / "cache")]).code == 0
        _CACHE["compare"] = out
    return _CACHE["compare"]


def _resume_damaged_ledger(tmp: Path, name: str, damage: Callable[[list[dict]], None]) -> CliResult:
    out = tmp / f"ledger-{name}"
    shutil.copytree(_compare_folder(tmp), out)
    lines = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    damage(lines)
    (out / "progress.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return cli([*COMPARE, "--out", str(out), "--cache-dir", str(tmp / "cache"), "--resume"])


def _set(mapping: dict, key: str, value: Any) -> None:
    mapping[key] = value


# --------------------------------------------------------------------------- the table
def cases(tmp: Path) -> list[Case]:
    table = [
        # 12. counts that are not integers, strings and bools for numbers: refused, never converted
        *[Case(f"12-make-{n}-n_behaviors={v!r}", lambda n=n, v=v: ppssa_learners.make(n, n_behaviors=v, seed=0),
               ("n_behaviors", repr(v)), "coerced")
          for n in ("zo", "fo", "trace", "ucb1", "random-search") for v in (5.7, 5.0, True, "5")],
        Case("12-make-zo-n_layers=3.0", lambda: ppssa_learners.make("zo", n_behaviors=5, n_layers=3.0), ("n_layers",),
             "coerced"),
        *[Case(f"12-make-ucb1-seed={v!r}", lambda v=v: ppssa_learners.make("ucb1", n_behaviors=4, seed=v), ("seed",),
               "coerced") for v in (1.5, True, "3", -1, 2**63)],
        Case("12-egreedy-epsilon-str", lambda: ppssa_learners.make("egreedy", n_behaviors=4, epsilon="0.1"), ("epsilon",),
             "coerced"),
        Case("12-egreedy-epsilon-bool", lambda: ppssa_learners.make("egreedy", n_behaviors=4, epsilon=True),
             ("epsilon",), "coerced"),
        Case("12-thompson-prior_std-str", lambda: ppssa_learners.make("thompson", n_behaviors=4, prior_std="1"),
             ("prior_std",), "coerced"),
        Case("12-trace-guard-1", lambda: ppssa_learners.make("trace", n_behaviors=4, guard=1), ("guard",), "coerced"),
        Case("12-trace-scale-str", lambda: ppssa_learners.make("trace", n_behaviors=4, thompson_scale="1"),
             ("thompson_scale",), "coerced"),
        Case("12-zo-alpha0-str", lambda: ppssa_learners.make("zo", n_behaviors=4, alpha0="0.1"), ("alpha0",), "coerced"),
        *[Case(f"12-LiftingParams-{k}={v!r}", lambda k=k, v=v: LiftingParams(**{k: v}), (k,), "coerced")
          for k, v in (("horizon", 5.0), ("horizon", True), ("horizon", "5"), ("delta_z", "0.2"), ("delta_z", True),
                       ("mass_range", ("1", 2.0)), ("mass_range", (True, 2.0)), ("hurry_up_literal", 1),
                       ("tau0", "4"))],
        Case("13-LiftingParams-horizon=10**12", lambda: LiftingParams(horizon=10**12), ("horizon", str(10**12))),
        Case("5-LiftingTask-params-dict", lambda: LiftingTask(params={"horizon": 5}), ("dict",), "coerced"),
        Case("5-LiftingParams.replace-unknown", lambda: LiftingParams().replace(bogus=1), ("bogus",)),
        Case("5-LunarLanderParams.replace-unknown", lambda: LunarLanderParams().replace(bogus=1), ("bogus",)),
        *[Case(f"12-LunarLanderParams-{k}={v!r}", lambda k=k, v=v: LunarLanderParams(**{k: v}), (k,), "coerced")
          for k, v in (("horizon", 5.0), ("brake_gain", "0.5"), ("steer_x", True))],
        *[Case(f"12-SyntheticTask-{k}={v!r}", lambda k=k, v=v: SyntheticTask(**{k: v}), (k,), "coerced")
          for k, v in (("n_behaviors", 5.0), ("horizon", "5"), ("noise", "0.5"), ("robots", True))],
        Case("12-validate_ordering-float", lambda: validate_ordering([0.0, 1, 2], 3), ("0.0",), "coerced"),
        Case("12-validate_ordering-bool", lambda: validate_ordering([True, 0, 2], 3), ("True",), "coerced"),
        Case("12-decode-float", lambda: decode(1.0, 3), ("1.0",), "coerced"),
        Case("12-n_orderings-float", lambda: n_orderings(5.0), ("5.0",), "coerced"),
        Case("12-episode_seed_table-float-seed", lambda: episode_seed_table(1.5, 1, 2), ("1.5",), "coerced"),
        Case("12-episode_seed_table-bool-runs", lambda: episode_seed_table(0, True, 2), ("n_runs",), "coerced"),
        Case("12-LiftingTask.run-float-orderings",
             lambda: LiftingTask(horizon=5).run(np.array([[0.5, 1, 2, 3, 4]]), np.array([0])), ("0.5", "integer"),
             "coerced"),
        # 11. a user's env is not trusted
        Case("11-BehaviorTask-seed-2**63", lambda: _cartpole().run(np.array([[0, 1, 2]]), [2**63], record="none"),
             check=lambda batch: np.isfinite(batch.episode_reward).all()),
        Case("11-BehaviorTask-seed-2**64", lambda: _cartpole().run(np.array([[0, 1, 2]]), [2**64]), (str(2**64),)),
        Case("11-BehaviorTask-seed-negative", lambda: _cartpole().run(np.array([[0, 1, 2]]), [-1]), ("-1",)),
        Case("11-BehaviorTask-seed-float", lambda: _cartpole().run(np.array([[0, 1, 2]]), [1.5]), ("1.5",), "coerced"),
        Case("11-BehaviorTask-repeated-ordering", lambda: _cartpole().run(np.array([[0, 0, 1]]), [0]), ("(0, 0, 1)",)),
        Case("11-BehaviorTask-float-ordering", lambda: _cartpole().run(np.array([[0.7, 1, 2]]), [0]), ("float",),
             "coerced"),
        Case("11-BehaviorTask-nan-reward", lambda: _cartpole({2: float("nan")}).run(np.array([[0, 1, 2]]), [0]),
             ("step 2",)),
        Case("11-BehaviorTask-inf-reward", lambda: _cartpole({0: float("inf")}).run(np.array([[0, 1, 2]]), [0]),
             ("step 0",)),
        Case("11-BehaviorTask-lost_step_reward-str",
             lambda: BehaviorTask("CartPole-v1", [Behavior("a", lambda o: True, lambda o: 0)], horizon=3,
                                  lost_step_reward="1"), ("lost_step_reward",), "coerced"),
        # 5. the trace learner's state (and every learner's: tests/test_state_validation.py)
        Case("5-trace-group_moments-nan", lambda: _load_damaged("trace", "group_moments", lambda v: v * np.nan),
             ("group_moments",)),
        Case("5-trace-group_keys-garbage", lambda: _load_damaged("trace", "group_keys", [["a", "b"]]), ("group_keys",)),
        Case("5-trace-group_keys-repeated", lambda: _load_damaged("trace", "group_keys", lambda v: [v[0]] * len(v)),
             ("group_keys",)),
        Case("5-trace-greedy-garbage", lambda: _load_damaged("trace", "greedy", "x"), ("greedy",)),
        Case("5-trace-greedy_valid-garbage", lambda: _load_damaged("trace", "greedy_valid", "yes"), ("greedy_valid",)),
        Case("5-trace-group_agrees-shape", lambda: _load_damaged("trace", "group_agrees", lambda v: v[:, :3]),
             ("group_agrees",)),
        Case("5-trace-seen_groups-out-of-range",
             lambda: _load_damaged("trace", "seen_groups", lambda v: v + 99, search="local"), ("seen_groups",)),
        Case("5-trace-seen_patterns-ints",
             lambda: _load_damaged("trace", "seen_patterns", lambda v: v.astype(int) * 3, search="local"),
             ("seen_patterns",), "coerced"),
        Case("5-zo-options-missing-key", lambda: _load_damaged("zo", "options", lambda o: {k: v for k, v in o.items()
                                                                                             if k != "alpha0"}),
             ("alpha0",)),
        Case("5-stats-float-counts", lambda: _load_damaged(
            "fo", "stats", lambda s: {**s, "layer_counts": s["layer_counts"] + 0.5}), ("layer_counts",), "coerced"),
        Case("12-random-search-state-keeps-its-best", lambda: _reloaded_greedy("random-search"), accepted="lost",
             check=bool),
        # 4, 8: the CLI
        # a --task-arg for lifting is used (not dropped): the run's recorded configuration has it
        Case("4-compare-task-arg-for-lifting", lambda: cli([*COMPARE, "--task-arg", "horizon=5", "--out",
                                                            str(tmp / "c4"), "--cache-dir", str(tmp / "cache")]),
             ("horizon",), check=lambda result: '"horizon": 5' in (tmp / "c4" / "progress.jsonl").read_text()),
        Case("4-compare-task-arg-unknown", lambda: cli([*COMPARE, "--task", "synthetic", "--task-arg", "bogus=1",
                                                        "--out", str(tmp / "c4b"), "--cache-dir", str(tmp / "cache")]),
             ("bogus",)),
        Case("2-synthetic-noise-nan", lambda: cli(["synthetic", "--noise", "nan", "--out", str(tmp / "s")]), ("nan",)),
        Case("2-compare-delta-z-inf", lambda: cli([*COMPARE, "--delta-z", "inf", "--out", str(tmp / "c2")]),
             ("--delta-z",)),
        Case("2-rank-seed-2**64", lambda: cli(["rank", "--seed", str(2**64), "--out", str(tmp / "r")]), ("--seed",)),
        Case("8-ledger-wall_s-empty", lambda: _resume_damaged_ledger(tmp, "empty", lambda lines: _set(
            lines[1], "wall_s", {})), ("progress.jsonl",)),
        Case("8-ledger-wall_s-string", lambda: _resume_damaged_ledger(tmp, "string", lambda lines: _set(
            lines[1], "wall_s", {"3": "x"})), ("progress.jsonl",)),
        Case("8-ledger-header-config-list", lambda: _resume_damaged_ledger(tmp, "header", lambda lines: _set(
            lines[0], "config", [1])), ("progress.jsonl",)),
    ]
    return table


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return {case.id: case for case in cases(tmp_path_factory.mktemp("fuzz"))}


CASE_IDS = [case.id for case in cases(Path("/nonexistent"))]


@pytest.mark.parametrize("case_id", CASE_IDS)
def test_bad_input_gets_a_clear_error_or_a_correct_result(table, case_id):
    assert classify(table[case_id]) in ("clear", "correct")


def tally(tmp: Path) -> collections.Counter:
    """The classes of every case (run from a checkout: ``python tests/test_fuzz_inputs.py``)."""
    return collections.Counter(classify(case) for case in cases(tmp))


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        found = {case.id: classify(case) for case in cases(Path(folder))}
    for case_id, outcome in found.items():
        print(f"{outcome:8} {case_id}")
    print(dict(collections.Counter(found.values())), f"of {len(found)} cases", file=sys.stderr)

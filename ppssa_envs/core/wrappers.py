"""Reward-transform wrappers: the same task with every step reward shifted or scaled.

A learner's results should not depend on the reward's origin or unit (``docs/worlds.md``,
"Reward transforms"). These wrappers make the worlds that test it:

* :class:`ShiftedTask` adds a constant ``shift`` to **every** step reward: the steps that ran,
  every robot's, and each step lost after an early end. The episode reward (the mean per-step
  reward over the horizon, ``V_T`` (4)) therefore moves by exactly ``shift`` for every ordering,
  so no ordering's rank changes. (A learner that credits step rewards to table entries sees
  more: an entry that is never credited — a layer below an always-active behaviour — keeps its
  initial value while the credited ones move; where one behaviour is always active every step
  is credited to some entry, and a shift-invariant rule then picks the same ordering.)
* :class:`ScaledTask` multiplies every step reward by ``scale > 0``: the episode reward and every
  exact value scale by ``scale``; ranks do not change.

Both keep the episodes themselves (activations, controlling layers, seeds, lengths) unchanged,
as :class:`~ppssa_envs.core.task.RelabelledTask` keeps them under a renumbering. The exact
values of a task that has them (``value``, ``best``, ``random_value``, ``exact_values``) are
transformed the same way; the per-episode outcome ``expected_reward`` (an expectation of the
episode reward) too; every other outcome (``success``, the env's own ``return``, ...) and every
other attribute (``horizon``, ``hand_designed``, ``oracle_episodes``,
``controlling_sequence_reward``, ...) is the inner task's.

Convention for suites: a world "with a constant added to every step reward" is
``ShiftedTask(make_task(name, **kwargs), shift)``; wrappers nest
(``ShiftedTask(ScaledTask(task, 2.0), -1.0)`` is ``2 r - 1``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

from ppssa_envs.core.task import EpisodeBatch, Task
from ppssa_envs.core.validation import check_number

__all__ = ["RewardTransformTask", "ShiftedTask", "ScaledTask"]

#: the inner task's methods whose results are values of orderings, transformed by the wrapper
_VALUE_METHODS = ("value", "value_by_patterns", "random_value", "exact_values", "best")
#: per-episode outcomes that are expectations of the episode reward
_REWARD_OUTCOMES = ("expected_reward",)


class RewardTransformTask:
    """``task`` with every step reward ``r`` replaced by ``scale * r + shift`` (base of the two
    wrappers; use :class:`ShiftedTask` or :class:`ScaledTask`)."""

    def __init__(self, task: Task, *, scale: float = 1.0, shift: float = 0.0) -> None:
        if not hasattr(task, "run") or not hasattr(task, "n_behaviors"):
            raise TypeError(f"task must be a Task (with run() and n_behaviors), got {type(task).__name__}")
        self.task = task
        self.scale = check_number("scale (a positive factor: a non-positive one changes the ranks)", scale, 0.0,
                                  low_open=True)
        self.shift = check_number("shift", shift)
        self.n_behaviors, self.n_robots = task.n_behaviors, task.n_robots
        self.behavior_names = tuple(task.behavior_names)
        self.name = f"{task.name}[{self._label()}]"

    def _label(self) -> str:
        return f"{self.scale:g}r+{self.shift:g}"

    def transform(self, values: Any) -> Any:
        """``scale * values + shift`` (an array or a number)."""
        return self.scale * values + self.shift

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        batch = self.task.run(orderings, seeds, record=record)
        outcome = {key: (self.transform(value) if key in _REWARD_OUTCOMES else value)
                   for key, value in batch.outcome.items()}
        # the task's own batch type and extra results (e.g. lifting's trajectories) are kept
        transformed = dataclasses.replace(
            batch, episode_reward=self.transform(batch.episode_reward),
            reward=None if batch.reward is None else self.transform(batch.reward),
            lost_reward=None if batch.lost_reward is None else self.transform(batch.lost_reward))
        transformed.outcome = outcome
        return transformed

    def config(self) -> dict[str, Any]:
        config = dict(self.task.config())
        config["reward_scale_factor"] = config.get("reward_scale_factor", 1.0) * self.scale
        config["reward_shift"] = config.get("reward_shift", 0.0) * self.scale + self.shift
        return config

    def source_modules(self) -> tuple[str, ...]:
        inner = (self.task.source_modules() if hasattr(self.task, "source_modules")
                 else (type(self.task).__module__,))
        return tuple(sorted({*inner, __name__}))

    def __getattr__(self, name: str) -> Any:
        # only reached for attributes not set here: the inner task's, value methods transformed
        if name == "task":  # not set yet (during unpickling): no recursion
            raise AttributeError(name)
        attribute = getattr(self.task, name)
        if name in _VALUE_METHODS and callable(attribute):
            return self._transformed(attribute)
        return attribute

    def _transformed(self, method: Callable[..., Any]) -> Callable[..., Any]:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            result = method(*args, **kwargs)
            if isinstance(result, tuple):  # (ordering, value) from best(), (orderings, values) from exact_values()
                return (*result[:-1], self._values(result[-1]))
            return self._values(result)

        wrapped.__doc__ = method.__doc__
        return wrapped

    def _values(self, values: Any) -> Any:
        if np.ndim(values) == 0:
            return float(self.transform(float(values)))
        return self.transform(np.asarray(values, dtype=np.float64))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.task!r}, {self._label()})"


class ShiftedTask(RewardTransformTask):
    """``task`` with the constant ``shift`` added to every step reward (module docstring)."""

    def __init__(self, task: Task, shift: float) -> None:
        super().__init__(task, shift=shift)

    def _label(self) -> str:
        return f"shift={self.shift:g}"


class ScaledTask(RewardTransformTask):
    """``task`` with every step reward multiplied by ``scale > 0`` (module docstring)."""

    def __init__(self, task: Task, scale: float) -> None:
        super().__init__(task, scale=scale)

    def _label(self) -> str:
        return f"scale={self.scale:g}"

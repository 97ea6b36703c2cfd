"""Tasks the architecture-selection meta-environment can run, behind one small interface.

A task runs a batch of whole episodes, episode ``b`` under ordering ``orderings[b]`` from episode
seed ``seeds[b]``, and returns an :class:`EpisodeBatch`: the per-step trace
(:class:`~ppssa_envs.core.trace.Trace`, ``docs/design.md`` §2) plus per-episode results.
:data:`TASKS` (a :class:`~ppssa_envs.core.registry.Registry`) maps names (``task="lifting"``) to
factories; outside code adds one with :func:`register_task`, which refuses a taken name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from ppssa_envs.core.registry import Registry
from ppssa_envs.core.trace import Trace

__all__ = ["INFO_KEYS", "EpisodeBatch", "outcome_schema_of", "Task", "RelabelledTask", "TASKS", "make_task", "register_task"]


#: the keys every episode's ``info`` has (:meth:`EpisodeBatch.info`), besides the task's outcomes,
#: the ``trace`` when it was recorded, and ``episode_seed`` / ``action`` where the caller gives them
INFO_KEYS = ("architecture", "episode_reward", "n_steps")


@dataclass
class EpisodeBatch:
    """A batch of ``B`` finished episodes: what every task's :meth:`Task.run` returns.

    A task with more results of its own returns a subclass with them as further fields (the
    lifting simulator's :class:`~ppssa_envs.lifting.simulator.LiftingEpisodes`), so one object
    goes from the simulator to the learners' :class:`~ppssa_envs.core.trace.Trace`.

    Attributes:
        orderings: (B, robots, m) ordering of every robot, top layer first.
        episode_reward: (B,) the team's mean per-step reward over the horizon, ``V_T`` (4).
        n_steps: (B,) steps actually run (a failed episode stops early).
        active: (B, H, robots, n) bool, or None when not recorded.
        controlling, next_active: (B, H, robots) int layer indices (-1 none), or None.
        reward: (B, H, robots) per-step per-robot reward of the steps that ran.
        outcome: per-episode arrays ``(B, ...)`` reported in ``info`` (``success``, ``failed``,
            ...), as the task's outcome schema declares them.
        lost_reward: (B, H) reward of each step lost after an early end (the same for every robot;
            counted in ``episode_reward``), or None for a task whose episodes never end early.
    """

    orderings: np.ndarray
    episode_reward: np.ndarray
    n_steps: np.ndarray
    active: np.ndarray | None
    controlling: np.ndarray | None
    next_active: np.ndarray | None
    reward: np.ndarray
    outcome: dict[str, np.ndarray] = field(default_factory=dict)
    lost_reward: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.episode_reward.shape[0])

    @classmethod
    def placeholder(cls, batch: int, n_robots: int, n_behaviors: int, n_layers: int,
                    outcome_schema: dict[str, tuple[Any, tuple[int, ...]]], record_trace: bool = True) -> "EpisodeBatch":
        """``batch`` "no episode yet" entries: orderings of -1s, zero rewards, 0 steps (an empty
        trace when ``record_trace``), zero outcomes of the schema's dtypes and shapes (name ->
        ``(dtype, shape of one episode's value)``). Its :meth:`info` is a reset info with the
        step info's keys and types."""
        empty = np.zeros((batch, 0, n_robots), dtype=np.int64)
        return cls(
            orderings=np.full((batch, n_robots, n_layers), -1, dtype=np.int64),
            episode_reward=np.zeros(batch), n_steps=np.zeros(batch, dtype=np.int64),
            active=np.zeros((batch, 0, n_robots, n_behaviors), dtype=bool) if record_trace else None,
            controlling=empty if record_trace else None, next_active=empty if record_trace else None,
            reward=np.zeros((batch, 0, n_robots)), lost_reward=np.zeros((batch, 0)),
            outcome={name: np.zeros((batch, *shape), dtype=dtype) for name, (dtype, shape) in outcome_schema.items()},
        )

    def trace(self, b: int) -> Trace:
        """The :class:`~ppssa_envs.core.trace.Trace` of episode ``b`` over the steps it ran (robot 0's
        ordering; per-robot orderings: see :meth:`Trace.robot`). ``lost_reward`` holds the reward
        of each step lost after an early end (empty when the episode ran to the horizon)."""
        if self.active is None:
            raise ValueError("this batch was run without recording the trace")
        t = int(self.n_steps[b])
        lost = self.lost_reward[b, t:] if self.lost_reward is not None else np.zeros(0)
        return Trace.from_arrays(self.orderings[b, 0], self.active[b, :t], self.controlling[b, :t],
                                 self.next_active[b, :t], self.reward[b, :t], lost, check=False)

    def info(self, b: int | None = None, episode_seed: Any = None, action: Any = None) -> dict[str, Any]:
        """The ``info`` of episode ``b``, as the meta-environment hands it to learners, or with
        ``b=None`` every episode's at once, batched as Gymnasium's vector envs batch infos.

        Keys (:data:`INFO_KEYS` first): ``architecture`` (robot 0's ordering: a tuple, or a
        ``(B, m)`` array), ``episode_reward`` (a float, or ``(B,)``), ``n_steps`` (an int, or
        ``(B,)``), the ``trace`` when recorded (a :class:`~ppssa_envs.core.trace.Trace`, or an
        object array of ``B``), the task's ``outcome`` entries (a Python scalar or an array
        copy; batched ``(B, ...)``), and ``episode_seed`` / ``action`` when given (an int, or an
        array of ``B``)."""
        whole = b is None
        info: dict[str, Any] = {}
        if action is not None:
            info["action"] = np.asarray(action).copy() if whole else int(action)
        if whole:
            info["architecture"] = self.orderings[:, 0].copy()
            info["episode_reward"] = self.episode_reward.copy()
            info["n_steps"] = self.n_steps.copy()
        else:
            info["architecture"] = tuple(int(x) for x in self.orderings[b, 0])
            info["episode_reward"] = float(self.episode_reward[b])
            info["n_steps"] = int(self.n_steps[b])
        if episode_seed is not None:
            info["episode_seed"] = np.asarray(episode_seed).copy() if whole else int(episode_seed)
        if self.active is not None:
            if whole:  # one Trace per episode, as SyncVectorEnv would batch them
                info["trace"] = np.empty(len(self), dtype=object)
                info["trace"][:] = [self.trace(row) for row in range(len(self))]
            else:
                info["trace"] = self.trace(b)
        for key, values in self.outcome.items():
            if whole:
                info[key] = values.copy()
            else:
                value = values[b]
                info[key] = value.copy() if isinstance(value, np.ndarray) else value.item()
        return info


def outcome_schema_of(batch: EpisodeBatch) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """The outcome schema (name -> ``(dtype, shape of one episode's value)``) a batch shows."""
    return {key: (values.dtype.type, tuple(values.shape[1:])) for key, values in batch.outcome.items()}


class Task(Protocol):
    name: str
    n_behaviors: int
    behavior_names: tuple[str, ...]
    n_robots: int

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch: ...

    def config(self) -> dict[str, Any]: ...


class RelabelledTask:
    """``task`` with its behaviours renumbered: behaviour ``k`` here is ``task``'s behaviour
    ``permutation[k]``.

    Orderings given to :meth:`run` and the orderings and activations it returns are in the new
    numbering; the episodes are the same. A learner's results must not depend on how the
    behaviours happen to be numbered (``docs/design.md`` §5): run it on a relabelled task, map
    its orderings back with :meth:`to_original`, and compare (``tests/test_relabelling.py``).
    """

    def __init__(self, task: Task, permutation: Any) -> None:
        permutation = np.asarray(permutation, dtype=np.int64)
        if sorted(permutation.tolist()) != list(range(task.n_behaviors)):
            raise ValueError(f"permutation must be a permutation of range({task.n_behaviors}), got {permutation.tolist()}")
        self.task, self.permutation = task, permutation
        self.inverse = np.argsort(permutation)
        self.name = f"{task.name}[relabelled]"
        self.n_behaviors, self.n_robots = task.n_behaviors, task.n_robots
        self.behavior_names = tuple(task.behavior_names[j] for j in permutation)

    def to_original(self, orderings: Any) -> np.ndarray:
        """Orderings in the new numbering -> the same orderings in ``task``'s numbering."""
        return self.permutation[np.asarray(orderings, dtype=np.int64)]

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        batch = self.task.run(self.to_original(orderings), seeds, record=record)
        # the task's own batch type and extra results are kept; only the numbering changes
        return dataclasses.replace(
            batch, orderings=self.inverse[batch.orderings],
            active=None if batch.active is None else batch.active[..., self.permutation])

    def config(self) -> dict[str, Any]:
        return {**self.task.config(), "relabelling": self.permutation.tolist()}


#: task name -> factory (``task="lifting"``); outside packages may add theirs through the
#: entry-point group ``ppssa.tasks``
TASKS: Registry[Callable[..., Task]] = Registry("task", entry_point_group="ppssa.tasks")


def register_task(name: str, factory: Callable[..., Task]) -> None:
    """Make ``task=name`` available to the meta-environment; a taken name is refused."""
    TASKS.register(name, factory)


def make_task(name: str, **kwargs: Any) -> Task:
    """The task registered as ``name``, made with ``kwargs``; unknown names list the known ones."""
    if not isinstance(name, str):
        raise ValueError(f"task must be a registered task name or a Task object, got {name!r}")
    return TASKS.get(name)(**kwargs)

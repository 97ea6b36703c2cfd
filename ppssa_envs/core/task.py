"""Tasks the architecture-selection meta-environment can run, behind one base class.

:class:`Task` declares every hook the meta-environment and the benchmark commands use, with its
default (names, hand-designed ordering, calibration groups, outcome schema, oracle defaults,
cache-key sources). A task runs a batch of whole episodes, episode ``b`` under ordering ``orderings[b]`` from episode
seed ``seeds[b]``, and returns an :class:`EpisodeBatch`: the per-step trace
(:class:`~ppssa_envs.core.trace.Trace`, ``docs/design.md`` §2) plus per-episode results.
:data:`TASKS` (a :class:`~ppssa_envs.core.registry.Registry`) maps names (``task="lifting"``) to
factories; outside code adds one with :func:`register_task`, which refuses a taken name.

A task can also be named where it lives, with no registration and no package, in every place
that takes a task name (:func:`make_task`, ``task=`` of the meta-env, ``--task`` of every
command) — Gymnasium's ``"module:attr"`` entry-point convention:

* ``"path/to/mytasks.py:make_task"``: the file is imported from its path (it need not be on
  ``sys.path`` nor in a package; a relative path is read from the current directory);
* ``"mypackage.tasks:make_task"``: an importable module.

``attr`` is called with the task's keyword arguments and returns a task (a
:class:`~ppssa_envs.core.behavior_task.BehaviorTask`, say). An installed package can instead
name its tasks in the entry-point group ``ppssa.tasks`` (``docs/tasks.md``)::

    [project.entry-points."ppssa.tasks"]
    mountaincar = "mytasks:make_task"
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ppssa_envs.core.registry import Registry
from ppssa_envs.core.trace import Trace

__all__ = ["INFO_KEYS", "EpisodeBatch", "OutcomeField", "outcome_schema_of", "Task", "RelabelledTask", "TASKS", "TASK_ENTRY_POINT_GROUP",
           "is_task_reference", "load_task_reference", "make_task", "register_task", "unknown_task_message"]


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

    def info(self, b: int | None = None, episode_seed: Any = None, action: Any = None,
             controlling_sequence_reward: bool | None = None) -> dict[str, Any]:
        """The ``info`` of episode ``b``, as the meta-environment hands it to learners, or with
        ``b=None`` every episode's at once, batched as Gymnasium's vector envs batch infos.

        Keys (:data:`INFO_KEYS` first): ``architecture`` (robot 0's ordering: a tuple, or a
        ``(B, m)`` array), ``episode_reward`` (a float, or ``(B,)``), ``n_steps`` (an int, or
        ``(B,)``), the ``trace`` when recorded (a :class:`~ppssa_envs.core.trace.Trace`, or an
        object array of ``B``), the task's ``outcome`` entries (a Python scalar or an array
        copy; batched ``(B, ...)``), ``episode_seed`` / ``action`` when given (an int, or an
        array of ``B``), and ``controlling_sequence_reward`` when given (the task's declaration,
        :attr:`Task.controlling_sequence_reward`: a bool, or a ``(B,)`` bool array), which tells
        a learner that an episode's reward is what every ordering that hands control to the same
        behaviours would have earned on it."""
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
        if controlling_sequence_reward is not None:
            declared = bool(controlling_sequence_reward)
            info["controlling_sequence_reward"] = np.full(len(self), declared) if whole else declared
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


def outcome_schema_of(batch: EpisodeBatch) -> dict[str, "OutcomeField"]:
    """The outcome schema (name -> :class:`OutcomeField`) a batch shows."""
    return {key: OutcomeField(values.dtype, tuple(values.shape[1:])) for key, values in batch.outcome.items()}


@dataclass(frozen=True)
class OutcomeField:
    """One per-episode outcome a task reports (``EpisodeBatch.outcome[key]`` and the ``info`` key).

    Attributes:
        dtype: the numpy dtype of one episode's value (``bool``, ``np.float64``, ...; kept as a
            ``np.dtype``).
        shape: the shape of one episode's value (``()`` for a number).
        description: what it is, in one line (not compared).
    """

    dtype: Any
    shape: tuple[int, ...] = ()
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        try:
            dtype = np.dtype(self.dtype)
        except TypeError:
            raise ValueError(f"OutcomeField dtype must be a numpy dtype, got {self.dtype!r}") from None
        shape = tuple(self.shape) if isinstance(self.shape, (tuple, list)) else None
        if shape is None or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 0
                                    for n in shape):
            raise ValueError(f"OutcomeField shape must be a tuple of sizes >= 0, got {self.shape!r}")
        object.__setattr__(self, "dtype", dtype)
        object.__setattr__(self, "shape", tuple(int(n) for n in shape))

    def __iter__(self):
        """``dtype, shape = field``: a field reads as the ``(dtype, shape)`` pair it declares."""
        return iter((self.dtype, self.shape))

    def empty(self) -> Any:
        """The value for "no episode yet" (zeros / False), as :meth:`EpisodeBatch.info` hands a
        value of this field: a Python scalar for shape ``()``, else an array."""
        value = np.zeros(self.shape, dtype=np.dtype(self.dtype))
        return value.item() if value.shape == () else value


class Task:
    """What the meta-environment and every benchmark command know about a task: a base class that
    declares every hook they use, with its default.

    A subclass sets the attributes and implements :meth:`run`; every other hook has a default
    that a task overrides where it knows better. ``rank``, the oracle, ``compare`` and the other
    commands of ``python -m benchmarks`` use only these hooks, so a user's task (e.g. a
    :class:`~ppssa_envs.core.behavior_task.BehaviorTask`) takes the same path as the lifting task.

    Attributes:
        name: the task's name (``config()["task"]``, the reports' titles).
        n_behaviors: ``n``, the behaviours the orderings order.
        behavior_names: their ``n`` names, in index order.
        n_robots: robots (agents) per episode, each under the episode's ordering (default 1).
        hand_designed: an ordering (behaviour indices, top layer first) a designer chose, which
            ``rank`` places among all orderings; None (default) when there is none.
        oracle_episodes: default common episodes per ordering of the exhaustive ranking (the
            oracle) of ``rank``, ``compare`` and the suite (default 100).
        benchmark_runs: default learning runs per method of ``compare`` (default 5).
        benchmark_budgets: default budgets (episodes per run) of ``compare`` (default (50, 200)).
        controlling_sequence_reward: True when the reward is a function of the
            controlling-behaviour sequence: two orderings that make the same behaviours control at
            every step earn the same reward (the lifting task, a :class:`BehaviorTask`); False
            (default) when it may depend on more, such as the synthetic first-order shape's
            next-active layer. Learners and checks that rely on the property may read it.
    """

    name: str = "task"
    n_behaviors: int
    behavior_names: tuple[str, ...]
    n_robots: int = 1
    hand_designed: tuple[int, ...] | None = None
    oracle_episodes: int = 100
    benchmark_runs: int = 5
    benchmark_budgets: tuple[int, ...] = (50, 200)
    controlling_sequence_reward: bool = False

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        """Run episode ``b`` under ``orderings[b]`` from episode seed ``seeds[b]``; ``record``:
        ``"full"``, ``"trace"`` (the per-step trace) or ``"none"`` (rewards and outcomes only)."""
        raise NotImplementedError(f"{type(self).__name__} must implement run(orderings, seeds, record)")

    def config(self) -> dict[str, Any]:
        """What determines the task's episodes, JSON-ready (part of the oracle's cache key);
        ``"task"`` holds the name. Default: just the name."""
        return {"task": self.name}

    def source_modules(self) -> tuple[str, ...]:
        """Modules whose source determines the episodes (the oracle's cache is keyed by their
        source). Default: the module of the task's class."""
        return (type(self).__module__,)

    def outcome_schema(self) -> dict[str, OutcomeField]:
        """The per-episode outcomes :meth:`run` reports (``EpisodeBatch.outcome``), key ->
        :class:`OutcomeField`, in the order ``run`` reports them; the meta-environment builds its
        reset ``info`` from it (:meth:`OutcomeField.empty`).

        Default, for a task that does not declare its outcomes: read once from one episode of
        ordering ``0, 1, ..., n-1`` from seed 0 (and kept). A task whose episodes cost much should
        declare them (the built-in tasks do)."""
        schema = self.__dict__.get("_outcome_schema_probe")
        if schema is None:
            batch = self.run(np.array([tuple(range(self.n_behaviors))]), np.array([0]), record="none")
            schema = {key: OutcomeField(np.asarray(value).dtype, np.asarray(value).shape[1:])
                      for key, value in batch.outcome.items()}
            self.__dict__["_outcome_schema_probe"] = schema
        return dict(schema)

    def oracle_outcomes(self, batch: EpisodeBatch) -> dict[str, np.ndarray]:
        """Per-episode numbers ``(B,)`` the oracle averages per ordering (``Ranking.outcomes``,
        the columns of ``rank.csv`` after the top class); a name ending in ``_rate`` holds a
        share in [0, 1]. Default: ``<key>_rate`` for each boolean number of ``batch.outcome``,
        ``mean_<key>`` for each other number, then ``mean_steps`` (the steps run)."""
        values: dict[str, np.ndarray] = {}
        for key, value in batch.outcome.items():
            value = np.asarray(value)
            if value.shape == (len(batch),) and (value.dtype == bool or np.issubdtype(value.dtype, np.number)):
                values[f"{key}_rate" if value.dtype == bool else f"mean_{key}"] = value.astype(np.float64)
        values["mean_steps"] = np.asarray(batch.n_steps, dtype=np.float64)
        return values

    def calibration_groups(self, orderings: np.ndarray) -> dict[str, tuple[str, np.ndarray]]:
        """The task's calibration: groups of orderings (rows of ``orderings``) whose best should
        score clearly below :attr:`hand_designed`, as ``name -> (title, boolean mask)``.

        A task that declares groups states a calibration, which ``rank`` checks (passed /
        FAILED); a task with none (default) gets its hand-designed ordering's rank reported as
        a finding."""
        return {}


class RelabelledTask(Task):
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
        # read with defaults: ``task`` may be a duck-typed task that does not subclass Task
        hand = getattr(task, "hand_designed", None)
        self.hand_designed = None if hand is None else tuple(int(self.inverse[b]) for b in hand)
        for name in ("oracle_episodes", "benchmark_runs", "benchmark_budgets", "controlling_sequence_reward"):
            if hasattr(task, name):
                setattr(self, name, getattr(task, name))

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

    def source_modules(self) -> tuple[str, ...]:
        return tuple(self.task.source_modules()) + (__name__,)

    def outcome_schema(self) -> dict[str, OutcomeField]:
        return self.task.outcome_schema()

    def oracle_outcomes(self, batch: EpisodeBatch) -> dict[str, np.ndarray]:
        return self.task.oracle_outcomes(batch)

    def calibration_groups(self, orderings: np.ndarray) -> dict[str, tuple[str, np.ndarray]]:
        return self.task.calibration_groups(self.to_original(orderings))


#: the entry-point group through which installed packages add tasks (``docs/tasks.md``)
TASK_ENTRY_POINT_GROUP = "ppssa.tasks"
#: how to name a task of one's own, for every "unknown task" message
HOW_TO_ADD_A_TASK = ("name your own task as FILE.py:FACTORY (a plain Python file) or package.module:FACTORY, "
                     f"or install a package that lists it in the entry-point group {TASK_ENTRY_POINT_GROUP!r} "
                     "(docs/tasks.md)")


class _TaskRegistry(Registry):
    """The task registry: registered names, plus ``"FILE.py:attr"`` / ``"module:attr"``
    references (loaded by :func:`load_task_reference`, not registered)."""

    def __contains__(self, name: object) -> bool:
        return super().__contains__(name) or is_task_reference(name)

    def get(self, name: str) -> Callable[..., Task]:
        if not super().__contains__(name):
            if is_task_reference(name):
                return load_task_reference(name)
            raise ValueError(unknown_task_message(name))
        return super().get(name)


#: task name -> factory (``task="lifting"``); outside packages may add theirs through the
#: entry-point group ``ppssa.tasks``
TASKS: Registry[Callable[..., Task]] = _TaskRegistry("task", entry_point_group=TASK_ENTRY_POINT_GROUP)
_LOADED_FILES: dict[Path, Any] = {}  # a task file is imported once per process


def register_task(name: str, factory: Callable[..., Task]) -> None:
    """Make ``task=name`` available to the meta-environment; a taken name is refused."""
    TASKS.register(name, factory)


def unknown_task_message(name: object) -> str:
    """The one-line error for a task name that is neither registered nor a reference."""
    return f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS.names())) or 'none'}; {HOW_TO_ADD_A_TASK}"


def is_task_reference(name: object) -> bool:
    """Whether ``name`` has the form ``"FILE.py:attr"`` or ``"module.path:attr"``."""
    if not isinstance(name, str) or name.count(":") < 1:
        return False
    where, _, attr = name.rpartition(":")
    return bool(where) and attr.isidentifier()


def load_task_reference(reference: str) -> Callable[..., Task]:
    """The factory named by ``"FILE.py:attr"`` (the file imported from its path, once per
    process) or ``"module.path:attr"`` (imported as usual).

    Raises ``ImportError`` naming the reference when the file or module cannot be imported or
    has no ``attr``, ``ValueError`` when ``attr`` is not callable.
    """
    if not is_task_reference(reference):
        raise ValueError(f"a task reference has the form FILE.py:FACTORY or package.module:FACTORY, got {reference!r}")
    where, _, attr = reference.rpartition(":")
    if where.endswith(".py"):
        module = _import_file(Path(where), reference)
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as error:
            raise ImportError(f"task {reference!r}: cannot import module {where!r} ({error})") from error
    try:
        factory = getattr(module, attr)
    except AttributeError:
        raise ImportError(f"task {reference!r}: {where} defines no {attr!r}") from None
    if not callable(factory):
        raise ValueError(f"task {reference!r}: {attr} must be a callable that returns a task, "
                         f"got {type(factory).__name__}")
    return factory


def _import_file(path: Path, reference: str) -> Any:
    path = path.expanduser().resolve()
    if path in _LOADED_FILES:
        return _LOADED_FILES[path]
    if not path.is_file():
        raise ImportError(f"task {reference!r}: no file {str(path)!r}")
    # a private module name per file (the stem alone could shadow an installed module)
    name = f"_ppssa_task_file_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:10]}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look their module up there
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise ImportError(f"task {reference!r}: importing {str(path)!r} failed: "
                          f"{type(error).__name__}: {error}") from error
    _LOADED_FILES[path] = module
    return module


def make_task(name: str, **kwargs: Any) -> Task:
    """The task registered as ``name`` (or named by a ``"FILE.py:attr"`` / ``"module:attr"``
    reference), made with ``kwargs``; unknown names list the known ones and how to add one."""
    if not isinstance(name, str):
        raise ValueError(f"task must be a registered task name, a FILE.py:FACTORY or module:FACTORY reference, "
                         f"or a Task object, got {name!r}")
    return TASKS.get(name)(**kwargs)

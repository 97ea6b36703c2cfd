"""The interface every architecture learner implements."""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import n_orderings, validate_ordering
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import check_array, check_int, check_number, check_seed, is_integer

__all__ = ["Learner"]


class Learner(ABC):
    """An architecture learner: proposes orderings, learns from finished episodes.

    Args:
        n_behaviors: ``n``, the size of the behaviour repertoire.
        n_layers: ``m <= n``, the number of layers (default ``n``).
        seed: seed of the learner's own generator (exploration, tie-breaking).

    A learner is driven episode by episode: ``propose()`` gives the ordering to run next
    (exploration included), ``learn(ordering, reward, info)`` takes the episode's outcome — the
    meta-environment's ``info`` with ``"architecture"`` and ``"trace"`` — and ``greedy()`` is
    the best ordering by current knowledge, without exploration. ``state_dict()`` /
    ``load_state_dict()`` hold everything needed to continue identically; ``save(path)`` /
    ``load(path)`` put it in a portable file (:mod:`ppssa_learners.common.state_file`).
    """

    name: str = "learner"
    #: whether learn() needs info["trace"] (ZO, FO) or only the episode reward (bandits)
    uses_trace: bool = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None) -> None:
        self.n_behaviors = check_int("n_behaviors", n_behaviors, 1)  # 5.7 behaviours is refused, not 5
        self.n_layers = self.n_behaviors if n_layers is None else n_layers
        self.n_orderings = n_orderings(self.n_behaviors, self.n_layers)  # validates m
        self.n_layers = int(self.n_layers)
        if seed is None or is_integer(seed) or isinstance(seed, (bool, np.bool_, float, str)):
            check_seed("seed", seed)  # a sequence of ints (per-robot streams) is numpy's to check
        self.seed = seed
        self.rng = np.random.default_rng(seed)  # an int, None, or a sequence of them (per-robot streams)
        self.episodes = 0  # learn() calls so far

    # ------------------------------------------------------------------ interface
    @abstractmethod
    def propose(self) -> tuple[int, ...]:
        """The ordering for the next episode, exploration included."""

    @abstractmethod
    def greedy(self) -> tuple[int, ...]:
        """The best ordering by current knowledge, without exploration."""

    @abstractmethod
    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any]) -> None:
        """Update from one finished episode run under ``ordering``."""

    # ------------------------------------------------------------------ many runs at once
    #: the methods a class's batched form does the work of: where one of them is no longer the
    #: one the class was defined with (a test's monkeypatch, a replaced method), it acts alone
    batch_methods: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._batch_originals = {name: getattr(cls, name, None) for name in cls.batch_methods}

    def batch_methods_intact(self) -> bool:
        """Whether every method of :attr:`batch_methods` is still the one the class was made with."""
        cls = type(self)
        return all(getattr(cls, name, None) is original for name, original in cls._batch_originals.items())

    def may_batch(self) -> bool:
        """Whether this learner's own class opts into its family's batched form (``batched_form =
        True`` in the class body itself: a subclass inherits the methods, not the opt-in) and
        every :attr:`batch_methods` is intact."""
        return bool(type(self).__dict__.get("batched_form", False)) and self.batch_methods_intact()

    def batch_key(self) -> Any:
        """A hashable key: learners with equal keys can act as one
        :class:`~ppssa_learners.common.batch.LearnerBatch` (:meth:`make_batch`), with results bit
        for bit those of each acting alone; ``None`` (the default): this learner acts alone."""
        return None

    @classmethod
    def make_batch(cls, learners: list["Learner"]) -> Any:
        """The :class:`~ppssa_learners.common.batch.LearnerBatch` of ``learners`` (equal
        :meth:`batch_key`, not ``None``)."""
        raise NotImplementedError(f"{cls.__name__} has no batched form")

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue identically: arrays, counters, the generator's state."""
        return {"name": self.name, "n_behaviors": self.n_behaviors, "n_layers": self.n_layers,
                "episodes": self.episodes, "rng": self.rng.bit_generator.state, **self._arrays()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict`. Everything is validated before anything is
        assigned: a state that is rejected (``ValueError`` naming the field) leaves the learner
        exactly as it was."""
        if not isinstance(state, Mapping):
            raise ValueError(f"a learner state is a mapping from state_dict(), got {type(state).__name__}")
        staged = copy.deepcopy(self)  # load into a copy; adopt it only when all of it passed
        staged._load(state)
        self.__dict__.update(staged.__dict__)

    def save(self, path: str | Path) -> Path:
        """Write :meth:`state_dict` to ``path`` in the portable state-file format (``.npz`` with a
        JSON header, no pickle: :mod:`ppssa_learners.common.state_file`); returns the path written
        (``.npz`` appended when missing). A learner whose state cannot be written that way (the SB3
        learners, Optuna's pickled study) refuses with one line saying why."""
        from ppssa_learners.common.state_file import write_state

        try:
            state = self.state_dict()
        except NotImplementedError as error:
            raise ValueError(f"learner {self.name!r} cannot be saved: {error}") from None
        try:
            return write_state(path, self.name, state)
        except ValueError as error:
            raise ValueError(f"learner {self.name!r} cannot be saved to a portable state file: {error}") from None

    def load(self, path: str | Path) -> None:
        """Continue from a file written by :meth:`save` (through :meth:`load_state_dict`: a
        file that is not a state file, of another learner, or with bad contents is refused with a
        one-line ``ValueError`` and leaves the learner as it was)."""
        from ppssa_learners.common.state_file import read_state

        state = read_state(path, self.name)
        try:
            self.load_state_dict(state)
        except NotImplementedError as error:
            raise ValueError(f"learner {self.name!r} cannot be loaded: {error}") from None
        except ValueError as error:
            raise ValueError(f"{str(path)!r}: {error}") from None

    def _checked_options(self, state: Mapping[str, Any], keys: tuple[str, ...] = ()) -> dict[str, Any]:
        """``state["options"]``, validated as ``__init__`` validates them (a learner is built with
        them and dropped), after checking that ``state`` has ``keys`` and ``"options"``."""
        if "name" in state and state["name"] != self.name:
            raise ValueError(f"state is for learner {state['name']!r}, not {self.name!r}")
        missing = [k for k in ("options", *keys) if k not in state]
        if missing:
            raise ValueError(f"the learner state lacks {missing}")
        options = state["options"]
        if not isinstance(options, dict):
            raise ValueError(f"state['options'] must be a dict of the learner's options, got {options!r}")
        try:
            type(self)(self.n_behaviors, self.n_layers, **options)
        except TypeError as error:
            raise ValueError(f"state['options'] is not this learner's: {error}") from None
        self._check_option_names(options)
        return options

    def _check_option_names(self, options: Mapping[str, Any]) -> None:
        """A saved state names every option the learner has (``options()``), and no other: a
        missing one would silently fall back to its default."""
        own = getattr(self, "options", None)
        if not callable(own):
            return
        missing, unknown = sorted(set(own()) - set(options)), sorted(set(options) - set(own()))
        if missing or unknown:
            raise ValueError(f"state['options'] is not this learner's: missing {missing}, unknown {unknown}")

    def _load(self, state: Mapping[str, Any]) -> None:
        """Validate and apply ``state`` (override: call ``super()._load(state)`` first)."""
        missing = [k for k in ("name", "n_behaviors", "n_layers", "episodes", "rng", *self._arrays()) if k not in state]
        if missing:
            raise ValueError(f"the learner state lacks {missing}")
        if state["name"] != self.name:
            raise ValueError(f"state is for learner {state['name']!r}, not {self.name!r}")
        sizes = (state["n_behaviors"], state["n_layers"])
        if not all(is_integer(x) for x in sizes) or sizes != (self.n_behaviors, self.n_layers):
            raise ValueError(
                f"state is for n={state['n_behaviors']}, m={state['n_layers']}; this learner has "
                f"n={self.n_behaviors}, m={self.n_layers}"
            )
        self.episodes = check_int("state['episodes']", state["episodes"], 0)
        try:
            if not isinstance(state["rng"], Mapping):
                raise TypeError(f"a generator state is a mapping, got {state['rng']!r}")
            self.rng.bit_generator.state = state["rng"]
        except (TypeError, ValueError, KeyError, OverflowError) as error:
            raise ValueError(f"state['rng'] is not a state of this learner's generator: {error}") from None
        for key, value in self._arrays().items():
            if isinstance(value, np.ndarray):
                setattr(self, key, _checked_array(key, state[key], value))
            elif type(state[key]) is type(value):
                setattr(self, key, state[key])
            else:  # no coercion: a str or a float is not a count
                raise ValueError(f"state[{key!r}] must be a {type(value).__name__}, got {state[key]!r}")

    def _arrays(self) -> dict[str, Any]:
        """The learner's own state, by attribute name (override)."""
        return {}


    # ------------------------------------------------------------------ helpers
    def check_ordering(self, ordering: Any) -> tuple[int, ...]:
        return validate_ordering(ordering, self.n_behaviors, self.n_layers)

    def check_episode(self, ordering: Any, reward: Any, info: dict[str, Any] | None) -> tuple[int, ...]:
        """Validate a learn() call: the ordering, a finite reward, an info that matches."""
        ordering = self.check_ordering(ordering)
        check_number("reward", reward)
        if info is not None and "architecture" in info:
            architecture = tuple(int(x) for x in info["architecture"])
            if architecture != ordering:
                raise ValueError(
                    f"learn() was given ordering {ordering} but info['architecture'] is {architecture}: "
                    "the trace belongs to another ordering"
                )
        return ordering

    def episode_trace(self, ordering: tuple[int, ...], info: Any) -> Trace:
        """The :class:`~ppssa_envs.core.trace.Trace` in ``info`` of an episode played under
        ``ordering`` (a checked :meth:`check_episode` ordering), for a learner that reads it; an
        info without one, or a trace of another number of behaviours, is a ``ValueError``."""
        if not isinstance(info, dict) or "trace" not in info:
            raise ValueError("this learner needs info['trace'] (run the meta-env with record_trace=True)")
        trace = Trace.from_mapping(ordering, info["trace"])
        if trace.n_behaviors != self.n_behaviors:
            raise ValueError(f"the trace has {trace.n_behaviors} behaviours, this learner {self.n_behaviors}")
        return trace

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_behaviors={self.n_behaviors}, n_layers={self.n_layers}, seed={self.seed})"


def _checked_array(key: str, loaded: Any, current: np.ndarray) -> np.ndarray:
    """``loaded`` as an array shaped and typed like ``current``, without coercion
    (:func:`~ppssa_envs.core.validation.check_array`): finite, and (integer arrays: counts,
    visits) non-negative; a ``ValueError`` naming ``key`` otherwise."""
    integer = np.issubdtype(current.dtype, np.integer)
    return check_array(f"state[{key!r}]", loaded, current.dtype, current.shape, minimum=0 if integer else None)

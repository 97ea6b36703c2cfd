"""Learners by name, each with what a benchmark needs to know about it.

``ppssa_learners.make("zo", n_behaviors=5, seed=0)`` makes a learner; :func:`spec` says what it
is (:class:`LearnerSpec`: its group, whether it reads the trace, whether it must know its budget
of episodes, which extra it needs, a one-line description). The benchmarks and the docs derive
their method lists from here. Built-in learners register themselves with :func:`register`;
outside packages add theirs through the entry-point group ``ppssa.learners``
(``name = "package.module:LearnerClass"`` in their ``pyproject.toml``). A taken name is refused.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ppssa_envs.core.registry import Registry
from ppssa_learners.common.base import Learner

__all__ = ["LearnerSpec", "LEARNERS", "GROUPS", "EXTRA_INSTALL", "register", "make", "spec", "available",
           "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "ppssa.learners"
#: ``"paper"``: the paper's ZO/FO; ``"trace"``: this project's own trace learners; ``"bandit"``:
#: plain bandits over the orderings; ``"semi-bandit"``: combinatorial semi-bandits from the literature
#: that read the same trace; ``"sb3"`` / ``"optuna"``: library baselines; ``"outside"``: registered
#: by another package.
GROUPS = ("paper", "trace", "bandit", "semi-bandit", "sb3", "optuna", "outside")
#: how to install each optional extra a learner may need
EXTRA_INSTALL = {"sb3": "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu "
                         "(the CPU build) then pip install -e .[sb3]",
                 "optuna": "pip install -e .[optuna]"}


@dataclass(frozen=True)
class LearnerSpec:
    """A registered learner: how to make it and what it is."""

    name: str
    factory: Callable[..., Learner]
    group: str
    uses_trace: bool
    description: str
    needs_budget: bool = False  #: the factory takes ``budget=``, the episodes the run is given
    budget_dependent: bool = False  #: its first ``b`` episodes depend on the budget (DQN's ε schedule)
    extra: str | None = None  #: the optional extra it needs (a key of :data:`EXTRA_INSTALL`)

    def __post_init__(self) -> None:
        if self.group not in GROUPS:
            raise ValueError(f"learner {self.name!r}: group must be one of {GROUPS}, got {self.group!r}")
        if self.extra is not None and self.extra not in EXTRA_INSTALL:
            raise ValueError(f"learner {self.name!r}: extra must be one of {sorted(EXTRA_INSTALL)}, got {self.extra!r}")


def _outside(name: str, factory: Any) -> LearnerSpec:
    doc = (getattr(factory, "__doc__", None) or "").strip().splitlines()
    return LearnerSpec(name, factory, "outside", bool(getattr(factory, "uses_trace", False)),
                       doc[0] if doc else f"learner from an outside package ({factory!r})")


LEARNERS: Registry[LearnerSpec] = Registry("learner", entry_point_group=ENTRY_POINT_GROUP, wrap=_outside)


def register(name: str, factory: Callable[..., Learner] | None = None, *, group: str = "outside",
             uses_trace: bool | None = None, description: str | None = None, needs_budget: bool = False,
             budget_dependent: bool = False, extra: str | None = None):
    """Register a learner class (or factory) under ``name``; usable as a decorator.

    ``uses_trace`` defaults to the class attribute of that name, ``description`` to the first
    line of its docstring.
    """

    def decorate(obj: Callable[..., Learner]) -> Callable[..., Learner]:
        doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
        LEARNERS.register(name, LearnerSpec(
            name, obj, group,
            bool(getattr(obj, "uses_trace", False)) if uses_trace is None else uses_trace,
            description if description is not None else (doc[0] if doc else name),
            needs_budget, budget_dependent, extra))
        return obj

    return decorate(factory) if factory is not None else decorate


def lazy(module: str, attribute: str, **bound: Any) -> Callable[..., Learner]:
    """A factory that imports ``module`` only when a learner is made (for optional extras)."""

    def factory(**options: Any) -> Learner:
        return getattr(importlib.import_module(module), attribute)(**bound, **options)

    factory.__qualname__ = f"lazy({module}:{attribute})"
    return factory


def spec(name: str) -> LearnerSpec:
    """The :class:`LearnerSpec` registered as ``name``; unknown names list the known ones."""
    return LEARNERS.get(name)


def available(group: str | None = None) -> list[str]:
    """Names of the registered learners (of one group), by group (in :data:`GROUPS` order), then
    in registration order."""
    chosen = [(GROUPS.index(s.group), i, name) for i, (name, s) in enumerate(LEARNERS.items())
              if group is None or s.group == group]
    return [name for _, _, name in sorted(chosen)]


def make(name: str, n_behaviors: int, n_layers: int | None = None, seed: int | None = None,
         **options: Any) -> Learner:
    """Create the learner registered as ``name``. Unknown names list the known ones."""
    return spec(name).factory(n_behaviors=n_behaviors, n_layers=n_layers, seed=seed, **options)

"""Learners by name: ``ppssa_learners.make("zo", n_behaviors=5, seed=0)``.

Built-in learners register themselves here; outside packages add theirs through the entry-point
group ``ppssa.learners`` (``name = "package.module:LearnerClass"`` in their ``pyproject.toml``).
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any, Callable

from ppssa_learners.base import Learner

__all__ = ["register", "make", "available", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "ppssa.learners"
_REGISTRY: dict[str, Callable[..., Learner]] = {}
_entry_points_loaded = False


def register(name: str, factory: Callable[..., Learner] | None = None):
    """Register a learner class (or factory) under ``name``; usable as a decorator."""

    def decorate(obj: Callable[..., Learner]) -> Callable[..., Learner]:
        if name in _REGISTRY and _REGISTRY[name] is not obj:
            raise ValueError(f"a learner named {name!r} is already registered ({_REGISTRY[name]!r})")
        _REGISTRY[name] = obj
        return obj

    return decorate(factory) if factory is not None else decorate


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ep.load()


def available() -> list[str]:
    """Names of every registered learner (built-in and from entry points)."""
    _load_entry_points()
    return sorted(_REGISTRY)


def make(name: str, n_behaviors: int, n_layers: int | None = None, seed: int | None = None,
         **options: Any) -> Learner:
    """Create the learner registered as ``name``. Unknown names list the known ones."""
    _load_entry_points()
    if name not in _REGISTRY:
        raise ValueError(f"unknown learner {name!r}; known learners: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](n_behaviors=n_behaviors, n_layers=n_layers, seed=seed, **options)

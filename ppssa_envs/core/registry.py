"""One registry type for everything the project looks up by name: tasks, learners, CLI commands.

A :class:`Registry` maps a name to an entry (a factory, a class, a module path, or a spec object
carrying metadata). Every registry behaves the same way:

* registering a name twice raises ``ValueError`` naming both entries (re-registering an equal
  entry is a no-op, so a module imported twice does no harm);
* looking up an unknown name raises ``ValueError`` listing the known names;
* an entry may be a ``"module:attr"`` string (Gymnasium's entry-point convention): it is imported
  the first time it is looked up, so one table of strings registers everything without importing it;
* optionally, outside packages add entries through an entry-point group, loaded on first use.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Generic, TypeVar

__all__ = ["Registry"]

Entry = TypeVar("Entry")


class Registry(Generic[Entry]):
    """Name -> entry, refusing duplicates.

    Args:
        kind: what the entries are, for error messages (``"task"``, ``"learner"``, ...).
        entry_point_group: an ``importlib.metadata`` entry-point group whose entries are added
            the first time the registry is read (their loaded objects pass through ``wrap``).
        wrap: turns a loaded entry-point object into an entry (default: the object itself).
    """

    def __init__(self, kind: str, entry_point_group: str | None = None,
                 wrap: Callable[[str, object], Entry] | None = None) -> None:
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._wrap = wrap
        self._entries: dict[str, Entry] = {}
        self._entry_points_loaded = entry_point_group is None

    def register(self, name: str, entry: Entry) -> Entry:
        """Add ``entry`` under ``name``; a different (unequal) entry under a taken name is refused."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {self.kind} name must be a non-empty string, got {name!r}")
        if name in self._entries and self._entries[name] != entry and self._resolve(name) != entry:
            raise ValueError(f"a {self.kind} named {name!r} is already registered ({self._entries[name]!r})")
        self._entries[name] = entry
        return entry

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for point in entry_points(group=self.entry_point_group):
            if point.name in self._entries:
                continue  # a built-in of the same name wins; the outside one is not loaded
            loaded = point.load()
            self.register(point.name, self._wrap(point.name, loaded) if self._wrap else loaded)

    def _resolve(self, name: str) -> Entry:
        """The entry of ``name``, a ``"module:attr"`` string imported (and kept) on first use."""
        entry = self._entries[name]
        if isinstance(entry, str) and ":" in entry:
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry

    def get(self, name: str) -> Entry:
        """The entry registered as ``name``; unknown names list the known ones."""
        self._load_entry_points()
        if name not in self._entries:
            known = ", ".join(sorted(self._entries)) or "none"
            raise ValueError(f"unknown {self.kind} {name!r}; known {self.kind}s: {known}")
        return self._resolve(name)

    def names(self) -> list[str]:
        """Every registered name, in registration order."""
        self._load_entry_points()
        return list(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load_entry_points()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def items(self) -> list[tuple[str, Entry]]:
        self._load_entry_points()
        return [(name, self._resolve(name)) for name in list(self._entries)]

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {sorted(self._entries)})"

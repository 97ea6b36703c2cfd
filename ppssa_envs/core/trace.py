"""The arbitration trace: what one episode of a PPSSA team shows a learner.

Every task (lifting, synthetic, a user's own), the PettingZoo controller and the meta-environment
produce a :class:`Trace`; every learner that uses the trace consumes one (``info["trace"]``). It
is what makes hierarchical credit assignment possible (``docs/design.md`` §2).

Over the ``t`` steps an episode ran and its ``r`` robots, for an ordering of ``m`` layers out of
``n`` behaviours:

===============  ===============  ===========================================================
field            shape, dtype     meaning
===============  ===============  ===========================================================
``active``       (t, r, n) bool   every behaviour's activation at the start of the step (all
                                  ``n`` predicates, whether or not the behaviour is in ``T``)
``controlling``  (t, r) int64     the controlling **layer** (``T[layer]`` is the behaviour),
                                  ``-1`` when no layer is active
``next_active``  (t, r) int64     the highest active layer below the controlling one, or ``-1``
``reward``       (t, r) float64   each robot's reward of the step
``lost_reward``  (l,) float64     the reward of each step lost after the episode ended early
                                  (an object that slipped), the same for every robot; empty
                                  when the episode ran to its horizon
===============  ===============  ===========================================================

A ``Trace`` is validated once, where it is made: :meth:`Trace.from_arrays` checks shapes, dtypes,
ranges and that the layers are what arbitration under the ordering gives (use it for a trace
that comes from outside); the project's own simulators build theirs with ``check=False`` (their
arbitration is tested, not re-run per episode). The arrays are read-only views. A ``Trace`` is
a plain object to Gymnasium's vector envs (an entry of an object array), so episodes of
different lengths do not break ``SyncVectorEnv`` / ``AsyncVectorEnv``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import arbitrate

__all__ = ["Trace"]


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.setflags(write=False)
    return view


@dataclass(frozen=True, eq=False)
class Trace:
    """One episode's trace (the table in the module docstring). Make one with :meth:`from_arrays`."""

    ordering: tuple[int, ...]
    active: np.ndarray
    controlling: np.ndarray
    next_active: np.ndarray
    reward: np.ndarray
    lost_reward: np.ndarray

    @classmethod
    def from_arrays(cls, ordering: Sequence[int], active: Any, controlling: Any, next_active: Any,
                    reward: Any, lost_reward: Any = None, *, check: bool = True) -> "Trace":
        """A trace from array-likes; with ``check`` (default) everything is validated, including
        that ``controlling`` / ``next_active`` are the layers arbitration under ``ordering``
        gives for ``active``. ``ValueError`` names the field and what was expected."""
        ordering = tuple(int(x) for x in ordering)
        arrays = {
            "active": np.asarray(active, dtype=bool),
            "controlling": np.asarray(controlling, dtype=np.int64),
            "next_active": np.asarray(next_active, dtype=np.int64),
            "reward": np.asarray(reward, dtype=np.float64),
            "lost_reward": np.zeros(0) if lost_reward is None else np.asarray(lost_reward, dtype=np.float64),
        }
        if check:
            _validate(ordering, arrays)
        return cls(ordering, **{k: _read_only(v) for k, v in arrays.items()})

    @classmethod
    def from_mapping(cls, ordering: Sequence[int], mapping: Mapping[str, Any]) -> "Trace":
        """A validated trace from a mapping with the field names as keys (``lost_reward`` optional);
        a :class:`Trace` is returned as it is once its ordering is checked."""
        if isinstance(mapping, Trace):  # validated where it was made; it must be this ordering's
            if tuple(int(x) for x in ordering) != mapping.ordering:
                raise ValueError(f"the trace does not match ordering {tuple(ordering)}: it was recorded "
                                 f"under {mapping.ordering}")
            return mapping
        if not isinstance(mapping, Mapping):
            raise ValueError(f"a trace must be a Trace or a mapping of arrays, got {type(mapping).__name__}")
        missing = [k for k in ("active", "controlling", "next_active", "reward") if k not in mapping]
        if missing:
            raise ValueError(f"the trace lacks {missing}; it needs active, controlling, next_active, reward")
        return cls.from_arrays(ordering, mapping["active"], mapping["controlling"], mapping["next_active"],
                               mapping["reward"], mapping.get("lost_reward"))

    @property
    def n_steps(self) -> int:
        """Steps the episode ran."""
        return int(self.active.shape[0])

    @property
    def n_robots(self) -> int:
        return int(self.active.shape[1])

    @property
    def n_behaviors(self) -> int:
        return int(self.active.shape[2])

    def robot(self, r: int, ordering: Sequence[int] | None = None) -> "Trace":
        """Robot ``r``'s records alone, as a one-robot trace (per-robot learners); ``ordering`` is
        that robot's own ordering when the robots ran different ones (default: the team's)."""
        if not 0 <= r < self.n_robots:
            raise ValueError(f"robot index {r!r} is out of range [0, {self.n_robots})")
        own = self.ordering if ordering is None else tuple(int(x) for x in ordering)
        return Trace(own, self.active[:, r:r + 1], self.controlling[:, r:r + 1],
                     self.next_active[:, r:r + 1], self.reward[:, r:r + 1], self.lost_reward)

    def episode_reward(self, horizon: int) -> float:
        """The team's mean per-step reward over ``horizon`` steps, lost steps included (``V_T``'s
        sample, (4))."""
        return float((self.reward.sum() + self.n_robots * self.lost_reward.sum()) / (horizon * self.n_robots))

    def as_dict(self) -> dict[str, np.ndarray]:
        """The arrays by field name (copies)."""
        return {k: np.array(getattr(self, k)) for k in ("active", "controlling", "next_active", "reward",
                                                        "lost_reward")}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Trace):
            return NotImplemented
        return self.ordering == other.ordering and all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("active", "controlling", "next_active", "reward", "lost_reward"))

    __hash__ = None  # mutable-looking arrays inside: compared by value, not hashable

    def __repr__(self) -> str:
        return (f"Trace(ordering={self.ordering}, steps={self.n_steps}, robots={self.n_robots}, "
                f"behaviours={self.n_behaviors}, lost={self.lost_reward.size})")


def _validate(ordering: tuple[int, ...], arrays: dict[str, np.ndarray]) -> None:
    active = arrays["active"]
    if active.ndim != 3:
        raise ValueError(f"trace active must be (steps, robots, behaviours), got shape {active.shape}")
    n, m = active.shape[2], len(ordering)
    if m == 0 or m > n or len(set(ordering)) != m or min(ordering) < 0 or max(ordering) >= n:
        raise ValueError(f"trace ordering {ordering} is not an ordering of distinct behaviours in [0, {n}) "
                         f"(trace active has {n} behaviours, shape {active.shape})")
    for name in ("controlling", "next_active", "reward"):
        if arrays[name].shape != active.shape[:2]:
            raise ValueError(f"trace {name} has shape {arrays[name].shape}, expected {active.shape[:2]}")
    for name in ("reward", "lost_reward"):
        if not np.isfinite(arrays[name]).all():
            raise ValueError(f"trace {name} must be finite, found NaN or infinite values")
    if arrays["lost_reward"].ndim != 1:
        raise ValueError(f"trace lost_reward must be 1-d, got shape {arrays['lost_reward'].shape}")
    if arrays["lost_reward"].size and active.shape[0] == 0:
        raise ValueError("trace lost_reward has lost steps but the trace has no step that ran")
    expected_ctrl, expected_next = arbitrate(active[..., list(ordering)], np.arange(m))
    if not np.array_equal(expected_ctrl, arrays["controlling"]):
        raise ValueError(f"the trace does not match ordering {ordering}: its controlling layers are not the "
                         "highest active layers")
    if not np.array_equal(expected_next, arrays["next_active"]):
        raise ValueError(f"the trace does not match ordering {ordering}: its next_active layers are not the "
                         "highest active layers below the controlling one")

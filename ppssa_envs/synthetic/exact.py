"""What the synthetic shapes beyond the paper's share: arguments, ordering checks, episode draws,
and the exact optimum by enumeration.

:class:`EnumeratedSyntheticTask` is the base of ``task="synthetic-higher-order"``
(:mod:`ppssa_envs.synthetic.higher_order`) and ``task="synthetic-state-feedback"``
(:mod:`ppssa_envs.synthetic.state_feedback`). A subclass gives the exact value of any batch of
orderings (:meth:`value`, closed form); the exact optimum and the values of every ordering then
come from enumerating the orderings (no dynamic programming over placed sets is exact for these
shapes: a placement's gain depends on the order of the behaviours above it), which is exact up to
:data:`MAX_ENUMERATED` orderings (``n = 9`` with ``m = n``). The ordering checks and the
``random_value`` estimate are :class:`~ppssa_envs.synthetic.paper_shapes.SyntheticTask`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.task import Task
from ppssa_envs.core.orderings import all_orderings, n_orderings
from ppssa_envs.core.seeding import episode_uniforms
from ppssa_envs.core.validation import check_int, check_number
from ppssa_envs.synthetic.paper_shapes import SyntheticTask, instance_sizes

__all__ = ["EnumeratedSyntheticTask", "MAX_ENUMERATED"]

#: the most orderings :meth:`EnumeratedSyntheticTask.best` / ``exact_values`` enumerate (9! = 362 880)
MAX_ENUMERATED = 362_880
#: orderings evaluated at once by the enumeration (bounds its memory)
_CHUNK = 8192


class EnumeratedSyntheticTask(Task):
    """Common arguments and machinery (module docstring); subclasses draw the instance in
    :meth:`_draw_instance` and implement :meth:`run` and :meth:`value`.

    Args:
        n_behaviors: ``n >= 1``.
        n_layers: default ``m`` of :meth:`best` / :meth:`exact_values` (default ``n``); :meth:`run`
            and :meth:`value` accept any ``m <= n``.
        instance_seed: seed that draws the instance.
        noise: standard deviation ``>= 0`` of the per-step Gaussian noise.
        p_low, p_high: range of the drawn activation probabilities.
        reward_scale: standard deviation of the drawn mean rewards.
        idle_reward: mean reward of a step in which no layer is active.
        horizon: steps per episode; robots: robots per episode (independent copies).
    """

    name = "synthetic-enumerated"
    # the paper shapes' ordering checks and random-ordering estimate, shared (not inherited: the
    # rest of SyntheticTask is about its own instance)
    _orderings = SyntheticTask._orderings
    _checked = SyntheticTask._checked
    _as_orderings = SyntheticTask._as_orderings
    random_value = SyntheticTask.random_value
    #: is the step reward a function of the controlling-behaviour sequence only? (set per shape)
    controlling_sequence_reward = False

    def __init__(self, n_behaviors: int = 5, n_layers: int | None = None, instance_seed: int = 0,
                 noise: float = 0.5, p_low: float = 0.1, p_high: float = 0.6, reward_scale: float = 1.0,
                 idle_reward: float = 0.0, horizon: int = 20, robots: int = 1) -> None:
        # the same checks as SyntheticTask's, in its words
        self.n_behaviors, self.n_layers, self.instance_seed = instance_sizes(n_behaviors, n_layers, instance_seed)
        n = self.n_behaviors
        self.noise = check_number("noise (a standard deviation)", noise, 0.0)
        self.p_low = check_number("p_low (a probability)", p_low, 0.0, 1.0)
        self.p_high = check_number("p_high (a probability)", p_high, 0.0, 1.0)
        if self.p_low > self.p_high:
            raise ValueError(f"p_low must be <= p_high, got p_low={p_low!r} > p_high={p_high!r}")
        self.reward_scale = check_number("reward_scale", reward_scale, 0.0)
        self.idle_reward = check_number("idle_reward", idle_reward)
        self.horizon = check_int("horizon", horizon, 1)
        self.n_robots = check_int("robots", robots, 1)
        self.behavior_names = tuple(f"b{j}" for j in range(n))
        self._cache: dict[int, tuple[tuple[int, ...], float]] = {}
        self._draw_instance(np.random.default_rng(self.instance_seed))

    def _draw_instance(self, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def value(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T`` (4) of each ordering ``(K, m)`` (or one ``(m,)``)."""
        raise NotImplementedError

    def config(self) -> dict[str, Any]:
        return {"task": self.name, "n_behaviors": self.n_behaviors, "n_layers": self.n_layers,
                "instance_seed": self.instance_seed, "noise": self.noise, "p_low": self.p_low,
                "p_high": self.p_high, "reward_scale": self.reward_scale, "idle_reward": self.idle_reward,
                "horizon": self.horizon, "robots": self.n_robots}

    # ------------------------------------------------------------------ episodes
    def _start(self, orderings: Any, seeds: Any, record: str) -> tuple[np.ndarray, np.ndarray]:
        """Validated ``(orderings (B, R, m), seeds (B,) uint64)`` of a :meth:`run` call."""
        if record not in ("full", "trace", "none"):
            raise ValueError(f"record must be 'full', 'trace' or 'none', got {record!r}")
        seeds = np.atleast_1d(np.asarray(seeds))
        if seeds.ndim != 1 or seeds.size == 0 or not np.issubdtype(seeds.dtype, np.integer) or (seeds < 0).any():
            raise ValueError(f"episode seeds must be a non-empty 1-d array of non-negative integers, got {seeds!r}")
        return self._orderings(orderings, seeds.size), seeds.astype(np.uint64)

    def _uniforms(self, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per episode, step and robot: ``n`` activation uniforms and one standard normal (the
        noise), from the episode seed alone (common random numbers)."""
        n = self.n_behaviors
        draws = episode_uniforms(seeds, self.horizon * self.n_robots * (n + 2))
        draws = draws.reshape(seeds.size, self.horizon, self.n_robots, n + 2)
        radius = np.sqrt(-2.0 * np.log1p(-draws[..., n]))  # Box-Muller
        return draws[..., :n], radius * np.cos(2.0 * np.pi * draws[..., n + 1])

    # ------------------------------------------------------------------ exact values
    def _enumerable(self, n_layers: int | None) -> int:
        m = self.n_layers if n_layers is None else n_layers
        count = n_orderings(self.n_behaviors, m)  # validates m
        if count > MAX_ENUMERATED:
            raise ValueError(
                f"the exact optimum of this shape enumerates the orderings: n!/(n-m)! = {count} for "
                f"n={self.n_behaviors}, m={m} exceeds {MAX_ENUMERATED}; value() is exact for any ordering")
        return int(m)

    def exact_values(self, n_layers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(orderings (K, m), values (K,))``: every ordering (in :func:`all_orderings` order, so
        row ``k`` is ordering index ``k``) and its exact ``V_T``, by enumeration."""
        m = self._enumerable(n_layers)
        orderings = all_orderings(self.n_behaviors, m)
        values = np.concatenate([self.value(orderings[k:k + _CHUNK]) for k in range(0, len(orderings), _CHUNK)])
        return orderings, values

    def best(self, n_layers: int | None = None) -> tuple[tuple[int, ...], float]:
        """The exact best ordering of ``m`` layers and its value, by enumeration (ties: the
        lowest ordering index)."""
        m = self._enumerable(n_layers)
        if m not in self._cache:
            orderings, values = self.exact_values(m)
            k = int(np.argmax(values))
            self._cache[m] = (tuple(int(x) for x in orderings[k]), float(values[k]))
        return self._cache[m]

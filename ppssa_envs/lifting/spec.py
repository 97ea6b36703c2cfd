"""The step-wise lifting envs' observation layout and info schema, shared by all of them.

The PettingZoo env (:mod:`ppssa_envs.lifting.lifting`, whose docstring is the full spec), the
Gymnasium and SB3 vector envs (:mod:`ppssa_envs.lifting.vector`, :mod:`ppssa_envs.lifting.sb3`)
and the learned-arbiter envs (:mod:`ppssa_envs.lifting.arbiter`) import them from here.

One robot's observation is ``N_OBS = 5`` float32 values ``(z, v, tilt, lowest, highest)``
bounded by :func:`observation_bounds`; every agent's info has the :data:`INFO_KEYS`.
"""

from __future__ import annotations

import numpy as np

from ppssa_envs.lifting import model as task

__all__ = ["AGENTS", "N_OBS", "INFO_KEYS", "height_limit", "observation_bounds"]

AGENTS = tuple(f"robot_{i}" for i in range(task.N_ROBOTS))
N_OBS = 5

#: The keys of every agent's info, at reset and after every step (see the module docstring).
INFO_KEYS = ("episode_seed", "step", "tilt", "failed", "success", "step_reward", "lost_steps", "lost_reward")


def _float32_at_least(value: float) -> np.float32:
    """The smallest float32 that is >= ``value`` (float32 rounding is monotone, so every float64
    at most ``value`` rounds to at most this)."""
    rounded = np.float32(value)
    if float(rounded) < value:
        rounded = np.nextafter(rounded, np.float32(np.inf))
    return rounded


def height_limit(params: task.LiftingParams) -> float:
    """The highest contact height any episode can reach, rounded up to float32.

    A contact starts at most at ``initial_height_max`` and rises by ``min(v, cap) * dt`` per step
    with ``v <= v_command_limit`` and ``cap <= v_unloaded``, for at most ``horizon`` steps. The
    relative 1e-9 covers the rounding of the float64 sum of up to ``horizon`` increments.
    """
    rise = params.horizon * params.dt * min(params.v_command_limit, params.v_unloaded)
    return float(_float32_at_least((params.initial_height_max + rise) * (1 + 1e-9)))


def observation_bounds(params: task.LiftingParams) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 arrays of one robot's observation (shape ``(5,)``)."""
    low = np.zeros(N_OBS, dtype=np.float32)
    high = np.array([height_limit(params), _float32_at_least(params.v_command_limit), 90.0, 1.0, 1.0],
                    dtype=np.float32)
    return low, high

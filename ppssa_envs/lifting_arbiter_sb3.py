"""``LiftingArbiterSB3VecEnv``: the learned-arbiter lifting task as a Stable-Baselines3 ``VecEnv``.

One row per robot of ``num_copies`` episodes (``num_envs = 3 * num_copies``), one policy shared
by the robots, ``Discrete(5)`` actions (the behaviour that controls); the full spec is the
docstring of :mod:`ppssa_envs.lifting_arbiter`. Importing this module imports Stable-Baselines3
(and torch): install the ``sb3`` extra.

Example (PPO choosing the controlling behaviour of every robot of 16 episodes at a time)::

    from stable_baselines3 import PPO
    from ppssa_envs.lifting_arbiter import sb3_arbiter_vec_env

    venv = sb3_arbiter_vec_env(num_copies=16)   # 48 robot rows
    model = PPO("MlpPolicy", venv, n_steps=64, seed=0).learn(total_timesteps=6_144)
"""

from __future__ import annotations

from typing import Any

from ppssa_envs import lifting_task as task
from ppssa_envs.lifting_arbiter import ARBITER_INFO_KEYS, ArbiterBatch
from ppssa_envs.lifting_vector_sb3 import LiftingSB3VecEnv

__all__ = ["LiftingArbiterSB3VecEnv"]


class LiftingArbiterSB3VecEnv(LiftingSB3VecEnv):
    """SB3 ``VecEnv`` of ``num_copies`` lifting episodes whose robots pick their controlling
    behaviour; see :mod:`ppssa_envs.lifting_arbiter`. Reset, step, seeding and attribute access
    are :class:`~ppssa_envs.lifting_vector_sb3.LiftingSB3VecEnv`'s: only the batch core (which
    turns choices into commands and adds the activation mask to the observation) and the info
    keys differ."""

    info_keys = ARBITER_INFO_KEYS
    step_keys = ARBITER_INFO_KEYS + ("TimeLimit.truncated",)

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None,
                 fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> None:
        self._adopt(ArbiterBatch(num_copies, params, fallback, **overrides))
        self.fallback = self.core.fallback

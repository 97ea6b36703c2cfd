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

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from ppssa_envs import lifting_task as task
from ppssa_envs.lifting_arbiter import ARBITER_INFO_KEYS, N_ARBITER_OBS, ArbiterBatch
from ppssa_envs.lifting_vector import N_ROBOTS
from ppssa_envs.lifting_vector_sb3 import LiftingSB3VecEnv

__all__ = ["LiftingArbiterSB3VecEnv"]

_STEP_KEYS = ARBITER_INFO_KEYS + ("TimeLimit.truncated",)


class LiftingArbiterSB3VecEnv(LiftingSB3VecEnv):
    """SB3 ``VecEnv`` of ``num_copies`` lifting episodes whose robots pick their controlling
    behaviour; see :mod:`ppssa_envs.lifting_arbiter`. Seeding and attribute access are
    :class:`~ppssa_envs.lifting_vector_sb3.LiftingSB3VecEnv`'s."""

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None,
                 fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> None:
        self.core = ArbiterBatch(num_copies, params, fallback, **overrides)
        self.params = self.core.params
        self.fallback = self.core.fallback
        self.num_copies = self.core.num_copies
        self.render_mode = None
        self._actions: np.ndarray | None = None
        self._base_seed: int | None = None
        VecEnv.__init__(self, N_ROBOTS * self.num_copies, self.core.single_observation_space,
                        self.core.single_action_space)

    def reset(self) -> np.ndarray:
        options = self._options[0] if self._options else {}
        self.core.reset_all(seed=self._base_seed, options=options or None)
        self._base_seed = None
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._info_dicts(self.core.info_columns(), ARBITER_INFO_KEYS)
        return self._observations()

    def step_wait(self):
        if self.core.state is None:
            raise RuntimeError("step() called before reset()")
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None  # a rejected step leaves nothing pending
        command = self.core.commands_from(actions)
        result = self.core.step(command)
        columns = self.core.info_columns(result)
        columns["TimeLimit.truncated"] = np.repeat(result["truncated"], N_ROBOTS)
        infos = self._info_dicts(columns, _STEP_KEYS)
        ended = result["failed"] | result["truncated"]
        observations = self._observations()
        if ended.any():  # SB3 resets in the same step and keeps the last observation in the info
            copies = np.flatnonzero(ended)
            rows = (copies[:, None] * N_ROBOTS + np.arange(N_ROBOTS)).ravel()
            for row in rows.tolist():
                infos[row]["terminal_observation"] = observations[row].copy()
            self.core.start(copies)
            fresh = self._observations()
            observations[rows] = fresh[rows]
            reset_infos = self._info_dicts(self.core.info_columns(None, copies), ARBITER_INFO_KEYS)
            for row, info in zip(rows.tolist(), reset_infos):
                self.reset_infos[row] = info
        dones = np.repeat(ended, N_ROBOTS)
        return observations, result["reward"].reshape(-1), dones, infos

    def _observations(self) -> np.ndarray:
        return self.core.observations().reshape(self.num_envs, N_ARBITER_OBS)

    def __repr__(self) -> str:
        return f"LiftingArbiterSB3VecEnv(num_copies={self.num_copies}, num_envs={self.num_envs})"

"""A frozen copy of ``LiftingParallelEnv`` as it was before its step went to Python floats
(commit 3ae742f, ``ppssa_envs/lifting/lifting.py``): the reference that
``tests/test_lifting_single_step.py`` compares today's env with, trajectory for trajectory.

Do not edit it to follow the env: it is what "bit-identical to the previous env" means. It
steps the batch model (``model.advance`` on a batch of one), as the env did.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ppssa_envs.core.validation import ArgumentError
from ppssa_envs.lifting import simulator as task
from ppssa_envs.lifting.spec import AGENTS, N_OBS, _float32_at_least, observation_bounds


def _fresh_episode_seed() -> int:
    return int.from_bytes(os.urandom(8), "little") >> 1


class FrozenLiftingParallelEnv(ParallelEnv):
    """The lifting env of commit 3ae742f (rendering left out)."""

    metadata = {"name": "lifting_v1", "render_modes": ["human", "rgb_array"], "render_fps": 100,
                "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, params: task.LiftingParams | None = None,
                 max_cycles: int | None = None, **overrides: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use one of {self.metadata['render_modes']} or None"
            )
        if params is not None and not isinstance(params, task.LiftingParams):
            raise ArgumentError(
                f"params must be a ppssa_envs.lifting.simulator.LiftingParams (or None), got {type(params).__name__}; "
                "pass single fields as keyword overrides, e.g. parallel_env(horizon=100)"
            )
        params = task.LiftingParams() if params is None else params
        if max_cycles is not None:  # PettingZoo's name for the horizon
            overrides["horizon"] = max_cycles
        self.params = params.replace(**overrides) if overrides else params
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._rng: np.random.Generator | None = None  # None until reset(seed=...): fresh entropy
        self._state: task.LiftingState | None = None
        self.lost_tail_table = task.lost_tail_table(self.params)
        self.episode_seed: int | None = None

        limit = self.params.v_command_limit
        low, high = observation_bounds(self.params)
        self._action_high = float(_float32_at_least(limit))  # what a float32 sample can reach
        # one space object per agent, held in dicts (the same object on every call, as PettingZoo
        # requires, without an lru_cache on the method that would keep every env alive)
        self.observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Box(np.float32(0.0), np.float32(self._action_high), shape=(1,), dtype=np.float32)
            for a in self.possible_agents
        }
        self.state_space = spaces.Box(
            low=np.zeros(2 * task.N_ROBOTS + 1, dtype=np.float32),
            high=np.concatenate([np.full(task.N_ROBOTS, high[0]), np.full(task.N_ROBOTS, high[1]), [high[2]]]
                                ).astype(np.float32),
            dtype=np.float32,
        )

    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self.observation_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> spaces.Box:
        try:
            return self.action_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
            self._rng = np.random.default_rng(int(seed))
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict (e.g. {{'episode_seed': 3}}) or None, got {options!r}")
        options = options or {}
        if "episode_seed" in options:
            episode_seed = options["episode_seed"]
            if (isinstance(episode_seed, (bool, np.bool_)) or not isinstance(episode_seed, (int, np.integer))
                    or not 0 <= episode_seed < 2**64):
                raise ValueError(f"options['episode_seed'] must be an integer in [0, 2**64), got {episode_seed!r}")
            self.episode_seed = int(episode_seed)
        elif self._rng is None:  # never seeded: copies of this env must not replay each other
            self.episode_seed = _fresh_episode_seed()
        else:
            self.episode_seed = int(self._rng.integers(2**63 - 1))
        config = task.sample_episodes(np.array([self.episode_seed], dtype=np.uint64), self.params)
        self._state = task.initial_state(config, self.params)
        self.agents = list(self.possible_agents)
        observations = self._observations()
        info = {"episode_seed": self.episode_seed, "step": 0, "tilt": float(self._state.tilt[0]),
                "failed": False, "success": False, "step_reward": 0.0, "lost_steps": 0, "lost_reward": 0.0}
        infos = {agent: dict(info) for agent in self.agents}
        return observations, infos

    def step(self, actions: dict[str, Any]):
        if self._state is None or not self.agents:
            raise RuntimeError("step() called on an env that is not running; call reset() first")
        command = self._command_from(actions)
        step_reward, slipped = task.advance(self._state, command[None, :], self.params, self.lost_tail_table,
                                            include_lost=False)
        failed = bool(slipped[0])
        steps = int(self._state.step[0])
        # the lost rest of the horizon is paid on the slip step, so reward sums span the horizon
        lost = float(self.lost_tail_table[steps]) if failed else 0.0
        lost_steps = self.params.horizon - steps if failed else 0
        reward = step_reward + lost if failed else step_reward
        truncated_now = not failed and steps >= self.params.horizon
        observations = self._observations()
        rewards = {agent: float(reward[0, i]) for i, agent in enumerate(self.agents)}
        terminations = {agent: failed for agent in self.agents}
        truncations = {agent: truncated_now for agent in self.agents}
        done = failed or truncated_now
        success = done and not failed and self._at_goal()
        tilt = float(self._state.tilt[0])
        infos = {
            agent: {"episode_seed": self.episode_seed, "step": steps, "tilt": tilt, "failed": failed,
                    "success": success, "step_reward": float(step_reward[0, i]), "lost_steps": lost_steps,
                    "lost_reward": lost}
            for i, agent in enumerate(self.agents)
        }
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _command_from(self, actions: dict[str, Any]) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> commanded velocity, got {type(actions).__name__}")
        unknown = [a for a in actions if a not in self.possible_agents]
        if unknown:
            raise ValueError(
                f"unknown agent(s) {sorted(unknown, key=repr)} in actions; agents are {self.possible_agents}"
            )
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"actions missing for live agent(s) {sorted(missing)}")
        command = np.empty(task.N_ROBOTS)
        limit, accepted = self.params.v_command_limit, self._action_high
        for i, agent in enumerate(self.possible_agents):
            value = actions[agent]
            if type(value) is np.ndarray and value.shape == (1,) and value.dtype.char in "fd":  # float32/64
                v = float(value[0])  # the common case, checked without a conversion
                if 0.0 <= v <= accepted:  # (False for NaN)
                    command[i] = min(v, limit)
                    continue
            array = None
            if not isinstance(value, (str, bytes, bool, np.bool_)):
                try:
                    array = np.asarray(value)
                except (TypeError, ValueError):
                    array = None
            if array is None or array.dtype.kind not in "fiu" or array.shape not in ((), (1,)):
                shape = None if array is None else array.shape
                raise ValueError(
                    f"action for {agent} must be a number or a float array of shape (1,), "
                    f"got {value!r} (shape {shape})"
                )
            v = float(array.reshape(()))
            if not math.isfinite(v) or not 0.0 <= v <= accepted:
                raise ValueError(
                    f"action for {agent} is {v!r}; expected a commanded velocity in [0, {limit}]"
                )
            command[i] = min(v, limit)
        return command

    def _at_goal(self) -> bool:
        z = self._state.z[0]
        return bool((np.abs(z - self.params.z_goal) < 0.5).all() and self._state.tilt[0] < self.params.tau0)

    def _observation_table(self) -> np.ndarray:
        """Every robot's observation row, float64 ``(3, 5)``."""
        s = self._state
        lowest, highest = task.extremes(s.z[0])
        table = np.empty((task.N_ROBOTS, N_OBS))
        table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4] = s.z[0], s.v[0], s.tilt[0], lowest, highest
        return table

    def _observations(self) -> dict[str, np.ndarray]:
        table = self._observation_table().astype(np.float32)
        return {agent: table[i] for i, agent in enumerate(self.possible_agents) if agent in self.agents}

    def exact_observations(self) -> dict[str, np.ndarray]:
        """Every robot's observation in float64: the values the float32 observations round.

        For policies that must reproduce the batch core bit for bit (the PPSSA controller);
        the rows of all ``possible_agents``, also after the episode ended.
        """
        if self._state is None:
            raise RuntimeError("exact_observations() called before reset()")
        table = self._observation_table()
        return {agent: table[i] for i, agent in enumerate(self.possible_agents)}

    def exact_state(self) -> np.ndarray:
        """``state()`` in float64 (heights, velocities, tilt), as the simulation holds it."""
        if self._state is None:
            raise RuntimeError("state() called before reset()")
        s = self._state
        return np.concatenate([s.z[0], s.v[0], s.tilt[:1]]).astype(np.float64)

    def state(self) -> np.ndarray:
        return self.exact_state().astype(np.float32)


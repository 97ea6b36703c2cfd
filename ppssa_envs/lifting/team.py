"""The whole team as one Gymnasium env: ``gymnasium.make("ppssa/Lifting-v1")``.

:class:`TeamEnv` turns any PettingZoo ``ParallelEnv`` whose agents all have ``Box`` observation
and action spaces into one single-agent Gymnasium env — the centralised view a single-agent
library (Stable-Baselines3, CleanRL) trains on:

* **action**: the joint action, one ``Box`` holding every agent's action in ``possible_agents``
  order (for the lifting task: ``(3,)``, the three robots' commanded velocities);
* **observation**: the agents' observations concatenated in the same order (lifting: ``(15,)``,
  each robot's ``z, v, τ, lowest, highest``);
* **reward**: the team reward, the mean of the agents' rewards (lifting: the episode's return
  divided by the horizon is then the meta-environment's ``V_T`` (4), lost steps included);
* **terminated** / **truncated**: when the agents terminate / truncate; the agents must leave the
  episode together (a team env has no place for an agent that left early: refused with an error);
* **info**: ``{agent: that agent's info}``.

``reset(seed=...)``, ``render()`` and ``close()`` go to the PettingZoo env; its
``render_mode`` and ``metadata`` are the team env's. The PettingZoo id ``ppssa/Lifting-v1``
(``pettingzoo.make("parallel", "ppssa/Lifting-v1")``) is unchanged: same name, other registry.

PettingZoo and SuperSuit convert between their own APIs and to *vector* envs with one row per
agent (parameter sharing, :mod:`ppssa_envs.lifting.vector`), but have no joint-action
single-agent adapter; this is one, kept generic.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

__all__ = ["TeamEnv", "lifting_team_env"]


class TeamEnv(gymnasium.Env):
    """A PettingZoo ``ParallelEnv`` as one Gymnasium env (see the module docstring).

    Args:
        parallel_env: the PettingZoo parallel env; every agent of ``possible_agents`` must have a
            ``Box`` observation space and a ``Box`` action space.
    """

    def __init__(self, parallel_env: Any) -> None:
        self.parallel_env = parallel_env
        self.agents = tuple(parallel_env.possible_agents)
        if not self.agents:
            raise ValueError(f"{parallel_env!r} has no possible_agents")
        observation_spaces = [parallel_env.observation_space(a) for a in self.agents]
        action_spaces = [parallel_env.action_space(a) for a in self.agents]
        for agent, obs_space, act_space in zip(self.agents, observation_spaces, action_spaces):
            if not isinstance(obs_space, spaces.Box) or not isinstance(act_space, spaces.Box):
                raise ValueError(f"TeamEnv needs Box observation and action spaces; agent {agent!r} has "
                                 f"{obs_space} and {act_space}")
        self.observation_space = _concatenated(observation_spaces)
        self.action_space = _concatenated(action_spaces)
        self._action_shapes = [s.shape for s in action_spaces]
        self._action_splits = np.cumsum([int(np.prod(s.shape)) for s in action_spaces])[:-1]
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self.metadata = {**getattr(parallel_env, "metadata", {}), "agents": list(self.agents)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        return self._joint_observation(observations), {a: infos.get(a, {}) for a in self.agents}

    def step(self, action: Any):
        flat = np.asarray(action, dtype=self.action_space.dtype).reshape(-1)
        if flat.shape != (self.action_space.shape[0],):
            raise ValueError(f"the joint action has {self.action_space.shape[0]} entries "
                             f"({len(self.agents)} agents), got an array of shape {np.shape(action)}")
        actions = {a: part.reshape(shape) for a, part, shape in
                   zip(self.agents, np.split(flat, self._action_splits), self._action_shapes)}
        observations, rewards, terminations, truncations, infos = self.parallel_env.step(actions)
        if set(observations) != set(self.agents):
            raise RuntimeError(f"agents {sorted(set(self.agents) - set(observations))} left the episode before "
                               "the others; a TeamEnv needs the agents to finish together")
        reward = float(np.mean([rewards[a] for a in self.agents]))
        terminated = any(bool(terminations[a]) for a in self.agents)
        truncated = not terminated and any(bool(truncations[a]) for a in self.agents)
        return (self._joint_observation(observations), reward, terminated, truncated,
                {a: infos.get(a, {}) for a in self.agents})

    def _joint_observation(self, observations: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(observations[a]).reshape(-1) for a in self.agents]
                              ).astype(self.observation_space.dtype, copy=False)

    def render(self):
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()

    def __repr__(self) -> str:
        return f"TeamEnv({self.parallel_env!r})"


def _concatenated(boxes: list[spaces.Box]) -> spaces.Box:
    dtype = np.result_type(*(b.dtype for b in boxes))
    low = np.concatenate([b.low.reshape(-1) for b in boxes]).astype(dtype)
    high = np.concatenate([b.high.reshape(-1) for b in boxes]).astype(dtype)
    return spaces.Box(low, high, dtype=dtype)


def lifting_team_env(render_mode: str | None = None, params: Any = None, **overrides: Any) -> TeamEnv:
    """The three-robot lifting task as one Gymnasium env (the entry point of ``ppssa/Lifting-v1``
    in Gymnasium's registry); the arguments are :func:`ppssa_envs.lifting.lifting.parallel_env`'s."""
    from ppssa_envs.lifting.lifting import parallel_env

    return TeamEnv(parallel_env(render_mode=render_mode, params=params, **overrides))

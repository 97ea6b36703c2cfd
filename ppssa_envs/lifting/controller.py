"""A PPSSA as the policy of every robot of the PettingZoo lifting env, recording the trace."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ppssa_envs.lifting import model as task
from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.ppssa import NO_LAYER, arbitrate
from ppssa_envs.core.trace import Trace

__all__ = ["PPSSAController", "run_episode"]


class PPSSAController:
    """Acts for the robots of :mod:`ppssa_envs.lifting.lifting` with a PPSSA per robot.

    Args:
        orderings: one ordering for the whole team, or a mapping agent -> ordering (per-robot
            architectures). Entries are behaviour indices or names, top layer first.
        params: the env's :class:`~ppssa_envs.lifting.simulator.LiftingParams` (the behaviours' constants).

    Every :meth:`act` records, per robot, every behaviour's activation, the controlling layer and
    the next active layer; :meth:`record_rewards` adds the step's rewards (with the env's infos:
    the step's own reward, the lost steps after a slip kept apart). :meth:`trace` returns
    them as arrays shaped like the meta-environment's ``info["trace"]``.

    :meth:`act` accepts the env's float32 observations; the behaviours then see float32-rounded
    heights and tilt, which can flip a threshold (``z ≥ z_goal``, ``τ > τ0``) within float32
    rounding of it. Acting on the env's ``exact_observations()`` (as :func:`run_episode` does)
    reproduces the batch core bit for bit. Actions are float64 arrays of shape ``(1,)``.
    """

    def __init__(self, orderings: Sequence[int] | Mapping[str, Sequence[int]],
                 params: task.LiftingParams | None = None,
                 agents: Sequence[str] = tuple(f"robot_{i}" for i in range(task.N_ROBOTS))) -> None:
        self.params = task.LiftingParams() if params is None else params
        self.agents = list(agents)
        if isinstance(orderings, Mapping):
            missing = set(self.agents) - set(orderings)
            if missing:
                raise ValueError(f"no ordering given for agent(s) {sorted(missing)}")
            rows = [orderings[a] for a in self.agents]
        else:
            rows = [orderings] * len(self.agents)
        checked = [validate_ordering(r, self.params.n_behaviors, names=self.params.behaviors) for r in rows]
        if len({len(r) for r in checked}) != 1:
            raise ValueError(f"per-robot orderings must have the same number of layers, got {checked}")
        self.orderings = np.array(checked, dtype=np.int64)  # (robots, m)
        self.reset()

    def reset(self) -> None:
        self._active: list[np.ndarray] = []
        self._controlling: list[np.ndarray] = []
        self._next: list[np.ndarray] = []
        self._rewards: list[np.ndarray] = []
        self._lost = np.zeros(0)
        self._last_command = np.zeros(len(self.agents))

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs_rows = np.stack([np.asarray(observations[a], dtype=np.float64) for a in self.agents])
        obs = {"z": obs_rows[:, 0], "v": obs_rows[:, 1], "tilt": obs_rows[:, 2],
               "lowest": obs_rows[:, 3] > 0.5, "highest": obs_rows[:, 4] > 0.5}
        active = task.activations(obs, self.params)  # (robots, n)
        # each robot is a batch element with its own ordering
        controlling, next_active = arbitrate(active, self.orderings)
        behavior = self.orderings[np.arange(len(self.agents)), np.maximum(controlling, 0)]
        proposals = task.commands(obs, self.params)
        chosen = proposals[np.arange(len(self.agents)), behavior]
        command = np.where(controlling == NO_LAYER, obs["v"], chosen)
        command = np.clip(command, 0.0, self.params.v_command_limit)  # the motors' (and the box's) range
        self._active.append(active)
        self._controlling.append(controlling)
        self._next.append(next_active)
        return {a: np.array([command[i]]) for i, a in enumerate(self.agents)}

    def record_rewards(self, rewards: Mapping[str, float], infos: Mapping[str, dict] | None = None) -> None:
        """Record a step's rewards. With the env's ``infos``, the step's own reward
        (``step_reward``) is recorded and the steps lost after a slip are kept apart, as in the
        batch core's trace: the env's info gives their count (``lost_steps``) after step
        ``step``, and each lost step ``j`` scored ``lifting_task.lost_step_reward(j)``."""
        infos = infos or {}
        own = [infos.get(a, {}).get("step_reward", rewards.get(a, 0.0)) for a in self.agents]
        self._rewards.append(np.array(own, dtype=np.float64))
        info = next((i for i in infos.values() if i.get("lost_steps", 0) > 0), None)
        if info is not None:  # the same for every robot
            first = int(info["step"]) + 1
            self._lost = task.lost_step_reward(np.arange(first, first + int(info["lost_steps"])), self.params)

    def trace(self) -> Trace:
        """The episode's :class:`~ppssa_envs.core.trace.Trace` so far: ``active`` (t, r, n) bool,
        ``controlling`` / ``next_active`` (t, r) int, ``reward`` (t, r), ``lost_reward`` (steps
        lost after a slip,). Its ``ordering`` is robot 0's (with per-robot orderings, take each
        robot's records with :meth:`Trace.robot`)."""
        n_robots, n = len(self.agents), self.params.n_behaviors
        return Trace.from_arrays(
            self.orderings[0],
            np.array(self._active, dtype=bool).reshape(-1, n_robots, n),
            np.array(self._controlling, dtype=np.int64).reshape(-1, n_robots),
            np.array(self._next, dtype=np.int64).reshape(-1, n_robots),
            np.array(self._rewards, dtype=np.float64).reshape(-1, n_robots),
            self._lost.copy(), check=False)  # arbitrated here, by the tested arbitrate()


def run_episode(env: Any, controller: PPSSAController, seed: int | None = None,
                options: dict | None = None, frames: bool = False) -> dict[str, Any]:
    """Run one episode of a lifting env under ``controller``; return its trace and trajectory.

    The controller acts on the env's float64 observations (``exact_observations()``, where the
    env has them) and the trajectory ``z``/``tilt`` is the float64 state (``exact_state()``), so
    the episode is bit-identical to ``lifting_task.simulate`` of the same ordering and episode seed.
    """
    base = getattr(env, "unwrapped", env)
    exact_obs = getattr(base, "exact_observations", None)
    exact_state = getattr(base, "exact_state", env.state)
    controller.reset()
    observations, _ = env.reset(seed=seed, options=options)
    state = exact_state()
    heights, tilts, images = [state[:3]], [state[6]], []
    if frames:
        images.append(env.render())
    infos: dict = {}
    while env.agents:
        actions = controller.act(exact_obs() if exact_obs is not None else observations)
        observations, rewards, _, _, infos = env.step(actions)
        controller.record_rewards(rewards, infos)
        state = exact_state()
        heights.append(state[:3])
        tilts.append(state[6])
        if frames:
            images.append(env.render())
    last = next(iter(infos.values()), {})
    return {
        "trace": controller.trace(),
        "z": np.array(heights),
        "tilt": np.array(tilts),
        "failed": bool(last.get("failed", False)),
        "success": bool(last.get("success", False)),
        "frames": images,
        "episode_seed": base.episode_seed,
    }

"""
# Lifting

| Import             | `from ppssa_envs import lifting_v0`                                    |
|--------------------|-------------------------------------------------------------------------|
| Creation           | `lifting_v0.parallel_env()` or `pettingzoo.make("parallel", "ppssa/Lifting-v0")` |
| Actions            | Continuous                                                              |
| Parallel API       | Yes                                                                     |
| Manual Control     | No                                                                      |
| Agents             | `agents= ['robot_0', 'robot_1', 'robot_2']`                             |
| Agents             | 3                                                                       |
| Action Shape       | (1,)                                                                    |
| Action Values      | [0, v_command_limit] (default [0, 100])                                 |
| Observation Shape  | (5,)                                                                    |
| Observation Values | see the table below                                                     |
| State Shape        | (7,)                                                                    |

## Description

Three robots lift a large object with fork-like end effectors, with no communication and no
central controller (paper §III, after Nili Ahmadabadi & Nakano). Each robot is an agent; its
action is the elevation velocity it commands. The task is the test bed of the paper's
architecture learning: a robot's policy is usually a PPSSA over the five behaviours below
(:class:`ppssa_envs.controller.PPSSAController`), but any policy may drive the env.

The paper gives no object model; this is the one the project chose (DESIGN §3):

* The three fork contacts sit at the corners of an equilateral triangle of circumradius
  `contact_radius` (2.5). The object is a rigid plate on them: its **tilt** `τ` is the angle (in
  degrees) between the plane through the three contact points and the horizontal.
* The object has an unknown **mass** and **centre of gravity**, drawn per episode. The weight is
  shared among the robots by the barycentric coordinates of the c.g. (statics of a plate on three
  supports).
* **Load-dependent speed saturation**: robot `i` follows its command `v_i` only up to
  `cap_i = v_unloaded · (1 − load_slowdown · mass · share_i)`; its contact rises by
  `min(v_i, cap_i) · ΔT` per step. The heavily loaded robot falls behind, and the object tilts.
* **Stability limit** (the paper's ZMP argument): once `τ > tilt_limit` (10°) the object slips
  off the forks and the episode terminates as a failure.
* "Lowest"/"highest": each robot measures the object's inclination in its own frame, which tells
  it whether the object rises from its contact towards every other contact (it is the lowest) or
  falls towards every other contact (the highest). Simulated as the strict order of the contact
  heights (two robots at the same height: neither is lowest/highest).

At `v_max` one robot alone changes the tilt by about 0.76° per step.

### Behaviours (paper (26)-(30)), `Δv = 1, v_max = 5, z_goal = 3, τ0 = 5°`

| Index | Name           | Active when                          | Commands                  |
|-------|----------------|--------------------------------------|---------------------------|
| 0     | `push_more`    | always                               | `v + Δv`                  |
| 1     | `dont_go_fast` | `v > v_max`                          | `v_max`                   |
| 2     | `stop_at_goal` | `z ≥ z_goal`                         | `0`                       |
| 3     | `hurry_up`     | `τ > τ0` and this robot is the lowest | `min(v + Δv, v_max)` (*) |
| 4     | `slow_down`    | `τ > τ0` and this robot is the highest | `max(v − Δv, 0)`        |

(*) The paper prints `max(v + Δv, v_max)`, read as a misprint (with `max` the lowest robot jumps
to `v_max` or beyond, which reward (35) punishes). `hurry_up_literal=True` gives the printed form;
the default is `min`. The hand-designed ordering is `ppssa_envs.HAND_DESIGNED`:
`stop_at_goal > slow_down > hurry_up > dont_go_fast > push_more`.

## Action Space

Each robot's action is a `Box(0, v_command_limit, (1,), float64)`: its commanded elevation
velocity `v(k+1)` (a plain float is accepted too). NaN, values outside the box and arrays of
another shape raise `ValueError`.

## Observation Space

Each robot observes what its behaviours read, a `Box` of shape `(5,)`, `float64`:

| Num | Observation                      | Min | Max               |
|-----|----------------------------------|-----|-------------------|
| 0   | contact height `z`               | 0   | Inf               |
| 1   | commanded velocity `v`           | 0   | `v_command_limit` |
| 2   | object tilt `τ` (degrees)        | 0   | 90                |
| 3   | 1 if this robot is the lowest    | 0   | 1                 |
| 4   | 1 if this robot is the highest   | 0   | 1                 |

`state()` returns every robot's height, every robot's velocity, then the tilt (shape `(7,)`),
as a centralised critic expects; `state_space` is its `Box`.

## Rewards

Per robot and step `k = 1, 2, ...` (paper (31)-(35)); terms (32)-(35) are evaluated on the state
the step leads to, so each rewards the action just taken:

| Term | Condition                          | Reward                              |
|------|------------------------------------|-------------------------------------|
| (31) | `τ(k+1) − τ(k) < −0.5°`            | `+1`, otherwise `−0.1`              |
| (32) | `τ(k+1) < τ0`                      | `+1/√k`, otherwise `−0.1·√k`        |
| (33) | `|z(k+1) − z_goal| < 0.5`          | `+1`, otherwise `−0.1`              |
| (34) | `z(k+1) > z_goal + δz`             | `−1`                                |
| (35) | `v(k+1) > v_max`                   | `−0.1`                              |

`δz` is `delta_z` (paper: 0.2 for the ZO runs, 0.05 for FO; default 0.2). When the object slips
on step `k`, the rest of the horizon is scored as lost: each remaining step `j` adds
`−0.2 − 0.1·√j` (what (31)-(33) give a stuck, tilted robot away from the goal), all of it on the
failing step's reward, so that the sum of rewards is comparable across episodes of any length.
`infos[agent]` holds `step_reward` (the step's own reward, without the lost steps) and, on the
failing step, `lost_reward` (what each lost step scored), for credit assignment.

## Starting State

Contact heights uniform in `[0, initial_height_max]` (0.3) each, commanded velocities 0; the
mass uniform in `mass_range` (`(0.5, 1.0)`); the c.g. uniform in the contact triangle, shrunk
towards its centroid by `cg_spread` (0.6). Every episode is drawn from its own *episode seed*
(`reset(seed=s)` draws one from the env's generator; `reset(options={"episode_seed": e})` uses
`e`), which makes it the same episode as `lifting_task.simulate(..., seeds=[e])`.

## Episode End

1. Termination: the tilt exceeds `tilt_limit` (the object slipped): every agent terminates.
2. Truncation: `horizon` steps (200, i.e. 2 s at `ΔT = 0.01 s`) have passed.

The episode counts as a **success** when it did not fail and, at the end, every contact is within
0.5 of the goal and `τ < τ0` (`infos[agent]["success"]` on the last step).

## Arguments

``` python
lifting_v0.parallel_env(render_mode=None, params=None, **overrides)
```

`render_mode`: `None` or `"rgb_array"` (a schematic side view: robots, contact heights, the
object, the goal line and a tilt gauge). `params`: a `ppssa_envs.lifting_task.LiftingParams`;
`overrides`: any of its fields (`horizon`, `dt`, `delta_z`, `tau0`, `tilt_limit`,
`hurry_up_literal`, `contact_radius`, ...), validated with a clear error.

## Version History

* v0: Initial release.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ppssa_envs import lifting_task as task
from ppssa_envs.rendering import draw_lifting_frame

__all__ = ["parallel_env", "LiftingParallelEnv", "AGENTS"]

AGENTS = tuple(f"robot_{i}" for i in range(task.N_ROBOTS))


def parallel_env(render_mode: str | None = None, params: task.LiftingParams | None = None,
                 **overrides: Any) -> "LiftingParallelEnv":
    """Create the lifting env (PettingZoo parallel API)."""
    return LiftingParallelEnv(render_mode=render_mode, params=params, **overrides)


class LiftingParallelEnv(ParallelEnv):
    """Three robots lifting an object; the PettingZoo spec is the module docstring."""

    metadata = {"name": "lifting_v0", "render_modes": ["rgb_array"], "render_fps": 100,
                "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, params: task.LiftingParams | None = None,
                 max_cycles: int | None = None, **overrides: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use one of {self.metadata['render_modes']} or None"
            )
        params = task.LiftingParams() if params is None else params
        if max_cycles is not None:  # PettingZoo's name for the horizon
            overrides["horizon"] = max_cycles
        self.params = params.replace(**overrides) if overrides else params
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self._state: task.LiftingState | None = None
        self.lost_tail_table = task.lost_tail_table(self.params)
        self.episode_seed: int | None = None

        limit = self.params.v_command_limit
        self._action_space = spaces.Box(0.0, limit, shape=(1,), dtype=np.float64)
        self._observation_space = spaces.Box(
            low=np.zeros(5), high=np.array([np.inf, limit, 90.0, 1.0, 1.0]), dtype=np.float64
        )
        self.state_space = spaces.Box(
            low=np.zeros(7),
            high=np.array([np.inf] * 3 + [limit] * 3 + [90.0]),
            dtype=np.float64,
        )

    # PettingZoo requires the same space object on every call
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}
        if "episode_seed" in options:
            episode_seed = options["episode_seed"]
            if isinstance(episode_seed, bool) or not isinstance(episode_seed, (int, np.integer)) or episode_seed < 0:
                raise ValueError(f"options['episode_seed'] must be an integer >= 0, got {episode_seed!r}")
            self.episode_seed = int(episode_seed)
        else:
            self.episode_seed = int(self._rng.integers(2**63 - 1))
        config = task.sample_episodes([self.episode_seed], self.params)
        self._state = task.initial_state(config, self.params)
        self.agents = list(self.possible_agents)
        observations = self._observations()
        infos = {agent: {"episode_seed": self.episode_seed} for agent in self.agents}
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
        lost = self.lost_tail_table[steps] if failed else 0.0
        reward = step_reward + lost if failed else step_reward
        truncated_now = not failed and steps >= self.params.horizon
        observations = self._observations()
        rewards = {agent: float(reward[0, i]) for i, agent in enumerate(self.agents)}
        terminations = {agent: failed for agent in self.agents}
        truncations = {agent: truncated_now for agent in self.agents}
        done = failed or truncated_now
        success = done and not failed and self._at_goal()
        infos = {
            agent: {"tilt": float(self._state.tilt[0]), "failed": failed, "success": success,
                    "step": steps, "step_reward": float(step_reward[0, i])}
            for i, agent in enumerate(self.agents)
        }
        if failed:  # what each lost step scored (the same for every robot), for credit assignment
            lost_steps = task.lost_step_reward(np.arange(steps + 1, self.params.horizon + 1), self.params)
            for info in infos.values():
                info["lost_reward"] = lost_steps
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _command_from(self, actions: dict[str, Any]) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> commanded velocity, got {type(actions).__name__}")
        unknown = set(actions) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"unknown agent(s) {sorted(unknown)} in actions; agents are {self.possible_agents}")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"actions missing for live agent(s) {sorted(missing)}")
        command = np.empty(task.N_ROBOTS)
        limit = self.params.v_command_limit
        for i, agent in enumerate(self.possible_agents):
            value = actions[agent]
            if type(value) is np.ndarray and value.shape == (1,) and value.dtype == np.float64:
                v = float(value[0])  # the common case, checked without a conversion
                if 0.0 <= v <= limit:  # (False for NaN)
                    command[i] = v
                    continue
            try:
                value = None if isinstance(actions[agent], str) else np.asarray(actions[agent], dtype=np.float64)
            except (TypeError, ValueError):
                value = None
            if value is None or value.shape not in ((), (1,)):
                shape = None if value is None else value.shape
                raise ValueError(
                    f"action for {agent} must be a float or an array of shape (1,), got {actions[agent]!r} (shape {shape})"
                )
            v = float(value.reshape(()))
            if not math.isfinite(v) or not 0.0 <= v <= limit:
                raise ValueError(
                    f"action for {agent} is {v!r}; expected a commanded velocity in [0, {limit}]"
                )
            command[i] = v
        return command

    def _at_goal(self) -> bool:
        z = self._state.z[0]
        return bool((np.abs(z - self.params.z_goal) < 0.5).all() and self._state.tilt[0] < self.params.tau0)

    def _observations(self) -> dict[str, np.ndarray]:
        s = self._state
        lowest, highest = task.extremes(s.z[0])
        table = np.empty((task.N_ROBOTS, 5))
        table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4] = s.z[0], s.v[0], s.tilt[0], lowest, highest
        return {agent: table[i] for i, agent in enumerate(self.possible_agents) if agent in self.agents}

    def state(self) -> np.ndarray:
        if self._state is None:
            raise RuntimeError("state() called before reset()")
        s = self._state
        return np.concatenate([s.z[0], s.v[0], s.tilt[:1]]).astype(np.float64)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._state is None:
            raise RuntimeError("render() called before reset()")
        s = self._state
        return draw_lifting_frame(s.z[0], float(s.tilt[0]), self.params.z_goal, self.params.tau0,
                                  self.params.tilt_limit, bool(s.failed[0]))

    def close(self) -> None:
        pass

"""
# Lifting

| Import             | `from ppssa_envs import lifting_v1`                                    |
|--------------------|-------------------------------------------------------------------------|
| Creation           | `lifting_v1.parallel_env()`, `lifting_v1.env()` (AEC), `pettingzoo.make("parallel" or "aec", "ppssa/Lifting-v1")` |
| Actions            | Continuous                                                              |
| Parallel API       | Yes                                                                     |
| Manual Control     | No                                                                      |
| Agents             | `agents= ['robot_0', 'robot_1', 'robot_2']`                             |
| Agents             | 3                                                                       |
| Action Shape       | (1,)                                                                    |
| Action Values      | [0, v_command_limit] (default [0, 100])                                 |
| Observation Shape  | (5,)                                                                    |
| Observation Values | see the table below (all finite)                                        |
| State Shape        | (7,)                                                                    |
| State Values       | the observation bounds: heights, velocities, tilt                      |

## Description

Three robots lift a large object with fork-like end effectors, with no communication and no
central controller (paper §III, after Nili Ahmadabadi & Nakano). Each robot is an agent; its
action is the elevation velocity it commands. The task is the test bed of the paper's
architecture learning: a robot's policy is usually a PPSSA over the five behaviours below
(:class:`ppssa_envs.lifting.controller.PPSSAController`), but any policy may drive the env. To train one
shared policy for the robots of many episodes at once (Stable-Baselines3, Gymnasium vector
training loops), use :mod:`ppssa_envs.lifting.vector`, which steps them all in one call.

The paper gives no object model; this is the one the project chose (docs/design.md, "The object
model"):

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

Each robot's action is a `Box(0, v_command_limit, (1,), float32)`: its commanded elevation
velocity `v(k+1)`. Accepted as well: float64 arrays of shape `(1,)` and plain numbers (Python or
NumPy ints and floats, or 0-d arrays); the env computes in float64, so a float64 command is used
exactly (the PPSSA controller sends float64, which keeps the env bit-identical to the batch core).
The upper bound is `v_command_limit` rounded up to float32; a command above `v_command_limit`
but within that rounding is clipped to it. NaN, values outside the box, arrays of another shape
and non-numbers (strings, bytes, bools, complex numbers, dicts) raise `ValueError` naming the
agent and the value. Every live agent needs an action; unknown agents are rejected.

## Observation Space

Each robot observes what its behaviours read, a `Box` of shape `(5,)`, `float32`, with finite
bounds that the dynamics cannot leave:

| Num | Observation                      | Min | Max                                                             |
|-----|----------------------------------|-----|-----------------------------------------------------------------|
| 0   | contact height `z`               | 0   | `height_limit(params)` (default 16.3)                           |
| 1   | commanded velocity `v`           | 0   | `v_command_limit`                                               |
| 2   | object tilt `τ` (degrees)        | 0   | 90                                                              |
| 3   | 1 if this robot is the lowest    | 0   | 1                                                               |
| 4   | 1 if this robot is the highest   | 0   | 1                                                               |

Why the height bound holds: a contact starts at most at `initial_height_max` and rises per step by
`min(v, cap) · ΔT` with `v ≤ v_command_limit` and `cap ≤ v_unloaded` (the load only lowers the
cap), for at most `horizon` steps, so `z ≤ initial_height_max + horizon · ΔT ·
min(v_command_limit, v_unloaded)` (0.3 + 200 · 0.01 · 8 = 16.3 by default); the bound is widened
by a relative 1e-9 for float rounding and rounded up to float32 (:func:`height_limit`). Heights
never fall (speeds are `≥ 0`). Every bound is rounded up to float32, so the float32 observation of
any reachable state is inside the box (tested over thousands of random and PPSSA steps).

The observations are float32 roundings of the float64 simulation. The behaviours' thresholds
(`z ≥ z_goal`, `τ > τ0`) can flip when a value lies within float32 rounding of them, so a policy
that must reproduce the batch core bit for bit reads :meth:`LiftingParallelEnv.exact_observations`
(float64, the same rows); :func:`ppssa_envs.lifting.controller.run_episode` does.

`state()` returns every robot's height, every robot's velocity, then the tilt (shape `(7,)`,
float32), as a centralised critic expects; `state_space` is its `Box` (the same bounds).
`exact_state()` is the float64 original.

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
The reward is always `info["step_reward"] + info["lost_reward"]` (below).

## Info

`reset()` and every `step()` give each agent a dict with the same keys and types; no entry is an
array, so vector wrappers, replay buffers and info specs built from the reset infos take it as is:

| Key           | Type    | At reset | After step `k`                                                      |
|---------------|---------|----------|---------------------------------------------------------------------|
| `episode_seed`| `int`   | the episode's seed | the same                                                  |
| `step`        | `int`   | 0        | `k`, the steps taken                                                |
| `tilt`        | `float` | `τ(0)`   | `τ(k)` (degrees)                                                    |
| `failed`      | `bool`  | False    | the object slipped on this step                                     |
| `success`     | `bool`  | False    | the episode ended without failure, every contact within 0.5 of the goal and `τ < τ0` |
| `step_reward` | `float` | 0.0      | the step's own reward (31)-(35), without the lost steps             |
| `lost_steps`  | `int`   | 0        | on the slip step, `horizon − k` (the steps lost); otherwise 0      |
| `lost_reward` | `float` | 0.0      | on the slip step, the lost steps' summed reward; otherwise 0.0     |

The reward of each lost step `j = k+1 … k+lost_steps` is
`lifting_task.lost_step_reward(j)`, a function of `j` alone, so the per-step list (the batch
core's `lost_reward` trace row) is recovered from `step` and `lost_steps`:
:meth:`ppssa_envs.lifting.controller.PPSSAController.record_rewards` does it, and its trace keeps
`lost_reward` of shape `(horizon − k,)`.

## Starting State

Contact heights uniform in `[0, initial_height_max]` (0.3) each, commanded velocities 0; the
mass uniform in `mass_range` (`(0.5, 1.0)`); the c.g. uniform in the contact triangle, shrunk
towards its centroid by `cg_spread` (0.6). Every episode is drawn from its own *episode seed*
(an integer in `[0, 2**64)`), which makes it the same episode as
`lifting_task.simulate(..., seeds=[e])`:

* `reset(options={"episode_seed": e})` plays episode `e`;
* `reset(seed=s)` (`s` an integer `≥ 0`) seeds the env's generator and draws the episode seed
  from it; later `reset()` calls continue that generator (PettingZoo's seeding convention);
* `reset()` on an env that was **never seeded** draws every episode seed from fresh OS entropy.
  So copies of an unseeded env (pickled, deep-copied, forked — as SuperSuit's
  `concat_vec_envs_v1` makes them) play different episodes, never the same ones. Copies of a
  seeded env continue the same generator and play the same episodes (as copies of a seeded
  Gymnasium env do).

## Episode End

1. Termination: the tilt exceeds `tilt_limit` (the object slipped): every agent terminates.
2. Truncation: `horizon` steps (200, i.e. 2 s at `ΔT = 0.01 s`) have passed.

All agents end together; the episode counts as a **success** as in the info table above.

## Rendering

`render_mode=None`, `"rgb_array"` (a `(320, 480, 3)` uint8 schematic side view: robots, contact
heights, the object, the goal line and a tilt gauge) or `"human"` (the same picture in a pygame
window, drawn by `reset()` and every `step()` at `1/ΔT` frames per second, as Gymnasium's and
PettingZoo's envs do; `render()` then returns None; `close()` closes the window). `"human"` needs
pygame (`pip install "ppssa[render]"`); headless machines can set `SDL_VIDEODRIVER=dummy`. One
window per process (pygame's limit): several human-rendered envs draw into the same window.

## Vector envs, SuperSuit and Stable-Baselines3

For training one policy shared by the robots, :mod:`ppssa_envs.lifting.vector` is the supported
path: `LiftingVectorEnv(num_copies=N)` (a Gymnasium `VectorEnv`) and `sb3_vec_env(num_copies=N)`
(an SB3 `VecEnv`) step the `3 N` robots of `N` episodes in one batch-core call, seed every copy
separately and reproducibly (`PPO(..., seed=s)` works) and keep the terminal infos.

PettingZoo's SB3 tutorial path works too (`supersuit.pettingzoo_env_to_vec_env_v1`, then
`concat_vec_envs_v1(..., base_class="stable_baselines3")`; `normalize_obs_v0` accepts the finite
bounds), within what SuperSuit 3.11 can do:

* `concat_vec_envs_v1` makes its copies by pickling the env. Copies of an env that was never
  seeded draw their own episodes (fresh entropy at every reset); copies of an env already reset
  with a seed (the tutorial's `env.reset(seed=seed)` before converting) carry the same generator
  and **replay the same episodes**. Convert the env unseeded, or seed the copies through
  SuperSuit's inner Gymnasium vector env, `venv.venv.reset(seed=s)` (copy `i` gets `s + i`).
* `PPO(..., seed=s)` raises `AttributeError: 'ConcatVecEnv' object has no attribute 'seed'`
  (SuperSuit's vector env has no `seed()`); seed as above and without `seed=`.
* On an episode's last step SuperSuit merges the next episode's reset info into the step's
  info: the keys are this env's, but `failed`, `success`, `step`, ... hold the new episode's
  values (`terminal_observation` is kept). It also passes no `TimeLimit.truncated`, so SB3 does
  not bootstrap the value of truncated episodes.

## Arguments

``` python
lifting_v1.parallel_env(render_mode=None, params=None, max_cycles=None, **overrides)
lifting_v1.env(...)       # AEC: parallel_to_aec(parallel_env(...)) (order enforcing)
lifting_v1.raw_env(...)   # AEC without the order-enforcing wrapper
```

`render_mode`: see Rendering. `params`: a `ppssa_envs.lifting.simulator.LiftingParams`; `max_cycles`:
PettingZoo's name for `horizon`; `overrides`: any `LiftingParams` field (`horizon`, `dt`,
`delta_z`, `tau0`, `tilt_limit`, `hurry_up_literal`, `contact_radius`, ...), validated with a clear
error.

## Version History

* v1 (current): float32 spaces with finite bounds derived from the model; one info schema
  (reset and step infos with the same scalar keys; `lost_reward` is the lost steps' sum and
  `lost_steps` their count, where it was the per-step array); `env()` / `raw_env()` AEC factories;
  `render_mode="human"`; unseeded envs draw each episode from fresh entropy; spaces held in
  dicts (no `lru_cache` keeping envs alive). Rewards and dynamics unchanged. (These changes were
  first made under v0; Gymnasium and PettingZoo bump the version when behaviour changes.)
* v0 (first release): float64 spaces, unbounded height, per-step `lost_reward` array in the
  failing step's info, parallel API only. The id `ppssa/Lifting-v0` and `ppssa_envs.lifting_v0`
  stay as aliases: they make the v1 env and warn (`DeprecationWarning`) with what changed.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from ppssa_envs.core.validation import ArgumentError
from ppssa_envs.lifting import simulator as task
from ppssa_envs.lifting.rendering import LiftingWindow, draw_lifting_frame
from ppssa_envs.lifting.single_step import SingleEpisode
from ppssa_envs.lifting.spec import AGENTS, INFO_KEYS, N_OBS, _float32_at_least, height_limit, observation_bounds  # noqa: F401

__all__ = ["parallel_env", "env", "raw_env", "LiftingParallelEnv", "AGENTS", "height_limit",
           "observation_bounds", "INFO_KEYS"]

def _fresh_episode_seed() -> int:
    """An episode seed from OS entropy, in the range reset(seed=...) draws from ([0, 2**63))."""
    return int.from_bytes(os.urandom(8), "little") >> 1


def parallel_env(render_mode: str | None = None, params: task.LiftingParams | None = None,
                 **overrides: Any) -> "LiftingParallelEnv":
    """Create the lifting env (PettingZoo parallel API); arguments as in the module docstring."""
    return LiftingParallelEnv(render_mode=render_mode, params=params, **overrides)


def raw_env(render_mode: str | None = None, params: task.LiftingParams | None = None,
            **overrides: Any) -> AECEnv:
    """The lifting env as an AEC env (PettingZoo's ``parallel_to_aec_wrapper``), unwrapped.

    Robots act in the order ``robot_0, robot_1, robot_2``; the physics steps once all three
    acted, so the AEC and parallel envs play the same episodes.
    """
    return parallel_to_aec_wrapper(parallel_env(render_mode=render_mode, params=params, **overrides))


def env(render_mode: str | None = None, params: task.LiftingParams | None = None,
        **overrides: Any) -> AECEnv:
    """The lifting env as an AEC env with PettingZoo's order-enforcing wrapper
    (``parallel_to_aec(parallel_env(...))``), as ``pettingzoo.make("aec", "ppssa/Lifting-v1")``."""
    return parallel_to_aec(parallel_env(render_mode=render_mode, params=params, **overrides))


class LiftingParallelEnv(ParallelEnv):
    """Three robots lifting an object; the PettingZoo spec is the module docstring.

    The episode runs in :class:`~ppssa_envs.lifting.single_step.SingleEpisode` (one episode in
    Python floats, the batch model's operations in its order: the same bits, without numpy's
    per-call cost on arrays of three).
    """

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
        self._episode: SingleEpisode | None = None  # the running episode (Python floats)
        self.lost_tail_table = task.lost_tail_table(self.params)
        self.episode_seed: int | None = None
        self._window: LiftingWindow | None = None

        limit = self.params.v_command_limit
        low, high = observation_bounds(self.params)
        self._action_high = float(_float32_at_least(limit))  # what a float32 sample can reach
        self._command_limit = float(limit)
        self._agent_order = tuple(self.possible_agents)  # what step() reads actions by
        self._agent_set = frozenset(self.possible_agents)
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
        self._episode = SingleEpisode(self.episode_seed, self.params)
        self.agents = list(self.possible_agents)
        observations = self._observations()
        info = {"episode_seed": self.episode_seed, "step": 0, "tilt": self._episode.tilt,
                "failed": False, "success": False, "step_reward": 0.0, "lost_steps": 0, "lost_reward": 0.0}
        infos = {agent: dict(info) for agent in self.agents}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]):
        episode = self._episode
        if episode is None or not self.agents:
            raise RuntimeError("step() called on an env that is not running; call reset() first")
        v0, v1, v2 = self._commands(actions)
        r0, r1, r2, failed = episode.advance(v0, v1, v2)
        steps = episode.step
        agents = self.agents  # every possible agent while the episode runs (all end together)
        if failed:  # the lost rest of the horizon is paid on the slip step, so reward sums span the horizon
            lost = float(self.lost_tail_table[steps])
            lost_steps = self.params.horizon - steps
            rewards = dict(zip(agents, (r0 + lost, r1 + lost, r2 + lost)))
            truncated_now = False
        else:
            lost, lost_steps = 0.0, 0
            rewards = dict(zip(agents, (r0, r1, r2)))
            truncated_now = steps >= self.params.horizon
        # a new table every step: callers may keep the observations they were given
        table = np.array(episode.observation_rows(), dtype=np.float32)
        observations = dict(zip(agents, table))
        terminations = dict.fromkeys(agents, failed)
        truncations = dict.fromkeys(agents, truncated_now)
        done = failed or truncated_now
        success = done and not failed and episode.at_goal()
        tilt, seed = episode.tilt, self.episode_seed
        infos = {
            agent: {"episode_seed": seed, "step": steps, "tilt": tilt, "failed": failed, "success": success,
                    "step_reward": own, "lost_steps": lost_steps, "lost_reward": lost}
            for agent, own in zip(agents, (r0, r1, r2))
        }
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _commands(self, actions: dict[str, Any]) -> list[float]:
        """Every robot's command, float: a dict of float arrays ``(1,)`` inside the box is read
        here with one type, shape and range check each; anything else (plain numbers, 0-d
        arrays, bad actions and their errors) goes through :meth:`_command_from`."""
        if type(actions) is dict and actions.keys() == self._agent_set:
            accepted, limit = self._action_high, self._command_limit
            command = []
            for agent in self._agent_order:
                value = actions[agent]
                if type(value) is np.ndarray and value.shape == (1,) and value.dtype.char in "fd":  # float32/64
                    v = value.item()
                    if 0.0 <= v <= accepted:  # (False for NaN)
                        command.append(v if v <= limit else limit)  # min(v, limit)
                        continue
                break
            else:
                return command
        return self._command_from(actions).tolist()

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

    def _observation_table(self) -> np.ndarray:
        """Every robot's observation row, float64 ``(3, 5)``."""
        return np.array(self._episode.observation_rows())

    def _observations(self) -> dict[str, np.ndarray]:
        table = np.array(self._episode.observation_rows(), dtype=np.float32)
        return {agent: table[i] for i, agent in enumerate(self.possible_agents) if agent in self.agents}

    def exact_observations(self) -> dict[str, np.ndarray]:
        """Every robot's observation in float64: the values the float32 observations round.

        For policies that must reproduce the batch core bit for bit (the PPSSA controller);
        the rows of all ``possible_agents``, also after the episode ended.
        """
        if self._episode is None:
            raise RuntimeError("exact_observations() called before reset()")
        table = self._observation_table()
        return {agent: table[i] for i, agent in enumerate(self.possible_agents)}

    def exact_state(self) -> np.ndarray:
        """``state()`` in float64 (heights, velocities, tilt), as the simulation holds it."""
        if self._episode is None:
            raise RuntimeError("state() called before reset()")
        return np.array(self._episode.state_row(), dtype=np.float64)

    def state(self) -> np.ndarray:
        return self.exact_state().astype(np.float32)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._episode is None:
            raise RuntimeError("render() called before reset()")
        episode = self._episode
        frame = draw_lifting_frame(np.array(episode.z), episode.tilt, self.params.z_goal, self.params.tau0,
                                   self.params.tilt_limit, episode.failed)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = LiftingWindow(fps=1.0 / self.params.dt, caption="ppssa lifting_v1")
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_window"] = None  # a pygame window does not travel; a copy opens its own
        return state

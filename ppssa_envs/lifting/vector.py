"""
# Lifting, vectorised: many episodes of the three-robot task in one call

| Import             | `from ppssa_envs.lifting.vector import LiftingVectorEnv`; `from ppssa_envs.lifting.sb3 import sb3_vec_env` |
|--------------------|------------------------------------------------------------------------------------|
| Creation           | `LiftingVectorEnv(num_copies=N)` (Gymnasium `VectorEnv`), `sb3_vec_env(num_copies=N)` (Stable-Baselines3 `VecEnv`, extra `sb3`) |
| Sub-environments   | `num_envs = 3 * N`: row `3c + i` is robot `i` of copy `c` (one shared policy)      |
| Actions            | Continuous, `Box(0, v_command_limit, (1,), float32)` per row                       |
| Observations       | `Box((5,), float32)` per row, the bounds of `ppssa_envs.lifting.lifting`              |
| Autoreset          | Gymnasium: `AutoresetMode.NEXT_STEP`; SB3: its own (same step, `terminal_observation`) |
| Backed by          | the batch core's step-wise functions (`ppssa_envs.lifting.simulator.advance`, ...)     |

## Description

`N` independent copies of the lifting task (`ppssa_envs.lifting.lifting`: same model, spaces,
rewards (31)-(35), lost steps, episode end) stepped together: one `step` applies the commands of
all `3 N` robots with one call of the batch core on arrays of shape `(N, 3)`, no Python loop over
robots or episodes. Each robot is one row (one sub-environment) of the vector env, so a
single-agent algorithm trains **one policy shared by all robots** (parameter sharing, as
PettingZoo's SB3 tutorial does with SuperSuit), with `3 N` transitions per step. Copies end and
restart independently.

Every copy plays exactly what `lifting_v1.parallel_env()` plays from the same episode seed under
the same commands, bit for bit (tested), and what `lifting_task.simulate` plays for a PPSSA.

## Action Space

`action_space` is the batch of `3 N` rows of `Box(0, v_command_limit, (1,), float32)` (shape
`(3N, 1)`); `(3N,)` arrays and float64 are accepted as well. Commands above `v_command_limit`
but within its float32 rounding are clipped to it. NaN, values outside the box, a wrong shape or
a non-numeric dtype raise `ValueError` naming the first bad row.

## Observation Space

Rows of the lifting env's observation (`z`, `v`, `τ`, lowest, highest), float32, shape `(3N, 5)`;
bounds as in `ppssa_envs.lifting.lifting` (finite, derived from the model).

## Rewards

Per row, the lifting env's reward of that robot: (31)-(35), with the lost rest of the horizon
added on the step where the object slipped. Rewards are float64 arrays of shape `(3N,)`.

## Info

The same eight keys on every row at every reset and step (the lifting env's info schema:
`episode_seed`, `step`, `tilt`, `failed`, `success`, `step_reward`, `lost_steps`,
`lost_reward`, see `ppssa_envs.lifting.lifting`):

* Gymnasium: `infos[key]` is an array of shape `(3N,)` (`episode_seed` uint64, `step` and
  `lost_steps` int64, `failed` and `success` bool, the rest float64) with Gymnasium's mask
  `infos["_" + key]`, all True.
* SB3: a list of `3N` dicts with these keys as Python scalars plus `"TimeLimit.truncated"`
  (`bool`, every row); rows whose episode ended on this step also carry
  `"terminal_observation"` (their last observation, float32 `(5,)`), as SB3's own vector envs
  do; `reset_infos` holds the new episodes' infos.

## Seeding

Copy `c`'s `j`-th episode has the episode seed `f(key_c, j)` (a SplitMix64 mix,
`ppssa_envs.core.seeding.episode_uniforms`, 53 bits), where `key_c` is word `c` of
`numpy.random.SeedSequence(seed).generate_state(N)`. So:

* `reset(seed=s)` (Gymnasium) or `seed(s)` then `reset()` (SB3; `PPO(..., seed=s)` calls it)
  gives every copy its own reproducible stream of episodes; copy `c`'s stream does not depend on
  `N`; later `reset()` calls and autoresets continue the streams.
* Never seeded: every episode seed is fresh OS entropy (copies of an unseeded env never replay
  each other), as in `ppssa_envs.lifting.lifting`.
* `reset(options={"episode_seeds": seeds})` (`N` integers in `[0, 2**64)`) starts copy `c` on
  episode `seeds[c]`; later autoresets continue the copies' streams. SB3: `set_options(...)`
  before `reset()`.

## Episode End and Autoreset

A copy terminates when its object slips (all three rows `terminated`) and is truncated after
`horizon` steps (all three rows `truncated`).

* Gymnasium (`metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP`, the mode Gymnasium's vector
  wrappers expect): the step that ends an episode returns its last observation; the next `step`
  ignores that copy's actions and returns the first observation of its next episode, reward 0,
  `terminated = truncated = False` and the new episode's reset info.
* SB3 (`sb3_vec_env`): SB3's convention, same step: `dones` is `terminated or truncated`, the
  returned observation is already the next episode's first one, the last one is in
  `info["terminal_observation"]`, and `info["TimeLimit.truncated"]` tells a truncation from a
  failure (so SB3 bootstraps truncated episodes and not failed ones).

## Arguments

``` python
LiftingVectorEnv(num_copies=1, params=None, **overrides)
sb3_vec_env(num_copies=1, params=None, **overrides)   # ppssa_envs.lifting.sb3, needs the sb3 extra
```

`num_copies`: episodes played at once (`N ≥ 1`); `params` / `overrides`: as for
`lifting_v1.parallel_env` (any `LiftingParams` field). `sb3_vec_env` and `LiftingSB3VecEnv`
live in `ppssa_envs.lifting.sb3`, which imports Stable-Baselines3, hence torch; this module and
the Gymnasium env need neither (and do not import that module). No rendering: watch an episode with
`lifting_v1.parallel_env(render_mode=...)`.

## Version History

* v0: Initial release.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ppssa_envs.core.validation import ArgumentError, check_int
from ppssa_envs.lifting import model as task
from ppssa_envs.lifting.spec import INFO_KEYS, N_OBS, observation_bounds
from ppssa_envs.core.seeding import episode_uniforms

__all__ = ["LiftingBatch", "LiftingVectorEnv"]

N_ROBOTS = task.N_ROBOTS
#: dtype of each info key in the Gymnasium vector env's info arrays
INFO_DTYPES = {"episode_seed": np.uint64, "step": np.int64, "tilt": np.float64, "failed": np.bool_,
               "success": np.bool_, "step_reward": np.float64, "lost_steps": np.int64, "lost_reward": np.float64}
_STREAM_STRIDE = np.uint64(0xD1B54A32D192ED03)  # odd: episode j of a copy is key + j * stride, then mixed


def _check_seed(seed: Any, name: str = "seed") -> int | None:
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} must be an integer >= 0 or None, got {seed!r}")
    return int(seed)


class LiftingBatch:
    """The shared core: ``num_copies`` lifting episodes stepped together in float64.

    Not an env itself (no autoreset): :class:`LiftingVectorEnv` and ``LiftingSB3VecEnv`` are its
    two faces. Arrays are per copy ``(N,)`` or per copy and robot ``(N, 3)``.
    """

    def __init__(self, num_copies: int, params: task.LiftingParams | None = None, **overrides: Any) -> None:
        check_int("num_copies", num_copies, 1)
        if params is not None and not isinstance(params, task.LiftingParams):
            raise ArgumentError(
                f"params must be a ppssa_envs.lifting.simulator.LiftingParams (or None), got {type(params).__name__}; "
                "pass single fields as keyword overrides, e.g. LiftingVectorEnv(4, horizon=100)"
            )
        params = task.LiftingParams() if params is None else params
        self.params = params.replace(**overrides) if overrides else params
        self.num_copies = int(num_copies)
        self.lost_tail = task.lost_tail_table(self.params)
        low, high = observation_bounds(self.params)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_high = float(high[1])  # v_command_limit rounded up to float32
        self.single_action_space = spaces.Box(np.float32(0.0), np.float32(self.action_high), shape=(1,),
                                              dtype=np.float32)
        self._keys: np.ndarray | None = None  # per-copy stream keys; None: never seeded
        self._episode_index = np.zeros(self.num_copies, dtype=np.uint64)
        self.episode_seeds = np.zeros(self.num_copies, dtype=np.uint64)
        self.state: task.LiftingState | None = None

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None) -> None:
        """Give copy ``c`` the stream key ``SeedSequence(seed).generate_state(N)[c]`` (fresh
        entropy for None) and restart every stream at its first episode."""
        seed = _check_seed(seed)
        self._keys = np.random.SeedSequence(seed).generate_state(self.num_copies, np.uint64)
        self._episode_index[:] = 0

    def _draw_episode_seeds(self, copies: np.ndarray) -> np.ndarray:
        if self._keys is None:  # never seeded: fresh entropy, so copies of this env never replay each other
            return np.frombuffer(os.urandom(8 * copies.size), dtype=np.uint64) >> np.uint64(1)
        with np.errstate(over="ignore"):  # the stream arithmetic wraps modulo 2**64 by design
            counters = self._keys[copies] + self._episode_index[copies] * _STREAM_STRIDE
        self._episode_index[copies] += np.uint64(1)
        return (episode_uniforms(counters, 1)[:, 0] * 2.0**53).astype(np.uint64)

    # ------------------------------------------------------------------ episodes
    def start(self, copies: np.ndarray, episode_seeds: np.ndarray | None = None) -> None:
        """Start a new episode in each of ``copies`` (int indices), from ``episode_seeds`` or the
        copies' streams."""
        if episode_seeds is None:
            episode_seeds = self._draw_episode_seeds(copies)
        fresh = task.initial_state(task.sample_episodes(episode_seeds, self.params), self.params)
        self.episode_seeds[copies] = episode_seeds
        if self.state is None or copies.size == self.num_copies:
            if self.state is None and copies.size != self.num_copies:
                raise RuntimeError("the first start() must start every copy")
            self.state = fresh
            return
        s, c = self.state, fresh.config
        s.z[copies], s.v[copies], s.tilt[copies] = fresh.z, fresh.v, fresh.tilt
        s.step[copies], s.failed[copies] = 0, False
        s.config.z0[copies], s.config.mass[copies] = c.z0, c.mass
        s.config.cg_share[copies], s.config.speed_cap[copies] = c.cg_share, c.speed_cap

    def observations(self) -> np.ndarray:
        """Every robot's observation, float32 ``(N, 3, 5)``."""
        s = self.state
        lowest, highest = task.extremes(s.z)
        obs = np.empty((self.num_copies, N_ROBOTS, N_OBS), dtype=np.float32)
        obs[:, :, 0], obs[:, :, 1], obs[:, :, 2] = s.z, s.v, s.tilt[:, None]
        obs[:, :, 3], obs[:, :, 4] = lowest, highest
        return obs

    def commands_from(self, actions: Any) -> np.ndarray:
        """Validated commands, float64 ``(N, 3)``, from actions of shape ``(3N, 1)`` or ``(3N,)``."""
        rows = N_ROBOTS * self.num_copies
        array = np.asarray(actions)
        if array.dtype.kind not in "fiu" or array.shape not in ((rows, 1), (rows,)):
            raise ValueError(
                f"actions must be a numeric array of shape ({rows}, 1) or ({rows},) (one commanded velocity per "
                f"robot row), got dtype {array.dtype} and shape {array.shape}"
            )
        command = array.reshape(self.num_copies, N_ROBOTS).astype(np.float64)
        bad = ~((command >= 0.0) & (command <= self.action_high))  # (True for NaN)
        if bad.any():
            row = int(np.flatnonzero(bad.ravel())[0])
            raise ValueError(
                f"action of row {row} (copy {row // N_ROBOTS}, robot_{row % N_ROBOTS}) is "
                f"{float(command.ravel()[row])!r}; expected a commanded velocity in [0, {self.params.v_command_limit}]"
            )
        return np.minimum(command, self.params.v_command_limit)

    def step(self, command: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every running copy by one step; copies that already ended do not move.

        Returns per copy and robot ``reward`` and ``step_reward`` ``(N, 3)``, and per copy
        ``running`` (was running before this step), ``failed`` (slipped on this step),
        ``truncated`` (reached the horizon on this step), ``success``, ``lost_steps``,
        ``lost_reward``.
        """
        s, p = self.state, self.params
        running = ~s.failed & (s.step < p.horizon)
        step_reward, slipped = task.advance(s, command, p, self.lost_tail, include_lost=False)
        steps = s.step
        lost_reward = np.where(slipped, self.lost_tail[np.minimum(steps, p.horizon)], 0.0)
        lost_steps = np.where(slipped, p.horizon - steps, 0)
        # the lost rest of the horizon is paid on the slip step, as lifting_v1 does
        reward = np.where(slipped[:, None], step_reward + lost_reward[:, None], step_reward)
        truncated = running & ~slipped & (steps >= p.horizon)
        at_goal = (np.abs(s.z - p.z_goal) < 0.5).all(axis=1) & (s.tilt < p.tau0)
        return {"reward": reward, "step_reward": step_reward, "running": running, "failed": slipped,
                "truncated": truncated, "success": truncated & at_goal, "lost_steps": lost_steps,
                "lost_reward": lost_reward}

    def info_columns(self, result: dict[str, np.ndarray] | None = None,
                     copies: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The info keys as arrays per row ``(3N,)`` (or for the rows of ``copies``), from a
        :meth:`step` result, or the reset values when ``result`` is None."""
        s = self.state
        rows = self.num_copies if copies is None else copies.size
        pick = (lambda a: a) if copies is None else (lambda a: a[copies])
        per_copy = {"episode_seed": pick(self.episode_seeds), "step": pick(s.step), "tilt": pick(s.tilt)}
        if result is None:
            zeros_f, zeros_b = np.zeros(rows), np.zeros(rows, dtype=bool)
            per_copy.update(failed=zeros_b, success=zeros_b, lost_steps=np.zeros(rows, dtype=np.int64),
                            lost_reward=zeros_f)
            step_reward = np.zeros((rows, N_ROBOTS))
        else:
            per_copy.update({k: pick(result[k]) for k in ("failed", "success", "lost_steps", "lost_reward")})
            step_reward = pick(result["step_reward"])
        columns = {k: np.repeat(np.asarray(v, dtype=INFO_DTYPES[k]), N_ROBOTS) for k, v in per_copy.items()}
        columns["step_reward"] = step_reward.reshape(-1)
        return {k: columns[k] for k in INFO_KEYS}

    def reset_all(self, seed: int | None = None, options: dict | None = None) -> None:
        """Start every copy on a new episode (seed / options as in the module docstring)."""
        seed = _check_seed(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict (e.g. {{'episode_seeds': [...]}}) or None, got {options!r}")
        unknown = set(options or {}) - {"episode_seeds"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown, key=repr)}; the only option is 'episode_seeds'")
        if seed is not None:
            self.seed(seed)
        episode_seeds = None
        if options and options.get("episode_seeds") is not None:
            episode_seeds = _episode_seed_array(options["episode_seeds"], self.num_copies)
        self.start(np.arange(self.num_copies), episode_seeds)


def _episode_seed_array(seeds: Any, num_copies: int) -> np.ndarray:
    values = list(seeds) if not isinstance(seeds, (str, bytes)) and np.ndim(seeds) == 1 else None
    if (values is None or len(values) != num_copies
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
                       and 0 <= v < 2**64 for v in values)):
        raise ValueError(
            f"options['episode_seeds'] must be {num_copies} integers in [0, 2**64) (one per copy), got {seeds!r}"
        )
    return np.array([int(v) for v in values], dtype=np.uint64)


class LiftingVectorEnv(VectorEnv):
    """Gymnasium ``VectorEnv`` of ``num_copies`` lifting episodes, one row per robot
    (``num_envs = 3 * num_copies``); the spec is the module docstring."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None, **overrides: Any) -> None:
        self._adopt(LiftingBatch(num_copies, params, **overrides))

    def _adopt(self, core: LiftingBatch) -> None:
        """Take ``core``'s sizes and spaces (a subclass passes its own batch core)."""
        self.core = core
        self.params = self.core.params
        self.num_copies = self.core.num_copies
        self.num_envs = N_ROBOTS * self.num_copies
        self.render_mode = None
        self.single_observation_space = self.core.single_observation_space
        self.single_action_space = self.core.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._ended = np.zeros(self.num_copies, dtype=bool)  # ended on the last step: reset on this one

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=_check_seed(seed))  # seeds self.np_random, Gymnasium's convention
        self.core.reset_all(seed=seed, options=options)
        self._ended[:] = False
        return self._observations(), self._infos(self.core.info_columns())

    def step(self, actions: Any):
        if self.core.state is None:
            raise RuntimeError("step() called before reset()")
        command = self.core.commands_from(actions)
        result = self.core.step(command)  # the copies that ended last step do not move
        columns = self.core.info_columns(result)
        ended_before = np.flatnonzero(self._ended)
        if ended_before.size:  # NEXT_STEP autoreset: their next episode starts now
            self.core.start(ended_before)
            rows = (ended_before[:, None] * N_ROBOTS + np.arange(N_ROBOTS)).ravel()
            for key, values in self.core.info_columns(None, ended_before).items():
                columns[key][rows] = values
        self._ended = result["failed"] | result["truncated"]
        rewards = result["reward"].reshape(-1)  # zero for the copies that were reset
        terminations = np.repeat(result["failed"], N_ROBOTS)
        truncations = np.repeat(result["truncated"], N_ROBOTS)
        return self._observations(), rewards, terminations, truncations, self._infos(columns)

    def _observations(self) -> np.ndarray:
        """Every row's observation, ``(num_envs, obs)`` (a subclass with a wider observation keeps this)."""
        return self.core.observations().reshape(self.num_envs, self.single_observation_space.shape[0])

    def _infos(self, columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        infos: dict[str, np.ndarray] = {}
        for key, values in columns.items():
            infos[key] = values
            infos["_" + key] = np.ones(self.num_envs, dtype=bool)
        return infos

    def render(self) -> None:
        raise NotImplementedError(
            "LiftingVectorEnv does not render; watch an episode with lifting_v1.parallel_env(render_mode=...)"
        )

    def __repr__(self) -> str:
        return f"LiftingVectorEnv(num_copies={self.num_copies}, num_envs={self.num_envs})"

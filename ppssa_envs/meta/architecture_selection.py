"""
## Description

Architecture selection as a Gymnasium environment: the agent picks the layer ordering of a
purely parallel subsumption architecture (PPSSA), and one step runs one whole episode of a task
(by default the three-robot lifting task, :mod:`ppssa_envs.lifting.lifting`) with every robot using
that ordering. It is the paper's learning problem (§II): find ``T* = argmax_T V_T`` (5), where
``V_T = E[r_t]`` (4) is the expected per-step reward of the team under ``T``.

With the default constant observation this is a multi-armed bandit with
``n!/(n-m)!`` arms (120 for the lifting task). The reward alone is what a generic RL agent
(Stable-Baselines3) sees; the paper's ZO and FO learners use the per-step trace in ``info`` for
hierarchical credit assignment — that asymmetry is what the benchmarks compare.

``gymnasium.make("ppssa/ArchitectureSelection-v1", task="lifting", ...)`` after
``import ppssa_envs``, or ``gymnasium.make("ppssa_envs:ppssa/ArchitectureSelection-v1")``.

## Action Space

`action_encoding="discrete"` (default): `Discrete(n!/(n-m)!)`, the index of an ordering in
lexicographic order (``ppssa_envs.encode`` / ``ppssa_envs.decode``; ``env.unwrapped.decode_action``).

`action_encoding="multidiscrete"`: `MultiDiscrete([n] * m)`, the behaviour index of each layer,
top first. A replicated behaviour is always suppressed by its upper copy in a PPSSA,
so by default (`repeats="reject"`) an action that repeats a behaviour raises a `ValueError`.
With `repeats="collapse"` (single env only) the paper's replicated representation is accepted and
run as what it is equivalent to: the ordering with each lower copy removed (fewer layers);
`info["architecture"]` then shows the collapsed ordering. Use `collapse` (or `Discrete`) with
algorithms that sample the action space freely, such as `check_env`.

## Observation Space

`Box(0, 1, (1,), float32)`, always `[0.]`: the problem is a bandit (no state carries over between
lifting episodes, and the random object is not observable before the episode).

## Rewards

The team's mean per-step reward over the episode's fixed horizon:
``reward = sum over steps and robots of r(k) / (horizon * robots)``, with ``r(k)`` the task's
per-robot reward (for lifting, paper (31)-(35); a failed episode scores its lost steps, see
:mod:`ppssa_envs.lifting.lifting`): ``(trace reward sum + robots * lost_reward sum) / (horizon * robots)``.

## Info

| Key              | Value                                                                          |
|------------------|--------------------------------------------------------------------------------|
| `architecture`   | the ordering, a tuple of behaviour indices, top layer first                    |
| `action`         | the action's ordering index                                                     |
| `trace`          | a `ppssa_envs.core.trace.Trace` over the episode's steps `t` and robots `r`: `active` (t, r, n) bool (every behaviour, index order), `controlling` (t, r) int controlling **layer** (−1 none), `next_active` (t, r) int next active layer (−1 none), `reward` (t, r) float (the steps that ran), `lost_reward` (horizon − t,) float: each step lost after the object slipped (empty otherwise). One object, so vector envs batch it as an object array whatever the episode lengths |
| `success`        | the object reached the goal without slipping and with τ < τ0                  |
| `failed`         | the object slipped                                                             |
| `max_tilt`       | largest tilt of the episode (degrees)                                          |
| `final_heights`  | (robots,) contact heights at the end                                           |
| `episode_seed`   | the seed that drew the episode (replayable with `options={"episode_seed": s}`) |
| `episode_reward` | the step's reward (the team's mean per-step reward), repeated for learners     |
| `n_steps`        | steps the episode ran (fewer than the horizon when it ended early)             |
| `controlling_sequence_reward` | the task's declaration (`Task.controlling_sequence_reward`): the reward is a function of the controlling-behaviour sequence, so an episode is what every ordering that hands control to the same behaviours would have earned on it (what `trace-eb` pools on) |

The outcome keys (`success`, `failed`, `max_tilt`, `final_heights` for lifting) are the task's
declared outcome schema (`task.outcome_schema()`: name -> dtype and shape); other tasks have
their own. One builder (`EpisodeBatch.info`) makes the single env's and the vector env's infos,
with the same keys.

## Starting State

Nothing to start: every step draws a fresh episode. The reset info has the step info's keys and
types with "no episode yet" values (`action` −1, `architecture` of −1s, a `trace` of 0 steps,
`n_steps` 0, zero outcomes of the declared schema's dtypes and shapes, `episode_seed` the fixed
next one or −1); no episode is run to make it. `reset(seed=s)` seeds the generator that
draws the episode seeds; `reset(options={"episode_seed": e})` fixes the next episode.

## Episode End

Every step is a whole lifting episode: `terminated=True` after each step, `truncated=False`.
Stepping again without a reset is allowed and runs another episode (a bandit has no state).

## Arguments

| Parameter         | Type   | Default      | Description                                                    |
|-------------------|--------|--------------|----------------------------------------------------------------|
| `task`            | str    | `"lifting"`  | a name in `ppssa_envs.core.task.TASKS`                             |
| `n_layers`        | int    | n            | number of layers `m`, `1 <= m <= n`                            |
| `action_encoding` | str    | `"discrete"` | `"discrete"` or `"multidiscrete"`                              |
| `repeats`         | str    | `"reject"`   | `MultiDiscrete` actions with a repeated behaviour: `"reject"` or `"collapse"` |
| `record_trace`    | bool   | `True`       | put the per-step trace in `info` (False: faster, reward only) |
| `render_mode`     | str    | None         | `"rgb_array"`: the last frame of the last episode (lifting)    |
| `**task_kwargs`   |        |              | the task's parameters, e.g. `delta_z=0.05`, `horizon=200`      |

## Vectorized environment

`gymnasium.make_vec("ppssa/ArchitectureSelection-v1", num_envs=N, vectorization_mode="vector_entry_point")`
gives :class:`ArchitectureSelectionVectorEnv`, which runs the `N` episodes of a step in one call
of the batch core. Its `info` has the single env's keys as batched arrays (`action` (N,),
`architecture` (N, m), `success` (N,), ..., `n_steps` (N,)) and `trace`, an object array of N
`Trace`s; its reset info is the single env's reset info, batched.

Autoreset: every step is a whole episode and nothing carries over, so there is nothing to reset;
the default `autoreset_mode=AutoresetMode.DISABLED` says so, and stepping again without a reset
is allowed. Gymnasium's vector wrappers accept it, observation wrappers included
(`FlattenObservation`, `DtypeObservation`, `TransformObservation`, `NormalizeReward`,
`ClipReward`, `DictInfoToList`; tested), except:

* `NormalizeObservation` demands `NEXT_STEP`: a NEXT_STEP bandit would spend every other step on
  a reset, and normalising a constant observation means nothing;
* `RecordEpisodeStatistics` reads `DISABLED` as `NEXT_STEP` (it expects a reset after every
  termination), so its episode lengths are only right with `autoreset_mode="same_step"` (or a
  `reset()` between steps).

`autoreset_mode=AutoresetMode.SAME_STEP` (or `"same_step"`) reports every step as Gymnasium's
`SyncVectorEnv` does in that mode (`final_obs` / `final_info` with their masks); Gymnasium's
observation wrappers refuse that mode. `gym.make_vec(..., vectorization_mode="sync" | "async")`
works too (with Gymnasium's own `NEXT_STEP` autoreset: every other step resets).

## Version History

* v1 (current): what changed since v0's first release (the results of an episode do not):
  `info["trace"]` is a `Trace` object (it was a dict of arrays, which broke `SyncVectorEnv` /
  `AsyncVectorEnv` when episode lengths differed); reset and step infos carry the same keys;
  the single and the vector env's infos have the same keys (`n_steps` in the single env,
  `action` in the vector env, and a batched reset info where the vector env returned `{}`); the
  reset info comes from the task's declared outcome schema (no probe episode); the vector env's
  autoreset mode defaults to `DISABLED` (it was `SAME_STEP`).
* v0: Initial release. The id `ppssa/ArchitectureSelection-v0` stays registered as an alias: it
  makes the v1 env and warns (`DeprecationWarning`) with the changes above.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ppssa_envs.core.orderings import all_orderings, decode, encode, n_orderings, validate_ordering
from ppssa_envs.core.task import EpisodeBatch, Task, make_task, outcome_schema_of
from ppssa_envs.core.trace import Trace
from ppssa_envs.core.validation import EPISODE_SEED_MAX, check_bool, check_int, check_seed

__all__ = ["ArchitectureSelectionEnv", "ArchitectureSelectionVectorEnv", "V0_CHANGES"]

#: what ``ppssa/ArchitectureSelection-v1`` changed since v0's first release (the v0 alias says it)
V0_CHANGES = ("info['trace'] is a Trace object (was a dict of arrays); reset and step infos have the same keys; the "
              "single and the vector env's infos have the same keys (n_steps, action; a batched vector reset info "
              "instead of {}); reset infos from the task's declared outcome schema; the vector env's autoreset mode "
              "defaults to DISABLED (was SAME_STEP). Episode results are unchanged")

ENCODINGS = ("discrete", "multidiscrete")
_SEED_HIGH = 2**63 - 1


class _Selection:
    """What the single and the vector env share: the task, the action encoding, the info."""

    def _setup(self, task: str | Task, n_layers: int | None, action_encoding: str,
               record_trace: bool, task_kwargs: dict[str, Any], repeats: str = "reject") -> None:
        if not isinstance(task, str) and not callable(getattr(task, "run", None)):
            raise ValueError(f"task must be a registered task name or a Task object (with run()), got {task!r}")
        if not isinstance(task, str) and task_kwargs:
            raise ValueError(f"task parameters {sorted(task_kwargs)} apply to a task given by name, not to {task!r}")
        self.task: Task = make_task(task, **task_kwargs) if isinstance(task, str) else task
        # handed on in every info (a duck-typed task without the declaration: False, as Task's default)
        self._declared = bool(getattr(self.task, "controlling_sequence_reward", False))
        n = self.task.n_behaviors
        self.n_behaviors = n
        self.n_layers = n if n_layers is None else n_layers
        self.n_orderings = n_orderings(n, self.n_layers)  # validates n_layers
        if action_encoding == "discrete" and self.n_orderings > _SEED_HIGH:
            raise ValueError(f"n={n}, m={self.n_layers} has {self.n_orderings} orderings, more than a Discrete "
                             "action space holds (int64); use action_encoding='multidiscrete'")
        if action_encoding not in ENCODINGS:
            raise ValueError(f"action_encoding must be one of {ENCODINGS}, got {action_encoding!r}")
        self.action_encoding = action_encoding
        if repeats not in ("reject", "collapse"):
            raise ValueError(f"repeats must be 'reject' or 'collapse', got {repeats!r}")
        self.repeats = repeats
        self.record = "trace" if check_bool("record_trace", record_trace) else "none"
        self._single_action_space = (
            spaces.Discrete(self.n_orderings) if action_encoding == "discrete"
            else spaces.MultiDiscrete([n] * self.n_layers)
        )
        self._single_observation_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self._next_episode_seed: int | None = None
        self._last_batch: EpisodeBatch | None = None
        self._outcome_schema: dict[str, tuple[Any, tuple[int, ...]]] | None = None
        self._placeholders: dict[int, EpisodeBatch] = {}

    def decode_action(self, action: Any) -> tuple[int, ...]:
        """The ordering an action stands for (validated; a clear error for a bad action)."""
        if self.action_encoding == "discrete":
            value = np.asarray(action)
            if value.shape not in ((), (1,)) or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(
                    f"action {action!r} must be one integer ordering index in [0, {self.n_orderings})"
                )
            return decode(int(value.reshape(())), self.n_behaviors, self.n_layers)
        value = np.asarray(action)
        if value.shape != (self.n_layers,):
            raise ValueError(
                f"action {action!r} must be {self.n_layers} behaviour indices (MultiDiscrete), got shape {value.shape}"
            )
        layers = value.tolist()
        if self.repeats == "collapse":  # drop every lower copy of a replicated behaviour
            layers = list(dict.fromkeys(layers))
            return validate_ordering(layers, self.n_behaviors, names=self.task.behavior_names)
        return validate_ordering(layers, self.n_behaviors, self.n_layers, self.task.behavior_names)

    def encode_ordering(self, ordering: Any) -> Any:
        """The action that picks ``ordering`` (the inverse of :meth:`decode_action`)."""
        ordering = validate_ordering(ordering, self.n_behaviors, self.n_layers, self.task.behavior_names)
        if self.action_encoding == "discrete":
            return encode(ordering, self.n_behaviors)
        return np.array(ordering, dtype=np.int64)

    def _action_index(self, ordering: tuple[int, ...]) -> int:
        return encode(ordering, self.n_behaviors)

    def outcome_schema(self) -> dict[str, tuple[Any, tuple[int, ...]]]:
        """The task's per-episode outcomes in ``info``: name -> (dtype, shape of one episode's value),
        as the task declares them (``task.outcome_schema()``). A task object without that hook
        (a duck-typed task predating :class:`~ppssa_envs.core.task.Task`'s declaration) is asked
        by one probe episode instead, once."""
        if self._outcome_schema is None:
            declared = getattr(self.task, "outcome_schema", None)
            if callable(declared):
                self._outcome_schema = dict(declared())
            else:
                probe = self.task.run(np.array([tuple(range(self.n_layers))]), np.array([0]), record="none")
                self._outcome_schema = outcome_schema_of(probe)
        return self._outcome_schema

    def _placeholder(self, count: int) -> EpisodeBatch:
        """``count`` "no episode yet" entries whose :meth:`EpisodeBatch.info` is the reset info."""
        if self._placeholders.get(count) is None:
            self._placeholders[count] = EpisodeBatch.placeholder(
                count, self.task.n_robots, self.n_behaviors, self.n_layers, self.outcome_schema(),
                record_trace=self.record != "none")
        return self._placeholders[count]


class ArchitectureSelectionEnv(_Selection, gym.Env):
    """Choose a PPSSA layer ordering; one step runs one whole episode. Spec: the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, task: str | Task = "lifting", n_layers: int | None = None,
                 action_encoding: str = "discrete", record_trace: bool = True,
                 render_mode: str | None = None, repeats: str = "reject", **task_kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self._setup(task, n_layers, action_encoding, record_trace, task_kwargs, repeats)
        self.render_mode = render_mode
        self.action_space = self._single_action_space
        self.observation_space = self._single_observation_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=check_seed("seed", seed))
        self._next_episode_seed = _episode_seed_option(options)
        return np.zeros(1, dtype=np.float32), self._reset_info()

    def _reset_info(self) -> dict[str, Any]:
        """The step info's keys with the same types, for "no episode yet" (the module docstring)."""
        seed = -1 if self._next_episode_seed is None else self._next_episode_seed
        return self._placeholder(1).info(0, episode_seed=seed, action=-1, controlling_sequence_reward=self._declared)

    def step(self, action: Any):
        ordering = self.decode_action(action)
        seed = self._next_episode_seed
        if seed is None:
            seed = int(self.np_random.integers(_SEED_HIGH))
        self._next_episode_seed = None
        record = "full" if self.render_mode == "rgb_array" else self.record
        batch = self.task.run(np.array([ordering]), np.array([seed]), record=record)
        self._last_batch = batch
        info = batch.info(0, episode_seed=seed, action=self._action_index(ordering),
                          controlling_sequence_reward=self._declared)
        return np.zeros(1, dtype=np.float32), float(batch.episode_reward[0]), True, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._last_batch is None or not hasattr(self.task, "render"):
            return np.full((320, 480, 3), 255, dtype=np.uint8)
        return self.task.render(self._last_batch, 0)


class ArchitectureSelectionVectorEnv(_Selection, VectorEnv):
    """``num_envs`` architecture-selection bandits stepped in one batch-core call."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, num_envs: int = 1, task: str | Task = "lifting", n_layers: int | None = None,
                 action_encoding: str = "discrete", record_trace: bool = True,
                 render_mode: str | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.DISABLED,
                 **task_kwargs: Any) -> None:
        num_envs = check_int("num_envs", num_envs, 1)
        if render_mode is not None:
            raise ValueError("the vector architecture-selection env does not render")
        modes = {AutoresetMode.DISABLED: AutoresetMode.DISABLED, AutoresetMode.SAME_STEP: AutoresetMode.SAME_STEP,
                 "disabled": AutoresetMode.DISABLED, "same_step": AutoresetMode.SAME_STEP}
        if not isinstance(autoreset_mode, (str, AutoresetMode)) or autoreset_mode not in modes:
            raise ValueError(f"autoreset_mode must be AutoresetMode.DISABLED or AutoresetMode.SAME_STEP "
                             f"(or 'disabled' / 'same_step'), got {autoreset_mode!r}")
        self.metadata = {**type(self).metadata, "autoreset_mode": modes[autoreset_mode]}
        self._setup(task, n_layers, action_encoding, record_trace, task_kwargs)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_action_space = self._single_action_space
        self.single_observation_space = self._single_observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._orderings = all_orderings(self.n_behaviors, self.n_layers) if self.n_orderings <= 1_000_000 else None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=check_seed("seed", seed))
        self._next_episode_seed = _episode_seed_option(options, self.num_envs)
        if self._next_episode_seed is None:
            seeds = np.full(self.num_envs, -1, dtype=np.int64)
        else:
            seeds = self._fixed_seeds(self._next_episode_seed)
        info = self._placeholder(self.num_envs).info(
            None, episode_seed=seeds, action=np.full(self.num_envs, -1, dtype=np.int64),
            controlling_sequence_reward=self._declared)
        return np.zeros((self.num_envs, 1), dtype=np.float32), info

    def _fixed_seeds(self, first: int) -> np.ndarray:
        return np.uint64(first) + np.arange(self.num_envs, dtype=np.uint64)

    def step(self, actions: Any):
        actions = np.asarray(actions)
        if self.action_encoding == "discrete":
            if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer):
                raise ValueError(f"actions must be {self.num_envs} integer ordering indices, got {actions!r}")
            bad = (actions < 0) | (actions >= self.n_orderings)
            if bad.any():
                raise ValueError(
                    f"action {int(actions[bad][0])} is out of range [0, {self.n_orderings})"
                )
            orderings = self._orderings[actions] if self._orderings is not None else np.array(
                [decode(int(a), self.n_behaviors, self.n_layers) for a in actions])
        else:
            if actions.shape != (self.num_envs, self.n_layers):
                raise ValueError(f"actions must have shape ({self.num_envs}, {self.n_layers}), got {actions.shape}")
            orderings = np.array([self.decode_action(a) for a in actions])
        if self._next_episode_seed is not None:
            seeds = self._fixed_seeds(self._next_episode_seed)
            self._next_episode_seed = None
        else:
            seeds = self.np_random.integers(_SEED_HIGH, size=self.num_envs)
        batch = self.task.run(orderings, seeds, record=self.record)
        if self.action_encoding == "discrete":
            indices = actions.astype(np.int64)
        else:  # the ordering index, as the single env reports it (object ints beyond int64)
            indices = [encode(tuple(int(b) for b in row), self.n_behaviors) for row in orderings]
            indices = np.array(indices, dtype=np.int64 if self.n_orderings <= _SEED_HIGH else object)
        info = batch.info(None, episode_seed=seeds, action=indices,
                          controlling_sequence_reward=self._declared)
        obs = np.zeros((self.num_envs, 1), dtype=np.float32)
        terminated = np.ones(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            # as Gymnasium's SyncVectorEnv reports it: every sub-env ended this step, its final
            # observation and info are under "final_obs" / "final_info" (the same episode results
            # are also at the top level, where a bandit user looks for them)
            info["final_obs"], info["_final_obs"] = obs.copy(), terminated.copy()
            info["final_info"] = {k: v for k, v in info.items() if k not in ("final_obs", "_final_obs")}
            info["_final_info"] = terminated.copy()
        return obs, batch.episode_reward.astype(np.float64), terminated, truncated, info


def _episode_seed_option(options: dict | None, count: int = 1) -> int | None:
    """The fixed episode seed of ``reset(options={"episode_seed": s})``: an integer with
    ``s + count - 1 <= 2**64 - 1`` (a vector env of ``count`` sub-envs plays ``s, s+1, ...``)."""
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict such as {{'episode_seed': 7}}, got {options!r}")
    if "episode_seed" not in options:
        return None
    return check_int("options['episode_seed']", options["episode_seed"], 0, EPISODE_SEED_MAX - (count - 1))


def _warn_v0() -> None:
    warnings.warn("ppssa/ArchitectureSelection-v0 is an alias of ppssa/ArchitectureSelection-v1, which it makes; "
                  f"changes since v0: {V0_CHANGES}", DeprecationWarning, stacklevel=3)


def make_v0(**kwargs: Any) -> ArchitectureSelectionEnv:
    """The entry point of the old id ``ppssa/ArchitectureSelection-v0``: the v1 env, with a warning."""
    _warn_v0()
    return ArchitectureSelectionEnv(**kwargs)


def make_vector_v0(**kwargs: Any) -> ArchitectureSelectionVectorEnv:
    """The vector entry point of the old id ``ppssa/ArchitectureSelection-v0``: the v1 vector env."""
    _warn_v0()
    return ArchitectureSelectionVectorEnv(**kwargs)

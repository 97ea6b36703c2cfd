"""
# Lifting with a learned arbiter: each robot picks, every step, which active behaviour controls

| Import             | `from ppssa_envs.lifting.arbiter import LiftingArbiterVectorEnv`; `from ppssa_envs.lifting.sb3 import sb3_arbiter_vec_env` |
|--------------------|------------------------------------------------------------------------------------|
| Creation           | `LiftingArbiterVectorEnv(num_copies=N)` (Gymnasium `VectorEnv`), `sb3_arbiter_vec_env(num_copies=N)` (Stable-Baselines3 `VecEnv`, extra `sb3`) |
| Sub-environments   | `num_envs = 3 * N`: row `3c + i` is robot `i` of copy `c` (one shared policy)      |
| Actions            | `Discrete(5)` per row: the index of the behaviour that controls (`ppssa_envs.BEHAVIOR_NAMES`) |
| Observations       | `Box((10,), float32)` per row: the lifting observation, then the 5 activations     |
| Autoreset          | Gymnasium: `AutoresetMode.NEXT_STEP`; SB3: its own (same step, `terminal_observation`) |
| Backed by          | the batch core's step-wise functions (`lifting_task.observe`, `activations`, `commands`, `advance`) |

## Description

The PPSSA's arbitration (a fixed priority order over the five behaviours (26)-(30): the highest
active layer controls) replaced by a **state-dependent switch**: every step, each robot's policy
chooses which of its behaviours controls, seeing its observation and which behaviours are
active. The chosen behaviour's command ((26)-(30), evaluated on the float64 state exactly as the
batch core does) is the robot's commanded velocity. Everything else (the object model, rewards
(31)-(35), lost steps, episode end, seeding, autoreset, the eight info keys) is
`ppssa_envs.lifting.vector`'s, of which this env is a variant over the same `LiftingBatch`.

A fixed ordering `T` is one particular arbiter (pick the highest active behaviour of `T`), so the
arbiter's policy class contains every PPSSA: comparing a learned arbiter with the best ordering
asks whether a state-dependent switch does better than any fixed order. Played with the
choices a PPSSA would make, a copy is bit for bit the episode
`lifting_task.simulate(ordering, [episode_seed])` plays (tested).

## Action Space

`Discrete(5)` per row; the batch is `MultiDiscrete([5] * 3N)` (Gymnasium) and SB3's `(3N,)`
integer arrays. Accepted: integer arrays (or integral floats, as SB3 hands discrete actions
over) of shape `(3N,)` or `(3N, 1)`; anything else (a value outside `0..4`, a non-integral float,
NaN, a wrong shape) raises `ValueError` naming the first bad row.

**Choosing an inactive behaviour** (its predicate is false in this state): the choice is
*masked*: the robot is controlled by the highest active behaviour of the `fallback` ordering,
by default `ppssa_envs.HAND_DESIGNED`, i.e. what the hand-designed PPSSA would do. So every step
is controlled by an active behaviour, as in any PPSSA, and the set of commands a robot can
send is the same as under every ordering. It is not penalised, but it is reported: the info key
`inactive_choice` is True on such rows, and `controlling_behavior` says which behaviour
controlled. A consequence to keep in mind when reading results: an arbiter that has learned
nothing still acts like the fallback ordering wherever it picks an inactive behaviour; pass
another `fallback` (any full ordering of the five) to see how much that default helps.

## Observation Space

Per row, float32, shape `(10,)`: columns 0-4 are `ppssa_envs.lifting.lifting`'s observation (`z`,
`v`, `τ`, lowest, highest; the same bounds), columns 5-9 are the activations of `push_more`,
`dont_go_fast`, `stop_at_goal`, `hurry_up`, `slow_down` in this state (0 or 1), computed from the
float64 state (so they are exactly what the behaviours' predicates see, even where a float32
rounding of `z` or `τ` lies on a threshold). `push_more` is always active.

## Rewards

As `ppssa_envs.lifting.vector`: per row, (31)-(35) of that robot, with the lost rest of the
horizon added on the step where the object slipped; float64 `(3N,)`. The team's mean per-step
reward of an episode (the meta-environment's episode reward, `V_T`) is the sum of its three rows'
rewards over the episode divided by `3 · horizon`.

## Info

`ppssa_envs.lifting.vector`'s eight keys, plus on every row at every reset and step:

* `controlling_behavior` (int): the behaviour index that controlled this step (-1 at reset and
  on the first step of a NEXT_STEP autoreset);
* `inactive_choice` (bool): the policy chose an inactive behaviour and the fallback controlled.

Gymnasium: arrays of shape `(3N,)` with their `"_" + key` masks; SB3: Python scalars in each
row's dict (plus `TimeLimit.truncated` and, at an episode's end, `terminal_observation`, the last
`(10,)` observation).

## Seeding, Episode End and Autoreset

Exactly `ppssa_envs.lifting.vector`'s: copy `c`'s stream of episode seeds comes from
`SeedSequence(seed)` word `c`; `options={"episode_seeds": [...]}` starts copy `c` on a given
episode; a copy terminates when its object slips and is truncated after `horizon` steps.

## Arguments

``` python
LiftingArbiterVectorEnv(num_copies=1, params=None, fallback=HAND_DESIGNED, **overrides)
sb3_arbiter_vec_env(num_copies=1, params=None, fallback=HAND_DESIGNED, **overrides)  # ppssa_envs.lifting.sb3, needs the sb3 extra
```

`fallback`: an ordering of all five behaviours (indices or names, top layer first) that decides
when the chosen behaviour is inactive. The other arguments are `ppssa_envs.lifting.vector`'s.

## Version History

* v0: Initial release.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.ppssa import controlling_behavior
from ppssa_envs.core.validation import ArgumentError
from ppssa_envs.lifting import model as task
from ppssa_envs.lifting.spec import INFO_KEYS, N_OBS
from ppssa_envs.lifting.vector import INFO_DTYPES, N_ROBOTS, LiftingBatch, LiftingVectorEnv

__all__ = ["ARBITER_INFO_KEYS", "N_ARBITER_OBS", "ArbiterBatch", "LiftingArbiterVectorEnv"]

N_BEHAVIORS = task.N_BEHAVIORS
N_ARBITER_OBS = N_OBS + N_BEHAVIORS
#: the info keys of every row: the lifting env's, then the arbiter's own
ARBITER_INFO_KEYS = INFO_KEYS + ("controlling_behavior", "inactive_choice")
ARBITER_INFO_DTYPES = {**INFO_DTYPES, "controlling_behavior": np.int64, "inactive_choice": np.bool_}


class ArbiterBatch(LiftingBatch):
    """:class:`~ppssa_envs.lifting.vector.LiftingBatch` whose actions are behaviour indices.

    :meth:`commands_from` turns each row's choice into the chosen behaviour's command (the
    ``fallback`` ordering's highest active behaviour when the choice is inactive) and remembers
    the controlling behaviour and whether the choice was inactive for the step's infos.
    """

    def __init__(self, num_copies: int, params: task.LiftingParams | None = None,
                 fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> None:
        super().__init__(num_copies, params, **overrides)
        if self.params.behaviors != task.BEHAVIOR_NAMES:  # its action space is the paper's five
            raise ArgumentError(f"the arbiter env arbitrates the paper's five behaviours "
                                f"({', '.join(task.BEHAVIOR_NAMES)}); got LiftingParams.behaviors="
                                f"{self.params.behaviors}: use the batch simulator for other behaviours")
        try:  # all five layers, so that one (push_more) is always active
            self.fallback = validate_ordering(fallback, N_BEHAVIORS, n_layers=N_BEHAVIORS, names=task.BEHAVIOR_NAMES)
        except ValueError as error:
            raise ValueError(f"fallback must be an ordering of all {N_BEHAVIORS} behaviours (indices or names, "
                             f"top layer first), got {fallback!r}: {error}") from None
        low, high = self.single_observation_space.low, self.single_observation_space.high
        self.single_observation_space = spaces.Box(
            np.concatenate([low, np.zeros(N_BEHAVIORS, np.float32)]),
            np.concatenate([high, np.ones(N_BEHAVIORS, np.float32)]), dtype=np.float32)
        self.single_action_space = spaces.Discrete(N_BEHAVIORS)
        self.controlling = np.full((self.num_copies, N_ROBOTS), -1, dtype=np.int64)
        self.inactive = np.zeros((self.num_copies, N_ROBOTS), dtype=bool)

    def start(self, copies: np.ndarray, episode_seeds: np.ndarray | None = None) -> None:
        super().start(copies, episode_seeds)
        self.controlling[copies], self.inactive[copies] = -1, False

    def activations(self) -> np.ndarray:
        """Every behaviour's activation in the current state, bool ``(N, 3, 5)``."""
        return task.activations(task.observe(self.state), self.params)

    def observations(self) -> np.ndarray:
        """Every robot's observation and activations, float32 ``(N, 3, 10)``."""
        obs = np.empty((self.num_copies, N_ROBOTS, N_ARBITER_OBS), dtype=np.float32)
        obs[:, :, :N_OBS] = super().observations()
        obs[:, :, N_OBS:] = self.activations()
        return obs

    def choices_from(self, actions: Any) -> np.ndarray:
        """Validated behaviour indices, int64 ``(N, 3)``, from actions of shape ``(3N,)`` or ``(3N, 1)``."""
        rows = N_ROBOTS * self.num_copies
        array = np.asarray(actions)
        if array.dtype.kind not in "fiu" or array.shape not in ((rows,), (rows, 1)):
            raise ValueError(
                f"actions must be an integer array of shape ({rows},) or ({rows}, 1) (one behaviour index per "
                f"robot row), got dtype {array.dtype} and shape {array.shape}"
            )
        flat = array.reshape(-1)
        with np.errstate(invalid="ignore"):
            bad = ~((flat >= 0) & (flat < N_BEHAVIORS) & (flat == np.floor(flat)))  # (True for NaN)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"action of row {row} (copy {row // N_ROBOTS}, robot_{row % N_ROBOTS}) is {flat[row].item()!r}; "
                f"expected a behaviour index in 0..{N_BEHAVIORS - 1} ({', '.join(task.BEHAVIOR_NAMES)})"
            )
        return flat.astype(np.int64).reshape(self.num_copies, N_ROBOTS)

    def commands_from(self, actions: Any) -> np.ndarray:
        """The commands ``(N, 3)`` of the chosen behaviours (masked to the fallback's highest active
        behaviour where the choice is inactive), from the float64 state as the batch core does."""
        choice = self.choices_from(actions)
        obs = task.observe(self.state)
        active = task.activations(obs, self.params)  # (N, 3, 5)
        proposals = task.commands(obs, self.params)  # (N, 3, 5)
        # the fallback ordering's arbitration (push_more is always active, so some layer is)
        fallback = controlling_behavior(active, self.fallback, default=self.fallback[-1])
        chosen_active = np.take_along_axis(active, choice[..., None], axis=-1)[..., 0]
        behavior = np.where(chosen_active, choice, fallback)
        self.controlling, self.inactive = behavior, ~chosen_active
        return np.take_along_axis(proposals, behavior[..., None], axis=-1)[..., 0]

    def info_columns(self, result: dict[str, np.ndarray] | None = None,
                     copies: np.ndarray | None = None) -> dict[str, np.ndarray]:
        columns = super().info_columns(result, copies)
        pick = (lambda a: a) if copies is None else (lambda a: a[copies])
        if result is None:
            rows = N_ROBOTS * (self.num_copies if copies is None else copies.size)
            columns["controlling_behavior"] = np.full(rows, -1, dtype=np.int64)
            columns["inactive_choice"] = np.zeros(rows, dtype=bool)
        else:
            columns["controlling_behavior"] = pick(self.controlling).reshape(-1).copy()
            columns["inactive_choice"] = pick(self.inactive).reshape(-1).copy()
        return columns


class LiftingArbiterVectorEnv(LiftingVectorEnv):
    """Gymnasium ``VectorEnv`` of ``num_copies`` lifting episodes whose robots pick their
    controlling behaviour (``num_envs = 3 * num_copies``); the spec is the module docstring."""

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None,
                 fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> None:
        self._adopt(ArbiterBatch(num_copies, params, fallback, **overrides))
        self.fallback = self.core.fallback

    # reset() and step() are LiftingVectorEnv's: the batch core (ArbiterBatch) turns choices into
    # commands and adds the activation mask to the observation

    def render(self) -> None:
        raise NotImplementedError(
            "LiftingArbiterVectorEnv does not render; watch an episode with lifting_v1.parallel_env(render_mode=...)"
        )

    def __repr__(self) -> str:
        return f"LiftingArbiterVectorEnv(num_copies={self.num_copies}, num_envs={self.num_envs})"

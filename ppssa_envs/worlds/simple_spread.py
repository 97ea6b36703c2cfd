"""``mpe2``'s ``simple_spread`` as a PPSSA task: ``task="simple-spread"`` (needs the extra ``[mpe]``).

A multi-agent world nobody here wrote: the Farama Foundation's Multi-Particle Environments
(``mpe2``, the maintained MPE; ``simple_spread_v4``, discrete actions: 0 nothing, 1 left, 2
right, 3 down, 4 up). Three agents must cover three landmarks; every agent gets the shared
reward ``-(sum over landmarks of the distance to the closest agent)`` (weight ``1 -
local_ratio``) plus its own ``-1`` per collision with another agent (weight ``local_ratio``), so
every step reward is negative. Each agent runs the same five behaviours on its own 18-dimensional
observation ``o = (own velocity (2), own position (2), landmarks relative to it (3 × 2), the other
agents relative to it (2 × 2), communication (4))``, vectorised over a batch of observations;
"towards" / "away from" a relative position ``d`` is the action along its larger component.

| index | name         | active when                                                        | action |
|-------|--------------|--------------------------------------------------------------------|--------|
| 0     | `avoid`      | another agent closer than `avoid_radius`                           | away from the nearest agent |
| 1     | `hold`       | a landmark closer than `hold_radius`                               | 0 (nothing) |
| 2     | `brake`      | own speed above `max_speed`                                        | against the velocity |
| 3     | `go_free`    | some landmark is closer to this agent than to every other agent   | towards the nearest such landmark |
| 4     | `go_nearest` | always                                                             | towards the nearest landmark |

The hand-designed ordering (:data:`HAND_DESIGNED`) is a user's first guess, ``avoid > hold >
brake > go_free > go_nearest``: do not collide, stay on a landmark once there, do not overshoot,
head for a landmark nobody else is closer to, else for the nearest one. The episode reward is the
team's mean per-step reward over the ``horizon`` (the env's ``max_cycles``), as in every
:class:`~ppssa_envs.core.behavior_task.BehaviorTask`; the reward is a function of what the
controlling behaviours did (``controlling_sequence_reward``). Episodes differ by their start
(``reset(seed=...)`` places agents and landmarks; the dynamics are deterministic).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.core.validation import check_int, check_number

__all__ = ["BEHAVIOR_NAMES", "HAND_DESIGNED", "SimpleSpreadTask", "make_behaviors", "require_mpe2", "MPE2_VERSION"]

#: the mpe2 version this task was written and tested against (the ``mpe`` extra pins it)
MPE2_VERSION = "1.2.0"
N_AGENTS = 3
BEHAVIOR_NAMES = ("avoid", "hold", "brake", "go_free", "go_nearest")
AVOID, HOLD, BRAKE, GO_FREE, GO_NEAREST = range(5)
#: do not collide; stay on a landmark; do not overshoot; a free landmark, else the nearest
HAND_DESIGNED = (AVOID, HOLD, BRAKE, GO_FREE, GO_NEAREST)
NOTHING, LEFT, RIGHT, DOWN, UP = range(5)


def towards(d: np.ndarray) -> np.ndarray:
    """The discrete action that moves along the larger component of each direction ``d`` (k, 2)."""
    horizontal = np.abs(d[:, 0]) >= np.abs(d[:, 1])
    return np.where(horizontal, np.where(d[:, 0] > 0, RIGHT, LEFT), np.where(d[:, 1] > 0, UP, DOWN)).astype(np.int64)


def make_behaviors(avoid_radius: float = 0.3, hold_radius: float = 0.1, max_speed: float = 0.6) -> tuple[Behavior, ...]:
    """The five behaviours (index order :data:`BEHAVIOR_NAMES`), vectorised over ``(k, 18)``."""

    def landmarks(o: np.ndarray) -> np.ndarray:
        return o[:, 4:10].reshape(-1, 3, 2)

    def others(o: np.ndarray) -> np.ndarray:
        return o[:, 10:14].reshape(-1, 2, 2)

    def nearest(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        distance = np.linalg.norm(points, axis=-1)
        index = np.argmin(distance, axis=1)
        rows = np.arange(len(points))
        return points[rows, index], distance[rows, index]

    def free_mask(o: np.ndarray) -> np.ndarray:
        marks, mates = landmarks(o), others(o)
        mine = np.linalg.norm(marks, axis=-1)  # (k, 3)
        theirs = np.linalg.norm(marks[:, :, None, :] - mates[:, None, :, :], axis=-1).min(axis=2)  # (k, 3)
        return mine < theirs

    def go_free(o: np.ndarray) -> np.ndarray:
        distance = np.where(free_mask(o), np.linalg.norm(landmarks(o), axis=-1), np.inf)
        target = landmarks(o)[np.arange(len(o)), np.argmin(distance, axis=1)]
        return towards(target)

    return (
        Behavior("avoid", lambda o: nearest(others(o))[1] < avoid_radius, lambda o: towards(-nearest(others(o))[0]),
                 vectorized=True, description="another agent too close: move away from it"),
        Behavior("hold", lambda o: nearest(landmarks(o))[1] < hold_radius, lambda o: np.full(len(o), NOTHING),
                 vectorized=True, description="on a landmark: do nothing"),
        Behavior("brake", lambda o: np.linalg.norm(o[:, 0:2], axis=1) > max_speed, lambda o: towards(-o[:, 0:2]),
                 vectorized=True, description="too fast: push against the velocity"),
        Behavior("go_free", lambda o: free_mask(o).any(axis=1), go_free, vectorized=True,
                 description="a landmark closer to me than to any other agent: go to the nearest such"),
        Behavior("go_nearest", lambda o: np.ones(len(o), dtype=bool), lambda o: towards(nearest(landmarks(o))[0]),
                 vectorized=True, description="always: go to the nearest landmark"),
    )


def require_mpe2() -> Any:
    """``mpe2.simple_spread_v4``, or an ImportError naming the extra when mpe2 is missing."""
    try:
        from mpe2 import simple_spread_v4
    except ImportError as error:
        raise ImportError(
            f"task 'simple-spread' needs mpe2: pip install 'ppssa[mpe]' (mpe2=={MPE2_VERSION})") from error
    return simple_spread_v4


class SimpleSpreadTask(BehaviorTask):
    """``mpe2``'s ``simple_spread_v4`` (3 agents) under five behaviours (module docstring).

    Args:
        horizon: the env's ``max_cycles``, steps per episode (default 25, the env's default).
        local_ratio: the env's weight of the collision penalty (in [0, 1], default 0.5).
        avoid_radius, hold_radius, max_speed: the behaviours' thresholds (> 0).
    """

    #: the environment only sees what the controlling behaviours did
    controlling_sequence_reward = True
    #: default episodes per ordering of the exhaustive ranking (5! orderings, 3 agents each)
    oracle_episodes = 8

    def __init__(self, horizon: int = 25, local_ratio: float = 0.5, avoid_radius: float = 0.3,
                 hold_radius: float = 0.1, max_speed: float = 0.6) -> None:
        module = require_mpe2()
        horizon = check_int("horizon (the env's max_cycles)", horizon, 1)
        self.local_ratio = check_number("local_ratio", local_ratio, 0.0, 1.0)
        thresholds = {name: check_number(name, value, 0.0, low_open=True) for name, value in
                      (("avoid_radius", avoid_radius), ("hold_radius", hold_radius), ("max_speed", max_speed))}
        self.thresholds = thresholds
        super().__init__(module.parallel_env, make_behaviors(**thresholds), horizon=horizon, name="simple-spread",
                         hand_designed=HAND_DESIGNED,
                         env_kwargs={"N": N_AGENTS, "local_ratio": self.local_ratio, "max_cycles": horizon,
                                     "continuous_actions": False},
                         config_extra={**thresholds, "mpe2": MPE2_VERSION})

    def source_modules(self) -> tuple[str, ...]:
        return ("ppssa_envs.core.behavior_task", "ppssa_envs.worlds.simple_spread", "ppssa_envs.core.ppssa",
                "mpe2.simple_spread.simple_spread")

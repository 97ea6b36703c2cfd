"""MountainCar as a PPSSA task: ``task="mountaincar"`` (every step reward is -1).

Gymnasium's ``MountainCar-v0`` (actions: 0 accelerate left, 1 do not accelerate, 2 accelerate
right; reward -1 every step until the car reaches the flag at ``position >= 0.5``, at most 200
steps; the engine is too weak to drive straight up, so the car must swing back and forth to
build up energy) under five behaviours of the README's kind, vectorised over a batch of
observations ``o = (position, velocity)``:

| index | name          | active when                                        | action          |
|-------|---------------|----------------------------------------------------|-----------------|
| 0     | `finish`      | high on the right slope: `position > finish_position` | 2 (right)    |
| 1     | `wall`        | close to the left wall: `position < wall_position`  | 2 (right)       |
| 2     | `pump_left`   | moving left: `velocity < 0`                         | 0 (left)        |
| 3     | `pump_right`  | moving right: `velocity > 0`                        | 2 (right)       |
| 4     | `coast`       | always                                              | 1 (no push)     |

The hand-designed ordering (:data:`HAND_DESIGNED`) is ``finish > wall > pump_left > pump_right >
coast``, a user's first guess: drive up the last slope, push off the left wall, otherwise push in
the direction of motion (that adds energy on every half swing), coast last. ``pump_left`` and
``pump_right`` are never active together. It is not the best ordering: ``finish`` above
``pump_left`` fights a car that rolls back from the right slope instead of letting it swing
(``docs/worlds.md`` has the ranking).

The episode reward is the return divided by the horizon, the steps after the car reached the
flag counting 0 (:mod:`ppssa_envs.core.behavior_task`): ``-1`` for an ordering that never
arrives, ``-(steps to the flag) / horizon`` otherwise. Every step reward the learners see is -1:
the world where a learner that is not shift-invariant (an unweighted sum, an initial value of 0
for an entry never credited) shows it (``docs/worlds.md``). Outcome per episode: ``success``
(reached the flag).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.core.validation import check_int, check_number

__all__ = ["BEHAVIOR_NAMES", "HAND_DESIGNED", "MountainCarTask", "make_behaviors"]

ENV_ID = "MountainCar-v0"
BEHAVIOR_NAMES = ("finish", "wall", "pump_left", "pump_right", "coast")
FINISH, WALL, PUMP_LEFT, PUMP_RIGHT, COAST = range(5)
#: drive up the last slope; push off the left wall; push with the motion; coast last
HAND_DESIGNED = (FINISH, WALL, PUMP_LEFT, PUMP_RIGHT, COAST)
LEFT, NOTHING, RIGHT = range(3)


def make_behaviors(finish_position: float = 0.2, wall_position: float = -0.9) -> tuple[Behavior, ...]:
    """The five behaviours (index order :data:`BEHAVIOR_NAMES`), vectorised over ``(k, 2)``."""

    def push(action: int):
        return lambda o: np.full(len(o), action)

    return (
        Behavior("finish", lambda o: o[:, 0] > finish_position, push(RIGHT), vectorized=True,
                 description="high on the right slope: accelerate right"),
        Behavior("wall", lambda o: o[:, 0] < wall_position, push(RIGHT), vectorized=True,
                 description="close to the left wall: accelerate right"),
        Behavior("pump_left", lambda o: o[:, 1] < 0, push(LEFT), vectorized=True,
                 description="moving left: accelerate left"),
        Behavior("pump_right", lambda o: o[:, 1] > 0, push(RIGHT), vectorized=True,
                 description="moving right: accelerate right"),
        Behavior("coast", lambda o: np.ones(len(o), dtype=bool), push(NOTHING), vectorized=True,
                 description="always: do not accelerate"),
    )


class MountainCarTask(BehaviorTask):
    """``MountainCar-v0`` under five behaviours (module docstring).

    Args:
        horizon: steps per episode (1 to 200; default 200, the env's limit).
        finish_position: where ``finish`` takes over on the right slope (a position in [-1.2, 0.6]).
        wall_position: left of this position ``wall`` is active (a position in [-1.2, 0.6]).
    """

    #: the environment only sees what the controlling behaviours did
    controlling_sequence_reward = True
    #: default episodes per ordering of the exhaustive ranking (5! orderings; the dynamics are
    #: deterministic, episodes differ by their start position only)
    oracle_episodes = 10

    def __init__(self, horizon: int = 200, finish_position: float = 0.2, wall_position: float = -0.9) -> None:
        horizon = check_int("horizon (MountainCar-v0 ends at 200)", horizon, 1, 200)
        self.finish_position = check_number("finish_position (a position)", finish_position, -1.2, 0.6)
        self.wall_position = check_number("wall_position (a position)", wall_position, -1.2, 0.6)

        def outcomes(basic: dict[str, Any]) -> dict[str, np.ndarray]:
            return {"success": np.asarray(basic["terminated"], dtype=bool)}

        super().__init__(ENV_ID, make_behaviors(self.finish_position, self.wall_position), horizon=horizon,
                         name="mountaincar", hand_designed=HAND_DESIGNED, outcomes=outcomes,
                         config_extra={"finish_position": self.finish_position, "wall_position": self.wall_position})

    def source_modules(self) -> tuple[str, ...]:
        return ("ppssa_envs.core.behavior_task", "ppssa_envs.worlds.mountain_car", "ppssa_envs.core.ppssa",
                "gymnasium.envs.classic_control.mountain_car")

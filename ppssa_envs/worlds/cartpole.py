"""CartPole as a PPSSA task: ``task="cartpole"``, the README's three behaviours.

Gymnasium's ``CartPole-v1`` (actions: 0 push the cart left, 1 push it right; +1 every step while
the pole is up, at most 500 steps) under the behaviours of the README's "Your own behaviours"
example, here vectorised over a batch of observations ``o = (cart position, cart velocity, pole
angle, pole angular velocity)``, with ``falling(o) = o[2] + angular_weight * o[3]`` (> 0: the
pole is falling to the right):

| index | name          | active when                     | action                       |
|-------|---------------|---------------------------------|------------------------------|
| 0     | `catch_left`  | `falling(o) < -threshold`       | 0 (push left)                |
| 1     | `catch_right` | `falling(o) > threshold`        | 1 (push right)               |
| 2     | `recenter`    | always                          | push towards the centre      |

The hand-designed ordering (:data:`HAND_DESIGNED`) is ``catch_left > catch_right > recenter``:
catch the pole first, recentre when it is not falling (the two catches are never active
together, so their order does not matter: the 6 orderings form 3 classes). The episode reward
is the return divided by the horizon (the share of the horizon the pole stayed up;
:mod:`ppssa_envs.core.behavior_task` says why). All step rewards are +1: the world where FO's
unweighted sum (22) puts the always-active behaviour on top (``docs/worlds.md``).
"""

from __future__ import annotations

import numpy as np

from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.core.validation import check_int, check_number

__all__ = ["BEHAVIOR_NAMES", "HAND_DESIGNED", "CartPoleTask", "make_behaviors"]

ENV_ID = "CartPole-v1"
BEHAVIOR_NAMES = ("catch_left", "catch_right", "recenter")
CATCH_LEFT, CATCH_RIGHT, RECENTER = range(3)
#: catch the pole first, recentre otherwise
HAND_DESIGNED = (CATCH_LEFT, CATCH_RIGHT, RECENTER)
LEFT, RIGHT = 0, 1


def make_behaviors(threshold: float = 0.02, angular_weight: float = 0.5) -> tuple[Behavior, ...]:
    """The three behaviours (index order :data:`BEHAVIOR_NAMES`), vectorised over ``(k, 4)``."""

    def falling(o: np.ndarray) -> np.ndarray:
        return o[:, 2] + angular_weight * o[:, 3]

    return (
        Behavior("catch_left", lambda o: falling(o) < -threshold, lambda o: np.full(len(o), LEFT), vectorized=True,
                 description="the pole falls to the left: push the cart left"),
        Behavior("catch_right", lambda o: falling(o) > threshold, lambda o: np.full(len(o), RIGHT), vectorized=True,
                 description="the pole falls to the right: push the cart right"),
        Behavior("recenter", lambda o: np.ones(len(o), dtype=bool), lambda o: (o[:, 0] < 0).astype(np.int64),
                 vectorized=True, description="always: push the cart towards the centre"),
    )


class CartPoleTask(BehaviorTask):
    """``CartPole-v1`` under the README's three behaviours (module docstring).

    Args:
        horizon: steps per episode (1 to 500; default 500, the env's limit).
        threshold: how fast the pole must be falling for a catch to be active (>= 0).
        angular_weight: weight of the angular velocity in ``falling`` (>= 0).
    """

    #: the environment only sees what the controlling behaviours did
    controlling_sequence_reward = True
    #: default episodes per ordering of the exhaustive ranking (3! orderings)
    oracle_episodes = 100

    def __init__(self, horizon: int = 500, threshold: float = 0.02, angular_weight: float = 0.5) -> None:
        horizon = check_int("horizon (CartPole-v1 ends at 500)", horizon, 1, 500)
        self.threshold = check_number("threshold", threshold, 0.0)
        self.angular_weight = check_number("angular_weight", angular_weight, 0.0)
        super().__init__(ENV_ID, make_behaviors(self.threshold, self.angular_weight), horizon=horizon, name="cartpole",
                         hand_designed=HAND_DESIGNED,
                         config_extra={"threshold": self.threshold, "angular_weight": self.angular_weight})

    def source_modules(self) -> tuple[str, ...]:
        return ("ppssa_envs.core.behavior_task", "ppssa_envs.worlds.cartpole", "ppssa_envs.core.ppssa",
                "gymnasium.envs.classic_control.cartpole")

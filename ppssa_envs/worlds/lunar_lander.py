"""LunarLander as a PPSSA task: ``task="lunar_lander"`` (needs the extra ``[box2d]``).

Gymnasium's ``LunarLander-v3`` (discrete actions: 0 nothing, 1 left orientation engine, 2 main
engine, 3 right orientation engine) driven by five subsumption behaviours written for its
8-dimensional observation ``s = (x, y, vx, vy, angle, angular velocity, left leg contact,
right leg contact)`` (``x = 0`` is the pad's centre, ``y = 0`` the pad's height). The
behaviours are :class:`~ppssa_envs.core.behavior_task.Behavior` objects, vectorised over a batch of
observations; the task is a :class:`~ppssa_envs.core.behavior_task.BehaviorTask`
(``docs/lunar_lander.md``: the behaviours table, the hand-designed ordering, the ranking).

| index | name          | active when                                                       | action |
|-------|---------------|-------------------------------------------------------------------|--------|
| 0     | `cut_engines` | both legs touch the ground                                        | 0      |
| 1     | `brake`       | falling faster than the safe speed for the height: `vy < -(brake_gain * (y - hover_slope * abs(x)) + brake_margin)` | 2 (main) |
| 2     | `level`       | the tilt needs correcting: `abs(0.5 * angle + angular velocity) > level_threshold` | 1 or 3, against the tilt |
| 3     | `steer`       | the attitude that brings the lander back over the pad, `target = clip(steer_x * x + steer_vx * vx, ±steer_max)`, is off: `abs(0.5 * (target - angle) - angular velocity) > steer_threshold` | 1 or 3, towards it |
| 4     | `drift`       | always                                                             | 0      |

The hand-designed ordering (:data:`HAND_DESIGNED`) is ``cut_engines > steer > brake > level >
drift``: once down, stay down; attitude before thrust (point back over the pad, then brake:
the main engine fired at the wrong attitude pushes the lander off course); keep level when there
is nothing to steer; otherwise coast. The formulas come from the classic heuristic that ships
with Gymnasium (``gymnasium.envs.box2d.lunar_lander.heuristic``), split into separate
behaviours; ``brake_gain`` (0.5 instead of the heuristic's 1) and the both-legs condition of
``cut_engines`` are the calibration (``docs/lunar_lander.md``).

Reward for the meta-env: the episode's total LunarLander return divided by the horizon (the mean
per-step reward over the horizon, the steps after the lander crashed or came to rest counting 0;
:mod:`ppssa_envs.core.behavior_task` says why). Outcomes per episode: ``return`` (the env's return),
``success`` (came to rest, both legs down, on the pad: ``abs(x) <= pad_half_width``),
``failed`` (crashed: the env's -100 end, body contact or out of the screen),
``terminated``/``truncated`` (the env's flags; truncated = still flying at the horizon).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ppssa_envs.core.behavior_task import Behavior, BehaviorTask
from ppssa_envs.core.task import OutcomeField
from ppssa_envs.core.validation import ArgumentError, check_int, check_number

__all__ = ["LunarLanderParams", "BEHAVIOR_NAMES", "HAND_DESIGNED", "make_behaviors", "LunarLanderTask",
           "landing_outcome", "require_box2d"]

ENV_ID = "LunarLander-v3"
BEHAVIOR_NAMES = ("cut_engines", "brake", "level", "steer", "drift")
CUT_ENGINES, BRAKE, LEVEL, STEER, DRIFT = range(5)
#: once down stay down; attitude before thrust: point back over the pad, then brake; keep level; coast
HAND_DESIGNED = (CUT_ENGINES, STEER, BRAKE, LEVEL, DRIFT)
NOOP, LEFT_ENGINE, MAIN_ENGINE, RIGHT_ENGINE = range(4)


@dataclass(frozen=True)
class LunarLanderParams:
    """The behaviours' thresholds and the episode horizon (defaults: the calibrated ones)."""

    horizon: int = 600
    brake_gain: float = 0.5
    brake_margin: float = 0.1
    hover_slope: float = 0.55
    level_threshold: float = 0.1
    steer_x: float = 0.5
    steer_vx: float = 1.0
    steer_max: float = 0.4
    steer_threshold: float = 0.05
    pad_half_width: float = 0.2

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, 1, 1000)  # LunarLander-v3 ends at step 1000
        for name, value in asdict(self).items():
            if name != "horizon":
                check_number(name, value, 0)

    def replace(self, **changes: Any) -> "LunarLanderParams":
        unknown = set(changes) - set(asdict(self))
        if unknown:
            raise ArgumentError(f"unknown LunarLander parameter(s) {sorted(unknown)}; known: {sorted(asdict(self))}")
        return replace(self, **changes)


def make_behaviors(params: LunarLanderParams | None = None) -> tuple[Behavior, ...]:
    """The five behaviours (index order :data:`BEHAVIOR_NAMES`), vectorised over ``(k, 8)`` batches."""
    p = LunarLanderParams() if params is None else params

    def down(s: np.ndarray) -> np.ndarray:
        return (s[:, 6] > 0.5) & (s[:, 7] > 0.5)

    def falling_too_fast(s: np.ndarray) -> np.ndarray:
        safe = p.brake_gain * (s[:, 1] - p.hover_slope * np.abs(s[:, 0])) + p.brake_margin
        return s[:, 3] < -safe

    def level_error(s: np.ndarray) -> np.ndarray:
        return -0.5 * s[:, 4] - s[:, 5]  # > 0: rotate counter-clockwise (fire the left engine)

    def steer_error(s: np.ndarray) -> np.ndarray:
        target = np.clip(p.steer_x * s[:, 0] + p.steer_vx * s[:, 2], -p.steer_max, p.steer_max)
        return 0.5 * (target - s[:, 4]) - s[:, 5]

    def turn(error: np.ndarray) -> np.ndarray:
        return np.where(error > 0, LEFT_ENGINE, RIGHT_ENGINE)

    return (
        Behavior("cut_engines", down, lambda s: np.full(len(s), NOOP), vectorized=True,
                 description="both legs touch the ground: engines off"),
        Behavior("brake", falling_too_fast, lambda s: np.full(len(s), MAIN_ENGINE), vectorized=True,
                 description="falling faster than the safe speed for the height: main engine"),
        Behavior("level", lambda s: np.abs(level_error(s)) > p.level_threshold, lambda s: turn(level_error(s)),
                 vectorized=True, description="tilted or turning: orientation engine against it"),
        Behavior("steer", lambda s: np.abs(steer_error(s)) > p.steer_threshold, lambda s: turn(steer_error(s)),
                 vectorized=True, description="not pointing back over the pad: orientation engine towards it"),
        Behavior("drift", lambda s: np.ones(len(s), dtype=bool), lambda s: np.full(len(s), NOOP), vectorized=True,
                 description="always: engines off"),
    )


def landing_outcome(last_observation: np.ndarray, last_reward: np.ndarray, terminated: np.ndarray,
                    pad_half_width: float = 0.2) -> dict[str, np.ndarray]:
    """``success`` and ``failed`` of LunarLander episodes from their last observation ``(B, 8)``,
    last reward ``(B,)`` and termination flag ``(B,)``: the env ends with -100 on a crash (body
    contact or off the screen) and with +100 when the lander comes to rest; success = at rest,
    both legs down, ``abs(x) <= pad_half_width``."""
    last = np.asarray(last_observation, dtype=np.float64)
    ended = np.asarray(terminated, dtype=bool)
    crashed = ended & (np.asarray(last_reward, dtype=np.float64) < -50)  # the env's -100 ending
    rest = ended & ~crashed
    on_pad = np.abs(last[:, 0]) <= pad_half_width
    legs = (last[:, 6] > 0.5) & (last[:, 7] > 0.5)
    return {"success": rest & on_pad & legs, "failed": crashed}


def require_box2d() -> None:
    """Raise an ImportError naming the extra when Box2D (``gymnasium[box2d]``) is missing."""
    try:
        import Box2D  # noqa: F401
    except ImportError as error:
        raise ImportError(
            "task 'lunar_lander' needs Box2D: pip install 'ppssa[box2d]' (gymnasium[box2d]==1.4.0)"
        ) from error


class LunarLanderTask(BehaviorTask):
    """``LunarLander-v3`` under the five behaviours above (spec: the module docstring).

    Keyword arguments are :class:`LunarLanderParams` fields (``horizon``, ``brake_margin``, ...)
    or ``params=`` a whole ``LunarLanderParams``.
    """

    def __init__(self, params: LunarLanderParams | None = None, **overrides: Any) -> None:
        require_box2d()
        params = LunarLanderParams() if params is None else params
        if not isinstance(params, LunarLanderParams):
            raise ArgumentError(f"params must be a LunarLanderParams, got {type(params).__name__}")
        self.params = params.replace(**overrides) if overrides else params
        pad = self.params.pad_half_width

        def outcomes(basic: dict[str, Any]) -> dict[str, np.ndarray]:
            return landing_outcome(basic["last_observation"], basic["last_reward"][:, 0], basic["terminated"], pad)

        super().__init__(ENV_ID, make_behaviors(self.params), horizon=self.params.horizon, default_action=NOOP,
                         name="lunar_lander", hand_designed=HAND_DESIGNED, outcomes=outcomes,
                         outcome_fields={"success": OutcomeField(bool, (), "came to rest on the pad, both legs down"),
                                         "failed": OutcomeField(bool, (), "crashed or flew off the screen")},
                         config_extra={"params": asdict(self.params)})

    def config(self) -> dict[str, Any]:
        return {"task": self.name, **asdict(self.params)}

    #: default episodes per ordering of ``python -m benchmarks rank --task lunar_lander``
    oracle_episodes = 100

    def calibration_groups(self, orderings: np.ndarray) -> dict[str, tuple[str, np.ndarray]]:
        """Groups of orderings that should score clearly below the hand-designed one (``rank``
        checks it): ``drift`` is always active, so a behaviour below it never controls; and
        ``level`` above ``steer`` undoes the tilt that steering needs."""
        position = {j: np.argmax(orderings == j, axis=1) for j in range(len(BEHAVIOR_NAMES))}
        return {
            "never_brakes": ("`drift` above `brake` (the lander never brakes)", position[DRIFT] < position[BRAKE]),
            "never_steers": ("`drift` above `steer` (the lander never steers back over the pad)",
                             position[DRIFT] < position[STEER]),
            "level_above_steer": ("`level` above `steer` (levelling fights the tilt that steers)",
                                  position[LEVEL] < position[STEER]),
        }

    def source_modules(self) -> tuple[str, ...]:
        return ("ppssa_envs.core.behavior_task", "ppssa_envs.worlds.lunar_lander", "ppssa_envs.core.ppssa",
                "gymnasium.envs.box2d.lunar_lander")

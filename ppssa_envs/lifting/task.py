"""The three-robot lifting task as a :class:`~ppssa_envs.core.task.Task` of the meta-environment."""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.validation import ArgumentError
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.rendering import draw_lifting_frame
from ppssa_envs.core.task import EpisodeBatch, OutcomeField, Task

__all__ = ["LiftingTask"]


def _hand_designed(names: tuple[str, ...]) -> tuple[int, ...]:
    """The hand-designed ordering of a task with other behaviours than the paper's five: the
    designer's guess over every known behaviour (:data:`~ppssa_envs.lifting.model.HAND_DESIGNED_NAMES`)
    restricted to the task's."""
    return tuple(names.index(name) for name in lifting_task.HAND_DESIGNED_NAMES if name in names)


class LiftingTask(Task):
    """The three-robot lifting task (:mod:`ppssa_envs.lifting.simulator`) as a meta-env task.

    Keyword arguments are :class:`~ppssa_envs.lifting.simulator.LiftingParams` fields (``delta_z``,
    ``horizon``, ...) or ``params=`` a whole ``LiftingParams``.

    Its calibration (``docs/design.md`` §3, :meth:`calibration_groups`): the hand-designed
    ordering is in the top class, and the best *tilt-blind* ordering (``push_more`` above both
    ``hurry_up`` and ``slow_down``: since ``push_more`` is always active, a tilt behaviour below
    it never controls) and the best ordering with ``push_more`` above ``dont_go_fast`` score
    clearly lower than it.
    """

    name = "lifting"
    n_behaviors = lifting_task.N_BEHAVIORS
    behavior_names = lifting_task.BEHAVIOR_NAMES
    n_robots = lifting_task.N_ROBOTS
    hand_designed = lifting_task.HAND_DESIGNED
    oracle_episodes = 500
    benchmark_runs = 20
    benchmark_budgets = (50, 200, 1000)
    controlling_sequence_reward = True

    def __init__(self, params: lifting_task.LiftingParams | None = None, **overrides: Any) -> None:
        params = lifting_task.LiftingParams() if params is None else params
        if not isinstance(params, lifting_task.LiftingParams):
            raise ArgumentError(f"params must be a LiftingParams (or pass its fields as keywords, e.g. "
                             f"delta_z=0.05), got {type(params).__name__}")
        self.params = params.replace(**overrides) if overrides else params
        # the behaviours are the parameters' (LiftingParams.behaviors, default the paper's five)
        self.behavior_names = self.params.behaviors
        self.n_behaviors = self.params.n_behaviors
        if self.behavior_names != lifting_task.BEHAVIOR_NAMES:
            self.hand_designed = _hand_designed(self.behavior_names)

    @property
    def horizon(self) -> int:
        return self.params.horizon

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        """The simulator's own result: a :class:`~ppssa_envs.lifting.simulator.LiftingEpisodes`
        is the :class:`~ppssa_envs.core.task.EpisodeBatch` (nothing copied)."""
        return lifting_task.simulate(orderings, seeds, self.params, record=record)

    def outcome_schema(self) -> dict[str, OutcomeField]:
        return {
            "success": OutcomeField(bool, (), "the object reached the goal height without slipping"),
            "failed": OutcomeField(bool, (), "the object slipped (the tilt passed the limit): the episode ended early"),
            "max_tilt": OutcomeField(np.float64, (), "the episode's largest tilt (degrees)"),
            "final_heights": OutcomeField(np.float64, (self.n_robots,), "each robot's corner height at the end"),
        }

    def oracle_outcomes(self, batch: EpisodeBatch) -> dict[str, np.ndarray]:
        """Success and failure rates and the mean and maximum tilt (degrees) of each episode."""
        return {"success_rate": np.asarray(batch.success, dtype=np.float64),
                "failure_rate": np.asarray(batch.failed, dtype=np.float64),
                "mean_tilt": np.asarray(batch.mean_tilt, dtype=np.float64),
                "max_tilt": np.asarray(batch.max_tilt, dtype=np.float64)}

    def calibration_groups(self, orderings: np.ndarray) -> dict[str, tuple[str, np.ndarray]]:
        """The paper task's calibration (docs/design.md §3). A task with other behaviours declares
        none: its hand-designed ordering is a first guess (emergency_stop on top), not a
        calibrated reference, and where it ranks is a finding (docs/worlds.md)."""
        names = self.behavior_names
        if names != lifting_task.BEHAVIOR_NAMES:
            return {}
        position = {name: np.argmax(np.asarray(orderings) == names.index(name), axis=1) for name in names}
        push = position["push_more"]
        return {
            "tilt_blind": ("Tilt-blind (`push_more` above both `hurry_up` and `slow_down`: the tilt behaviours "
                           "never control)", (push < position["hurry_up"]) & (push < position["slow_down"])),
            "push_more_above_dont_go_fast": ("`push_more` above `dont_go_fast` (the speed limit never controls)",
                                             push < position["dont_go_fast"]),
        }

    def source_modules(self) -> tuple[str, ...]:
        return ("ppssa_envs.lifting.simulator", "ppssa_envs.lifting.model", "ppssa_envs.lifting.kernel", "ppssa_envs.lifting.task",
                "ppssa_envs.core.ppssa", "ppssa_envs.core.orderings", "ppssa_envs.core.seeding")

    def render(self, batch: EpisodeBatch, b: int) -> np.ndarray:
        """The last frame of episode ``b`` (needs a batch run with ``record="full"``)."""
        t = int(batch.n_steps[b])
        return draw_lifting_frame(batch.z[b, t], float(batch.tilt[b, t]), self.params.z_goal,
                                  self.params.tau0, self.params.tilt_limit, bool(batch.failed[b]))

    def config(self) -> dict[str, Any]:
        return {"task": self.name, **self.params.to_dict()}

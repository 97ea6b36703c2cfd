"""The three-robot lifting task as a :class:`~ppssa_envs.core.task.Task` of the meta-environment."""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.validation import ArgumentError
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.rendering import draw_lifting_frame
from ppssa_envs.core.task import EpisodeBatch

__all__ = ["LiftingTask"]


class LiftingTask:
    """The three-robot lifting task (:mod:`ppssa_envs.lifting.simulator`) as a meta-env task.

    Keyword arguments are :class:`~ppssa_envs.lifting.simulator.LiftingParams` fields (``delta_z``,
    ``horizon``, ...) or ``params=`` a whole ``LiftingParams``.
    """

    name = "lifting"
    n_behaviors = lifting_task.N_BEHAVIORS
    behavior_names = lifting_task.BEHAVIOR_NAMES
    n_robots = lifting_task.N_ROBOTS
    hand_designed = lifting_task.HAND_DESIGNED

    def __init__(self, params: lifting_task.LiftingParams | None = None, **overrides: Any) -> None:
        params = lifting_task.LiftingParams() if params is None else params
        if not isinstance(params, lifting_task.LiftingParams):
            raise ArgumentError(f"params must be a LiftingParams (or pass its fields as keywords, e.g. "
                             f"delta_z=0.05), got {type(params).__name__}")
        self.params = params.replace(**overrides) if overrides else params

    @property
    def horizon(self) -> int:
        return self.params.horizon

    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        result = lifting_task.simulate(orderings, seeds, self.params, record=record)
        return EpisodeBatch(
            orderings=result.orderings,
            episode_reward=result.episode_reward,
            n_steps=result.n_steps,
            active=result.active,
            controlling=result.controlling,
            next_active=result.next_active,
            reward=result.reward,
            lost_reward=result.lost_reward,
            outcome={
                "success": result.success,
                "failed": result.failed,
                "max_tilt": result.max_tilt,
                "final_heights": result.final_heights,
            },
            raw=result,
        )

    def render(self, batch: EpisodeBatch, b: int) -> np.ndarray:
        """The last frame of episode ``b`` (needs a batch run with ``record="full"``)."""
        raw = batch.raw
        t = int(batch.n_steps[b])
        return draw_lifting_frame(raw.z[b, t], float(raw.tilt[b, t]), self.params.z_goal,
                                  self.params.tau0, self.params.tilt_limit, bool(raw.failed[b]))

    def config(self) -> dict[str, Any]:
        return {"task": self.name, **self.params.to_dict()}

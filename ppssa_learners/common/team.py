"""Per-robot learners: each robot of the team carries its own learner and its own ordering.

By default one ordering serves the whole team and is credited with every robot's records
(``docs/design.md`` §5). :class:`PerRobotLearners` is the alternative: robot ``r`` proposes its own ordering
and learns only from its own column of the trace. It drives the PettingZoo env through
:class:`ppssa_envs.lifting.controller.PPSSAController` (a mapping agent -> ordering), or the batch core
with ``(batch, robots, m)`` orderings.
"""

from __future__ import annotations

import copy

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ppssa_envs.core.trace import Trace
from ppssa_learners.common.base import Learner
from ppssa_learners.common.registry import make

__all__ = ["PerRobotLearners", "run_per_robot_episode"]


class PerRobotLearners:
    """One learner (registered as ``name``) per robot agent.

    Args:
        name: a registered learner name (``"zo"``, ``"fo"``, ...).
        agents: the robot agents, e.g. ``env.possible_agents``.
        n_behaviors, n_layers, seed, **options: passed to every robot's learner; robot ``r``'s
            generator is seeded with ``[seed, r]`` (independent streams).
    """

    def __init__(self, name: str, agents: Sequence[str], n_behaviors: int, n_layers: int | None = None,
                 seed: int | None = None, **options: Any) -> None:
        if not agents:
            raise ValueError("PerRobotLearners needs at least one agent")
        self.agents = list(agents)
        self.learners: dict[str, Learner] = {
            agent: make(name, n_behaviors=n_behaviors, n_layers=n_layers,
                        seed=None if seed is None else [seed, r], **options)
            for r, agent in enumerate(self.agents)
        }

    def propose(self) -> dict[str, tuple[int, ...]]:
        return {agent: learner.propose() for agent, learner in self.learners.items()}

    def greedy(self) -> dict[str, tuple[int, ...]]:
        return {agent: learner.greedy() for agent, learner in self.learners.items()}

    def learn(self, orderings: dict[str, tuple[int, ...]], trace: Trace | Mapping[str, Any], horizon: int) -> None:
        """Credit robot ``r``'s learner with column ``r`` of a team trace (steps, robots, ...), a
        :class:`~ppssa_envs.core.trace.Trace` or a mapping of its arrays (validated per robot).

        ``horizon`` turns a robot's summed reward into its per-step episode reward.
        """
        missing = set(self.agents) - set(orderings)
        if missing:
            raise ValueError(f"no ordering given for agent(s) {sorted(missing)}")
        arrays = trace.as_dict() if isinstance(trace, Trace) else trace
        n_robots = np.shape(arrays["controlling"])[1]
        if n_robots != len(self.agents):
            raise ValueError(f"the trace has {n_robots} robots, this team has {len(self.agents)} agents")
        for r, agent in enumerate(self.agents):
            own = {key: np.asarray(arrays[key])[:, r:r + 1] for key in ("active", "controlling", "next_active", "reward")}
            own = Trace.from_mapping(orderings[agent], {**own, "lost_reward": arrays.get("lost_reward")})
            self.learners[agent].learn(orderings[agent], own.episode_reward(horizon),
                                       {"architecture": tuple(orderings[agent]), "trace": own})

    def state_dict(self) -> dict[str, Any]:
        return {agent: learner.state_dict() for agent, learner in self.learners.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Every robot's learner from :meth:`state_dict`, all or nothing: a state rejected for one
        robot (``ValueError``) leaves every learner as it was."""
        if not isinstance(state, Mapping) or set(state) != set(self.agents):
            got = sorted(state) if isinstance(state, Mapping) else type(state).__name__
            raise ValueError(f"a team state maps each of the agents {list(self.agents)} to its learner's state, "
                             f"got {got}")
        staged = {agent: copy.deepcopy(learner) for agent, learner in self.learners.items()}
        for agent, learner in staged.items():
            learner.load_state_dict(state[agent])
        self.learners.update(staged)


def run_per_robot_episode(env: Any, team: PerRobotLearners, seed: int | None = None,
                          options: dict | None = None) -> dict[str, Any]:
    """One episode of the PettingZoo lifting env, every robot under its own proposed ordering,
    followed by each robot's learner learning from its own records."""
    from ppssa_envs.lifting.controller import PPSSAController, run_episode

    orderings = team.propose()
    controller = PPSSAController(orderings, env.params, agents=team.agents)
    episode = run_episode(env, controller, seed=seed, options=options)
    team.learn(orderings, episode["trace"], env.params.horizon)
    episode["orderings"] = orderings
    return episode

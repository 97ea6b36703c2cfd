"""PPSSA environments: the purely parallel subsumption architecture, the three-robot lifting task
(PettingZoo env ``ppssa/Lifting-v1``, parallel and AEC; the whole team as one Gymnasium env under
the same id, :mod:`ppssa_envs.lifting.team`; many episodes at once as a Gymnasium or SB3 vector env
in :mod:`ppssa_envs.lifting.vector`) and, registered for ``gymnasium.make``, the
architecture-selection meta-environment.

Layout: ``core/`` is task-agnostic (the PPSSA arbitration, orderings, the trace, seeding,
validation, registries, the :class:`~ppssa_envs.core.task.Task` interface and the
:class:`~ppssa_envs.core.behavior_task.BehaviorTask` adapter); ``lifting/`` is the paper's task
(model and batch simulator, compiled kernel, PettingZoo face, vector envs, controller, rendering);
``synthetic/`` and ``worlds/`` are the other tasks; ``meta/`` is the architecture-selection
meta-environment. The core imports no task and no task imports another (``tests/test_layers.py``).
Every id and task name is registered below, in one table per registry, as ``"module:attr"``
strings imported on first use.
"""

from __future__ import annotations

import gymnasium
import pettingzoo

from ppssa_envs.core.orderings import all_orderings, decode, encode, n_orderings, validate_ordering
from ppssa_envs.core.task import TASKS
from ppssa_envs.lifting.simulator import BEHAVIOR_NAMES, HAND_DESIGNED, LiftingParams

__all__ = [
    "BEHAVIOR_NAMES",
    "HAND_DESIGNED",
    "LiftingParams",
    "all_orderings",
    "decode",
    "encode",
    "n_orderings",
    "validate_ordering",
]

__version__ = "0.1.0"

#: Gymnasium ids -> (entry point, vector entry point or None)
GYMNASIUM_ENVS = {
    # the whole team as one env (joint action, concatenated observation, team reward); the same id
    # in PettingZoo's registry is the per-robot env
    "ppssa/Lifting-v1": ("ppssa_envs.lifting.team:lifting_team_env", None),
    "ppssa/ArchitectureSelection-v1": ("ppssa_envs.meta.architecture_selection:ArchitectureSelectionEnv",
                                       "ppssa_envs.meta.architecture_selection:ArchitectureSelectionVectorEnv"),
    # the old id: the v1 env with a DeprecationWarning saying what changed
    "ppssa/ArchitectureSelection-v0": ("ppssa_envs.meta.architecture_selection:make_v0",
                                       "ppssa_envs.meta.architecture_selection:make_vector_v0"),
}
#: PettingZoo ids -> {API: entry point}
PETTINGZOO_ENVS = {
    "ppssa/Lifting-v1": {"parallel": "ppssa_envs.lifting_v1:parallel_env", "aec": "ppssa_envs.lifting_v1:env"},
    # the old id: the v1 env with a DeprecationWarning saying what changed
    "ppssa/Lifting-v0": {"parallel": "ppssa_envs.lifting_v0:parallel_env", "aec": "ppssa_envs.lifting_v0:env"},
}
#: task names (``task="lifting"``) -> factory; outside packages add theirs through the entry-point
#: group ``ppssa.tasks`` or :func:`ppssa_envs.core.task.register_task`
BUILTIN_TASKS = {
    "lifting": "ppssa_envs.lifting.task:LiftingTask",
    "synthetic": "ppssa_envs.synthetic.paper_shapes:SyntheticTask",
    "synthetic-higher-order": "ppssa_envs.synthetic.higher_order:HigherOrderTask",
    "synthetic-state-feedback": "ppssa_envs.synthetic.state_feedback:StateFeedbackTask",
    "lunar_lander": "ppssa_envs.worlds.lunar_lander:LunarLanderTask",  # Box2D imported only when built
    "cartpole": "ppssa_envs.worlds.cartpole:CartPoleTask",
    "mountaincar": "ppssa_envs.worlds.mountain_car:MountainCarTask",
    "simple-spread": "ppssa_envs.worlds.simple_spread:SimpleSpreadTask",  # mpe2 imported only when built
}

for _id, (_entry, _vector_entry) in GYMNASIUM_ENVS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry, vector_entry_point=_vector_entry)
_PETTINGZOO_REGISTRIES = {"parallel": pettingzoo.parallel_registry, "aec": pettingzoo.aec_registry}
for _id, _apis in PETTINGZOO_ENVS.items():
    for _api, _entry in _apis.items():
        if _id not in _PETTINGZOO_REGISTRIES[_api]:
            pettingzoo.register(_api, _id, entry_point=_entry)
for _name, _entry in BUILTIN_TASKS.items():
    TASKS.register(_name, _entry)

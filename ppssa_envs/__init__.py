"""PPSSA environments: the purely parallel subsumption architecture, the three-robot lifting task
(PettingZoo env ``ppssa/Lifting-v0``, parallel and AEC; many episodes at once as a Gymnasium or SB3
vector env in :mod:`ppssa_envs.lifting_vector`) and, registered for ``gymnasium.make``, the
architecture-selection meta-environment.
"""

from __future__ import annotations

import gymnasium
import pettingzoo

from ppssa_envs.lifting_task import BEHAVIOR_NAMES, HAND_DESIGNED, LiftingParams
from ppssa_envs.orderings import all_orderings, decode, encode, n_orderings, validate_ordering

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

if "ppssa/Lifting-v0" not in pettingzoo.parallel_registry:
    pettingzoo.register("parallel", "ppssa/Lifting-v0", entry_point="ppssa_envs.lifting_v0:parallel_env")
if "ppssa/Lifting-v0" not in pettingzoo.aec_registry:
    pettingzoo.register("aec", "ppssa/Lifting-v0", entry_point="ppssa_envs.lifting_v0:env")

if "ppssa/ArchitectureSelection-v0" not in gymnasium.registry:
    gymnasium.register(
        id="ppssa/ArchitectureSelection-v0",
        entry_point="ppssa_envs.architecture_selection:ArchitectureSelectionEnv",
        vector_entry_point="ppssa_envs.architecture_selection:ArchitectureSelectionVectorEnv",
    )

from ppssa_envs import synthetic as _synthetic  # noqa: E402,F401  (registers task="synthetic")
from ppssa_envs import lunar_lander as _lunar_lander  # noqa: E402,F401  (registers task="lunar_lander"; Box2D only when built)

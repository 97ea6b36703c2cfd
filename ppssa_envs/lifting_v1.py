"""``ppssa/Lifting-v1``: the three-robot lifting task as a PettingZoo env (the versioned public module).

A thin alias, PettingZoo-style: the implementation and its spec are in
:mod:`ppssa_envs.lifting.lifting`.
"""

from ppssa_envs.lifting.lifting import LiftingParallelEnv, env, parallel_env, raw_env  # noqa: F401

__all__ = ["LiftingParallelEnv", "env", "parallel_env", "raw_env"]

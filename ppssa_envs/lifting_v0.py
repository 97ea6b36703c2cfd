"""``ppssa/Lifting-v0``: the old id of the lifting PettingZoo env, kept as an alias of ``lifting_v1``.

Its factories make the v1 env (:mod:`ppssa_envs.lifting.lifting`) and warn with what changed
since v0's first release (:data:`V0_CHANGES`); use :mod:`ppssa_envs.lifting_v1`.
"""

from __future__ import annotations

import warnings
from typing import Any

from ppssa_envs.lifting import lifting as _lifting
from ppssa_envs.lifting.lifting import LiftingParallelEnv  # noqa: F401

__all__ = ["LiftingParallelEnv", "env", "parallel_env", "raw_env", "V0_CHANGES"]

#: what ``ppssa/Lifting-v1`` changed since v0's first release (rewards and dynamics did not change)
V0_CHANGES = ("float32 spaces with finite bounds (were float64, height unbounded); one info schema (reset and step "
              "infos with the same scalar keys; lost_reward is the lost steps' sum and lost_steps their count, where "
              "it was the per-step array); env() / raw_env() AEC factories; render_mode='human'; unseeded envs draw "
              "each episode from fresh entropy")


def _warn() -> None:
    warnings.warn(f"ppssa_envs.lifting_v0 / ppssa/Lifting-v0 is an alias of lifting_v1, which it makes; changes since "
                  f"v0: {V0_CHANGES}", DeprecationWarning, stacklevel=3)


def parallel_env(*args: Any, **kwargs: Any) -> LiftingParallelEnv:
    """:func:`ppssa_envs.lifting_v1.parallel_env`, with a ``DeprecationWarning``."""
    _warn()
    return _lifting.parallel_env(*args, **kwargs)


def env(*args: Any, **kwargs: Any):
    """:func:`ppssa_envs.lifting_v1.env`, with a ``DeprecationWarning``."""
    _warn()
    return _lifting.env(*args, **kwargs)


def raw_env(*args: Any, **kwargs: Any):
    """:func:`ppssa_envs.lifting_v1.raw_env`, with a ``DeprecationWarning``."""
    _warn()
    return _lifting.raw_env(*args, **kwargs)

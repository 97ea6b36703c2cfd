"""The lifting task as Stable-Baselines3 ``VecEnv`` classes, for both action kinds: ``LiftingSB3VecEnv``
(velocity commands, :mod:`ppssa_envs.lifting.vector`) and ``LiftingArbiterSB3VecEnv`` (the
controlling behaviour, :mod:`ppssa_envs.lifting.arbiter`).

One row per robot of ``num_copies`` episodes (``num_envs = 3 * num_copies``), one policy shared
by the robots; the full spec (spaces, rewards, infos, seeding, autoreset) is the docstring of
:mod:`ppssa_envs.lifting.vector`. Importing this module imports Stable-Baselines3 (and torch):
install the ``sb3`` extra.

Example (PPO with one policy for every robot of 16 episodes at a time)::

    from stable_baselines3 import PPO
    from ppssa_envs.lifting.sb3 import sb3_vec_env

    venv = sb3_vec_env(num_copies=16)          # 48 robot rows
    model = PPO("MlpPolicy", venv, n_steps=64, seed=0).learn(total_timesteps=6_144)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "ppssa_envs.lifting.sb3 (LiftingSB3VecEnv, sb3_vec_env) needs Stable-Baselines3: install torch first "
        '(pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu, the CPU build, see README), then pip install "ppssa[sb3]"'
    ) from error

from ppssa_envs.lifting import model as task
from ppssa_envs.lifting.spec import INFO_KEYS
from ppssa_envs.lifting.arbiter import ARBITER_INFO_KEYS, ArbiterBatch
from ppssa_envs.lifting.vector import N_ROBOTS, LiftingBatch, _check_seed

__all__ = ["LiftingArbiterSB3VecEnv", "LiftingSB3VecEnv", "sb3_vec_env", "sb3_arbiter_vec_env"]

_STEP_KEYS = INFO_KEYS + ("TimeLimit.truncated",)  # every row of every step


class LiftingSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_copies`` lifting episodes, one row per robot; see
    :mod:`ppssa_envs.lifting.vector` for the spec.

    ``get_attr`` / ``set_attr`` / ``env_method`` address this env as a whole (the rows share
    one simulation): ``get_attr(name)`` returns this env's attribute once per requested row,
    ``env_method(name)`` calls the method once and returns its result once per requested row.
    """

    #: the info keys of every row at reset, and at every step (a subclass with more keys sets both)
    info_keys: tuple[str, ...] = INFO_KEYS
    step_keys: tuple[str, ...] = _STEP_KEYS

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None, **overrides: Any) -> None:
        self._adopt(LiftingBatch(num_copies, params, **overrides))

    def _adopt(self, core: LiftingBatch) -> None:
        """Take ``core``'s sizes and spaces (a subclass passes its own batch core)."""
        self.core = core
        self.params = self.core.params
        self.num_copies = self.core.num_copies
        self.render_mode = None
        self._actions: np.ndarray | None = None
        self._base_seed: int | None = None  # set by seed(), used by the next reset()
        VecEnv.__init__(self, N_ROBOTS * self.num_copies, self.core.single_observation_space,
                        self.core.single_action_space)

    def _observations(self) -> np.ndarray:
        """Every row's observation, ``(num_envs, obs)``."""
        return self.core.observations().reshape(self.num_envs, self.observation_space.shape[0])

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the copies' episode streams from ``seed`` at the next :meth:`reset` (SB3 calls this
        for ``PPO(..., seed=s)``). Returns SB3's per-row seeds ``seed + row`` for compatibility;
        copy ``c`` gets the stream of ``SeedSequence(seed)`` word ``c``."""
        if seed is None:  # as SB3 does: a random seed, so the streams are reproducible from it
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._base_seed = _check_seed(seed)
        self._seeds = [self._base_seed + row for row in range(self.num_envs)]
        return self._seeds

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        options = self._options[0] if self._options else {}
        self.core.reset_all(seed=self._base_seed, options=options or None)
        self._base_seed = None
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._info_dicts(self.core.info_columns(), self.info_keys)
        return self._observations()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self.core.state is None:
            raise RuntimeError("step() called before reset()")
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None  # a rejected step leaves nothing pending
        command = self.core.commands_from(actions)
        result = self.core.step(command)
        columns = self.core.info_columns(result)
        columns["TimeLimit.truncated"] = np.repeat(result["truncated"], N_ROBOTS)
        infos = self._info_dicts(columns, self.step_keys)
        ended = result["failed"] | result["truncated"]
        observations = self._observations()
        if ended.any():  # SB3 resets in the same step and keeps the last observation in the info
            copies = np.flatnonzero(ended)
            rows = (copies[:, None] * N_ROBOTS + np.arange(N_ROBOTS)).ravel()
            for row in rows.tolist():
                infos[row]["terminal_observation"] = observations[row].copy()
            self.core.start(copies)
            fresh = self._observations()
            observations[rows] = fresh[rows]
            reset_infos = self._info_dicts(self.core.info_columns(None, copies), self.info_keys)
            for row, info in zip(rows.tolist(), reset_infos):
                self.reset_infos[row] = info
        dones = np.repeat(ended, N_ROBOTS)
        return observations, result["reward"].reshape(-1), dones, infos

    @staticmethod
    def _info_dicts(columns: dict[str, np.ndarray], keys: tuple[str, ...]) -> list[dict[str, Any]]:
        # SB3 wants one dict per row: built from Python lists in one pass (the cost of this facade)
        values = [columns[key].tolist() for key in keys]
        return [dict(zip(keys, row)) for row in zip(*values)]

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ attribute access
    def _rows(self, indices: VecEnvIndices) -> list[int]:
        rows = list(self._get_indices(indices))
        bad = [i for i in rows if not (isinstance(i, (int, np.integer)) and 0 <= i < self.num_envs)]
        if bad:
            raise ValueError(f"indices {bad} are not rows of this vector env (0 .. {self.num_envs - 1})")
        return rows

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._rows(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._rows(indices)
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._rows(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._rows(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError(
            "LiftingSB3VecEnv does not render; watch an episode with lifting_v1.parallel_env(render_mode=...)"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_copies={self.num_copies}, num_envs={self.num_envs})"


class LiftingArbiterSB3VecEnv(LiftingSB3VecEnv):
    """SB3 ``VecEnv`` of ``num_copies`` lifting episodes whose robots pick their controlling
    behaviour; see :mod:`ppssa_envs.lifting.arbiter`. Reset, step, seeding and attribute access
    are :class:`~ppssa_envs.lifting.sb3.LiftingSB3VecEnv`'s: only the batch core (which
    turns choices into commands and adds the activation mask to the observation) and the info
    keys differ."""

    info_keys = ARBITER_INFO_KEYS
    step_keys = ARBITER_INFO_KEYS + ("TimeLimit.truncated",)

    def __init__(self, num_copies: int = 1, params: task.LiftingParams | None = None,
                 fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> None:
        self._adopt(ArbiterBatch(num_copies, params, fallback, **overrides))
        self.fallback = self.core.fallback


def sb3_vec_env(num_copies: int = 1, params: task.LiftingParams | None = None, **overrides: Any) -> LiftingSB3VecEnv:
    """A Stable-Baselines3 ``VecEnv`` of ``num_copies`` lifting episodes, one row per robot
    (:class:`LiftingSB3VecEnv`). The spec is :mod:`ppssa_envs.lifting.vector`'s docstring."""
    return LiftingSB3VecEnv(num_copies, params, **overrides)


def sb3_arbiter_vec_env(num_copies: int = 1, params: task.LiftingParams | None = None,
                        fallback: Any = task.HAND_DESIGNED, **overrides: Any) -> "LiftingArbiterSB3VecEnv":
    """A Stable-Baselines3 ``VecEnv`` of ``num_copies`` lifting episodes whose robots pick their
    controlling behaviour (:class:`LiftingArbiterSB3VecEnv`). The spec is
    :mod:`ppssa_envs.lifting.arbiter`'s docstring."""
    return LiftingArbiterSB3VecEnv(num_copies, params, fallback, **overrides)

"""One episode of the lifting model stepped in Python floats: the single PettingZoo env's step
without numpy's per-call cost on arrays of three numbers.

:func:`ppssa_envs.lifting.model.advance` steps a batch of episodes; the PettingZoo env
(:mod:`ppssa_envs.lifting.lifting`) used to call it on a batch of one, where each of its
few dozen numpy calls costs about a microsecond for three numbers. :class:`SingleEpisode`
holds one episode's state as Python floats and makes the same operations in the same order:

* float64 ``+ - * /``, comparisons, ``abs`` and the square root are IEEE operations in Python
  as in numpy (correctly rounded, no fused multiply-add), so the same expressions give the same
  bits; ``np.where(c, a, b)`` becomes ``a if c else b``, ``np.minimum`` of two ordered numbers
  the smaller one, a bool in an arithmetic expression 0 or 1 as numpy casts it;
* the tilt's ``hypot`` and ``arctan`` are numpy's own float64 loops, called on scalars (the
  loops numpy runs for a batch of one): ``math.atan`` is the C library's, which differs in the
  last bit from numpy's SVML ``arctan`` on AVX-512 CPUs, and ``math.hypot`` is CPython's own
  algorithm, not the C library's ``hypot`` that numpy calls; ``np.degrees`` is one product by
  ``180 / pi``, as in numpy's loop (and in the compiled kernel);
* a command that ``np.maximum(v, 0.0)`` might not return unchanged (``-0.0``: which zero comes
  back depends on numpy's loop) goes through the model's own numpy expression.

``tests/test_lifting_single_step.py`` compares whole trajectories of the env with a frozen copy
of the env that stepped ``model.advance``, on many seeds and random actions.

The reset is not a hot path: it draws the episode with :func:`~ppssa_envs.lifting.model.sample_episodes`
and :func:`~ppssa_envs.lifting.model.initial_state` as the batch core does, then reads the
state into floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ppssa_envs.lifting import model

__all__ = ["StepConstants", "step_constants", "SingleEpisode"]

if model.N_ROBOTS != 3:  # the step below is written out for the three contacts of the triangle
    raise ImportError(f"single_step is written for 3 robots, the model has {model.N_ROBOTS}")

_DEGREES_PER_RADIAN = 180.0 / math.pi  # np.degrees(x) is x * (180.0 / pi)
_hypot, _arctan = np.hypot, np.arctan


@dataclass(frozen=True)
class StepConstants:
    """What a step reads of :class:`~ppssa_envs.lifting.model.LiftingParams`, as Python floats."""

    dt: float
    v_command_limit: float
    v_max: float
    z_goal: float
    overshoot_height: float  # z_goal + delta_z, as step_reward adds them
    tau0: float
    tilt_limit: float
    horizon: int
    gradient: tuple[float, float, float, float, float, float]  # rows of model's tilt matrix G


@lru_cache(maxsize=64)
def step_constants(params: model.LiftingParams) -> StepConstants:
    """The :class:`StepConstants` of ``params`` (cached: params are frozen and hashable)."""
    # tilt_degrees' coefficients: the model's G, the matrix it multiplies out element by element
    gradient = tuple(float(x) for x in model._gradient_matrix(params.contact_radius).ravel())
    return StepConstants(
        dt=float(params.dt), v_command_limit=float(params.v_command_limit), v_max=float(params.v_max),
        z_goal=float(params.z_goal), overshoot_height=params.z_goal + params.delta_z,
        tau0=float(params.tau0), tilt_limit=float(params.tilt_limit), horizon=int(params.horizon),
        gradient=gradient,
    )


class SingleEpisode:
    """One episode of the lifting model, stepped as ``model.advance`` steps a batch of one.

    Attributes: ``z``, ``v`` (lists of 3 floats: heights, commanded velocities), ``tilt``
    (degrees), ``step`` (steps taken), ``failed`` (the object slipped), ``speed_cap`` (the
    episode's load-dependent caps), ``params``.
    """

    __slots__ = ("params", "constants", "z", "v", "tilt", "step", "failed", "speed_cap")

    def __init__(self, episode_seed: int, params: model.LiftingParams) -> None:
        config = model.sample_episodes(np.array([episode_seed], dtype=np.uint64), params)
        state = model.initial_state(config, params)
        self.params = params
        self.constants = step_constants(params)
        self.z: list[float] = state.z[0].tolist()
        self.v: list[float] = state.v[0].tolist()
        self.tilt: float = float(state.tilt[0])
        self.step = 0
        self.failed = False
        self.speed_cap: list[float] = config.speed_cap[0].tolist()

    @property
    def running(self) -> bool:
        return not self.failed and self.step < self.constants.horizon

    def advance(self, v0: float, v1: float, v2: float) -> tuple[float, float, float, bool]:
        """Apply the commanded velocities for one step: ``(reward of each robot, slipped)``,
        the step's own reward (31)-(35), as ``model.advance(..., include_lost=False)``.

        The episode must be running (the env steps only running episodes).
        """
        c = self.constants
        limit = c.v_command_limit
        # v_new = min(max(v, 0), limit): the command itself when it is in (0, limit] or +0.0
        if not ((0.0 < v0 <= limit or (v0 == 0.0 and math.copysign(1.0, v0) > 0.0))
                and (0.0 < v1 <= limit or (v1 == 0.0 and math.copysign(1.0, v1) > 0.0))
                and (0.0 < v2 <= limit or (v2 == 0.0 and math.copysign(1.0, v2) > 0.0))):
            v0, v1, v2 = np.minimum(np.maximum(np.array([[v0, v1, v2]]), 0.0), limit)[0].tolist()
        cap0, cap1, cap2 = self.speed_cap
        z0, z1, z2 = self.z
        dt = c.dt
        # load-dependent saturation: speed = min(v_new, cap), then z += speed * dt
        z0 = z0 + (v0 if v0 < cap0 else cap0) * dt
        z1 = z1 + (v1 if v1 < cap1 else cap1) * dt
        z2 = z2 + (v2 if v2 < cap2 else cap2) * dt
        # tilt_degrees: the plane's slope G @ z written out as the model writes it
        g00, g01, g02, g10, g11, g12 = c.gradient
        slope_x = g00 * z0 + g01 * z1 + g02 * z2
        slope_y = g10 * z0 + g11 * z1 + g12 * z2
        tilt_new = float(_arctan(_hypot(slope_x, slope_y))) * _DEGREES_PER_RADIAN
        k = self.step + 1
        # step_reward (31)-(35), the robots' common terms first, in the model's order
        sqrt_k = math.sqrt(k)
        r = 1.0 if tilt_new - self.tilt < -0.5 else -0.1  # (31)
        r = r + (1.0 / sqrt_k if tilt_new < c.tau0 else -0.1 * sqrt_k)  # (32)
        goal, over, v_max = c.z_goal, c.overshoot_height, c.v_max
        r0 = r + (1.0 if abs(z0 - goal) < 0.5 else -0.1)  # (33)
        r1 = r + (1.0 if abs(z1 - goal) < 0.5 else -0.1)
        r2 = r + (1.0 if abs(z2 - goal) < 0.5 else -0.1)
        r0, r1, r2 = r0 - (z0 > over), r1 - (z1 > over), r2 - (z2 > over)  # (34)
        r0, r1, r2 = r0 - 0.1 * (v0 > v_max), r1 - 0.1 * (v1 > v_max), r2 - 0.1 * (v2 > v_max)  # (35)
        slipped = tilt_new > c.tilt_limit
        self.z, self.v, self.tilt, self.step = [z0, z1, z2], [v0, v1, v2], tilt_new, k
        self.failed = slipped
        return r0, r1, r2, slipped

    def observation_rows(self) -> list[list[float]]:
        """Every robot's observation ``(z, v, tilt, lowest, highest)`` as floats (the env's
        float64 table); lowest / highest as :func:`~ppssa_envs.lifting.model.extremes`: strictly
        below / above both other robots."""
        z0, z1, z2 = self.z
        v0, v1, v2 = self.v
        tilt = self.tilt
        return [
            [z0, v0, tilt, float(z0 < z1 and z0 < z2), float(z0 > z1 and z0 > z2)],
            [z1, v1, tilt, float(z1 < z0 and z1 < z2), float(z1 > z0 and z1 > z2)],
            [z2, v2, tilt, float(z2 < z0 and z2 < z1), float(z2 > z0 and z2 > z1)],
        ]

    def at_goal(self) -> bool:
        """Every contact within 0.5 of the goal and the tilt below τ0 (the success test)."""
        c = self.constants
        return all(abs(z - c.z_goal) < 0.5 for z in self.z) and self.tilt < c.tau0

    def state_row(self) -> list[float]:
        """Heights, velocities, tilt (the env's ``exact_state``), floats."""
        return [*self.z, *self.v, self.tilt]

"""The three-robot object-lifting task (paper §III), batch-first.

This module is the simulator shared by the PettingZoo env (:mod:`ppssa_envs.lifting.lifting`), the
meta-environment and the benchmarks: one set of functions, arrays shaped ``(batch, robots)``,
no Python loop over robots or episodes. :func:`simulate` runs a batch of whole episodes, each
under its own ordering, and returns the per-step trace. The full specification of the model
(spaces, dynamics, rewards, starting state, episode end) is the docstring of
:mod:`ppssa_envs.lifting.lifting`; the parameter meanings are on :class:`LiftingParams`.

Object model, in short (docs/design.md, "The object model"):

* three fork contacts at the corners of an equilateral triangle of circumradius
  ``contact_radius``; the object is a rigid plate resting on them, so its tilt ``τ`` is the angle
  of the plane through the three contact points and its weight is shared among the robots by
  the barycentric coordinates of its centre of gravity (statics of a plate on three supports);
* the mass and the c.g. are unknown to the robots and drawn per episode;
* **load-dependent speed saturation**: robot ``i`` follows its command only up to
  ``cap_i = v_unloaded * (1 - load_slowdown * mass * share_i)``;
* **stability limit** (the paper's ZMP argument): when ``τ`` exceeds ``tilt_limit`` the object
  slips off the forks; the episode terminates as a failure and every remaining step of the
  horizon is scored as lost (see :func:`lost_step_reward`);
* a **fixed horizon**, so that per-step average rewards compare architectures fairly.

Two implementations of :func:`simulate`, one result: the numpy reference in this module (whole
batch steps of the public step-wise functions :func:`observe`, :func:`activations`,
:func:`commands`, :func:`advance`, which the step-wise envs use too) and the compiled kernel of
:mod:`ppssa_envs.lifting.kernel` (numba, the ``fast`` extra: ``pip install 'ppssa[fast]'``),
equal to it bit for bit and an order of magnitude faster. ``simulate(..., backend="auto")``, the
default, takes the kernel when numba is installed and the kernel compiles and passes a check
against the reference on a small batch at first use (once per process; numba caches the
compiled code on disk), and otherwise warns once and runs numpy.

Behaviour indices, fixed for the whole project::

    0 push_more   1 dont_go_fast   2 stop_at_goal   3 hurry_up   4 slow_down
"""

from __future__ import annotations

import importlib
import math
import warnings
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.seeding import episode_uniforms
from ppssa_envs.core.validation import ArgumentError, check_bool, check_int, is_number
from ppssa_envs.core.ppssa import NO_LAYER, Behavior, arbitration_tables

__all__ = [
    "N_ROBOTS",
    "BEHAVIOR_NAMES",
    "PUSH_MORE",
    "DONT_GO_FAST",
    "STOP_AT_GOAL",
    "HURRY_UP",
    "SLOW_DOWN",
    "HAND_DESIGNED",
    "LiftingParams",
    "EpisodeConfig",
    "LiftingState",
    "LiftingTrace",
    "behaviors",
    "sample_episodes",
    "initial_state",
    "tilt_degrees",
    "extremes",
    "observe",
    "activations",
    "commands",
    "step_reward",
    "lost_step_reward",
    "lost_tail_table",
    "advance",
    "simulate",
    "compiled_core_available",
]

N_ROBOTS = 3
#: the longest episode LiftingParams accepts: 500 times the paper's 200 steps (a trace of a batch
#: of episodes is (B, horizon, robots, behaviours): 10**12 steps fail later with a MemoryError)
MAX_HORIZON = 100_000
BEHAVIOR_NAMES = ("push_more", "dont_go_fast", "stop_at_goal", "hurry_up", "slow_down")
PUSH_MORE, DONT_GO_FAST, STOP_AT_GOAL, HURRY_UP, SLOW_DOWN = range(5)
N_BEHAVIORS = len(BEHAVIOR_NAMES)

#: The hand-designed ordering (reconstructed, docs/design.md), top layer first:
#: stop_at_goal > slow_down > hurry_up > dont_go_fast > push_more.
HAND_DESIGNED: tuple[int, ...] = (STOP_AT_GOAL, SLOW_DOWN, HURRY_UP, DONT_GO_FAST, PUSH_MORE)


@dataclass(frozen=True)
class LiftingParams:
    """Parameters of the lifting task. The behaviour and reward constants are the paper's.

    Attributes:
        dt: time step ΔT in seconds (paper: 0.01).
        horizon: steps per episode (fixed horizon).
        delta_v: velocity increment Δv of push_more / hurry_up / slow_down (paper: 1).
        v_max: velocity limit of dont_go_fast, hurry_up and reward (35) (paper: 5).
        z_goal: goal height (paper: 3).
        tau0: tilt threshold τ0 in degrees (paper: 5).
        delta_z: overshoot tolerance δz of reward (34) (paper: 0.2 for ZO, 0.05 for FO runs).
        hurry_up_literal: use the paper's printed ``max(v + Δv, v_max)`` for hurry_up instead of
            the default reading ``min(v + Δv, v_max)`` (docs/design.md: a misprint).
        contact_radius: circumradius of the triangle of fork contacts.
        tilt_limit: stability limit in degrees; beyond it the object slips (failure).
        v_unloaded: speed a robot reaches when it carries no load.
        load_slowdown: how much the speed cap falls per unit of carried load.
        mass_range: range of the object's (relative) mass, drawn uniformly per episode.
        cg_spread: how far the c.g. may lie from the triangle's centroid, as a fraction of the
            way to the contacts (0: always at the centroid, 1: anywhere in the triangle). Values
            near 1 let one robot carry nearly all the weight; with the default mass and load
            constants 1.0 itself is refused (that robot could not move).
        initial_height_max: initial contact heights are drawn uniformly in ``[0, this]``.
        v_command_limit: the motors accept commands in ``[0, v_command_limit]``; commands are
            clipped to it (push_more on top would otherwise grow without bound).
    """

    dt: float = 0.01
    horizon: int = 200
    delta_v: float = 1.0
    v_max: float = 5.0
    z_goal: float = 3.0
    tau0: float = 5.0
    delta_z: float = 0.2
    hurry_up_literal: bool = False
    contact_radius: float = 2.5
    tilt_limit: float = 10.0
    v_unloaded: float = 8.0
    load_slowdown: float = 1.0
    mass_range: tuple[float, float] = (0.5, 1.0)
    cg_spread: float = 0.6
    initial_height_max: float = 0.3
    v_command_limit: float = 100.0

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (is_number(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"LiftingParams.{name} must be a finite number > 0, got {value!r}")

        for name in ("dt", "delta_v", "v_max", "z_goal", "tau0", "contact_radius", "tilt_limit",
                     "v_unloaded", "v_command_limit"):
            positive(name)
        for name in ("delta_z", "load_slowdown", "initial_height_max"):
            value = getattr(self, name)
            if not (is_number(value) and math.isfinite(value) and value >= 0):
                raise ValueError(f"LiftingParams.{name} must be a finite number >= 0, got {value!r}")
        check_bool("LiftingParams.hurry_up_literal", self.hurry_up_literal)
        pair = self.mass_range if isinstance(self.mass_range, (tuple, list)) else ()
        if len(pair) != 2 or not all(is_number(x) for x in pair):  # no "1" or True for a mass
            raise ValueError(f"LiftingParams.mass_range must be a pair of numbers (lo, hi), got {self.mass_range!r}")
        lo, hi = (float(x) for x in pair)
        # frozen dataclass: normalise a list (e.g. from JSON) to a hashable tuple
        object.__setattr__(self, "mass_range", (lo, hi))
        object.__setattr__(self, "horizon", check_int("LiftingParams.horizon (steps)", self.horizon, 1, MAX_HORIZON))
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"LiftingParams.mass_range must be (lo, hi) with 0 <= lo <= hi, got {self.mass_range!r}")
        if not (is_number(self.cg_spread) and math.isfinite(self.cg_spread) and 0 <= self.cg_spread <= 1):
            raise ValueError(f"LiftingParams.cg_spread must be a number in [0, 1], got {self.cg_spread!r}")
        if self.tilt_limit <= self.tau0:
            raise ValueError(
                f"LiftingParams.tilt_limit ({self.tilt_limit}) must exceed tau0 ({self.tau0})"
            )
        max_share = (1 - self.cg_spread) / N_ROBOTS + self.cg_spread
        min_cap = self.v_unloaded * (1 - self.load_slowdown * hi * max_share)
        if min_cap <= 0:
            raise ValueError(
                f"with cg_spread={self.cg_spread} a robot can carry a share {max_share:.3g} of the weight, and "
                f"with v_unloaded={self.v_unloaded}, load_slowdown={self.load_slowdown} and mass up to {hi} "
                f"it could not move (cap {min_cap:.3g} <= 0): lower cg_spread, mass_range or load_slowdown"
            )

    def replace(self, **changes: Any) -> "LiftingParams":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ArgumentError(
                f"unknown lifting parameter(s) {sorted(unknown)}; known: {[f.name for f in fields(self)]}"
            )
        return LiftingParams(**{**asdict(self), **changes})

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


# --------------------------------------------------------------------------- behaviours (26)-(30)
@lru_cache(maxsize=64)
def behaviors(params: LiftingParams) -> tuple[Behavior, ...]:
    """The five behaviours of the lifting task, in index order.

    Each predicate and command takes keyword arrays ``z, v, tilt, lowest, highest`` (any
    broadcastable shapes); ``v`` is the robot's current commanded velocity.
    """
    p = params

    def hurry(v, **_):
        if p.hurry_up_literal:
            return np.maximum(v + p.delta_v, p.v_max)  # (29) as printed
        return np.minimum(v + p.delta_v, p.v_max)  # (29) read as min (docs/design.md)

    return (
        Behavior("push_more", lambda v, **_: np.ones_like(v, dtype=bool),
                 lambda v, **_: v + p.delta_v, "(26) always active; v <- v + Δv"),
        Behavior("dont_go_fast", lambda v, **_: v > p.v_max,
                 lambda v, **_: np.full_like(v, p.v_max), "(27) v > v_max; v <- v_max"),
        Behavior("stop_at_goal", lambda z, **_: z >= p.z_goal,
                 lambda v, **_: np.zeros_like(v), "(28) z >= z_goal; v <- 0"),
        Behavior("hurry_up", lambda tilt, lowest, **_: (tilt > p.tau0) & lowest,
                 hurry, "(29) τ > τ0 and lowest; v <- min(v + Δv, v_max)"),
        Behavior("slow_down", lambda tilt, highest, **_: (tilt > p.tau0) & highest,
                 lambda v, **_: np.maximum(v - p.delta_v, 0.0), "(30) τ > τ0 and highest; v <- max(v - Δv, 0)"),
    )


# --------------------------------------------------------------------------- geometry
def _contact_positions(radius: float) -> np.ndarray:
    angles = np.deg2rad([90.0, 210.0, 330.0])
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (3, 2)


@lru_cache(maxsize=16)
def _gradient_matrix(radius: float) -> np.ndarray:
    """``G`` (2, 3) with ``G @ z`` the slope (dz/dx, dz/dy) of the plane through the contacts."""
    xy = _contact_positions(radius)
    design = np.column_stack([xy, np.ones(N_ROBOTS)])  # z = a x + b y + c
    matrix = np.linalg.inv(design)[:2]
    matrix.setflags(write=False)
    return matrix


def tilt_degrees(z: np.ndarray, params: LiftingParams) -> np.ndarray:
    """Tilt of the object (degrees) for contact heights ``z`` of shape ``(..., 3)``."""
    z = np.asarray(z, dtype=np.float64)
    g = _gradient_matrix(params.contact_radius)
    # written out element by element, not as a matrix product: a BLAS product may round
    # differently with the batch size, and a batch of one must equal the same row in a batch
    slope_x = g[0, 0] * z[..., 0] + g[0, 1] * z[..., 1] + g[0, 2] * z[..., 2]
    slope_y = g[1, 0] * z[..., 0] + g[1, 1] * z[..., 1] + g[1, 2] * z[..., 2]
    return np.degrees(np.arctan(np.hypot(slope_x, slope_y)))


_OTHER_ROBOTS = np.array([[j for j in range(N_ROBOTS) if j != i] for i in range(N_ROBOTS)])


def extremes(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lowest, highest)`` bool masks ``(..., 3)``: strictly below / above both other robots.

    Each robot measures the object's inclination in its own frame; the object rising from its
    contact towards every other contact means it is the lowest, falling towards every other
    contact means the highest. Simulated as the strict order of contact heights (ties: neither).
    """
    z = np.asarray(z)
    first, *rest = _OTHER_ROBOTS.T  # column q: for every robot i, the q-th other robot
    other = z[..., first]
    lowest, highest = z < other, z > other
    for column in rest:
        other = z[..., column]
        lowest &= z < other
        highest &= z > other
    return lowest, highest


# --------------------------------------------------------------------------- episodes and state
@dataclass
class EpisodeConfig:
    """What is random in an episode, for a batch of ``B`` episodes.

    Attributes: ``z0`` (B, 3) initial heights, ``mass`` (B,), ``cg_share`` (B, 3) barycentric
    coordinates of the c.g. = each robot's share of the weight, ``speed_cap`` (B, 3).
    """

    z0: np.ndarray
    mass: np.ndarray
    cg_share: np.ndarray
    speed_cap: np.ndarray

    def __len__(self) -> int:
        return self.z0.shape[0]

    def take(self, index: Any) -> "EpisodeConfig":
        return EpisodeConfig(self.z0[index], self.mass[index], self.cg_share[index], self.speed_cap[index])


def _episode_seeds(seeds: Any) -> np.ndarray:
    seeds = np.atleast_1d(np.asarray(seeds))
    if seeds.ndim != 1 or seeds.size == 0 or not np.issubdtype(seeds.dtype, np.integer) or (seeds < 0).any():
        raise ValueError(f"episode seeds must be a non-empty 1-d array of non-negative integers, got {seeds!r}")
    return seeds.astype(np.uint64)


def sample_episodes(seeds: Any, params: LiftingParams) -> EpisodeConfig:
    """Draw one episode configuration per seed.

    Each episode's random numbers are a function of its seed alone
    (:func:`ppssa_envs.core.seeding.episode_uniforms`), so an episode seed names the same object and
    starting heights whatever else is in the batch: common random numbers come for free (the same
    seeds under different orderings are the same episodes).
    """
    seeds = _episode_seeds(seeds)
    draws = episode_uniforms(seeds, 6)
    z0 = params.initial_height_max * draws[:, 0:3]
    lo, hi = params.mass_range
    mass = lo + (hi - lo) * draws[:, 3]
    # c.g. uniform in the triangle (sqrt trick), shrunk towards the centroid by cg_spread
    r1, r2 = np.sqrt(draws[:, 4]), draws[:, 5]
    uniform = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)
    share = (1 - params.cg_spread) / N_ROBOTS + params.cg_spread * uniform
    cap = params.v_unloaded * (1 - params.load_slowdown * mass[:, None] * share)
    return EpisodeConfig(z0=z0, mass=mass, cg_share=share, speed_cap=cap)


@dataclass
class LiftingState:
    """Mutable state of a batch of episodes (arrays ``(B, 3)`` unless said otherwise)."""

    z: np.ndarray  # contact heights
    v: np.ndarray  # commanded velocities
    tilt: np.ndarray  # (B,) degrees
    step: np.ndarray  # (B,) steps taken so far
    failed: np.ndarray  # (B,) bool: the object slipped
    config: EpisodeConfig


def initial_state(config: EpisodeConfig, params: LiftingParams) -> LiftingState:
    z = config.z0.astype(np.float64, copy=True)
    batch = z.shape[0]
    return LiftingState(
        z=z,
        v=np.zeros_like(z),
        tilt=tilt_degrees(z, params),
        step=np.zeros(batch, dtype=np.int64),
        failed=np.zeros(batch, dtype=bool),
        config=config,
    )


def observe(state: LiftingState) -> dict[str, np.ndarray]:
    """What the behaviours read: ``z, v, lowest, highest`` per robot (B, 3) and the tilt, which every
    robot measures alike, as (B, 1) (it broadcasts against the robots' arrays)."""
    lowest, highest = extremes(state.z)
    return {
        "z": state.z,
        "v": state.v,
        "tilt": state.tilt[:, None],
        "lowest": lowest,
        "highest": highest,
    }


def activations(obs: dict[str, np.ndarray], params: LiftingParams) -> np.ndarray:
    """Every behaviour's activation, bool ``(..., 5)`` in behaviour-index order."""
    # every observation field has the robots' shape, so every predicate returns that shape
    return np.stack([b.is_active(**obs) for b in behaviors(params)], axis=-1)


def commands(obs: dict[str, np.ndarray], params: LiftingParams) -> np.ndarray:
    """Every behaviour's commanded velocity, ``(..., 5)`` in behaviour-index order ((26)-(30))."""
    return np.stack([b.command(**obs) for b in behaviors(params)], axis=-1)


# --------------------------------------------------------------------------- reward (31)-(35)
def step_reward(
    tilt_before: np.ndarray,
    tilt_after: np.ndarray,
    z_after: np.ndarray,
    v_after: np.ndarray,
    k: np.ndarray,
    params: LiftingParams,
) -> np.ndarray:
    """The paper's reward (31)-(35) for the transition of step ``k`` (1, 2, ...), per robot.

    ``tilt_*`` broadcast against ``z_after`` / ``v_after``. Terms (32)-(35) are evaluated on the
    state the step led to (``τ(k+1)``, ``z(k+1)``, the command ``v(k+1)``), so that every term
    rewards the action actually taken at step ``k``; (31) compares the tilt before and after.
    """
    p = params
    k = np.asarray(k, dtype=np.float64)
    sqrt_k = np.sqrt(k)
    r = np.where(tilt_after - tilt_before < -0.5, 1.0, -0.1)  # (31) tilt reduced by > 0.5°
    r = r + np.where(tilt_after < p.tau0, 1.0 / sqrt_k, -0.1 * sqrt_k)  # (32)
    r = r + np.where(np.abs(z_after - p.z_goal) < 0.5, 1.0, -0.1)  # (33)
    r = r - (z_after > p.z_goal + p.delta_z)  # (34)
    r = r - 0.1 * (v_after > p.v_max)  # (35)
    return r


def lost_step_reward(k: np.ndarray, params: LiftingParams) -> np.ndarray:
    """Reward of a step ``k`` lost after the object slipped.

    Scored as what (31)-(33) give a robot whose tilt does not fall, is above τ0 and is away from
    the goal: ``-0.1 - 0.1·sqrt(k) - 0.1``. (34)/(35) add nothing: the robot no longer moves.
    """
    return -0.2 - 0.1 * np.sqrt(np.asarray(k, dtype=np.float64))


def lost_tail_table(params: LiftingParams) -> np.ndarray:
    """``tail[k]`` = total lost reward of steps ``k+1 .. horizon`` (``tail[horizon] = 0``)."""
    ks = np.arange(1, params.horizon + 1)
    lost = lost_step_reward(ks, params)
    return np.concatenate([np.cumsum(lost[::-1])[::-1], [0.0]])


def advance(state: LiftingState, v_command: np.ndarray, params: LiftingParams,
            lost_tail: np.ndarray | None = None, include_lost: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Apply commanded velocities ``(B, 3)`` for one step, in place.

    Only running episodes move. Returns ``(reward (B, 3), slipped (B,))``: the step's reward
    (zero for episodes that had already ended; with ``include_lost``, the lost rest of the
    horizon is added on the step where the object slipped) and which episodes failed on this step.
    """
    if lost_tail is None:
        lost_tail = lost_tail_table(params)
    running = ~state.failed & (state.step < params.horizon)
    v_new = np.minimum(np.maximum(v_command, 0.0), params.v_command_limit)
    speed = np.minimum(v_new, state.config.speed_cap)  # load-dependent saturation
    z_new = state.z + speed * params.dt
    tilt_new = tilt_degrees(z_new, params)
    k = state.step + 1
    reward = step_reward(state.tilt[:, None], tilt_new[:, None], z_new, v_new, k[:, None], params)
    slipped = running & (tilt_new > params.tilt_limit)
    if include_lost and slipped.any():
        reward = reward + np.where(slipped, lost_tail[np.minimum(k, params.horizon)], 0.0)[:, None]
    if running.all():  # the common case: no masking needed
        state.z, state.v, state.tilt, state.step = z_new, v_new, tilt_new, k
    else:
        reward = np.where(running[:, None], reward, 0.0)
        keep = running[:, None]
        state.z = np.where(keep, z_new, state.z)
        state.v = np.where(keep, v_new, state.v)
        state.tilt = np.where(running, tilt_new, state.tilt)
        state.step = state.step + running
    state.failed = state.failed | slipped
    return reward, slipped


# --------------------------------------------------------------------------- batch episodes
@dataclass
class LiftingTrace:
    """Result of :func:`simulate` for ``B`` episodes of horizon ``H``.

    Per-step arrays are padded to ``H``; steps after a failure have ``active`` all False,
    ``controlling = next_active = -1`` and zero reward. ``n_steps[b]`` is how many steps ran.

    Attributes:
        orderings: (B, 3, m) the ordering of each robot in each episode, top layer first.
        active: (B, H, 3, n) bool, every behaviour's activation at the start of the step.
        controlling, next_active: (B, H, 3) int layer indices (-1 none).
        reward: (B, H, 3) per-robot reward (31)-(35) of the steps that ran.
        lost_reward: (B, H) reward of each step lost after a slip (:func:`lost_step_reward`, the
            same for every robot; 0 where the step ran or nothing was lost).
        z, v: (B, H+1, 3) heights and commanded velocities (index 0 is the start).
        tilt: (B, H+1) degrees.
        failed: (B,) bool; fail_step: (B,) step index of the slip or -1.
        success: (B,) no failure and, at the end, every robot within 0.5 of the goal and τ < τ0.
        episode_reward: (B,) the team's mean per-step reward over the horizon, lost steps
            included: ``(reward.sum((1, 2)) + 3 * lost_reward.sum(1)) / (H * 3)``.
    """

    orderings: np.ndarray
    active: np.ndarray | None
    controlling: np.ndarray | None
    next_active: np.ndarray | None
    reward: np.ndarray
    lost_reward: np.ndarray
    z: np.ndarray | None
    v: np.ndarray | None
    tilt: np.ndarray | None
    n_steps: np.ndarray
    failed: np.ndarray
    fail_step: np.ndarray
    success: np.ndarray
    max_tilt: np.ndarray
    mean_tilt: np.ndarray
    final_heights: np.ndarray
    episode_reward: np.ndarray


def _validated_orderings(orderings: Any, batch: int) -> np.ndarray:
    """Orderings as a ``(batch, robots, m)`` int array (one per robot of every episode)."""
    array = np.asarray(orderings)
    if array.ndim == 1:
        array = array[None, None, :]
    elif array.ndim == 2:
        array = array[:, None, :]
    if array.ndim != 3 or array.shape[0] not in (1, batch) or array.shape[1] not in (1, N_ROBOTS):
        raise ValueError(
            f"orderings must be one ordering (m,), one per episode ({batch}, m) or one per robot "
            f"({batch}, {N_ROBOTS}, m); got shape {array.shape}"
        )
    if not np.issubdtype(array.dtype, np.integer):  # names (or floats): validate and convert
        rows = [validate_ordering(row.tolist(), N_BEHAVIORS, names=BEHAVIOR_NAMES)
                for row in array.reshape(-1, array.shape[-1])]
        array = np.array(rows, dtype=np.int64).reshape(array.shape)
    array = np.broadcast_to(array, (batch, N_ROBOTS, array.shape[2])).astype(np.int64)
    flat = array.reshape(-1, array.shape[2])
    if not 1 <= flat.shape[1] <= N_BEHAVIORS:  # no layers, or more than behaviours: invalid
        validate_ordering(flat[0].tolist(), N_BEHAVIORS, names=BEHAVIOR_NAMES)
    if flat.min() < 0 or flat.max() >= N_BEHAVIORS:
        bad = flat[((flat < 0) | (flat >= N_BEHAVIORS)).any(axis=1)][0]
        validate_ordering(bad.tolist(), N_BEHAVIORS, names=BEHAVIOR_NAMES)
    valid = _ordering_tables(flat.shape[1]).row_of_key[_ordering_keys(flat)] >= 0
    if not valid.all():  # repeated behaviours: validate_ordering says what is wrong
        validate_ordering(flat[~valid][0].tolist(), N_BEHAVIORS, names=BEHAVIOR_NAMES)
    return np.ascontiguousarray(array)


# --------------------------------------------------------------------------- simulate: shared parts
RECORDS = ("full", "trace", "none")
_DEFAULT_PARAMS = LiftingParams()
BACKENDS = ("auto", "compiled", "numpy")


def simulate(
    orderings: Any,
    seeds: Any,
    params: LiftingParams | None = None,
    record: str = "full",
    backend: str = "auto",
) -> LiftingTrace:
    """Run a batch of whole episodes, episode ``b`` under ``orderings[b]`` from ``seeds[b]``.

    Args:
        orderings: ``(m,)`` one ordering for every episode, ``(B, m)`` one per episode, or
            ``(B, 3, m)`` one per robot of every episode (per-robot architectures).
        seeds: ``(B,)`` episode seeds (see :func:`sample_episodes`).
        params: task parameters (defaults if None).
        record: ``"full"`` keeps the trace and trajectories, ``"trace"`` the trace but not the
            trajectories, ``"none"`` only rewards and episode statistics (fastest).
        backend: ``"numpy"``: the reference implementation in this module, a step-wise loop of
            :func:`observe`, the arbitration tables, :func:`commands` and :func:`advance`;
            ``"compiled"``: the numba kernel of :mod:`ppssa_envs.lifting.kernel` (the ``fast``
            extra), bit-identical to the reference and an order of magnitude faster;
            ``"auto"`` (default): the compiled kernel when numba is installed and the kernel
            compiles and passes its check, else numpy (with one warning per process).
            ``"compiled"`` raises when the kernel is unavailable.
    """
    params = _DEFAULT_PARAMS if params is None else params
    if record not in RECORDS:
        raise ValueError(f"record must be 'full', 'trace' or 'none', got {record!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be 'auto', 'compiled' or 'numpy', got {backend!r}")
    seeds = _episode_seeds(seeds)
    order = _validated_orderings(orderings, seeds.size)
    config = sample_episodes(seeds, params)
    core = None if backend == "numpy" else _COMPILED_CORE.get(required=backend == "compiled")
    if core is None:
        return _simulate_numpy(order, config, params, record)
    return _simulate_compiled(order, config, params, record, core)


@dataclass(frozen=True)
class _ArbitrationTables:
    """Arbitration as table look-ups: for every ordering of the batch's length and each of the
    2**5 activation patterns, the controlling layer, its behaviour and the next active layer,
    flattened so a step needs one gather each; ``base[b, i]`` is where robot ``i`` of episode
    ``b`` finds its ordering's 32 entries."""

    controlling: np.ndarray
    next_active: np.ndarray
    behavior: np.ndarray
    base: np.ndarray  # (B, 3) int64
    can_be_idle: bool  # some pattern that occurs activates no layer (push_more not in T)


def _ordering_keys(rows: np.ndarray) -> np.ndarray:
    """An int per ordering row ``(..., m)``: its digits in base 5."""
    return rows @ (N_BEHAVIORS ** np.arange(rows.shape[-1], dtype=np.int64))


@dataclass(frozen=True)
class _OrderingTables:
    """The arbitration tables of every valid ordering of ``m`` layers, built once per ``m``."""

    row_of_key: np.ndarray  # (5**m,) table row of the ordering with that key, -1 if invalid
    controlling: np.ndarray  # (P, 32) each
    next_active: np.ndarray
    behavior: np.ndarray
    idle: np.ndarray  # (P,) some pattern that occurs (push_more active) activates no layer


@lru_cache(maxsize=N_BEHAVIORS)
def _ordering_tables(layers: int) -> _OrderingTables:
    from ppssa_envs.core.orderings import all_orderings

    every = all_orderings(N_BEHAVIORS, layers)
    row_of_key = np.full(N_BEHAVIORS**layers, -1, dtype=np.int64)
    row_of_key[_ordering_keys(every)] = np.arange(len(every))
    ctrl, next_active = arbitration_tables(every, N_BEHAVIORS)  # (P, 32) each
    behavior = np.where(ctrl >= 0, np.take_along_axis(every, np.maximum(ctrl, 0), axis=1), 0)
    # push_more is always active, so only the odd patterns (bit PUSH_MORE set) occur
    idle = (ctrl[:, 1::2] == NO_LAYER).any(axis=1)
    for array in (row_of_key, ctrl, next_active, behavior, idle):
        array.setflags(write=False)
    return _OrderingTables(row_of_key, ctrl, next_active, behavior, idle)


def _arbitration_tables(order: np.ndarray) -> _ArbitrationTables:
    """The tables of the orderings of a validated ``(B, 3, m)`` batch."""
    tables = _ordering_tables(order.shape[2])
    rows = tables.row_of_key[_ordering_keys(order)]  # (B, 3)
    return _ArbitrationTables(
        controlling=tables.controlling.reshape(-1),
        next_active=tables.next_active.reshape(-1),
        behavior=tables.behavior.reshape(-1),
        base=rows * 2**N_BEHAVIORS,
        can_be_idle=bool(tables.idle[rows].any()),
    )


def _lost_rewards(n_steps: np.ndarray, failed: np.ndarray, params: LiftingParams) -> np.ndarray:
    """``(B, H)`` reward of every step lost after a slip (0 where it ran or nothing was lost)."""
    ks = np.arange(1, params.horizon + 1)
    lost_reward = np.where(ks > n_steps[:, None], lost_step_reward(ks, params), 0.0)
    lost_reward[~failed] = 0.0
    return lost_reward


def _trace(order: np.ndarray, params: LiftingParams, lost_tail: np.ndarray, reward_sum: np.ndarray,
           final_z: np.ndarray, final_tilt: np.ndarray, tilt_sum: np.ndarray,
           **arrays: np.ndarray | None) -> LiftingTrace:
    """The :class:`LiftingTrace` of per-step and per-episode results (``arrays``: its fields)."""
    horizon, n_steps, failed = params.horizon, arrays["n_steps"], arrays["failed"]
    final_ok = (np.abs(final_z - params.z_goal) < 0.5).all(axis=1) & (final_tilt < params.tau0)
    return LiftingTrace(
        orderings=order,
        final_heights=final_z,
        success=~failed & final_ok,
        mean_tilt=tilt_sum / np.maximum(n_steps, 1),
        # the lost steps, one after another, as advance() adds them on the slip step
        episode_reward=(reward_sum + N_ROBOTS * lost_tail[np.where(failed, n_steps, horizon)])
        / (horizon * N_ROBOTS),
        **arrays,
    )


# --------------------------------------------------------------------------- simulate: numpy
class _NumpyRecorder:
    """The result arrays of the numpy path: per step (padded to the horizon) and per episode."""

    def __init__(self, batch: int, horizon: int, record: str, state: LiftingState) -> None:
        self.keep_trace, self.keep_traj = record in ("full", "trace"), record == "full"
        self.reward = np.zeros((batch, horizon, N_ROBOTS))
        self.active = self.controlling = self.next_active = None
        self.z = self.v = self.tilt = None
        if self.keep_trace:
            self.active = np.zeros((batch, horizon, N_ROBOTS, N_BEHAVIORS), dtype=bool)
            self.controlling = np.full((batch, horizon, N_ROBOTS), NO_LAYER, dtype=np.int64)
            self.next_active = np.full((batch, horizon, N_ROBOTS), NO_LAYER, dtype=np.int64)
        if self.keep_traj:
            self.z = np.zeros((batch, horizon + 1, N_ROBOTS))
            self.v = np.zeros((batch, horizon + 1, N_ROBOTS))
            self.tilt = np.zeros((batch, horizon + 1))
            self.z[:, 0], self.v[:, 0], self.tilt[:, 0] = state.z, state.v, state.tilt
        # per-episode results, filled in when an episode ends (slips) or at the horizon
        self.final_z = np.zeros((batch, N_ROBOTS))
        self.final_tilt = np.zeros(batch)
        self.n_steps = np.zeros(batch, dtype=np.int64)
        self.failed = np.zeros(batch, dtype=bool)
        self.fail_step = np.full(batch, -1, dtype=np.int64)
        self.max_tilt = np.zeros(batch)
        self.tilt_sum = np.zeros(batch)

    def record_step(self, rows: Any, t: int, reward: np.ndarray, predicates: list[np.ndarray],
                    controlling: np.ndarray, next_active: np.ndarray | None, state: LiftingState) -> None:
        """Write step ``t`` of the running episodes ``rows`` (a slice or index array)."""
        self.reward[rows, t] = reward
        if self.keep_trace:
            self.active[rows, t] = np.stack(predicates, axis=-1)
            self.controlling[rows, t] = controlling
            self.next_active[rows, t] = next_active
        if self.keep_traj:
            self.z[rows, t + 1], self.v[rows, t + 1], self.tilt[rows, t + 1] = state.z, state.v, state.tilt

    def retire(self, episodes: np.ndarray, gone: np.ndarray, t: int, state: LiftingState,
               max_tilt: np.ndarray, tilt_sum: np.ndarray) -> None:
        """Write the results of working rows ``gone`` (bool; batch rows ``episodes``) after step ``t``."""
        self.final_z[episodes], self.final_tilt[episodes] = state.z[gone], state.tilt[gone]
        self.n_steps[episodes], self.failed[episodes] = state.step[gone], state.failed[gone]
        self.max_tilt[episodes], self.tilt_sum[episodes] = max_tilt[gone], tilt_sum[gone]
        if self.keep_traj:  # an ended episode's trajectory stays at its last state
            self.z[episodes, t + 2:] = state.z[gone][:, None]
            self.v[episodes, t + 2:] = state.v[gone][:, None]
            self.tilt[episodes, t + 2:] = state.tilt[gone][:, None]


def _numpy_commands(state: LiftingState, tables: _ArbitrationTables, base: np.ndarray,
                    params: LiftingParams) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """One step's arbitration: ``(predicates, lookup, controlling, v_command)``, arrays ``(B, 3)``."""
    obs = observe(state)
    predicates = [b.is_active(**obs) for b in behaviors(params)]
    pattern = predicates[0].view(np.uint8).copy()  # bit j set when B_j is active (n <= 8)
    for j in range(1, N_BEHAVIORS):
        pattern |= predicates[j].view(np.uint8) << j
    lookup = base + pattern  # (live, 3) index into the tables
    controlling = tables.controlling[lookup]
    behavior = tables.behavior[lookup]
    proposals = np.stack([b.command(**obs) for b in behaviors(params)]).reshape(N_BEHAVIORS, -1)
    chosen = proposals[behavior.ravel(), np.arange(behavior.size)].reshape(behavior.shape)
    # nobody active (possible only when push_more is not in T): the previous command stays
    v_command = np.where(controlling == NO_LAYER, state.v, chosen) if tables.can_be_idle else chosen
    return predicates, lookup, controlling, v_command


def _take(state: LiftingState, keep: np.ndarray) -> LiftingState:
    return LiftingState(z=state.z[keep], v=state.v[keep], tilt=state.tilt[keep], step=state.step[keep],
                        failed=state.failed[keep], config=state.config.take(keep))


def _simulate_numpy(order: np.ndarray, config: EpisodeConfig, params: LiftingParams,
                    record: str) -> LiftingTrace:
    """The reference: whole batch steps of the public step-wise functions."""
    batch, horizon = len(config), params.horizon
    tables = _arbitration_tables(order)
    state = initial_state(config, params)
    lost_tail = lost_tail_table(params)
    out = _NumpyRecorder(batch, horizon, record, state)
    # Only running episodes are simulated: ``live`` maps the rows of the working arrays (state,
    # base, the running statistics) to episodes of the batch; a slipped episode is retired from
    # them, so a step never computes an episode that has ended.
    live, base = np.arange(batch), tables.base
    live_max_tilt, live_tilt_sum = state.tilt.copy(), np.zeros(batch)
    for t in range(horizon):
        rows = slice(None) if live.size == batch else live  # plain slices while none has ended
        predicates, lookup, controlling, v_command = _numpy_commands(state, tables, base, params)
        step_r, slipped = advance(state, v_command, params, lost_tail, include_lost=False)
        next_active = tables.next_active[lookup] if out.keep_trace else None
        out.record_step(rows, t, step_r, predicates, controlling, next_active, state)
        live_max_tilt = np.maximum(live_max_tilt, state.tilt)
        live_tilt_sum += state.tilt
        if slipped.any():
            out.fail_step[live[slipped]] = t
            out.retire(live[slipped], slipped, t, state, live_max_tilt, live_tilt_sum)
            keep = ~slipped
            live, base = live[keep], base[keep]
            live_max_tilt, live_tilt_sum = live_max_tilt[keep], live_tilt_sum[keep]
            state = _take(state, keep)
            if live.size == 0:
                break
    else:  # the rest reached the horizon
        out.retire(live, np.ones(live.size, dtype=bool), horizon - 1, state, live_max_tilt, live_tilt_sum)
    return _trace(
        order, params, lost_tail, out.reward.sum(axis=(1, 2)), out.final_z, out.final_tilt, out.tilt_sum,
        active=out.active, controlling=out.controlling, next_active=out.next_active, reward=out.reward,
        lost_reward=_lost_rewards(out.n_steps, out.failed, params), z=out.z, v=out.v, tilt=out.tilt,
        n_steps=out.n_steps, failed=out.failed, fail_step=out.fail_step, max_tilt=out.max_tilt,
    )


# --------------------------------------------------------------------------- simulate: compiled
@dataclass
class _CompiledCore:
    """The compiled kernel, loaded (compiled, or read from numba's cache) and checked once per
    process; or why it is unavailable."""

    kernel: Any = None  # (lifting_kernel module, its tilt loops)
    error: BaseException | None = None
    warned: bool = False

    def get(self, required: bool = False, warn: bool = True) -> Any:
        """The kernel, or None (warning once) when unavailable; ``required``: raise instead."""
        if self.kernel is None and self.error is None:
            try:
                self.kernel = _load_compiled_core()
            except Exception as exc:  # numba missing, failing to compile, or the check failing
                self.error = exc
        if self.kernel is not None:
            return self.kernel
        message = (f"the compiled lifting core is unavailable ({type(self.error).__name__}: {self.error}); "
                   "install the 'fast' extra for it: pip install 'ppssa[fast]'")
        if required:
            error_type = ImportError if isinstance(self.error, ImportError) else RuntimeError
            raise error_type(message) from self.error
        if warn and not self.warned:
            self.warned = True
            warnings.warn(message + "; using the numpy core", RuntimeWarning, stacklevel=3)
        return None


_COMPILED_CORE = _CompiledCore()


def compiled_core_available() -> bool:
    """Whether :func:`simulate` with ``backend="auto"`` runs the compiled kernel (loads it)."""
    return _COMPILED_CORE.get(warn=False) is not None


def _load_compiled_core() -> tuple[Any, tuple[Any, ...]]:
    """Import and compile the kernel, then check it against the reference on a small batch."""
    from ppssa_envs.core.orderings import all_orderings

    lifting_kernel = importlib.import_module("ppssa_envs.lifting.kernel")  # imports numba

    kernel = (lifting_kernel, lifting_kernel.tilt_loops())
    rng = np.random.default_rng(20260101)
    batch = 3 * lifting_kernel.LANES + 5  # lanes refilled, a last round partly empty
    order = all_orderings(N_BEHAVIORS, 4)[rng.integers(0, 120, size=(batch, N_ROBOTS))]
    params = LiftingParams()
    config = sample_episodes(rng.integers(0, 2**62, size=batch), params)
    reference = _simulate_numpy(order, config, params, "full")
    compiled = _simulate_compiled(order, config, params, "full", kernel)
    differing = [f.name for f in fields(LiftingTrace)
                 if not _identical(getattr(reference, f.name), getattr(compiled, f.name))]
    if differing:
        raise RuntimeError(f"the compiled kernel differs from the numpy reference in {differing}")
    return kernel


def _identical(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and a.shape == b.shape and bool((a == b).all())


@lru_cache(maxsize=64)
def _kernel_constants(params: LiftingParams, module: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """What the kernel needs of ``params``: (KernelParams, lost-step rewards, lost tails, sum plan)."""
    p, horizon = params, params.horizon
    kernel_params = module.KernelParams(
        dt=float(p.dt), delta_v=float(p.delta_v), v_max=float(p.v_max), z_goal=float(p.z_goal),
        tau0=float(p.tau0), overshoot_height=float(p.z_goal + p.delta_z), tilt_limit=float(p.tilt_limit),
        v_command_limit=float(p.v_command_limit), hurry_up_literal=bool(p.hurry_up_literal),
        horizon=int(horizon), **dict(zip(("gx0", "gx1", "gx2", "gy0", "gy1", "gy2"),
                                         _gradient_matrix(p.contact_radius).ravel().tolist())),
    )
    lost = lost_step_reward(np.arange(1, horizon + 1), params)
    lost_tail = lost_tail_table(params)
    for array in (lost, lost_tail):
        array.setflags(write=False)
    return kernel_params, lost, lost_tail, module.pairwise_plan(horizon * N_ROBOTS)


def _simulate_compiled(order: np.ndarray, config: EpisodeConfig, params: LiftingParams, record: str,
                       kernel: tuple[Any, tuple[Any, ...]]) -> LiftingTrace:
    """The same as :func:`_simulate_numpy`, by :func:`ppssa_envs.lifting.kernel.run_episodes`."""
    module, loops = kernel
    batch, horizon = len(config), params.horizon
    tables = _arbitration_tables(order)
    keep_trace, keep_traj = record in ("full", "trace"), record == "full"
    kernel_params, lost, lost_tail, plan = _kernel_constants(params, module)
    trace_shape = (batch, horizon, N_ROBOTS) if keep_trace else (0, 0, 0)
    traj_batch = batch if keep_traj else 0
    reward = np.empty((batch, horizon, N_ROBOTS))
    out = module.KernelOutputs(
        reward=reward.reshape(batch, horizon * N_ROBOTS), lost_reward=np.empty((batch, horizon)),
        reward_sum=np.empty(batch), n_steps=np.empty(batch, dtype=np.int64),
        failed=np.empty(batch, dtype=bool), fail_step=np.empty(batch, dtype=np.int64),
        max_tilt=np.empty(batch), tilt_sum=np.empty(batch), final_z=np.empty((batch, N_ROBOTS)),
        final_tilt=np.empty(batch), active=np.empty(trace_shape + (N_BEHAVIORS,), dtype=bool),
        controlling=np.empty(trace_shape, dtype=np.int64), next_active=np.empty(trace_shape, dtype=np.int64),
        z=np.empty((traj_batch, horizon + 1, N_ROBOTS)), v=np.empty((traj_batch, horizon + 1, N_ROBOTS)),
        tilt=np.empty((traj_batch, horizon + 1)),
    )
    module.run_episodes(
        np.ascontiguousarray(config.z0, dtype=np.float64), np.ascontiguousarray(config.speed_cap, dtype=np.float64),
        tilt_degrees(config.z0, params), order, tables.base, tables.controlling, tables.next_active,
        lost, plan, kernel_params, keep_trace, keep_traj, loops, out,
    )
    return _trace(
        order, params, lost_tail, out.reward_sum, out.final_z, out.final_tilt, out.tilt_sum,
        active=out.active if keep_trace else None, controlling=out.controlling if keep_trace else None,
        next_active=out.next_active if keep_trace else None, reward=reward, lost_reward=out.lost_reward,
        z=out.z if keep_traj else None, v=out.v if keep_traj else None, tilt=out.tilt if keep_traj else None,
        n_steps=out.n_steps, failed=out.failed, fail_step=out.fail_step, max_tilt=out.max_tilt,
    )

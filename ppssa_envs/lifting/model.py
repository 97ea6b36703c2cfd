"""The three-robot object-lifting task's model (paper §III): parameters, behaviours, dynamics, rewards.

Everything here is a plain function of batch arrays shaped ``(batch, robots)``: the behaviours
(26)-(30), the object's geometry, the random episode configuration, one step of the dynamics
(:func:`advance`) and the reward (31)-(35). The step-wise envs (:mod:`ppssa_envs.lifting.lifting`,
:mod:`ppssa_envs.lifting.vector`, :mod:`ppssa_envs.lifting.arbiter`) step it directly; the batch
simulator (:mod:`ppssa_envs.lifting.simulator`) runs whole episodes of it, in numpy or in the
compiled kernel. The full specification (spaces, dynamics, rewards, starting state, episode end)
is the docstring of :mod:`ppssa_envs.lifting.lifting`; the parameter meanings are on
:class:`LiftingParams`; the observation layout and info schema of the step-wise envs are in
:mod:`ppssa_envs.lifting.spec`.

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

Behaviour indices of the paper's task, fixed for the whole project::

    0 push_more   1 dont_go_fast   2 stop_at_goal   3 hurry_up   4 slow_down

More behaviours (``LiftingParams(behaviors=...)``, docs/worlds.md "Lifting with eight
behaviours"): :data:`EXTRA_BEHAVIOR_NAMES` are four more of the paper's kind (a condition on what
one robot measures, a velocity command); a task's behaviour ``j`` is ``params.behaviors[j]``, any
distinct names of :data:`KNOWN_BEHAVIOR_NAMES`; the default is the paper's five, in the order
above, and every result for it is what it was before the option existed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import Behavior
from ppssa_envs.core.seeding import episode_uniforms
from ppssa_envs.core.validation import ArgumentError, check_bool, check_int, is_number

__all__ = [
    "N_ROBOTS",
    "N_BEHAVIORS",
    "BEHAVIOR_NAMES",
    "EXTRA_BEHAVIOR_NAMES",
    "KNOWN_BEHAVIOR_NAMES",
    "LIFTING8_BEHAVIORS",
    "LIFTING8_HAND_DESIGNED",
    "HAND_DESIGNED_NAMES",
    "PUSH_MORE",
    "DONT_GO_FAST",
    "STOP_AT_GOAL",
    "HURRY_UP",
    "SLOW_DOWN",
    "HAND_DESIGNED",
    "LiftingParams",
    "EpisodeConfig",
    "LiftingState",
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
]

N_ROBOTS = 3
#: the longest episode LiftingParams accepts: 500 times the paper's 200 steps (a trace of a batch
#: of episodes is (B, horizon, robots, behaviours): 10**12 steps fail later with a MemoryError)
MAX_HORIZON = 100_000
BEHAVIOR_NAMES = ("push_more", "dont_go_fast", "stop_at_goal", "hurry_up", "slow_down")
PUSH_MORE, DONT_GO_FAST, STOP_AT_GOAL, HURRY_UP, SLOW_DOWN = range(5)
N_BEHAVIORS = len(BEHAVIOR_NAMES)
#: Behaviours beyond the paper's five (docs/worlds.md, "Lifting with eight behaviours"):
#: ``catch_up`` (the lowest robot, more than ``gap`` below the highest: v <- v_max),
#: ``wait_for_others`` (the highest robot, more than ``gap`` above the lowest: v <- 0),
#: ``emergency_stop`` (τ > ``emergency_tilt``: v <- 0) and ``approach_goal`` (within
#: ``approach_margin`` of the goal: v <- min(v, Δv)).
EXTRA_BEHAVIOR_NAMES = ("catch_up", "wait_for_others", "emergency_stop", "approach_goal")
#: every behaviour the model implements; a behaviour's position here is its *kind* (what the
#: compiled kernel computes), its position in ``params.behaviors`` its index in orderings
KNOWN_BEHAVIOR_NAMES = BEHAVIOR_NAMES + EXTRA_BEHAVIOR_NAMES
#: the eight-behaviour task of the suite's ``lifting8`` worlds: the paper's five and three more
#: (of the four, the three under which the ordering matters most: docs/worlds.md)
LIFTING8_BEHAVIORS = BEHAVIOR_NAMES + ("wait_for_others", "emergency_stop", "approach_goal")
#: the parameters that only the extra behaviours read: left out of ``LiftingParams.to_dict`` while
#: the task has none of them and they are at their defaults, so that the paper task's
#: configuration (cache keys, written results) is what it was before they existed
_EXTENSION_FIELDS = ("behaviors", "gap", "emergency_tilt", "approach_margin")

#: The hand-designed ordering (reconstructed, docs/design.md), top layer first:
#: stop_at_goal > slow_down > hurry_up > dont_go_fast > push_more.
HAND_DESIGNED: tuple[int, ...] = (STOP_AT_GOAL, SLOW_DOWN, HURRY_UP, DONT_GO_FAST, PUSH_MORE)
#: A designer's first guess at an ordering of every known behaviour, top layer first: the safety
#: stop on top, then the paper's hand-designed order with each new behaviour above its milder
#: twin (wait_for_others above slow_down, catch_up above hurry_up) and approach_goal, which only
#: slows a robot down, above dont_go_fast. A task with fewer behaviours takes its own in this order.
HAND_DESIGNED_NAMES = ("emergency_stop", "stop_at_goal", "wait_for_others", "slow_down", "catch_up", "hurry_up",
                       "approach_goal", "dont_go_fast", "push_more")
#: the guess for :data:`LIFTING8_BEHAVIORS` (indices into it): emergency_stop > stop_at_goal >
#: wait_for_others > slow_down > hurry_up > approach_goal > dont_go_fast > push_more
LIFTING8_HAND_DESIGNED: tuple[int, ...] = tuple(LIFTING8_BEHAVIORS.index(name) for name in HAND_DESIGNED_NAMES
                                                if name in LIFTING8_BEHAVIORS)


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
        behaviors: the task's behaviours, by name, in index order: distinct names of
            :data:`KNOWN_BEHAVIOR_NAMES` (default: the paper's five, :data:`BEHAVIOR_NAMES`).
        gap: height difference (same unit as ``z``) beyond which ``catch_up`` (the lowest robot
            trails the highest by more) and ``wait_for_others`` (the highest leads the lowest by
            more) are active.
        emergency_tilt: tilt in degrees beyond which ``emergency_stop`` is active; between
            ``tau0`` and ``tilt_limit``.
        approach_margin: ``approach_goal`` is active within this distance below the goal
            (``z > z_goal - approach_margin``).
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
    behaviors: tuple[str, ...] = BEHAVIOR_NAMES
    gap: float = 0.05
    emergency_tilt: float = 5.5
    approach_margin: float = 0.3

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (is_number(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"LiftingParams.{name} must be a finite number > 0, got {value!r}")

        names = self.behaviors
        if isinstance(names, str) or not isinstance(names, (tuple, list)) or not names:
            raise ArgumentError(f"LiftingParams.behaviors must be a non-empty sequence of behaviour names "
                                f"(known: {', '.join(KNOWN_BEHAVIOR_NAMES)}), got {names!r}")
        for name in names:
            if name not in KNOWN_BEHAVIOR_NAMES:
                raise ArgumentError(f"LiftingParams.behaviors: unknown behaviour {name!r}; known behaviours: "
                                    f"{', '.join(KNOWN_BEHAVIOR_NAMES)}")
        if len(set(names)) != len(names):
            repeated = sorted({n for n in names if names.count(n) > 1})
            raise ArgumentError(f"LiftingParams.behaviors names {repeated} more than once; each behaviour once")
        object.__setattr__(self, "behaviors", tuple(names))  # a JSON list back to a hashable tuple
        for name in ("dt", "delta_v", "v_max", "z_goal", "tau0", "contact_radius", "tilt_limit",
                     "v_unloaded", "v_command_limit", "gap", "emergency_tilt", "approach_margin"):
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
        if "emergency_stop" in self.behaviors and not self.tau0 < self.emergency_tilt < self.tilt_limit:
            raise ValueError(f"LiftingParams.emergency_tilt ({self.emergency_tilt}) must lie between tau0 "
                             f"({self.tau0}) and tilt_limit ({self.tilt_limit})")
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

    @property
    def n_behaviors(self) -> int:
        return len(self.behaviors)

    @property
    def behavior_kinds(self) -> tuple[int, ...]:
        """Each behaviour's position in :data:`KNOWN_BEHAVIOR_NAMES` (what the kernel computes)."""
        return tuple(KNOWN_BEHAVIOR_NAMES.index(name) for name in self.behaviors)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields; the extra behaviours' fields only where they matter (see
        ``_EXTENSION_FIELDS``), so the paper task's dict is what it always was."""
        data = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}
        if self.behaviors == BEHAVIOR_NAMES:
            defaults = _DEFAULT_EXTENSION
            for name in _EXTENSION_FIELDS:
                if getattr(self, name) == defaults[name]:
                    del data[name]
        return data


_DEFAULT_EXTENSION = {f.name: f.default for f in fields(LiftingParams) if f.name in _EXTENSION_FIELDS}


# --------------------------------------------------------------------------- behaviours (26)-(30)
@lru_cache(maxsize=64)
def behaviors(params: LiftingParams) -> tuple[Behavior, ...]:
    """The task's behaviours (``params.behaviors``; default the paper's five), in index order.

    Each predicate and action takes keyword arrays ``z, v, tilt, lowest, highest`` (any
    broadcastable shapes; ``vectorized``); ``v`` is the robot's current commanded velocity.
    ``catch_up`` and ``wait_for_others`` read every robot's height: their ``z`` is ``(..., 3)``.
    """
    every = _known_behaviors(params)
    return tuple(every[name] for name in params.behaviors)


def _known_behaviors(params: LiftingParams) -> dict[str, Behavior]:
    """Every behaviour of :data:`KNOWN_BEHAVIOR_NAMES` under ``params``, by name."""
    p = params

    def hurry(v, **_):
        if p.hurry_up_literal:
            return np.maximum(v + p.delta_v, p.v_max)  # (29) as printed
        return np.minimum(v + p.delta_v, p.v_max)  # (29) read as min (docs/design.md)

    every = (
        Behavior("push_more", lambda v, **_: np.ones_like(v, dtype=bool),
                 lambda v, **_: v + p.delta_v, True, "(26) always active; v <- v + Δv"),
        Behavior("dont_go_fast", lambda v, **_: v > p.v_max,
                 lambda v, **_: np.full_like(v, p.v_max), True, "(27) v > v_max; v <- v_max"),
        Behavior("stop_at_goal", lambda z, **_: z >= p.z_goal,
                 lambda v, **_: np.zeros_like(v), True, "(28) z >= z_goal; v <- 0"),
        Behavior("hurry_up", lambda tilt, lowest, **_: (tilt > p.tau0) & lowest,
                 hurry, True, "(29) τ > τ0 and lowest; v <- min(v + Δv, v_max)"),
        Behavior("slow_down", lambda tilt, highest, **_: (tilt > p.tau0) & highest,
                 lambda v, **_: np.maximum(v - p.delta_v, 0.0), True, "(30) τ > τ0 and highest; v <- max(v - Δv, 0)"),
        # the extra behaviours (not the paper's; docs/worlds.md): a gap is measured between the
        # robot and the farthest other robot, as the kernel computes it (max / min are exact)
        Behavior("catch_up", lambda z, lowest, **_: lowest & (z.max(axis=-1, keepdims=True) - z > p.gap),
                 lambda v, **_: np.full_like(v, p.v_max), True, "lowest and more than gap below the highest; v <- v_max"),
        Behavior("wait_for_others", lambda z, highest, **_: highest & (z - z.min(axis=-1, keepdims=True) > p.gap),
                 lambda v, **_: np.zeros_like(v), True, "highest and more than gap above the lowest; v <- 0"),
        Behavior("emergency_stop", lambda tilt, v, **_: np.broadcast_to(tilt > p.emergency_tilt, v.shape),
                 lambda v, **_: np.zeros_like(v), True, "τ > emergency_tilt; v <- 0"),
        Behavior("approach_goal", lambda z, **_: z > p.z_goal - p.approach_margin,
                 lambda v, **_: np.minimum(v, p.delta_v), True, "z > z_goal - approach_margin; v <- min(v, Δv)"),
    )
    return {b.name: b for b in every}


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
    """Every behaviour's activation, bool ``(..., n)`` in behaviour-index order."""
    # every observation field has the robots' shape, so every predicate returns that shape
    return np.stack([b.is_active(**obs) for b in behaviors(params)], axis=-1)


def commands(obs: dict[str, np.ndarray], params: LiftingParams) -> np.ndarray:
    """Every behaviour's commanded velocity, ``(..., n)`` in behaviour-index order ((26)-(30))."""
    return np.stack([b.act(**obs) for b in behaviors(params)], axis=-1)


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

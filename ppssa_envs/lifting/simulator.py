"""The lifting task's batch simulator: whole episodes of the model, many at once, in one call.

:func:`simulate` runs a batch of whole episodes of :mod:`ppssa_envs.lifting.model`, each under its
own ordering, arrays shaped ``(batch, robots)``, no Python loop over robots or episodes, and
returns a :class:`LiftingEpisodes`: the :class:`~ppssa_envs.core.task.EpisodeBatch` every task
returns, with the lifting trajectories and statistics beside it (no copy between containers:
the meta-environment, the learners and the benchmarks read the same arrays).

Two implementations of :func:`simulate`, one result: the numpy reference in this module (whole
batch steps of the model's step-wise functions :func:`~ppssa_envs.lifting.model.observe`, the
arbitration tables, :func:`~ppssa_envs.lifting.model.commands` and
:func:`~ppssa_envs.lifting.model.advance`, which the step-wise envs use too) and the compiled
kernel of :mod:`ppssa_envs.lifting.kernel` (numba, the ``fast`` extra: ``pip install
'ppssa[fast]'``), equal to it bit for bit and an order of magnitude faster.
``simulate(..., backend="auto")``, the default, takes the kernel when numba is installed and the
kernel compiles and passes a check against the reference on a small batch at first use (once per
process; numba caches the compiled code on disk), and otherwise warns once and runs numpy.

The model's public names (:class:`~ppssa_envs.lifting.model.LiftingParams`, the behaviour
indices, ...) are re-exported here, so ``simulator.LiftingParams`` is the model's.
"""

from __future__ import annotations

import importlib
import warnings
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.ppssa import NO_LAYER, arbitration_tables
from ppssa_envs.core.task import EpisodeBatch
from ppssa_envs.lifting.model import (  # noqa: F401  (re-exported: the model's public names)
    BEHAVIOR_NAMES, DONT_GO_FAST, EXTRA_BEHAVIOR_NAMES, HAND_DESIGNED, HURRY_UP, KNOWN_BEHAVIOR_NAMES,
    HAND_DESIGNED_NAMES, LIFTING8_BEHAVIORS, LIFTING8_HAND_DESIGNED, N_BEHAVIORS, N_ROBOTS, PUSH_MORE, SLOW_DOWN,
    STOP_AT_GOAL, EpisodeConfig, LiftingParams, LiftingState, _episode_seeds, _gradient_matrix, activations,
    advance, behaviors, commands, extremes, initial_state, lost_step_reward, lost_tail_table, observe,
    sample_episodes, step_reward, tilt_degrees,
)
from ppssa_envs.lifting import model as _model

__all__ = [*_model.__all__, "OUTCOME_SCHEMA", "LiftingEpisodes", "simulate", "compiled_core_available"]


# --------------------------------------------------------------------------- batch episodes
#: The per-episode outcomes a lifting batch reports (``EpisodeBatch.outcome``, the meta-env's
#: ``info``): name -> (dtype, shape of one episode's value).
OUTCOME_SCHEMA: dict[str, tuple[type, tuple[int, ...]]] = {
    "success": (np.bool_, ()),
    "failed": (np.bool_, ()),
    "max_tilt": (np.float64, ()),
    "final_heights": (np.float64, (N_ROBOTS,)),
}


@dataclass(kw_only=True)
class LiftingEpisodes(EpisodeBatch):
    """Result of :func:`simulate` for ``B`` episodes of horizon ``H``: an
    :class:`~ppssa_envs.core.task.EpisodeBatch` (what every task returns: orderings, rewards, the
    trace arrays) with the lifting model's trajectories and statistics beside it.

    Per-step arrays are padded to ``H``; steps after a failure have ``active`` all False,
    ``controlling = next_active = -1`` and zero reward. ``n_steps[b]`` is how many steps ran.
    ``outcome`` is not passed: it holds the :data:`OUTCOME_SCHEMA` fields themselves (the same
    arrays, not copies).

    Attributes (besides :class:`~ppssa_envs.core.task.EpisodeBatch`'s):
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

    lost_reward: np.ndarray
    outcome: dict[str, np.ndarray] = field(init=False, repr=False)
    z: np.ndarray | None
    v: np.ndarray | None
    tilt: np.ndarray | None
    failed: np.ndarray
    fail_step: np.ndarray
    success: np.ndarray
    max_tilt: np.ndarray
    mean_tilt: np.ndarray
    final_heights: np.ndarray

    def __post_init__(self) -> None:
        self.outcome = {name: getattr(self, name) for name in OUTCOME_SCHEMA}


#: the array fields of :class:`LiftingEpisodes` (``outcome`` holds some of them again)
RESULT_FIELDS = tuple(f.name for f in fields(LiftingEpisodes) if f.name != "outcome")


def _validated_orderings(orderings: Any, batch: int, params: LiftingParams | None = None) -> np.ndarray:
    """Orderings as a ``(batch, robots, m)`` int array (one per robot of every episode), of the
    behaviours of ``params`` (default: the paper's five)."""
    n, names = (N_BEHAVIORS, BEHAVIOR_NAMES) if params is None else (params.n_behaviors, params.behaviors)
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
        rows = [validate_ordering(row.tolist(), n, names=names) for row in array.reshape(-1, array.shape[-1])]
        array = np.array(rows, dtype=np.int64).reshape(array.shape)
    array = np.broadcast_to(array, (batch, N_ROBOTS, array.shape[2])).astype(np.int64)
    flat = array.reshape(-1, array.shape[2])
    if not 1 <= flat.shape[1] <= n:  # no layers, or more than behaviours: invalid
        validate_ordering(flat[0].tolist(), n, names=names)
    if flat.min() < 0 or flat.max() >= n:
        bad = flat[((flat < 0) | (flat >= n)).any(axis=1)][0]
        validate_ordering(bad.tolist(), n, names=names)
    # a behaviour repeated in a row: fewer distinct bits than layers
    repeated = np.bitwise_count(np.bitwise_or.reduce(np.left_shift(1, flat), axis=1)) != flat.shape[1]
    if repeated.any():  # repeated behaviours: validate_ordering says what is wrong
        validate_ordering(flat[repeated][0].tolist(), n, names=names)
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
) -> LiftingEpisodes:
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
    order = _validated_orderings(orderings, seeds.size, params)
    config = sample_episodes(seeds, params)
    core = None if backend == "numpy" else _COMPILED_CORE.get(required=backend == "compiled")
    if core is None:
        return _simulate_numpy(order, config, params, record)
    return _simulate_compiled(order, config, params, record, core)


@dataclass(frozen=True)
class _ArbitrationTables:
    """Arbitration as table look-ups: for every distinct ordering of the batch and each of the
    ``2**n`` activation patterns, the controlling layer, its behaviour and the next active layer,
    flattened so a step needs one gather each; ``base[b, i]`` is where robot ``i`` of episode
    ``b`` finds its ordering's ``2**n`` entries. Built for the orderings the batch holds (a batch
    of ``B`` episodes has at most ``3 B``), not for every ordering of ``m`` layers: at ``n = 8``
    those tables would be a quarter of a gigabyte."""

    controlling: np.ndarray
    next_active: np.ndarray
    behavior: np.ndarray
    base: np.ndarray  # (B, 3) int64
    can_be_idle: bool  # some pattern that occurs activates no layer (push_more not in T)


#: key spaces up to this size (5**5 = 3125 for the paper's task) find the distinct orderings by a
#: dense look-up instead of a sort
_DENSE_KEYS = 1 << 16


def _always_active_bits(params: LiftingParams) -> int:
    """The pattern bits that are set at every step: ``push_more``'s, where the task has it."""
    return 1 << params.behaviors.index("push_more") if "push_more" in params.behaviors else 0


def _arbitration_tables(order: np.ndarray, params: LiftingParams | None = None) -> _ArbitrationTables:
    """The tables of the orderings of a validated ``(B, 3, m)`` batch (of ``params``' behaviours)."""
    params = _DEFAULT_PARAMS if params is None else params
    n = params.n_behaviors
    flat = order.reshape(-1, order.shape[2])
    # the distinct orderings, by their digits in base n (an int64 for n, m <= 9: one sort of
    # ints, several times faster than np.unique(axis=0) on the rows)
    keys = flat @ (n ** np.arange(flat.shape[1], dtype=np.int64))
    if n ** flat.shape[1] <= _DENSE_KEYS:  # the paper's task: a look-up is faster than a sort
        present = np.zeros(n ** flat.shape[1], dtype=bool)
        present[keys] = True
        distinct_keys = np.flatnonzero(present)
        row = (np.cumsum(present) - 1)[keys]
        first = np.zeros(distinct_keys.size, dtype=np.int64)
        first[row] = np.arange(keys.size)  # any row with that key
    else:
        _, first, row = np.unique(keys, return_index=True, return_inverse=True)
    distinct = flat[first]
    ctrl, next_active = arbitration_tables(distinct, n)  # (U, 2**n) each
    behavior = np.where(ctrl >= 0, np.take_along_axis(distinct, np.maximum(ctrl, 0), axis=1), 0)
    # only the patterns with the always-active bits set occur
    always = _always_active_bits(params)
    occurring = (np.arange(2**n) & always) == always
    idle = (ctrl[:, occurring] == NO_LAYER).any(axis=1)
    return _ArbitrationTables(
        controlling=ctrl.reshape(-1),
        next_active=next_active.reshape(-1),
        behavior=behavior.reshape(-1),
        base=(row.reshape(order.shape[:2]) * 2**n).astype(np.int64),
        can_be_idle=bool(idle.any()),
    )


#: what the kernel is given for the tables when it records no trace (it reads none)
_NO_TABLES = _ArbitrationTables(controlling=np.zeros(0, dtype=np.int64), next_active=np.zeros(0, dtype=np.int64),
                                behavior=np.zeros(0, dtype=np.int64), base=np.zeros((0, N_ROBOTS), dtype=np.int64),
                                can_be_idle=True)


def _lost_rewards(n_steps: np.ndarray, failed: np.ndarray, params: LiftingParams) -> np.ndarray:
    """``(B, H)`` reward of every step lost after a slip (0 where it ran or nothing was lost)."""
    ks = np.arange(1, params.horizon + 1)
    lost_reward = np.where(ks > n_steps[:, None], lost_step_reward(ks, params), 0.0)
    lost_reward[~failed] = 0.0
    return lost_reward


def _episodes(order: np.ndarray, params: LiftingParams, lost_tail: np.ndarray, reward_sum: np.ndarray,
              final_z: np.ndarray, final_tilt: np.ndarray, tilt_sum: np.ndarray,
              **arrays: np.ndarray | None) -> LiftingEpisodes:
    """The :class:`LiftingEpisodes` of per-step and per-episode results (``arrays``: its fields)."""
    horizon, n_steps, failed = params.horizon, arrays["n_steps"], arrays["failed"]
    final_ok = (np.abs(final_z - params.z_goal) < 0.5).all(axis=1) & (final_tilt < params.tau0)
    return LiftingEpisodes(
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

    def __init__(self, batch: int, horizon: int, record: str, state: LiftingState,
                 n_behaviors: int = N_BEHAVIORS) -> None:
        self.keep_trace, self.keep_traj = record in ("full", "trace"), record == "full"
        self.reward = np.zeros((batch, horizon, N_ROBOTS))
        self.active = self.controlling = self.next_active = None
        self.z = self.v = self.tilt = None
        if self.keep_trace:
            self.active = np.zeros((batch, horizon, N_ROBOTS, n_behaviors), dtype=bool)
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
    n = len(predicates)
    if n <= 8:
        pattern = predicates[0].view(np.uint8).copy()  # bit j set when B_j is active
        for j in range(1, n):
            pattern |= predicates[j].view(np.uint8) << j
    else:
        pattern = predicates[0].astype(np.uint16)
        for j in range(1, n):
            pattern |= predicates[j].astype(np.uint16) << j
    lookup = base + pattern  # (live, 3) index into the tables
    controlling = tables.controlling[lookup]
    behavior = tables.behavior[lookup]
    proposals = np.stack([b.act(**obs) for b in behaviors(params)]).reshape(n, -1)
    chosen = proposals[behavior.ravel(), np.arange(behavior.size)].reshape(behavior.shape)
    # nobody active (possible only when push_more is not in T): the previous command stays
    v_command = np.where(controlling == NO_LAYER, state.v, chosen) if tables.can_be_idle else chosen
    return predicates, lookup, controlling, v_command


def _take(state: LiftingState, keep: np.ndarray) -> LiftingState:
    return LiftingState(z=state.z[keep], v=state.v[keep], tilt=state.tilt[keep], step=state.step[keep],
                        failed=state.failed[keep], config=state.config.take(keep))


def _simulate_numpy(order: np.ndarray, config: EpisodeConfig, params: LiftingParams,
                    record: str) -> LiftingEpisodes:
    """The reference: whole batch steps of the public step-wise functions."""
    batch, horizon = len(config), params.horizon
    tables = _arbitration_tables(order, params)
    state = initial_state(config, params)
    lost_tail = lost_tail_table(params)
    out = _NumpyRecorder(batch, horizon, record, state, params.n_behaviors)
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
    return _episodes(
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


def _check_against_reference(order: np.ndarray, config: EpisodeConfig, params: LiftingParams, record: str,
                             kernel: tuple[Any, tuple[Any, ...]], case: str) -> None:
    """Raise unless the kernel gives the numpy reference's results on every field, bit for bit."""
    reference = _simulate_numpy(order, config, params, record)
    compiled = _simulate_compiled(order, config, params, record, kernel)
    differing = [name for name in RESULT_FIELDS
                 if not _identical(getattr(reference, name), getattr(compiled, name))]
    if differing:
        raise RuntimeError(f"the compiled kernel differs from the numpy reference{case} in {differing}")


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
    _check_against_reference(order, config, params, "full", kernel, "")
    # every known behaviour (the extra ones' conditions and commands), on fewer episodes
    every = LiftingParams(behaviors=KNOWN_BEHAVIOR_NAMES, delta_z=0.05)
    batch = lifting_kernel.LANES + 3
    order = np.argsort(rng.random((batch, N_ROBOTS, every.n_behaviors)), axis=2)
    config = sample_episodes(rng.integers(0, 2**62, size=batch), every)
    _check_against_reference(order, config, every, "trace", kernel, " with the extra behaviours")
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
        horizon=int(horizon), gap=float(p.gap), emergency_tilt=float(p.emergency_tilt),
        approach_height=float(p.z_goal - p.approach_margin), **dict(zip(("gx0", "gx1", "gx2", "gy0", "gy1", "gy2"),
                                         _gradient_matrix(p.contact_radius).ravel().tolist())),
    )
    lost = lost_step_reward(np.arange(1, horizon + 1), params)
    lost_tail = lost_tail_table(params)
    for array in (lost, lost_tail):
        array.setflags(write=False)
    return kernel_params, lost, lost_tail, module.pairwise_plan(horizon * N_ROBOTS)


def _simulate_compiled(order: np.ndarray, config: EpisodeConfig, params: LiftingParams, record: str,
                       kernel: tuple[Any, tuple[Any, ...]]) -> LiftingEpisodes:
    """The same as :func:`_simulate_numpy`, by :func:`ppssa_envs.lifting.kernel.run_episodes`."""
    module, loops = kernel
    batch, horizon = len(config), params.horizon
    keep_trace, keep_traj = record in ("full", "trace"), record == "full"
    # the kernel finds the controlling behaviour itself; the tables give only the trace's layers
    tables = _arbitration_tables(order, params) if keep_trace else _NO_TABLES
    kernel_params, lost, lost_tail, plan = _kernel_constants(params, module)
    trace_shape = (batch, horizon, N_ROBOTS) if keep_trace else (0, 0, 0)
    traj_batch = batch if keep_traj else 0
    reward = np.empty((batch, horizon, N_ROBOTS))
    out = module.KernelOutputs(
        reward=reward.reshape(batch, horizon * N_ROBOTS), lost_reward=np.empty((batch, horizon)),
        reward_sum=np.empty(batch), n_steps=np.empty(batch, dtype=np.int64),
        failed=np.empty(batch, dtype=bool), fail_step=np.empty(batch, dtype=np.int64),
        max_tilt=np.empty(batch), tilt_sum=np.empty(batch), final_z=np.empty((batch, N_ROBOTS)),
        final_tilt=np.empty(batch), active=np.empty(trace_shape + (params.n_behaviors,), dtype=bool),
        controlling=np.empty(trace_shape, dtype=np.int64), next_active=np.empty(trace_shape, dtype=np.int64),
        z=np.empty((traj_batch, horizon + 1, N_ROBOTS)), v=np.empty((traj_batch, horizon + 1, N_ROBOTS)),
        tilt=np.empty((traj_batch, horizon + 1)),
    )
    module.run_episodes(
        np.ascontiguousarray(config.z0, dtype=np.float64), np.ascontiguousarray(config.speed_cap, dtype=np.float64),
        tilt_degrees(config.z0, params), order, np.array(params.behavior_kinds, dtype=np.int64), tables.base, tables.controlling, tables.next_active,
        lost, plan, kernel_params, keep_trace, keep_traj, loops, out,
    )
    return _episodes(
        order, params, lost_tail, out.reward_sum, out.final_z, out.final_tilt, out.tilt_sum,
        active=out.active if keep_trace else None, controlling=out.controlling if keep_trace else None,
        next_active=out.next_active if keep_trace else None, reward=reward, lost_reward=out.lost_reward,
        z=out.z if keep_traj else None, v=out.v if keep_traj else None, tilt=out.tilt if keep_traj else None,
        n_steps=out.n_steps, failed=out.failed, fail_step=out.fail_step, max_tilt=out.max_tilt,
    )

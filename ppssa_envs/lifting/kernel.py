"""The compiled batch core of :func:`ppssa_envs.lifting.simulator.simulate` (numba; the ``fast`` extra).

One compiled loop over episodes, steps and robots computes what the numpy reference in
:mod:`ppssa_envs.lifting.simulator` computes, bit for bit: the same floating-point operations in the
same order, no ``fastmath`` (tests/test_compiled_core.py compares every field of the trace).
What makes the results identical rather than close:

* **the tilt is numpy's.** On CPUs with AVX-512 numpy evaluates ``np.arctan`` with SVML, which
  differs from the C library's ``atan`` (what numba calls) in the last bit for a share of
  arguments. The kernel therefore calls numpy's own float64 ``arctan`` loop, read from the
  ufunc's C struct (``PyUFuncObject.functions``, part of numpy's documented C-API), on all
  episodes in flight at once. ``np.hypot`` is the C library's ``hypot``: the kernel inlines
  glibc's algorithm when a check at load time finds it equal to ``np.hypot`` on a sample over
  the whole float range, and calls numpy's loop otherwise. ``np.degrees`` is one product.
* **(31)-(35) term by term in the reference's order**; ``1/sqrt(k)`` and ``-0.1*sqrt(k)`` of (32)
  computed as numpy does (sqrt, division and product are correctly rounded everywhere).
* **arbitration as the reference's tables say**: the controlling behaviour is the active one of
  the highest layer (paper §II.A), found with selects rather than the tables' look-ups; the
  trace's controlling and next active layers are read from the same tables the numpy path uses
  (:func:`ppssa_envs.core.ppssa.arbitration_tables`).
* **the episode's reward total** is numpy's pairwise summation (the order ``ndarray.sum`` uses on
  a contiguous row: blocks of 128 with eight partial sums, halved recursively,
  :func:`pairwise_plan`), so that ``episode_reward`` equals the reference's
  ``reward.sum(axis=(1, 2))`` without a second pass over the reward array.

How it is fast (figures: ``python -m benchmarks throughput``):

* **lanes**: :data:`LANES` episodes are in flight; a round advances each by one step, phase by
  phase over all lanes, in loops without branches on data and without table look-ups, which
  the compiler turns into vector code; an episode that ends is replaced by the next one. Each
  episode is still computed alone, so a batch of one equals the same row in any batch.
* **one function body**: numba reference-counts every array passed to a call with atomic
  instructions, which cost more than a step; the kernel calls only scalar helpers.
* **streaming writes**: a lane's trace and trajectory are kept in a buffer and written to the
  episode's rows, in order, when it ends (sixteen rows written a little at every step make the
  stores miss the cache).
* ``error_model="numpy"``: a division by zero gives inf/nan as in numpy instead of a Python
  exception, so divisions need no checks (the hypot's common case is evaluated on every lane;
  the rare lanes it does not cover, a level object, are recomputed one by one).

The kernel is compiled with ``cache=True``: once per machine (a few seconds), then loaded from
numba's cache (well under a second). :mod:`ppssa_envs.lifting.simulator` imports this module on the
first compiled ``simulate``, checks the kernel against the numpy reference on a small batch,
and falls back to numpy (with one warning) when numba is missing, fails to compile or the check
fails. Importing this module imports numba.
"""

from __future__ import annotations

import ctypes
import functools
from typing import NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["LANES", "KernelParams", "KernelOutputs", "TiltLoops", "run_episodes", "tilt_loops", "pairwise_plan"]

#: Episodes in flight at once: their tilts are one call of numpy's arctan loop, and the lane
#: loops are vector code. 16 was the fastest of 16, 32 and 64 on the development machine.
LANES = 16
_NO_LAYER = -1  # ppssa.NO_LAYER (not imported: keeps this module free of the rest of the package)
# behaviour kinds: positions in lifting.model.KNOWN_BEHAVIOR_NAMES (the paper's five first, so
# for the paper's task a behaviour's index is its kind)
_PUSH_MORE, _DONT_GO_FAST, _STOP_AT_GOAL, _HURRY_UP, _SLOW_DOWN = range(5)
_CATCH_UP, _WAIT_FOR_OTHERS, _EMERGENCY_STOP, _APPROACH_GOAL = range(5, 9)
N_KINDS = 9
_KIND_BITS = 15  # a rank's low bits: its kind (see run_episodes)
_LAYER_STRIDE = 16
_PAIRWISE_BLOCK = 128  # numpy's PW_BLOCKSIZE
_DEGREES_PER_RADIAN = 180.0 / np.pi  # numpy's rad2deg: x * (180.0 / NPY_PI)
_U1, _U2, _U3, _U4, _U5, _U6, _U7, _U8 = (np.uint64(k) for k in range(1, 9))
_NOT_IN_T = 1 << 20  # the rank of a behaviour not in the ordering (see run_episodes)


class KernelParams(NamedTuple):
    """The task parameters the kernel reads (see :class:`ppssa_envs.lifting.simulator.LiftingParams`)."""

    dt: float
    delta_v: float
    v_max: float
    z_goal: float
    tau0: float
    overshoot_height: float  # z_goal + delta_z, as the reference computes it
    tilt_limit: float
    v_command_limit: float
    hurry_up_literal: bool
    horizon: int
    gap: float  # catch_up / wait_for_others
    emergency_tilt: float  # emergency_stop
    approach_height: float  # approach_goal: z_goal - approach_margin, as the reference computes it
    # the plane's slope through the contacts: (gx0 z0 + gx1 z1 + gx2 z2, gy0 z0 + gy1 z1 + gy2 z2);
    # scalars, not an array: an array in the tuple would be reference-counted on every call
    gx0: float
    gx1: float
    gx2: float
    gy0: float
    gy1: float
    gy2: float


class KernelOutputs(NamedTuple):
    """Arrays the kernel fills completely (allocate them with ``np.empty``).

    ``reward`` is the ``(B, H, 3)`` reward viewed as ``(B, H*3)``; with ``keep_trace`` false the
    trace arrays, with ``keep_traj`` false the trajectory arrays are not touched (pass any
    arrays of the right dimensionality)."""

    reward: np.ndarray  # (B, H*3)
    lost_reward: np.ndarray  # (B, H)
    reward_sum: np.ndarray  # (B,) reward.sum over steps and robots, numpy's order
    n_steps: np.ndarray  # (B,) int64
    failed: np.ndarray  # (B,) bool
    fail_step: np.ndarray  # (B,) int64
    max_tilt: np.ndarray  # (B,)
    tilt_sum: np.ndarray  # (B,)
    final_z: np.ndarray  # (B, 3)
    final_tilt: np.ndarray  # (B,)
    active: np.ndarray  # (B, H, 3, n) bool
    controlling: np.ndarray  # (B, H, 3) int64
    next_active: np.ndarray  # (B, H, 3) int64
    z: np.ndarray  # (B, H+1, 3)
    v: np.ndarray  # (B, H+1, 3)
    tilt: np.ndarray  # (B, H+1)


# --------------------------------------------------------------------------- numpy's own loops
# PyUFuncObject as declared in numpy/ufuncobject.h, up to the fields read here.
class _UFuncStruct(ctypes.Structure):
    _fields_ = [
        ("ob_refcnt", ctypes.c_ssize_t),
        ("ob_type", ctypes.c_void_p),
        ("nin", ctypes.c_int),
        ("nout", ctypes.c_int),
        ("nargs", ctypes.c_int),
        ("identity", ctypes.c_int),
        ("functions", ctypes.POINTER(ctypes.c_void_p)),
        ("data", ctypes.POINTER(ctypes.c_void_p)),
        ("ntypes", ctypes.c_int),
        ("reserved1", ctypes.c_int),
        ("name", ctypes.c_char_p),
        ("types", ctypes.POINTER(ctypes.c_char)),
    ]


def _float64_loop(ufunc: np.ufunc) -> tuple[int, int]:
    """Addresses of numpy's all-float64 inner loop of ``ufunc`` and of its data.

    Raises RuntimeError when the ufunc's C struct does not look as declared (another numpy
    ABI, a free-threaded CPython): the caller then falls back to numpy."""
    struct = _UFuncStruct.from_address(id(ufunc))
    if (struct.name != ufunc.__name__.encode() or struct.nin != ufunc.nin or struct.nout != ufunc.nout
            or struct.ntypes != ufunc.ntypes or struct.nargs != ufunc.nin + ufunc.nout):
        raise RuntimeError(f"numpy.{ufunc.__name__}: the ufunc's C struct is not the one expected")
    signature = "d" * ufunc.nin + "->" + "d" * ufunc.nout
    try:
        index = ufunc.types.index(signature)
    except ValueError:
        raise RuntimeError(f"numpy.{ufunc.__name__} has no {signature} loop") from None
    type_codes = struct.types[index * struct.nargs:(index + 1) * struct.nargs]
    if any(code != np.dtype(np.float64).num for code in type_codes):
        raise RuntimeError(f"numpy.{ufunc.__name__}: loop {index} is not the float64 loop")
    function = struct.functions[index]
    data = struct.data[index] if struct.data else None
    if not function:
        raise RuntimeError(f"numpy.{ufunc.__name__}: no float64 loop")
    return int(function), int(data or 0)


class TiltLoops(NamedTuple):
    """How the kernel evaluates ``degrees(arctan(hypot(slope_x, slope_y)))`` exactly as numpy does."""

    hypot: int  # address of numpy's float64 hypot loop
    hypot_data: int
    arctan: int  # address of numpy's float64 arctan loop
    arctan_data: int
    inline_hypot: bool  # use _hypot (glibc's algorithm), checked equal to numpy's, not the loop


def tilt_loops() -> TiltLoops:
    """numpy's float64 loops of the tilt, and whether the inline hypot may replace numpy's."""
    hypot, hypot_data = _float64_loop(np.hypot)
    arctan, arctan_data = _float64_loop(np.arctan)
    return TiltLoops(hypot, hypot_data, arctan, arctan_data, inline_hypot=_inline_hypot_is_numpys())


@intrinsic
def _call_loop(typingctx, function, args, dimensions, steps, data):
    """Call the ufunc inner loop at address ``function``:
    ``void loop(char **args, npy_intp const *dimensions, npy_intp const *steps, void *data)``.

    Every argument is an address as an integer (the same registers as pointers on 64-bit ABIs).
    An intrinsic rather than a ctypes function: the address is an ordinary argument, so the
    kernel stays cacheable."""
    signature = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, sig, llargs):
        address, *pointers = llargs
        word = ir.IntType(64)
        loop_type = ir.FunctionType(ir.VoidType(), [word] * 4)
        builder.call(builder.inttoptr(address, loop_type.as_pointer()), pointers)
        return context.get_dummy_value()

    return signature, codegen


# --------------------------------------------------------------------------- the kernel
@functools.lru_cache(maxsize=16)
def pairwise_plan(n: int) -> np.ndarray:
    """numpy's pairwise summation of ``n`` contiguous values as a postfix program, ``(k, 2)`` int64.

    numpy's ``pairwise_sum_DOUBLE`` sums a block of at most 128 values directly and splits a
    longer range in two at ``n/2`` rounded down to a multiple of 8, adding the two halves' sums.
    A row ``(start, length)`` pushes the sum of that block, a row ``(-1, 0)`` replaces the top
    two sums by their sum. (A program rather than a recursive kernel: numba's cache does not
    load recursive functions reliably.)
    """
    plan: list[tuple[int, int]] = []

    def visit(start: int, length: int) -> None:
        if length <= _PAIRWISE_BLOCK:
            plan.append((start, length))
            return
        half = length // 2
        half -= half % 8
        visit(start, half)
        visit(start + half, length - half)
        plan.append((-1, 0))

    visit(0, n)
    program = np.array(plan, dtype=np.int64)
    program.setflags(write=False)
    return program


_HYPOT_SCALE, _HYPOT_LARGE, _HYPOT_TINY, _HYPOT_EPS = 2.0**-600, 2.0**511, 2.0**-511, 2.0**-54


# numpy's hypot is the C library's. glibc's (2.35 and later, without FMA: x86-64) is below,
# operation for operation; inline it is faster than a call of numpy's loop. Where the C
# library is another, _inline_hypot_is_numpys() finds out and the kernel calls numpy's loop.
@numba.njit(cache=True, error_model="numpy")
def _hypot_kernel(ax: float, ay: float) -> float:
    """glibc's hypot kernel (Borges' algorithm) for ``ax >= ay >= 0``, squares representable."""
    h = np.sqrt(ax * ax + ay * ay)
    # both of glibc's corrections, then the one it takes: a select rather than a branch that
    # the CPU would mispredict half the time
    delta_y = h - ay
    t1_y = ax * (2.0 * delta_y - ax)
    t2_y = (delta_y - 2.0 * (ax - ay)) * delta_y
    delta_x = h - ax
    t1_x = 2.0 * delta_x * (ax - 2.0 * ay)
    t2_x = (4.0 * delta_x - ay) * ay + delta_x * delta_x
    near = h <= 2.0 * ay
    t1 = t1_y if near else t1_x
    t2 = t2_y if near else t2_x
    return h - (t1 + t2) / (2.0 * h)


@numba.njit(cache=True, error_model="numpy")
def _hypot(x: float, y: float) -> float:
    """glibc's ``hypot`` (sysdeps/ieee754/dbl-64/e_hypot.c) for finite arguments."""
    x, y = abs(x), abs(y)
    ax = y if x < y else x
    ay = x if x < y else y
    if ax > _HYPOT_LARGE:
        if ay <= ax * _HYPOT_EPS:
            return ax + ay
        return _hypot_kernel(ax * _HYPOT_SCALE, ay * _HYPOT_SCALE) / _HYPOT_SCALE
    if ay < _HYPOT_TINY:
        if ax >= ay / _HYPOT_EPS:
            return ax + ay
        return _hypot_kernel(ax / _HYPOT_SCALE, ay / _HYPOT_SCALE) * _HYPOT_SCALE
    if ay <= ax * _HYPOT_EPS:
        return ax + ay
    return _hypot_kernel(ax, ay)


@numba.njit(cache=True, error_model="numpy")
def _hypots(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = _hypot(x[i], y[i])
    return out


def _inline_hypot_is_numpys(n: int = 50_000) -> bool:
    """Whether :func:`_hypot` equals ``np.hypot`` on a sample over the whole float range (where
    the C library uses another algorithm, a sizeable share of last bits differ)."""
    rng = np.random.default_rng(7)
    scales = 10.0 ** np.array([-310, -300, -160, -8, -3, -1.3, -0.5, 0, 5, 160, 300])
    x = rng.normal(size=(scales.size, n)) * scales[:, None]
    y = x * rng.choice([1.0, -1.0, 0.5, 1e-3, 1e-9, 1e-17, 0.0], size=x.shape) + rng.normal(size=x.shape) * scales[:, None]
    x, y = x.ravel(), y.ravel()
    return bool(np.array_equal(_hypots(x, y), np.hypot(x, y)))


@numba.njit(cache=True, error_model="numpy")
def _select_command(kind: int, v: float, p: KernelParams) -> float:
    """The commanded velocity of a behaviour kind, (26)-(30) and the extra behaviours', as
    lifting.model.behaviors computes it.

    Every candidate is computed and one selected by the bits of the behaviour index: with random
    orderings the behaviour changes from robot to robot, and a branch on it (or the jump table
    that a chain of ``==`` compiles to) is mispredicted. ``a if a > b else b`` is np.maximum here
    (no NaN)."""
    faster = v + p.delta_v  # (26)
    if p.hurry_up_literal:  # (29): the printed max, or the min reading
        hurried = faster if faster > p.v_max else p.v_max
    else:
        hurried = faster if faster < p.v_max else p.v_max
    slower = v - p.delta_v
    slower = slower if slower > 0.0 else 0.0  # (30)
    crawl = v if v < p.delta_v else p.delta_v  # approach_goal: np.minimum(v, Δv)
    # kind 0..4 = push_more, dont_go_fast (27), stop_at_goal (28), hurry_up, slow_down;
    # 5..8 = catch_up (v_max), wait_for_others (0), emergency_stop (0), approach_goal
    low_pair = p.v_max if kind & 1 else faster  # 1 or 0
    high_pair = hurried if kind & 1 else 0.0  # 3 or 2
    below_four = high_pair if kind & 2 else low_pair
    fifth_pair = p.v_max if kind & 1 else slower  # 5 or 4
    below_eight = 0.0 if kind & 2 else fifth_pair  # 6, 7 (stop) or 4, 5
    below_eight = below_eight if kind & 4 else below_four
    return crawl if kind & 8 else below_eight


@numba.njit(cache=True, error_model="numpy")
def run_episodes(z0, speed_cap, tilt0, orderings, kinds, table_base, ctrl_table, next_table, lost, sum_plan,
                 p, keep_trace, keep_traj, loops, out):
    """Run every episode of the batch to its end; fills ``out`` (:class:`KernelOutputs`).

    Args:
        z0, speed_cap: (B, 3) from :func:`lifting_task.sample_episodes`; tilt0: (B,) their tilt.
        orderings: (B, 3, m) int64, each robot's ordering, top layer first.
        kinds: (n,) int64, each behaviour index's kind (its position in
            ``lifting.model.KNOWN_BEHAVIOR_NAMES``); the paper's task: 0..4.
        table_base: (B, 3) int64 offset of each robot's arbitration table in the flat tables
            (read only with keep_trace).
        ctrl_table, next_table: flat int64 tables, 2**n patterns per ordering: controlling and next
            active layer (read for the trace; the step finds its controlling behaviour itself).
        lost: (H,) reward of a lost step k = 1..H (:func:`lifting_task.lost_step_reward`).
        sum_plan: ``pairwise_plan(H * 3)``, how numpy sums an episode's rewards.
        p: :class:`KernelParams`; keep_trace / keep_traj: what to record.
        loops: :func:`tilt_loops`.

    ``LANES`` episodes are in flight. A round advances each by one step, phase by phase over all
    lanes: arbitration, commands and dynamics; the tilt; reward (31)-(35); then the step is
    written to the episodes' rows and an episode that ended is finished and replaced by the next.
    Lane state is robot-major ``(3, lanes)`` so that a phase reads contiguous memory. One
    function body on purpose: numba reference-counts every array passed to a function call,
    with atomic instructions, which cost more than the step itself.
    """
    batch, horizon = z0.shape[0], p.horizon
    lanes = min(LANES, batch)
    # numpy loop buffers: slope_x, slope_y -> hypot -> arctan, one column per lane
    slope = np.zeros((4, lanes))
    address = slope.ctypes.data
    row = lanes * 8
    hypot_args = np.array([address, address + row, address + 2 * row], dtype=np.intp)
    arctan_args = np.array([address + 2 * row, address + 3 * row], dtype=np.intp)
    dims = np.array([lanes], dtype=np.intp)
    steps = np.array([8, 8, 8], dtype=np.intp)
    sum_stack = np.zeros(sum_plan.shape[0])
    # lane state; an empty lane (episode -1) computes harmless values from zeros
    episode = np.full(lanes, -1, dtype=np.int64)
    idle = np.ones(lanes, dtype=np.bool_)  # the lane needs its next episode
    step = np.zeros(lanes, dtype=np.int64)
    z, v = np.zeros((3, lanes)), np.zeros((3, lanes))
    z_new, v_new = np.zeros((3, lanes)), np.zeros((3, lanes))
    base = np.zeros((3, lanes), dtype=np.int64)
    # rank[k, i, lane]: 16 * (the layer of the behaviour of kind k in robot i's ordering) + k, or
    # _NOT_IN_T: the controlling behaviour is the active one of least rank, its kind the rank's
    # low four bits (for the paper's task, kind = behaviour index)
    rank = np.full((N_KINDS, 3, lanes), _NOT_IN_T, dtype=np.int64)
    # pattern bit of each kind: 1 << its behaviour index, 0 for a kind the task does not have
    n_behaviors = kinds.shape[0]
    kind_bit = np.zeros(N_KINDS, dtype=np.int64)
    for j in range(n_behaviors):
        kind_bit[kinds[j]] = np.int64(1) << j
    bit_push, bit_fast, bit_goal = kind_bit[_PUSH_MORE], kind_bit[_DONT_GO_FAST], kind_bit[_STOP_AT_GOAL]
    bit_hurry, bit_slow, bit_catch = kind_bit[_HURRY_UP], kind_bit[_SLOW_DOWN], kind_bit[_CATCH_UP]
    bit_wait, bit_emergency, bit_approach = kind_bit[_WAIT_FOR_OTHERS], kind_bit[_EMERGENCY_STOP], kind_bit[_APPROACH_GOAL]
    extended = (bit_catch | bit_wait | bit_emergency | bit_approach) != 0  # some extra behaviour
    extra_least = np.full((3, lanes), _NOT_IN_T, dtype=np.int64)  # stays so without one
    extra_pattern = np.zeros((3, lanes), dtype=np.int64)
    layers = orderings.shape[2]
    cap = np.zeros((3, lanes))
    patterns = np.zeros((3, lanes), dtype=np.int64)
    reward = np.zeros((3, lanes))
    ended = np.zeros(lanes, dtype=np.bool_)
    tilt, max_tilt, tilt_sum = np.zeros(lanes), np.zeros(lanes), np.zeros(lanes)
    tilt_new = np.zeros(lanes)
    # each lane's trace and trajectory so far, written to the episode's rows when it ends: 16
    # episodes' rows written a little at every step make the stores miss the cache, one after
    # another they stream (the reward, 3 values a step, is cheaper written in place)
    pattern_buf = np.zeros((lanes if keep_trace else 0, horizon, 3), dtype=np.uint16)
    traj_buf = np.zeros((lanes if keep_traj else 0, horizon + 1, 7))  # z, v, tilt
    next_episode, running, n_idle = 0, 0, lanes

    while True:
        # 0. lanes without an episode take the next one (or stay empty); rare, hence the count
        for lane in range(lanes if n_idle > 0 else 0):
            if not idle[lane]:
                continue
            idle[lane] = False
            if next_episode == batch:
                if episode[lane] >= 0:
                    running -= 1
                episode[lane], step[lane] = -1, 0
                for i in range(3):
                    base[i, lane] = 0
                continue
            b = next_episode
            next_episode += 1
            if episode[lane] < 0:
                running += 1
            episode[lane], step[lane] = b, 0
            for i in range(3):
                z[i, lane], v[i, lane] = z0[b, i], 0.0
                # (without a trace the tables are not read, and table_base may be empty)
                base[i, lane], cap[i, lane] = table_base[b, i] if keep_trace else 0, speed_cap[b, i]
                for j in range(N_KINDS):
                    rank[j, i, lane] = _NOT_IN_T
                for layer in range(layers):
                    kind = kinds[orderings[b, i, layer]]
                    rank[kind, i, lane] = _LAYER_STRIDE * layer + kind
            tilt[lane], max_tilt[lane], tilt_sum[lane] = tilt0[b], tilt0[b], 0.0
            if keep_traj:
                for i in range(3):
                    traj_buf[lane, 0, i], traj_buf[lane, 0, 3 + i] = z0[b, i], 0.0
                traj_buf[lane, 0, 6] = tilt0[b]
        n_idle = 0
        if running == 0:
            break

        # 1a. the extra behaviours (lifting.model._known_behaviors), only in a task that has
        # some: their least rank and pattern bits, which 1b folds in (a pass of its own, so that
        # the paper's task pays two loads for them, not their conditions)
        if extended:
            for i in range(3):
                a, c = (i + 1) % 3, (i + 2) % 3
                for lane in range(lanes):
                    zi, z_a, z_c = z[i, lane], z[a, lane], z[c, lane]
                    lowest = (zi < z_a) & (zi < z_c)
                    highest = (zi > z_a) & (zi > z_c)
                    # the gap to the farthest other robot (max / min exact, as numpy's z.max /
                    # z.min of all three)
                    catch_up = lowest & ((z_a if z_a > z_c else z_c) - zi > p.gap)
                    wait_for_others = highest & (zi - (z_a if z_a < z_c else z_c) > p.gap)
                    emergency_stop = tilt[lane] > p.emergency_tilt
                    approach_goal = zi > p.approach_height
                    least = rank[_CATCH_UP, i, lane] if catch_up else _NOT_IN_T
                    least = min(least, rank[_WAIT_FOR_OTHERS, i, lane] if wait_for_others else _NOT_IN_T)
                    least = min(least, rank[_EMERGENCY_STOP, i, lane] if emergency_stop else _NOT_IN_T)
                    least = min(least, rank[_APPROACH_GOAL, i, lane] if approach_goal else _NOT_IN_T)
                    extra_least[i, lane] = least
                    extra_pattern[i, lane] = ((bit_catch if catch_up else 0) | (bit_wait if wait_for_others else 0)
                                              | (bit_emergency if emergency_stop else 0)
                                              | (bit_approach if approach_goal else 0))

        # 1b. arbitration, commands (26)-(30), dynamics: no branches on data, no table look-ups
        # (a gather each), so that the compiler makes vector code of the lane loop
        for i in range(3):
            a, c = (i + 1) % 3, (i + 2) % 3
            for lane in range(lanes):
                zi, vi = z[i, lane], v[i, lane]
                z_a, z_c = z[a, lane], z[c, lane]
                tilted = tilt[lane] > p.tau0
                lowest = (zi < z_a) & (zi < z_c)  # extremes(): strictly below / above both others
                highest = (zi > z_a) & (zi > z_c)
                dont_go_fast, stop_at_goal = vi > p.v_max, zi >= p.z_goal
                hurry_up, slow_down = tilted & lowest, tilted & highest
                # the controlling layer: the highest whose behaviour is active (paper §II.A);
                # push_more is always active
                least = min(rank[_PUSH_MORE, i, lane], extra_least[i, lane])
                least = min(least, rank[_DONT_GO_FAST, i, lane] if dont_go_fast else _NOT_IN_T)
                least = min(least, rank[_STOP_AT_GOAL, i, lane] if stop_at_goal else _NOT_IN_T)
                least = min(least, rank[_HURRY_UP, i, lane] if hurry_up else _NOT_IN_T)
                least = min(least, rank[_SLOW_DOWN, i, lane] if slow_down else _NOT_IN_T)
                command = _select_command(least & _KIND_BITS, vi, p)
                # nobody active (only when push_more is not in T): the previous command stays
                command = command if least < _NOT_IN_T else vi
                # bit j: behaviour j active, for the trace (a kind the task lacks has bit 0)
                pattern = (bit_push | (bit_fast if dont_go_fast else 0) | (bit_goal if stop_at_goal else 0)
                           | (bit_hurry if hurry_up else 0) | (bit_slow if slow_down else 0) | extra_pattern[i, lane])
                clipped = command if command > 0.0 else 0.0
                clipped = clipped if clipped < p.v_command_limit else p.v_command_limit
                limit = cap[i, lane]
                speed = clipped if clipped < limit else limit  # load-dependent saturation
                z_new[i, lane] = zi + speed * p.dt
                v_new[i, lane] = clipped
                patterns[i, lane] = pattern

        # 2. the tilt: the plane's slope in tilt_degrees' order, hypot, numpy's arctan
        unusual = False
        for lane in range(lanes):
            sx = p.gx0 * z_new[0, lane] + p.gx1 * z_new[1, lane] + p.gx2 * z_new[2, lane]
            sy = p.gy0 * z_new[0, lane] + p.gy1 * z_new[1, lane] + p.gy2 * z_new[2, lane]
            slope[0, lane], slope[1, lane] = sx, sy
            x, y = abs(sx), abs(sy)
            ax = y if x < y else x
            ay = x if x < y else y
            slope[2, lane] = _hypot_kernel(ax, ay)  # glibc's common case ...
            unusual |= (ax > _HYPOT_LARGE) | (ay < _HYPOT_TINY) | (ay <= ax * _HYPOT_EPS)
        if loops.inline_hypot:
            if unusual:  # ... and the rest (a level object: ay = 0) one by one
                for lane in range(lanes):
                    slope[2, lane] = _hypot(slope[0, lane], slope[1, lane])
        else:
            _call_loop(loops.hypot, hypot_args.ctypes.data, dims.ctypes.data, steps.ctypes.data,
                       loops.hypot_data)
        _call_loop(loops.arctan, arctan_args.ctypes.data, dims.ctypes.data, steps.ctypes.data,
                   loops.arctan_data)

        # 3. reward (31)-(35) (loops that write one or two arrays each: vector code)
        for lane in range(lanes):
            t = step[lane]
            tilt_after = slope[3, lane] * _DEGREES_PER_RADIAN  # np.degrees: one product
            tilt_new[lane] = tilt_after
            shared = 1.0 if tilt_after - tilt[lane] < -0.5 else -0.1  # (31)
            # (32) as step_reward computes it: sqrt, / and * round alike everywhere (IEEE 754)
            sqrt_k = np.sqrt(np.float64(t + 1))
            small, large = 1.0 / sqrt_k, -0.1 * sqrt_k
            shared = shared + (small if tilt_after < p.tau0 else large)
            for i in range(3):
                zi, vi = z_new[i, lane], v_new[i, lane]
                r = shared + (1.0 if abs(zi - p.z_goal) < 0.5 else -0.1)  # (33)
                r = r - (1.0 if zi > p.overshoot_height else 0.0)  # (34)
                r = r - (0.1 if vi > p.v_max else 0.0)  # (35)
                reward[i, lane] = r
        # the new state, which episodes end
        for i in range(3):
            for lane in range(lanes):
                z[i, lane], v[i, lane] = z_new[i, lane], v_new[i, lane]
        for lane in range(lanes):
            tilt_after = tilt_new[lane]
            tilt[lane] = tilt_after
            highest_so_far = max_tilt[lane]
            max_tilt[lane] = tilt_after if tilt_after > highest_so_far else highest_so_far
            tilt_sum[lane] += tilt_after
        for lane in range(lanes):
            step[lane] += 1
            ended[lane] = (tilt_new[lane] > p.tilt_limit) | (step[lane] >= horizon)

        # 4. into the lanes' buffers; an episode that ended is written to its rows
        for lane in range(lanes):
            b = episode[lane]
            if b < 0:
                step[lane] = 0  # an empty lane stays at step 0
                continue
            t = step[lane] - 1
            for i in range(3):
                out.reward[b, t * 3 + i] = reward[i, lane]
            if keep_trace:
                for i in range(3):
                    pattern_buf[lane, t, i] = patterns[i, lane]
            if keep_traj:
                for i in range(3):
                    traj_buf[lane, t + 1, i], traj_buf[lane, t + 1, 3 + i] = z[i, lane], v[i, lane]
                traj_buf[lane, t + 1, 6] = tilt[lane]
            if not ended[lane]:
                continue
            idle[lane] = True
            n_idle += 1
            # the episode's results; its rows, padded to the horizon, written in order
            n, slipped = t + 1, tilt[lane] > p.tilt_limit
            out.n_steps[b], out.failed[b], out.fail_step[b] = n, slipped, n - 1 if slipped else -1
            out.final_tilt[b], out.max_tilt[b], out.tilt_sum[b] = tilt[lane], max_tilt[lane], tilt_sum[lane]
            for i in range(3):
                out.final_z[b, i] = z[i, lane]
            for k in range(n * 3, horizon * 3):
                out.reward[b, k] = 0.0
            first_lost = n if slipped else horizon  # the steps lost after a slip, each with its own k
            for k in range(first_lost):
                out.lost_reward[b, k] = 0.0
            for k in range(first_lost, horizon):
                out.lost_reward[b, k] = lost[k]
            if keep_trace:
                for k in range(horizon):
                    for i in range(3):
                        if k < n:
                            pattern = np.int64(pattern_buf[lane, k, i])
                            at = base[i, lane] + pattern
                            for j in range(n_behaviors):
                                out.active[b, k, i, j] = (pattern >> j) & 1 == 1
                            out.controlling[b, k, i] = ctrl_table[at]
                            out.next_active[b, k, i] = next_table[at]
                        else:
                            for j in range(n_behaviors):
                                out.active[b, k, i, j] = False
                            out.controlling[b, k, i] = out.next_active[b, k, i] = _NO_LAYER
            if keep_traj:  # an ended episode's trajectory stays at its last state
                for k in range(horizon + 1):
                    last = k if k <= n else n
                    for i in range(3):
                        out.z[b, k, i], out.v[b, k, i] = traj_buf[lane, last, i], traj_buf[lane, last, 3 + i]
                    out.tilt[b, k] = traj_buf[lane, last, 6]
            # the reward total in numpy's pairwise order (pairwise_plan); 0.0 + ...: numpy's
            # reduction starts from the identity of add
            top = 0
            for leaf in range(sum_plan.shape[0]):
                start, length = sum_plan[leaf, 0], sum_plan[leaf, 1]
                if start < 0:
                    top -= 1
                    sum_stack[top - 1] = sum_stack[top - 1] + sum_stack[top]
                    continue
                if length < 8:
                    total = 0.0
                    for k in range(start, start + length):
                        total += out.reward[b, k]
                else:  # numpy's eight partial sums; unsigned indices: no negative-index checks
                    first, stop = np.uint64(start), np.uint64(start + length - length % 8)
                    r0, r1 = out.reward[b, first], out.reward[b, first + _U1]
                    r2, r3 = out.reward[b, first + _U2], out.reward[b, first + _U3]
                    r4, r5 = out.reward[b, first + _U4], out.reward[b, first + _U5]
                    r6, r7 = out.reward[b, first + _U6], out.reward[b, first + _U7]
                    for k in range(first + _U8, stop, _U8):
                        r0 += out.reward[b, k]
                        r1 += out.reward[b, k + _U1]
                        r2 += out.reward[b, k + _U2]
                        r3 += out.reward[b, k + _U3]
                        r4 += out.reward[b, k + _U4]
                        r5 += out.reward[b, k + _U5]
                        r6 += out.reward[b, k + _U6]
                        r7 += out.reward[b, k + _U7]
                    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                    for k in range(start + length - length % 8, start + length):
                        total += out.reward[b, k]
                sum_stack[top] = total
                top += 1
            out.reward_sum[b] = 0.0 + sum_stack[0]

"""The compiled batch core of :func:`ppssa_envs.lifting_task.simulate` (numba; the ``fast`` extra).

One fused loop over episodes, steps and robots computes what the numpy reference in
:mod:`ppssa_envs.lifting_task` computes, bit for bit: the same arbitration tables (built by
:func:`ppssa_envs.ppssa.arbitration_tables` and passed in), the same floating-point operations in
the same order, no ``fastmath``. Three details make the results identical rather than close:

* **the tilt is numpy's.** On CPUs with AVX-512 numpy evaluates ``np.arctan`` with SVML, which
  differs from the C library's ``atan`` (what numba calls) in the last bit for about 1 % of
  arguments. The kernel therefore calls numpy's own float64 ``arctan`` loop, read from the
  ufunc's C struct (``PyUFuncObject.functions``, part of numpy's documented C-API). To amortise
  the call, the kernel keeps a few episodes in flight ("lanes", :data:`LANES`) and computes
  their tilts in one call per step; an episode that ends is replaced by the next one. Each
  episode is still computed alone, so a batch of one equals the same row in any batch.
  ``np.hypot`` is the C library's ``hypot``; the kernel inlines glibc's algorithm (twice as fast
  as numpy's loop) when a check at load time finds it equal to ``np.hypot``, and calls numpy's
  loop otherwise. ``np.degrees`` is one product by ``180/pi``.
* **reward (31)-(35) is summed term by term in the reference's order**; the per-step factors
  ``1/sqrt(k)`` and ``-0.1*sqrt(k)`` of (32) and the lost-step rewards come in as tables computed
  by numpy.
* **the episode's reward total** is numpy's pairwise summation (the order ``ndarray.sum`` uses on
  a contiguous row: blocks of 128 with eight partial sums, halved recursively), so that
  ``episode_reward`` equals ``reward.sum(axis=(1, 2))`` of the reference without a second pass
  over the reward array.

The kernel is compiled with ``cache=True``: once per machine, then loaded from numba's cache.
:mod:`ppssa_envs.lifting_task` imports this module on the first compiled ``simulate``, checks
the kernel against the numpy reference on a small batch, and falls back to numpy (with one
warning) when numba is missing, fails to compile or the check fails. Importing this module
imports numba.
"""

from __future__ import annotations

import ctypes
from typing import NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["LANES", "KernelParams", "KernelOutputs", "TiltLoops", "run_episodes", "tilt_loops", "pairwise_plan"]

#: Episodes in flight at once: the tilt of all of them is one call of each numpy loop. 16 is
#: where the call overhead stops mattering (about 4 ns per arctan against 37 ns one by one).
LANES = 16
_NO_LAYER = -1  # ppssa.NO_LAYER (not imported: keeps this module free of the rest of the package)
# behaviour indices, as in lifting_task
_PUSH_MORE, _DONT_GO_FAST, _STOP_AT_GOAL, _HURRY_UP, _SLOW_DOWN = range(5)
_PAIRWISE_BLOCK = 128  # numpy's PW_BLOCKSIZE
_DEGREES_PER_RADIAN = 180.0 / np.pi  # numpy's rad2deg: x * (180.0 / NPY_PI)


class KernelParams(NamedTuple):
    """The task parameters the kernel reads (see :class:`ppssa_envs.lifting_task.LiftingParams`)."""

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
    gradient: np.ndarray  # (2, 3): slope of the plane through the contacts = gradient @ z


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
    active: np.ndarray  # (B, H, 3, 5) bool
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
    return np.array(plan, dtype=np.int64)


@numba.njit(cache=True)
def _block_sum(a: np.ndarray, start: int, n: int) -> float:
    """A leaf of numpy's pairwise summation: ``n <= 128`` values from ``a[start]``."""
    if n < 8:
        total = 0.0
        for i in range(start, start + n):
            total += a[i]
        return total
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        j = start + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += a[start + i]
        i += 1
    return total


@numba.njit(cache=True)
def _pairwise_sum(a: np.ndarray, plan: np.ndarray, stack: np.ndarray) -> float:
    """Sum of ``a`` in numpy's order: run :func:`pairwise_plan` (``stack``: scratch, ``len(plan)``)."""
    top = 0
    for k in range(plan.shape[0]):
        if plan[k, 0] < 0:
            top -= 1
            stack[top - 1] = stack[top - 1] + stack[top]
        else:
            stack[top] = _block_sum(a, plan[k, 0], plan[k, 1])
            top += 1
    return stack[0]


_HYPOT_SCALE, _HYPOT_LARGE, _HYPOT_TINY, _HYPOT_EPS = 2.0**-600, 2.0**511, 2.0**-511, 2.0**-54


# numpy's hypot is the C library's. glibc's (2.35 and later, without FMA: x86-64) is below,
# operation for operation; it is about twice as fast inline as through numpy's loop. Where the C
# library is another, _inline_hypot_is_numpys() finds out and the kernel calls numpy's loop.
@numba.njit(cache=True)
def _hypot_kernel(ax: float, ay: float) -> float:
    """glibc's hypot kernel (Borges' algorithm) for ``ax >= ay >= 0``, squares representable."""
    h = np.sqrt(ax * ax + ay * ay)
    if h <= 2.0 * ay:
        delta = h - ay
        t1 = ax * (2.0 * delta - ax)
        t2 = (delta - 2.0 * (ax - ay)) * delta
    else:
        delta = h - ax
        t1 = 2.0 * delta * (ax - 2.0 * ay)
        t2 = (4.0 * delta - ay) * ay + delta * delta
    h -= (t1 + t2) / (2.0 * h)
    return h


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _command(behavior: int, v: float, p: KernelParams) -> float:
    """The commanded velocity of a behaviour, (26)-(30), as lifting_task.behaviors computes it."""
    if behavior == _PUSH_MORE:
        return v + p.delta_v  # (26)
    if behavior == _DONT_GO_FAST:
        return p.v_max  # (27)
    if behavior == _STOP_AT_GOAL:
        return 0.0  # (28)
    if behavior == _HURRY_UP:  # (29), the min reading or the printed max
        faster = v + p.delta_v
        if p.hurry_up_literal:
            return max(faster, p.v_max)
        return min(faster, p.v_max)
    return max(v - p.delta_v, 0.0)  # (30)


@numba.njit(cache=True)
def _finish_episode(b, n, slipped, lane_z, lane_v, tilt, max_tilt, tilt_sum, lost, p, keep_trace,
                    keep_traj, sum_plan, sum_stack, out):
    """Write episode ``b``'s results after its ``n``-th (last) step and pad its rows to the horizon."""
    horizon = p.horizon
    out.n_steps[b] = n
    out.failed[b] = slipped
    out.fail_step[b] = n - 1 if slipped else -1
    out.final_tilt[b] = tilt
    out.max_tilt[b] = max_tilt
    out.tilt_sum[b] = tilt_sum
    for i in range(3):
        out.final_z[b, i] = lane_z[i]
    for t in range(n * 3, horizon * 3):
        out.reward[b, t] = 0.0
    for t in range(horizon):  # the steps lost after a slip, each with its own k
        out.lost_reward[b, t] = lost[t] if slipped and t >= n else 0.0
    if keep_trace:
        for t in range(n, horizon):
            for i in range(3):
                out.controlling[b, t, i] = _NO_LAYER
                out.next_active[b, t, i] = _NO_LAYER
                for j in range(5):
                    out.active[b, t, i, j] = False
    if keep_traj:  # an ended episode's trajectory stays at its last state
        for t in range(n + 1, horizon + 1):
            for i in range(3):
                out.z[b, t, i] = lane_z[i]
                out.v[b, t, i] = lane_v[i]
            out.tilt[b, t] = tilt
    # 0.0 + ...: numpy's reduction starts from the identity of add
    out.reward_sum[b] = 0.0 + _pairwise_sum(out.reward[b], sum_plan, sum_stack)


@numba.njit(cache=True)
def run_episodes(z0, speed_cap, tilt0, table_base, ctrl_table, next_table, behavior_table,
                 bonus, penalty, lost, sum_plan, p, keep_trace, keep_traj, loops, out):
    """Run every episode of the batch to its end; fills ``out`` (:class:`KernelOutputs`).

    Args:
        z0, speed_cap: (B, 3) from :func:`lifting_task.sample_episodes`; tilt0: (B,) their tilt.
        table_base: (B, 3) int64 offset of each robot's arbitration table in the flat tables.
        ctrl_table, next_table, behavior_table: flat int64 tables, 32 patterns per ordering:
            controlling layer, next active layer, the controlling layer's behaviour.
        bonus, penalty: (H,) ``1/sqrt(k)`` and ``-0.1*sqrt(k)`` of (32) for k = 1..H.
        lost: (H,) reward of a lost step k = 1..H (:func:`lifting_task.lost_step_reward`).
        sum_plan: ``pairwise_plan(H * 3)``, how numpy sums an episode's rewards.
        p: :class:`KernelParams`; keep_trace / keep_traj: what to record.
        loops: :func:`tilt_loops`.
    """
    batch, horizon, g = z0.shape[0], p.horizon, p.gradient
    lanes = min(LANES, batch)
    # numpy loop buffers, one column per lane: slope_x, slope_y -> hypot -> arctan
    buf = np.zeros((4, lanes))
    base = buf.ctypes.data
    row = lanes * 8
    hypot_args = np.array([base, base + row, base + 2 * row], dtype=np.intp)
    arctan_args = np.array([base + 2 * row, base + 3 * row], dtype=np.intp)
    dims = np.array([lanes], dtype=np.intp)
    sum_stack = np.zeros(sum_plan.shape[0])
    steps = np.array([8, 8, 8], dtype=np.intp)
    # lane state
    episode = np.full(lanes, -1, dtype=np.int64)
    step = np.zeros(lanes, dtype=np.int64)
    z = np.zeros((lanes, 3))
    v = np.zeros((lanes, 3))
    z_new = np.zeros((lanes, 3))
    v_new = np.zeros((lanes, 3))
    tilt = np.zeros(lanes)
    max_tilt = np.zeros(lanes)
    tilt_sum = np.zeros(lanes)

    next_episode, running = 0, 0
    for lane in range(lanes):  # the first episodes
        b = next_episode
        next_episode += 1
        running += 1
        episode[lane] = b
        for i in range(3):
            z[lane, i] = z0[b, i]
        tilt[lane] = tilt0[b]
        max_tilt[lane] = tilt0[b]
        if keep_traj:
            for i in range(3):
                out.z[b, 0, i] = z0[b, i]
                out.v[b, 0, i] = 0.0
            out.tilt[b, 0] = tilt0[b]

    while running > 0:
        # 1. arbitration, commands and dynamics of every lane, up to the new heights
        for lane in range(lanes):
            b = episode[lane]
            if b < 0:
                buf[0, lane] = buf[1, lane] = 0.0
                continue
            t = step[lane]
            tilted = tilt[lane] > p.tau0
            for i in range(3):
                zi, vi = z[lane, i], v[lane, i]
                z_a, z_b = z[lane, (i + 1) % 3], z[lane, (i + 2) % 3]
                lowest = zi < z_a and zi < z_b
                highest = zi > z_a and zi > z_b
                dont_go_fast = vi > p.v_max
                stop_at_goal = zi >= p.z_goal
                hurry_up = tilted and lowest
                slow_down = tilted and highest
                pattern = 1  # bit j: behaviour j active; push_more always is
                if dont_go_fast:
                    pattern |= 1 << _DONT_GO_FAST
                if stop_at_goal:
                    pattern |= 1 << _STOP_AT_GOAL
                if hurry_up:
                    pattern |= 1 << _HURRY_UP
                if slow_down:
                    pattern |= 1 << _SLOW_DOWN
                index = table_base[b, i] + pattern
                layer = ctrl_table[index]
                # nobody active (only when push_more is not in T): the previous command stays
                command = vi if layer == _NO_LAYER else _command(behavior_table[index], vi, p)
                v_clipped = min(max(command, 0.0), p.v_command_limit)
                speed = min(v_clipped, speed_cap[b, i])  # load-dependent saturation
                z_new[lane, i] = zi + speed * p.dt
                v_new[lane, i] = v_clipped
                if keep_trace:
                    out.active[b, t, i, _PUSH_MORE] = True
                    out.active[b, t, i, _DONT_GO_FAST] = dont_go_fast
                    out.active[b, t, i, _STOP_AT_GOAL] = stop_at_goal
                    out.active[b, t, i, _HURRY_UP] = hurry_up
                    out.active[b, t, i, _SLOW_DOWN] = slow_down
                    out.controlling[b, t, i] = layer
                    out.next_active[b, t, i] = next_table[index]
            # element by element, in tilt_degrees' order
            buf[0, lane] = g[0, 0] * z_new[lane, 0] + g[0, 1] * z_new[lane, 1] + g[0, 2] * z_new[lane, 2]
            buf[1, lane] = g[1, 0] * z_new[lane, 0] + g[1, 1] * z_new[lane, 1] + g[1, 2] * z_new[lane, 2]
            if loops.inline_hypot:
                buf[2, lane] = _hypot(buf[0, lane], buf[1, lane])
        # 2. the tilt of every lane, numpy's arctan (and hypot) on all lanes at once
        if not loops.inline_hypot:
            _call_loop(loops.hypot, hypot_args.ctypes.data, dims.ctypes.data, steps.ctypes.data,
                       loops.hypot_data)
        _call_loop(loops.arctan, arctan_args.ctypes.data, dims.ctypes.data, steps.ctypes.data,
                   loops.arctan_data)
        # 3. reward (31)-(35), the new state, episode ends
        for lane in range(lanes):
            b = episode[lane]
            if b < 0:
                continue
            t = step[lane]
            tilt_after = buf[3, lane] * _DEGREES_PER_RADIAN  # np.degrees: one product
            shared = 1.0 if tilt_after - tilt[lane] < -0.5 else -0.1  # (31)
            shared = shared + (bonus[t] if tilt_after < p.tau0 else penalty[t])  # (32)
            for i in range(3):
                zi, vi = z_new[lane, i], v_new[lane, i]
                r = shared + (1.0 if abs(zi - p.z_goal) < 0.5 else -0.1)  # (33)
                r = r - (1.0 if zi > p.overshoot_height else 0.0)  # (34)
                r = r - (0.1 if vi > p.v_max else 0.0)  # (35)
                out.reward[b, t * 3 + i] = r
                z[lane, i] = zi
                v[lane, i] = vi
            tilt[lane] = tilt_after
            if tilt_after > max_tilt[lane]:
                max_tilt[lane] = tilt_after
            tilt_sum[lane] += tilt_after
            if keep_traj:
                for i in range(3):
                    out.z[b, t + 1, i] = z[lane, i]
                    out.v[b, t + 1, i] = v[lane, i]
                out.tilt[b, t + 1] = tilt_after
            step[lane] = t + 1
            slipped = tilt_after > p.tilt_limit
            if not slipped and t + 1 < horizon:
                continue
            _finish_episode(b, t + 1, slipped, z[lane], v[lane], tilt_after, max_tilt[lane],
                            tilt_sum[lane], lost, p, keep_trace, keep_traj, sum_plan, sum_stack, out)
            if next_episode == batch:  # the lane stays empty
                episode[lane] = -1
                running -= 1
                continue
            b = next_episode
            next_episode += 1
            episode[lane] = b
            step[lane] = 0
            for i in range(3):
                z[lane, i] = z0[b, i]
                v[lane, i] = 0.0
            tilt[lane] = tilt0[b]
            max_tilt[lane] = tilt0[b]
            tilt_sum[lane] = 0.0
            if keep_traj:
                for i in range(3):
                    out.z[b, 0, i] = z0[b, i]
                    out.v[b, 0, i] = 0.0
                out.tilt[b, 0] = tilt0[b]


"""The purely parallel subsumption architecture (PPSSA), paper §II.A.

A behaviour ``B_j`` has a name, an activation predicate on what it observes (``s in S_j``) and
an action; all behaviours output the same kind of action (here a commanded velocity). An
ordering ``T`` places ``m <= n`` distinct behaviours in layers, ``T[0]`` the highest.

Arbitration, at every step and for every robot:

* the **controlling layer** is the highest layer whose behaviour is active; its behaviour's
  action is applied;
* the **next active layer** is the highest active layer below the controlling one;
* either is ``-1`` (``NO_LAYER``) where there is none. When no layer is active the previous
  command stays in force (the paper assumes one always is; with ``push_more`` in ``T`` one is).

Layers are the unit of the trace; ``T[layer]`` turns a layer into a behaviour index.

Everything here is batch-first: ``active`` arrays are ``(..., n)`` over every behaviour, whether
or not it is in ``T`` (every predicate can be evaluated on the state), and orderings come as
``(batch, m)`` arrays, so a batch of episodes with different architectures is arbitrated in one
call. The hot path uses :func:`arbitration_tables`: since ``n`` is small, every activation pattern
(an ``n``-bit integer) is resolved once per ordering and looked up per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from ppssa_envs.core.orderings import all_orderings

__all__ = [
    "NO_LAYER",
    "Behavior",
    "arbitrate",
    "arbitrate_patterns",
    "controlling_behavior",
    "activation_patterns",
    "arbitration_tables",
]

NO_LAYER = -1
MAX_TABLE_BEHAVIORS = 16  # 2**16 patterns per ordering; beyond that arbitrate() directly
_MAX_ENUMERATION = 1_000_000  # arbitrate_patterns walks the enumeration's prefix tree up to this many
_PREFIX_TREE_MIN = 720  # ... and from this many (6!): for fewer, one matrix product is faster (timed with 5!-8!)


@dataclass(frozen=True)
class Behavior:
    """One behaviour ``B_j : S_j -> A`` (paper (1)): a name, an activation condition and an action.

    The one behaviour type of the project: the lifting model's behaviours and a user's
    behaviours for :class:`~ppssa_envs.core.behavior_task.BehaviorTask` are both of this type.

    Attributes:
        name: unique within a task; used in orderings (``"land>brake>steer"``) and errors.
        is_active: the activation predicate ``s in S_j``; returns a bool (or a bool array).
        act: the action the behaviour commands (here a commanded velocity, for lifting).
        vectorized: whether both take and return batches. :class:`BehaviorTask` calls them with
            one observation, or with a batch of ``k`` when True; the lifting model's behaviours are
            vectorized and take keyword arrays of the fields they read (``z, v, tilt, lowest,
            highest``, broadcastable shapes).
        description: what it does, for the docs.
    """

    name: str
    is_active: Callable[..., Any]
    act: Callable[..., Any]
    vectorized: bool = False
    description: str = ""


def arbitrate(active: np.ndarray, orderings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controlling and next active layer for every element of a batch.

    Args:
        active: bool array ``(batch, ..., n)``: every behaviour's activation.
        orderings: int array ``(batch, m)`` (or ``(m,)`` for one ordering shared by all):
            behaviour index per layer, top first.

    Returns:
        ``(controlling, next_active)``, int arrays of shape ``active.shape[:-1]``: layer indices,
        ``NO_LAYER`` where no layer (or no second layer) is active.
    """
    active = np.asarray(active, dtype=bool)
    orderings = np.asarray(orderings, dtype=np.int64)
    if orderings.ndim == 1:
        orderings = np.broadcast_to(orderings, (active.shape[0],) + orderings.shape)
    if orderings.ndim != 2 or orderings.shape[0] != active.shape[0]:
        raise ValueError(
            f"orderings must have shape (batch={active.shape[0]}, m), got {orderings.shape}"
        )
    m = orderings.shape[1]
    extra = active.ndim - 2
    index = orderings.reshape((orderings.shape[0],) + (1,) * extra + (m,))
    index = np.broadcast_to(index, active.shape[:-1] + (m,))
    layer_active = np.take_along_axis(active, index, axis=-1)  # (..., m) activation per layer

    any_active = layer_active.any(axis=-1)
    controlling = np.where(any_active, layer_active.argmax(axis=-1), NO_LAYER)

    layers = np.arange(m)
    below = layer_active & (layers > controlling[..., None])
    any_below = below.any(axis=-1)
    next_active = np.where(any_below, below.argmax(axis=-1), NO_LAYER)
    return controlling, next_active


def controlling_behavior(active: np.ndarray, ordering: Sequence[int], default: int | None = None) -> np.ndarray:
    """The behaviour that controls under one ordering, for activations ``active`` ``(batch, ..., n)``:
    ``ordering[controlling layer]`` (:func:`arbitrate`), ``default`` where no layer is active
    (``None``: ``NO_LAYER``). Int64, shape ``active.shape[:-1]``."""
    ordering = np.asarray(ordering, dtype=np.int64)
    controlling, _ = arbitrate(active, ordering)
    behavior = ordering[np.maximum(controlling, 0)]
    return np.where(controlling >= 0, behavior, NO_LAYER if default is None else default)


def arbitrate_patterns(orderings: np.ndarray, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arbitrate` of every ordering ``(K, m)`` in every activation pattern ``(U, n)``:
    ``(controlling, next_active)``, int arrays ``(K, U)`` equal to ``arbitrate``'s.

    What the learners' selection rules score candidates with. Two exact shortcuts, whichever is
    faster for the input: every ordering of its length in index order, at least
    :data:`_PREFIX_TREE_MIN` of them, walks the enumeration's prefix tree
    (:func:`_enumerated_layers`, int8); otherwise, for ``m <= 52``, one matrix product
    (:func:`_bit_layers`, faster for fewer orderings); beyond, :func:`arbitrate` itself
    (``tests/test_arbitration.py`` checks all three equal).
    """
    orderings = np.asarray(orderings, dtype=np.int64)
    patterns = np.asarray(patterns, dtype=bool)
    if orderings.shape[0] >= _PREFIX_TREE_MIN and _is_enumeration(orderings, patterns.shape[1]):
        return _enumerated_layers(patterns.shape[1], orderings.shape[1], patterns)
    if orderings.shape[1] <= 52:
        return _bit_layers(orderings, patterns)
    active = np.broadcast_to(patterns, (orderings.shape[0],) + patterns.shape)
    return arbitrate(active, orderings)


def _is_enumeration(orderings: np.ndarray, n: int) -> bool:
    """Whether ``orderings`` is every ordering of its length in index order."""
    if orderings.ndim != 2 or not 1 <= orderings.shape[1] <= n:
        return False
    total = math.perm(n, orderings.shape[1])
    if orderings.shape[0] != total or total > _MAX_ENUMERATION:
        return False
    reference = all_orderings(n, orderings.shape[1])
    return orderings is reference or np.array_equal(orderings, reference)


def _enumerated_layers(n: int, m: int, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arbitrate` of every ordering of ``m`` out of ``n`` (index order) in every pattern.

    Walks the prefix tree of the lexicographic enumeration: the orderings that share a prefix
    share what it decided (controlling / next active layer so far) in every pattern, so each
    layer costs one pass over the prefixes of that length instead of one over all orderings.
    Returns int8 arrays ``(n!/(n-m)!, U)``, equal to arbitrate()'s.
    """
    active_t = np.ascontiguousarray(patterns.T)  # (n, U)
    n_patterns = active_t.shape[1]
    ctrl = np.full((1, n_patterns), -1, dtype=np.int8)
    nxt = np.full((1, n_patterns), -1, dtype=np.int8)
    remaining = np.arange(n)[None, :]  # behaviours not yet placed, per prefix, ascending
    for layer in range(m):
        prefixes, r = remaining.shape
        act = active_t[remaining]  # (P, r, U): the child's new behaviour in each pattern
        c, q = ctrl[:, None, :], nxt[:, None, :]
        unset = c < 0
        here = np.int8(layer)
        new_ctrl = np.where(act & unset, here, c)
        new_next = np.where(act & ~unset & (q < 0), here, q)
        ctrl = new_ctrl.reshape(prefixes * r, n_patterns)
        nxt = new_next.reshape(prefixes * r, n_patterns)
        if layer + 1 < m:
            keep = np.nonzero(~np.eye(r, dtype=bool))[1].reshape(r, r - 1)  # child t drops t
            remaining = remaining[:, keep].reshape(prefixes * r, r - 1)
    return ctrl, nxt


def _bit_layers(orderings: np.ndarray, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controlling / next active layer of each ordering (K, m) in each pattern (U, n), ``m <= 52``.

    One matrix product instead of a (K, U, m) gather: layer ``i`` of ``T`` weighs ``2^(m-1-i)``,
    so the highest set bit of ``Σ_{b active} weight_T(b)`` is the controlling layer and the next
    bit below it the next active one (exact in float64 for ``m <= 52``).
    """
    k, m = orderings.shape
    weights = np.zeros((k, patterns.shape[1]))
    np.put_along_axis(weights, orderings, np.exp2(np.arange(m - 1, -1, -1, dtype=float))[None, :], axis=1)
    total = weights @ patterns.T.astype(float)  # (K, U)
    _, exponent = np.frexp(total)  # total = mantissa * 2**exponent, mantissa in [0.5, 1)
    ctrl = np.where(total > 0, m - exponent, -1)
    rest = total - np.where(total > 0, np.ldexp(1.0, exponent - 1), 0.0)
    _, exponent = np.frexp(rest)
    nxt = np.where(rest > 0, m - exponent, -1)
    return ctrl, nxt


def activation_patterns(active: np.ndarray) -> np.ndarray:
    """Encode ``(..., n)`` bool activations as integers: bit ``j`` set when ``B_j`` is active."""
    active = np.asarray(active, dtype=bool)
    weights = np.left_shift(1, np.arange(active.shape[-1], dtype=np.int64))
    return active.astype(np.int64) @ weights


def arbitration_tables(orderings: np.ndarray, n_behaviors: int) -> tuple[np.ndarray, np.ndarray]:
    """Controlling / next active layer of every activation pattern, per ordering.

    Returns two int arrays ``(batch, 2**n)``: entry ``[b, p]`` is what :func:`arbitrate` gives
    for ordering ``b`` and the activation pattern whose bits are ``p``.
    """
    if n_behaviors > MAX_TABLE_BEHAVIORS:
        raise ValueError(
            f"arbitration tables cover at most {MAX_TABLE_BEHAVIORS} behaviours, got {n_behaviors}"
        )
    orderings = np.atleast_2d(np.asarray(orderings, dtype=np.int64))
    patterns = np.arange(2**n_behaviors, dtype=np.int64)
    bits = ((patterns[:, None] >> np.arange(n_behaviors)) & 1).astype(bool)  # (P, n)
    active = np.broadcast_to(bits, (orderings.shape[0],) + bits.shape)
    return arbitrate(active, orderings)

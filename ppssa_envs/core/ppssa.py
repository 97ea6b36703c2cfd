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

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "NO_LAYER",
    "Behavior",
    "arbitrate",
    "activation_patterns",
    "arbitration_tables",
]

NO_LAYER = -1
MAX_TABLE_BEHAVIORS = 16  # 2**16 patterns per ordering; beyond that arbitrate() directly


@dataclass(frozen=True)
class Behavior:
    """One behaviour ``B_j : S_j -> A`` (paper (1)).

    ``is_active`` and ``command`` take the same keyword arguments (the observation fields the
    behaviour reads, as broadcastable arrays) and return a bool array and the commanded action.
    """

    name: str
    is_active: Callable[..., np.ndarray]
    command: Callable[..., np.ndarray]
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

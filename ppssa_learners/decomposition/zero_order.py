"""The zero-order (ZO) learner, paper §II.B: the value of each behaviour in each layer."""

from __future__ import annotations

import numpy as np

from ppssa_envs.core.trace import Trace
from ppssa_learners.decomposition.updates import ordering_cells
from ppssa_learners.common.registry import register
from ppssa_learners.decomposition.value_learner import DecompositionLearner

__all__ = ["ZeroOrderLearner"]


@register("zo", group="paper", description="zero-order learner (paper §II.B): V[layer, behaviour], selection (11)")
class ZeroOrderLearner(DecompositionLearner):
    """ZO: ``V[i, j] = E[r | B_j is the controlling behaviour in layer i]`` (6), an ``m × n`` table (12).

    Credit (13): a record whose controlling layer is ``i`` under ``T`` updates ``V[i, T(i)]``
    with its reward. Selection: (11) under the chosen reading of ``P(L_i controls)``.
    Options: see :class:`~ppssa_learners.decomposition.value_learner.DecompositionLearner`.
    """

    name = "zo"
    kind = "zo"
    batched_form = True  # ppssa_learners.decomposition.batched

    def _table_shape(self) -> tuple[int, int]:
        return (self.n_layers, self.n_behaviors)

    def _entries(self, ordering: tuple[int, ...], trace: Trace) -> np.ndarray:
        return ordering_cells(ordering, self.n_behaviors, "zo")[trace.controlling + 1]  # (13)

"""The first-order (FO) learner, paper §II.C: the value of one behaviour above another."""

from __future__ import annotations

import numpy as np

from ppssa_envs.core.trace import Trace
from ppssa_learners.decomposition.updates import ordering_cells
from ppssa_learners.common.registry import register
from ppssa_learners.decomposition.value_learner import DecompositionLearner

__all__ = ["FirstOrderLearner"]


@register("fo", group="paper", description="first-order learner (paper §II.C): V[i > j] and V[i, 0], selection (22)")
class FirstOrderLearner(DecompositionLearner):
    """FO: ``V_{i>j} = E[r | B_i controls, B_j is the next active behaviour]`` (16) and
    ``V_{i0} = E[r | B_i controls, nobody else is active]`` (19).

    Stored as an ``n × (n + 1)`` table (25): column 0 is ``V_i0``, column ``j + 1`` is ``V_{i>j}``.
    Credit: (23) when only the controlling behaviour is active, (24) otherwise, with the next
    active behaviour. Selection: (22) under the chosen reading of ``P(L_i controls)``.
    Options: see :class:`~ppssa_learners.decomposition.value_learner.DecompositionLearner`.
    """

    name = "fo"
    kind = "fo"
    batched_form = True  # ppssa_learners.decomposition.batched

    def _table_shape(self) -> tuple[int, int]:
        return (self.n_behaviors, self.n_behaviors + 1)

    def _entries(self, ordering: tuple[int, ...], trace: Trace) -> np.ndarray:
        cells = ordering_cells(ordering, self.n_behaviors, "fo")  # (24), or (23) when none
        return cells[trace.controlling + 1, trace.next_active + 1]

"""The zero-order (ZO) learner, paper §II.B: the value of each behaviour in each layer."""

from __future__ import annotations

import numpy as np

from ppssa_learners.registry import register
from ppssa_learners.selection import Objective, make_objective, zo_literal_scores, zo_weighted_scores
from ppssa_learners.value_learner import DecompositionLearner

__all__ = ["ZeroOrderLearner"]


@register("zo")
class ZeroOrderLearner(DecompositionLearner):
    """ZO: ``V[i, j] = E[r | B_j is the controlling behaviour in layer i]`` (6), an ``m × n`` table (12).

    Credit (13): a record whose controlling layer is ``i`` under ``T`` updates ``V[i, T(i)]``
    with its reward. Selection: (11) (``selection="literal"``) or the pattern-weighted form.
    Options: see :class:`~ppssa_learners.value_learner.DecompositionLearner`.
    """

    name = "zo"

    def _table_shape(self) -> tuple[int, int]:
        return (self.n_layers, self.n_behaviors)

    def _entries(self, ordering, trace) -> np.ndarray:
        layer = trace["controlling"]
        behavior = np.asarray(ordering)[np.maximum(layer, 0)]
        return np.where(layer >= 0, layer * self.n_behaviors + behavior, -1)  # (13)

    def scores(self, orderings: np.ndarray | None = None) -> np.ndarray:
        candidates = self._candidates(orderings)
        if self.selection == "literal":
            return zo_literal_scores(self.values, self.stats.layer_probabilities(), candidates)  # (11)
        patterns, probs = self.stats.patterns()
        return zo_weighted_scores(self.values, patterns, probs, candidates)

    def objective(self) -> Objective:
        if self.selection == "literal":
            return make_objective("zo", "literal", self.values, self.n_behaviors, self.n_layers,
                                  layer_probs=self.stats.layer_probabilities())
        patterns, probs = self.stats.patterns()
        return make_objective("zo", "weighted", self.values, self.n_behaviors, self.n_layers,
                              patterns=patterns, probs=probs)

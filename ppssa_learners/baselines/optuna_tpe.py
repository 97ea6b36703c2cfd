"""Optuna's ``TPESampler`` with the trials' values and parameters kept as arrays between asks.

For each parameter it samples, Optuna 5.1's TPE walks every earlier trial in Python several
times (``_split_trials`` reads each trial's state, constraints and value; ``_get_internal_repr``
reads its parameters): a 1000-trial study over the five lifting layers spends seconds there, a
trial costs time in proportion to the trials before it, and that walk was nearly all of
``compare``'s time. :class:`IncrementalTPESampler` keeps each finished trial's value and internal
parameter values in arrays, filled once per trial, and computes the same below/above split
(the same stable sort) and the same observations from them; the Parzen estimators, the
candidates, the random numbers and the acquisition are Optuna's own code. So it proposes exactly
what ``TPESampler`` proposes for the same seed (tested trial by trial against it).

It takes this path only where that identity is known to hold and falls back to Optuna's own
``_sample`` otherwise: Optuna :data:`TESTED_OPTUNA` (its private internals change between
versions), one objective, independent sampling, no constraints, and a study whose every
earlier trial is finished and complete (a pruned, failed or other running trial, as in a study
shared between processes, takes Optuna's path). This module imports Optuna: import it only
where Optuna is installed (:mod:`ppssa_learners.baselines.optuna_search` does so lazily).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import optuna
from optuna.samplers import TPESampler
from optuna.samplers._tpe.sampler import default_gamma
from optuna.trial import TrialState

__all__ = ["TESTED_OPTUNA", "IncrementalTPESampler"]

TESTED_OPTUNA = ("5.1.0",)  # the versions whose TPESampler._sample this reproduces


class IncrementalTPESampler(TPESampler):
    """``TPESampler`` (same arguments) whose independent sampling reads arrays kept per trial."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: list[float] = []  # trial number -> value, for the complete trials 0..N-1
        self._params: dict[str, list[Any]] = {}  # parameter -> internal values, per trial number
        self._arrays: dict[str, np.ndarray] = {}  # the same as arrays
        self._split: tuple[int, np.ndarray, np.ndarray] | None = None  # (N, below, above), last computed

    def _sample(self, study, trial, search_space: dict[str, Any]) -> dict[str, Any]:
        observed = self._observations(study, trial, search_space)
        if observed is None:
            return super()._sample(study, trial, search_space)
        below, above = observed
        # from here on, TPESampler._sample (Optuna 5.1.0) as it is
        mpe_below = self._parzen_estimator_cls(below, search_space, self._parzen_estimator_parameters)
        mpe_above = self._parzen_estimator_cls(above, search_space, self._parzen_estimator_parameters)
        samples_below = mpe_below.sample(self._rng.rng, self._n_ei_candidates)
        acq_func_vals = self._compute_acquisition_func(samples_below, mpe_below, mpe_above)
        ret = TPESampler._compare(samples_below, acq_func_vals)
        for param_name, dist in search_space.items():
            ret[param_name] = dist.to_external_repr(ret[param_name])
        return ret

    def _observations(self, study, trial, search_space) -> tuple[dict, dict] | None:
        """The below and above observations ``_sample`` builds, or ``None`` off the tested path."""
        if (optuna.__version__ not in TESTED_OPTUNA or study._is_multi_objective() or self._is_multivariate(study)
                or self._constraints_func is not None):
            return None
        everything = study._get_trials(deepcopy=False, use_cache=False)
        n = trial.number
        if len(everything) != n + 1 or everything[n].number != n:
            return None  # other trials running beside this one (they would count as "above")
        complete = study._get_trials(deepcopy=False, states=(TrialState.COMPLETE,), use_cache=False)
        if len(complete) != n:
            return None  # a pruned or failed trial: Optuna's own split
        for earlier in complete[len(self._values):]:  # finished trials never change: read each once
            if earlier.constraints:
                return None
            self._values.append(float(earlier.value))
        names = list(search_space)
        for name in names:
            column = self._params.setdefault(name, [])
            distribution = search_space[name]
            if len(column) < n:
                for earlier in complete[len(column):]:
                    if name not in earlier.params:
                        self._params.pop(name)
                        self._arrays.pop(name, None)
                        return None  # a trial without this parameter (a search space that changed)
                    column.append(distribution.to_internal_repr(earlier.params[name]))
                self._arrays[name] = np.asarray(column)  # what np.asarray of _get_internal_repr's list gives
        if self._split is None or self._split[0] != n:
            if self._gamma is None:
                self._gamma = default_gamma  # what _sample sets for one objective
            values = np.asarray(self._values[:n], dtype=float)
            # sorted(trials, key=value, reverse=True) is stable: equal values keep trial order
            order = np.argsort(-values, kind="stable") if study.direction == optuna.study.StudyDirection.MAXIMIZE \
                else np.argsort(values, kind="stable")
            n_below = min(self._gamma(n), n)
            self._split = (n, np.sort(order[:n_below]), np.sort(order[n_below:]))
        _, below, above = self._split
        return ({name: _as_observed(self._arrays[name], below) for name in names},
                {name: _as_observed(self._arrays[name], above) for name in names})


def _as_observed(column: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The column's values at ``rows``, as ``_get_internal_repr`` builds them (``np.asarray`` of a
    list: an empty one is float64)."""
    return column[rows] if rows.size else np.asarray([])

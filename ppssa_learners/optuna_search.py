"""Optuna's TPE over the orderings, one trial per lifting episode (an optional extra).

This is what a practitioner reaches for to search a discrete design space: a
``TPESampler`` study (seeded, maximising the episode reward) driven with ``ask``/``tell``, so it
runs under the same harness as every other learner (``ppssa_learners.make("optuna", ...)``).

**Search space** (``space=``):

* ``"layers"`` (default): one categorical choice per layer, top first, in the factorial number
  system (a Lehmer code): layer 0 chooses among all ``n`` behaviours, layer 1 among the ``n-1``
  not yet used (by index among them, in behaviour order), and so on. Every combination is a
  valid ordering and every ordering has exactly one code, so no trial is wasted and TPE can
  model each layer's choice separately (``"which behaviour is on top"`` is a parameter of its
  own). Drawing each layer from all ``n`` behaviours and *rejecting* repeats was not chosen:
  ``5^5 = 3125`` combinations hold only 120 orderings, TPE learns nothing from a rejected
  (failed) trial, so it would keep proposing repeats, and a lifting episode cannot be spent on
  them.
* ``"index"``: one categorical parameter over the ``n!/(n-m)!`` ordering indices. TPE then has
  no structure to exploit; it is a smoothed bandit over the arms.

TPE settings: ``n_startup_trials = 10`` random trials first (Optuna's default), independent
per-parameter densities (``multivariate=False``, Optuna's default). ``greedy()`` is the best
trial's ordering — the best *single* noisy episode reward seen, as ``study.best_trial`` reports
it (not a mean: an ordering that got lucky once is kept; that is how Optuna is used).

Optuna's logging is set to WARNING when a learner is created (it prints a line per trial
otherwise). Optuna is imported lazily: without it, creating the learner raises an ``ImportError``
that names ``pip install -e .[optuna]``.
"""

from __future__ import annotations

import pickle
import warnings
from typing import Any

import numpy as np

from ppssa_envs.orderings import decode, encode
from ppssa_learners.base import Learner
from ppssa_learners.registry import register

__all__ = ["SPACES", "OptunaLearner", "require_optuna"]

SPACES = ("layers", "index")


def require_optuna():
    """The ``optuna`` module, or an ``ImportError`` that says how to install it."""
    try:
        import optuna
    except ImportError as error:
        raise ImportError(
            "the Optuna baseline needs optuna, an optional extra: pip install -e .[optuna] "
            f"(or pip install optuna); import failed: {error}"
        ) from error
    return optuna


@register("optuna", group="optuna", description="Optuna TPE, one trial per episode", extra="optuna")
class OptunaLearner(Learner):
    """A seeded TPE study over the orderings; one ``ask``/``tell`` per episode.

    Options: ``space`` (``"layers"`` or ``"index"``, see the module docstring),
    ``n_startup_trials`` (integer >= 1, default 10), ``multivariate`` (bool, default False).
    """

    name = "optuna"
    uses_trace = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 space: str = "layers", n_startup_trials: int = 10, multivariate: bool = False) -> None:
        super().__init__(n_behaviors, n_layers, seed)
        optuna = require_optuna()
        if space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {space!r}")
        if (isinstance(n_startup_trials, bool) or not isinstance(n_startup_trials, (int, np.integer))
                or n_startup_trials < 1):
            raise ValueError(f"n_startup_trials must be an integer >= 1, got {n_startup_trials!r}")
        if not isinstance(multivariate, bool):
            raise ValueError(f"multivariate must be True or False, got {multivariate!r}")
        self.space = space
        self.n_startup_trials = int(n_startup_trials)
        self.multivariate = multivariate
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        from optuna.distributions import CategoricalDistribution

        if space == "index":
            self.distributions = {"ordering": CategoricalDistribution(list(range(self.n_orderings)))}
        else:
            self.distributions = {f"layer{i}": CategoricalDistribution(list(range(self.n_behaviors - i)))
                                  for i in range(self.n_layers)}
        sampler_seed = None if seed is None else int(np.random.SeedSequence(seed).generate_state(1)[0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=self.n_startup_trials,
                                                 multivariate=multivariate)
        self.study = optuna.create_study(direction="maximize", sampler=sampler)
        self._trial = None  # the asked, not yet told trial
        self._proposal: tuple[int, ...] | None = None

    # ------------------------------------------------------------------ encoding
    def ordering_from_params(self, params: dict[str, Any]) -> tuple[int, ...]:
        if self.space == "index":
            return decode(int(params["ordering"]), self.n_behaviors, self.n_layers)
        remaining = list(range(self.n_behaviors))
        return tuple(remaining.pop(int(params[f"layer{i}"])) for i in range(self.n_layers))

    def params_from_ordering(self, ordering: tuple[int, ...]) -> dict[str, int]:
        if self.space == "index":
            return {"ordering": encode(ordering, self.n_behaviors)}
        remaining = list(range(self.n_behaviors))
        params = {}
        for i, behavior in enumerate(ordering):
            params[f"layer{i}"] = remaining.index(behavior)
            remaining.remove(behavior)
        return params

    # ------------------------------------------------------------------ Learner
    def propose(self) -> tuple[int, ...]:
        if self._trial is None:
            self._trial = self.study.ask(self.distributions)
            self._proposal = self.ordering_from_params(self._trial.params)
        return self._proposal

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any] | None = None) -> None:
        ordering = self.check_episode(ordering, reward, info)
        if self._trial is not None and ordering == self._proposal:
            self.study.tell(self._trial, float(reward))
            self._trial, self._proposal = None, None
        else:  # an episode the study did not ask for: add it as a finished trial
            import optuna

            self.study.add_trial(optuna.trial.create_trial(
                params=self.params_from_ordering(ordering), distributions=self.distributions,
                value=float(reward)))
        self.episodes += 1

    def greedy(self) -> tuple[int, ...]:
        import optuna

        if not self.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
            return decode(0, self.n_behaviors, self.n_layers)
        return self.ordering_from_params(self.study.best_trial.params)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """The learner's state; the study (trials and the sampler's generator) is pickled."""
        state = super().state_dict()
        state["options"] = {"space": self.space, "n_startup_trials": self.n_startup_trials,
                            "multivariate": self.multivariate}
        state["study"] = pickle.dumps((self.study, self._trial, self._proposal))
        return state

    def _load(self, state) -> None:
        """Load a state from :meth:`state_dict` (it unpickles the study: load only your own states)."""
        super()._load(state)
        if state["options"] != {"space": self.space, "n_startup_trials": self.n_startup_trials,
                                "multivariate": self.multivariate}:
            raise ValueError(f"state has options {state['options']}, this learner has "
                             f"space={self.space!r}, n_startup_trials={self.n_startup_trials}, "
                             f"multivariate={self.multivariate}")
        self.study, self._trial, self._proposal = pickle.loads(state["study"])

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

**Sharing a study across processes** (``storage=``, ``study_name=``), as Optuna users do to spread
one search over several processes or machines: ``storage`` is

* an SQLAlchemy database URL, e.g. ``"sqlite:///results/optuna.db"`` (Optuna's ``RDBStorage``;
  SQLite needs a file, ``sqlite://`` in memory cannot be shared), ``"postgresql://user@host/db"``;
* or a file path (a ``str`` without ``://`` or an ``os.PathLike``): an append-only journal file
  (Optuna's ``JournalStorage`` over ``JournalFileBackend``), which needs no database and works on
  a file system the processes share (NFS included);
* or an ``optuna.storages.BaseStorage`` object, used as is.

Every learner created with the same storage and ``study_name`` joins the same study
(``if_exists="join"``, the default, Optuna's ``load_if_exists=True``): each asks its own trials, TPE models the trials of all of them, and
``greedy()`` is the best trial of the whole study. ``study_name=None`` makes a new study with a
name Optuna generates (nothing is shared). A learner refuses to join a study that minimises or
that was made for another search space (``space``, ``n_behaviors``, ``n_layers``, recorded in the
study's user attribute ``"ppssa"``). A learner alone in a fresh study proposes exactly what the
in-memory learner with the same seed proposes; once studies are shared, what a learner proposes
depends on when the other processes told their trials, so shared runs are not reproducible bit for
bit. ``if_exists="replace"`` deletes a study of that name first (a seeded run that is rerun, say
after an interrupt, then starts from nothing and proposes what it proposed the first time; never
give it a study other processes are using), ``if_exists="error"`` refuses to reuse one. With a
storage the trials live in the storage: ``state_dict()`` is not supported (create a
learner with the same storage and ``study_name`` to continue the study).

Optuna's logging is set to WARNING when a learner is created (it prints a line per trial
otherwise). Optuna is imported lazily: without it, creating the learner raises an ``ImportError``
that names ``pip install -e .[optuna]``.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import decode, encode
from ppssa_envs.core.validation import check_bool, check_int
from ppssa_learners.common.base import Learner
from ppssa_learners.common.registry import register

__all__ = ["SPACES", "STUDY_ATTRIBUTE", "OptunaLearner", "make_storage", "require_optuna"]

SPACES = ("layers", "index")
IF_EXISTS = ("join", "replace", "error")
#: the study's user attribute that records what a shared study was made for
STUDY_ATTRIBUTE = "ppssa"
_URL_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]+:")  # "sqlite:" but not a drive letter "C:"


def make_storage(storage: Any) -> Any:
    """An Optuna storage from ``storage`` (see the module docstring): ``None`` (in memory), a
    database URL (``"sqlite:///path.db"``), a journal file path, or a ``BaseStorage``.

    Raises ``ValueError`` naming the bad value (a malformed URL, an unknown database, an SQLite
    database in memory or in a folder that does not exist, a journal path that is a folder or in a
    folder that does not exist) and ``TypeError`` for another type.
    """
    optuna = require_optuna()
    if storage is None or isinstance(storage, optuna.storages.BaseStorage):
        return storage
    if isinstance(storage, os.PathLike) or (isinstance(storage, str) and "://" not in storage):
        if isinstance(storage, str) and _URL_SCHEME.match(storage):
            raise ValueError(f"storage {storage!r} looks like a URL without '//': write a database URL as "
                             f"'dialect://...' (e.g. 'sqlite:///path.db') or give a journal file path")
        path = Path(storage).expanduser()
        if not str(storage).strip():
            raise ValueError("storage must be a database URL such as 'sqlite:///path.db' or a journal file path, "
                             "got ''")
        if path.is_dir():
            raise ValueError(f"journal storage {str(path)!r} is a folder; give a file path, e.g. {str(path / 'optuna.log')!r}")
        if not path.parent.is_dir():
            raise ValueError(f"journal storage {str(path)!r}: folder {str(path.parent)!r} does not exist")
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        return JournalStorage(JournalFileBackend(str(path)))
    if not isinstance(storage, str):
        raise TypeError(f"storage must be a database URL, a journal file path or an optuna storage, "
                        f"got {type(storage).__name__} {storage!r}")
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError, SQLAlchemyError

    try:
        url = make_url(storage)
    except ArgumentError:
        raise ValueError(f"storage {storage!r} is not a database URL (expected e.g. 'sqlite:///path.db')") from None
    if url.get_backend_name() == "sqlite":
        if url.database in (None, "", ":memory:"):
            raise ValueError(f"storage {storage!r} is an SQLite database in memory, which no other process can "
                             f"share; give a file, e.g. 'sqlite:///optuna.db'")
        folder = Path(url.database).expanduser().parent
        if not folder.is_dir():
            raise ValueError(f"storage {storage!r}: folder {str(folder)!r} of the SQLite file does not exist")
    try:
        return optuna.storages.RDBStorage(storage)
    except ImportError as error:  # a known database whose driver is not installed (mysql:// without MySQLdb)
        raise ValueError(f"storage {storage!r}: the driver of database '{url.drivername}' is not installed "
                         f"({error}); install it, or use e.g. 'sqlite:///path.db'") from None
    except NoSuchModuleError:
        raise ValueError(f"storage {storage!r}: unknown database '{url.drivername}' (or its driver is not "
                         f"installed); expected e.g. 'sqlite:///path.db' or 'postgresql://user@host/db'") from None
    except SQLAlchemyError as error:
        raise ValueError(f"cannot open storage {storage!r}: {str(error).splitlines()[0]}") from None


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
    ``n_startup_trials`` (integer >= 1, default 10), ``multivariate`` (bool, default False),
    ``storage`` (``None``: in memory; a database URL or a journal file path, see the module
    docstring), ``study_name`` (``None`` or a non-empty string: the study to create or join) and
    ``if_exists`` (``"join"``, ``"replace"`` or ``"error"``: what to do with an existing study of
    that name).
    """

    name = "optuna"
    uses_trace = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 space: str = "layers", n_startup_trials: int = 10, multivariate: bool = False,
                 storage: Any = None, study_name: str | None = None, if_exists: str = "join") -> None:
        super().__init__(n_behaviors, n_layers, seed)
        optuna = require_optuna()
        if space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {space!r}")
        check_int("n_startup_trials", n_startup_trials, 1)
        check_bool("multivariate", multivariate)
        if study_name is not None and (not isinstance(study_name, str) or not study_name.strip()):
            raise ValueError(f"study_name must be None or a non-empty string, got {study_name!r}")
        if if_exists not in IF_EXISTS:
            raise ValueError(f"if_exists must be one of {IF_EXISTS}, got {if_exists!r}")
        storage_object = make_storage(storage)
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
        self.storage, self.study_name = storage, study_name
        if storage_object is not None and study_name is not None and if_exists != "join":
            existing = set(optuna.get_all_study_names(storage_object))
            if study_name in existing and if_exists == "error":
                raise ValueError(f"study {study_name!r} already exists in storage {storage!r} (if_exists='error')")
            if study_name in existing:
                optuna.delete_study(study_name=study_name, storage=storage_object)
        self.study = optuna.create_study(direction="maximize", sampler=sampler, storage=storage_object,
                                         study_name=study_name, load_if_exists=storage_object is not None)
        if storage_object is not None:
            self._check_shared_study(optuna)
        self._trial = None  # the asked, not yet told trial
        self._proposal: tuple[int, ...] | None = None

    def _check_shared_study(self, optuna) -> None:
        """Join only a maximising study made for the same search space; record it in a new one."""
        name = self.study.study_name
        if self.study.direction != optuna.study.StudyDirection.MAXIMIZE:
            raise ValueError(f"study {name!r} in storage {self.storage!r} minimises; the Optuna baseline "
                             f"maximises the episode reward: use another study_name")
        made_for = {"space": self.space, "n_behaviors": self.n_behaviors, "n_layers": self.n_layers}
        recorded = self.study.user_attrs.get(STUDY_ATTRIBUTE)
        if recorded is None:
            if self.study.get_trials(deepcopy=False):
                raise ValueError(f"study {name!r} in storage {self.storage!r} already holds trials that no "
                                 f"OptunaLearner made; use another study_name")
            self.study.set_user_attr(STUDY_ATTRIBUTE, made_for)
        elif recorded != made_for:
            raise ValueError(f"study {name!r} in storage {self.storage!r} was made for {recorded}, this learner "
                             f"has {made_for}; use another study_name")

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
        """The learner's state; the study (trials and the sampler's generator) is pickled.

        Not supported with a ``storage`` (the trials live there; see the module docstring)."""
        if self.storage is not None:
            raise NotImplementedError(
                f"the study {self.study.study_name!r} lives in storage {self.storage!r}: create a learner with "
                f"the same storage and study_name to continue it")
        state = super().state_dict()
        state["options"] = {"space": self.space, "n_startup_trials": self.n_startup_trials,
                            "multivariate": self.multivariate}
        state["study"] = pickle.dumps((self.study, self._trial, self._proposal))
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self.storage is not None:  # before the base class copies the learner, study and all
            raise NotImplementedError(f"a learner with a storage ({self.storage!r}) cannot load a state; "
                                      f"see state_dict()")
        super().load_state_dict(state)

    def _load(self, state) -> None:
        """Load a state from :meth:`state_dict` (it unpickles the study: load only your own states)."""
        missing = [k for k in ("options", "study") if k not in state]
        if missing:
            raise ValueError(f"the learner state lacks {missing}")
        super()._load(state)
        if state["options"] != {"space": self.space, "n_startup_trials": self.n_startup_trials,
                                "multivariate": self.multivariate}:
            raise ValueError(f"state has options {state['options']}, this learner has "
                             f"space={self.space!r}, n_startup_trials={self.n_startup_trials}, "
                             f"multivariate={self.multivariate}")
        if not isinstance(state["study"], bytes):
            raise ValueError(f"state['study'] must be the pickled study (bytes), got {type(state['study']).__name__}")
        try:
            study, trial, proposal = pickle.loads(state["study"])
        except Exception as error:  # any unpickling failure: not a state this learner wrote
            raise ValueError(f"state['study'] is not a pickled study of this learner: {type(error).__name__}") from None
        import optuna

        if not isinstance(study, optuna.Study) or not (trial is None or isinstance(trial, optuna.Trial)):
            raise ValueError("state['study'] does not hold an optuna study (and its trial in progress)")
        if proposal is not None:
            self.check_ordering(proposal)
        self.study, self._trial, self._proposal = study, trial, proposal

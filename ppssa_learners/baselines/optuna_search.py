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

**Backend** (``backend=``): ``"optuna"`` (default) runs the study in Optuna itself; ``"rustuna"``
runs the same ask/tell study, with the same TPE settings and seed, in Rustuna (the Optuna
project's implementation in Rust, ``pip install rustuna``). Optuna's TPE walks every earlier trial
in Python for each parameter it samples, so a trial costs time in proportion to the trials
before it. In memory the learner's study therefore samples with
:class:`~ppssa_learners.baselines.optuna_tpe.IncrementalTPESampler`, Optuna's ``TPESampler``
with that walk kept as arrays between asks: the same proposals for the same seed, trial by
trial, several times faster at 1000 trials; a study in a ``storage`` uses ``TPESampler`` itself.
Rustuna is faster still (``docs/results/optuna_backends/``). The two backends draw different
random numbers, so their runs differ trial by trial; each is reproducible bit for bit from its
seed. Rustuna studies live in memory only (``storage`` needs the ``"optuna"`` backend), and
cannot be pickled: ``state_dict()`` then records the trials, and loading replays them into a
fresh study with the same seed, which leaves its sampler where the saved one was.

Optuna's logging is set to WARNING when a learner is created (it prints a line per trial
otherwise). Optuna is imported lazily: without it, creating the learner raises an ``ImportError``
that names ``pip install -e .[optuna]``.
"""

from __future__ import annotations

import copy
import math
import os
import pickle
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import decode, encode
from ppssa_envs.core.validation import check_bool, check_int, is_integer
from ppssa_learners.common.base import Learner
from ppssa_learners.common.registry import register

__all__ = ["SPACES", "BACKENDS", "STUDY_ATTRIBUTE", "OptunaLearner", "make_storage", "require_optuna",
           "require_rustuna"]

SPACES = ("layers", "index")
BACKENDS = ("optuna", "rustuna")
_ASK, _TELL, _ADD = 0, 1, 2  # the events of a rustuna study, replayed in order by load_state_dict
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


def require_rustuna():
    """The ``rustuna`` module, or an ``ImportError`` that says how to install it."""
    try:
        import rustuna
    except ImportError as error:
        raise ImportError(
            "backend='rustuna' needs rustuna, an optional extra: pip install -e .[optuna] "
            f"(or pip install rustuna==0.2.0; Python >= 3.11); import failed: {error}"
        ) from error
    return rustuna


@register("optuna", group="optuna", description="Optuna TPE, one trial per episode", extra="optuna")
class OptunaLearner(Learner):
    """A seeded TPE study over the orderings; one ``ask``/``tell`` per episode.

    Options: ``space`` (``"layers"`` or ``"index"``, see the module docstring),
    ``n_startup_trials`` (integer >= 1, default 10), ``multivariate`` (bool, default False),
    ``storage`` (``None``: in memory; a database URL or a journal file path, see the module
    docstring), ``study_name`` (``None`` or a non-empty string: the study to create or join) and
    ``if_exists`` (``"join"``, ``"replace"`` or ``"error"``: what to do with an existing study of
    that name) and ``backend`` (``"optuna"`` or ``"rustuna"``, see the module docstring).
    """

    name = "optuna"
    uses_trace = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 space: str = "layers", n_startup_trials: int = 10, multivariate: bool = False,
                 storage: Any = None, study_name: str | None = None, if_exists: str = "join",
                 backend: str = "optuna") -> None:
        super().__init__(n_behaviors, n_layers, seed)
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "rustuna" and storage is not None:
            raise ValueError(f"storage={storage!r} needs backend='optuna': a rustuna study lives in memory only")
        optuna = require_optuna() if backend == "optuna" else None
        if space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {space!r}")
        check_int("n_startup_trials", n_startup_trials, 1)
        check_bool("multivariate", multivariate)
        if study_name is not None and (not isinstance(study_name, str) or not study_name.strip()):
            raise ValueError(f"study_name must be None or a non-empty string, got {study_name!r}")
        if if_exists not in IF_EXISTS:
            raise ValueError(f"if_exists must be one of {IF_EXISTS}, got {if_exists!r}")
        self.space = space
        self.n_startup_trials = int(n_startup_trials)
        self.multivariate = multivariate
        self.backend = backend
        if space == "index":
            self.choices = {"ordering": list(range(self.n_orderings))}
        else:
            self.choices = {f"layer{i}": list(range(self.n_behaviors - i)) for i in range(self.n_layers)}
        self.sampler_seed = None if seed is None else int(np.random.SeedSequence(seed).generate_state(1)[0])
        self._trial = None  # the asked, not yet told trial
        self._proposal: tuple[int, ...] | None = None
        if backend == "rustuna":
            if self.sampler_seed is None:  # a seed of its own, from fresh entropy: its state replays exactly
                self.sampler_seed = int(np.random.SeedSequence().generate_state(1)[0])
            self.storage, self.study_name = None, study_name
            self._history: list[tuple[int, dict[str, int], float]] = []  # (ASK / TELL / ADD, params, value)
            self._new_rustuna_study()
            return
        storage_object = make_storage(storage)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        from optuna.distributions import CategoricalDistribution

        self.distributions = {name: CategoricalDistribution(choices) for name, choices in self.choices.items()}
        sampler_seed = self.sampler_seed
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # in memory, the same sampler with its per-trial walk kept as arrays (optuna_tpe)
            sampler_class = optuna.samplers.TPESampler
            if storage_object is None:
                from ppssa_learners.baselines.optuna_tpe import IncrementalTPESampler as sampler_class
            sampler = sampler_class(seed=sampler_seed, n_startup_trials=self.n_startup_trials,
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

    def _new_rustuna_study(self) -> None:
        rustuna = require_rustuna()
        from rustuna.distributions import CategoricalDistribution

        self.distributions = {name: CategoricalDistribution(choices) for name, choices in self.choices.items()}
        sampler = rustuna.samplers.TPESampler(seed=self.sampler_seed, n_startup_trials=self.n_startup_trials,
                                              multivariate=self.multivariate)
        self.study = rustuna.create_study(direction="maximize", sampler=sampler, study_name=self.study_name)
        self._best: tuple[float, dict[str, int]] | None = None  # the first trial of the highest value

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
            if self.backend == "rustuna":  # no ask(fixed_distributions): the same choices, suggested in order
                self._trial = self.study.ask()
                params = {name: self._trial.suggest_categorical(name, choices) for name, choices in self.choices.items()}
                self._history.append((_ASK, params, math.nan))  # when it asked matters: TPE sees the trials before
            else:
                self._trial = self.study.ask(self.distributions)
                params = self._trial.params
            self._proposal = self.ordering_from_params(params)
        return self._proposal

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any] | None = None) -> None:
        ordering = self.check_episode(ordering, reward, info)
        asked = self._trial is not None and ordering == self._proposal
        self._tell(asked, self.params_from_ordering(ordering), float(reward))
        self.episodes += 1

    def _tell(self, asked: bool, params: dict[str, int], value: float) -> None:
        """The asked trial's value, or an episode the study did not ask for as a finished trial."""
        if self.backend == "rustuna":
            if asked:
                self.study.tell(self._trial.number, value)
            else:
                import rustuna

                self.study.add_trial(rustuna.create_trial(params=params, distributions=self.distributions, value=value))
            self._history.append((_TELL if asked else _ADD, params, value))
            if self._best is None or value > self._best[0]:  # study.best_trial: the first of the best
                self._best = (value, params)
        elif asked:
            self.study.tell(self._trial, value)
        else:
            import optuna

            self.study.add_trial(optuna.trial.create_trial(params=params, distributions=self.distributions, value=value))
        if asked:
            self._trial, self._proposal = None, None

    def greedy(self) -> tuple[int, ...]:
        if self.backend == "rustuna":
            return decode(0, self.n_behaviors, self.n_layers) if self._best is None else self.ordering_from_params(self._best[1])
        try:  # study.best_trial without its deep copy (read only here)
            best = self.study._get_best_trial(deepcopy=False)
        except ValueError:  # no trial completed yet
            return decode(0, self.n_behaviors, self.n_layers)
        return self.ordering_from_params(best.params)

    # ------------------------------------------------------------------ state
    def _options(self) -> dict[str, Any]:
        return {"space": self.space, "n_startup_trials": self.n_startup_trials, "multivariate": self.multivariate,
                "backend": self.backend}

    def state_dict(self) -> dict[str, Any]:
        """The learner's state. Optuna: the study (trials and the sampler's generator) is pickled.
        Rustuna: the study's events in order (``events`` (E,): 0 a trial asked, 1 told, 2 an episode
        it did not ask for added as a finished trial; ``event_params`` (E, layers) their parameters,
        ``event_values`` (E,) the values, NaN for an ask) and the sampler's seed: loading replays
        them (see the module docstring).

        Not supported with a ``storage`` (the trials live there; see the module docstring)."""
        if self.storage is not None:
            raise NotImplementedError(
                f"the study {self.study.study_name!r} lives in storage {self.storage!r}: create a learner with "
                f"the same storage and study_name to continue it")
        state = super().state_dict()
        state["options"] = self._options()
        if self.backend == "rustuna":
            state.update(self._events())
            return state
        state["study"] = pickle.dumps((self.study, self._trial, self._proposal))
        return state

    def _events(self) -> dict[str, Any]:
        """A rustuna study's events and its sampler's seed (see :meth:`state_dict`)."""
        names = list(self.choices)
        return {"events": np.array([kind for kind, _, _ in self._history], dtype=np.int64),
                "event_params": np.array([[params[k] for k in names] for _, params, _ in self._history],
                                         dtype=np.int64).reshape(len(self._history), len(names)),
                "event_values": np.array([value for _, _, value in self._history], dtype=np.float64),
                "sampler_seed": self.sampler_seed}

    def __deepcopy__(self, memo: dict) -> "OptunaLearner":
        """A copy (a rustuna study, which cannot be copied, is replayed from its events)."""
        copied = object.__new__(type(self))
        memo[id(self)] = copied
        rebuilt = ("study", "_trial", "distributions", "_history", "_best") if self.backend == "rustuna" else ()
        for key, value in self.__dict__.items():
            if key not in rebuilt:
                copied.__dict__[key] = copy.deepcopy(value, memo)
        if self.backend == "rustuna":
            copied._replay(self._events())
        return copied

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if self.storage is not None:  # before the base class copies the learner, study and all
            raise NotImplementedError(f"a learner with a storage ({self.storage!r}) cannot load a state; "
                                      f"see state_dict()")
        if self.backend != "rustuna":
            super().load_state_dict(state)
            return
        if not isinstance(state, dict):
            raise ValueError(f"a learner state is a mapping from state_dict(), got {type(state).__name__}")
        # a rustuna study cannot be copied (the base class stages a deep copy): stage a shallow copy
        # whose generator, study and trials are its own, and adopt it only when all of it loaded
        staged = copy.copy(self)
        staged.rng = copy.deepcopy(self.rng)
        staged._load(state)
        self.__dict__.update(staged.__dict__)

    def _load(self, state) -> None:
        """Load a state from :meth:`state_dict` (Optuna: it unpickles the study: load only your own states)."""
        keys = ("events", "event_params", "event_values", "sampler_seed") if self.backend == "rustuna" else ("study",)
        missing = [k for k in ("options", *keys) if k not in state]
        if missing:
            raise ValueError(f"the learner state lacks {missing}")
        super()._load(state)
        if state["options"] != self._options():
            raise ValueError(f"state has options {state['options']}, this learner has "
                             + ", ".join(f"{k}={v!r}" for k, v in self._options().items()))
        if self.backend == "rustuna":
            self._replay(state)
            return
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

    def _replay(self, state) -> None:
        """A fresh rustuna study with the saved seed, given the saved events in their order: each
        ask is asked again (and must come out as saved: the sampler is then where it was)."""
        kinds, params, values = (np.asarray(state[k]) if isinstance(state[k], np.ndarray) else np.zeros((0, 0, 0))
                                 for k in ("events", "event_params", "event_values"))
        count = kinds.shape[0] if kinds.ndim == 1 else -1
        well_formed = (count >= 0 and kinds.dtype.kind in "iu" and params.dtype.kind in "iu" and values.dtype.kind == "f"
                       and params.shape == (count, len(self.choices)) and values.shape == (count,))
        if not (well_formed and np.isin(kinds, (_ASK, _TELL, _ADD)).all()
                and np.isfinite(values[kinds != _ASK]).all()):
            raise ValueError(f"state's study must be events (E,) integers 0/1/2, event_params (E, {len(self.choices)}) "
                             f"integers and event_values (E,) floats, finite where told; got "
                             + ", ".join(f"{a.dtype} {a.shape}" for a in (kinds, params, values)))
        seed = state["sampler_seed"]
        if not (is_integer(seed) and 0 <= seed < 2**32):
            raise ValueError(f"state['sampler_seed'] must be an integer in [0, 2**32), got {seed!r}")
        names = list(self.choices)
        for row in params.tolist():
            if not all(0 <= value < len(self.choices[name]) for name, value in zip(names, row)):
                raise ValueError(f"state's trial parameters {row} are out of range for {self.choices}")
        self.sampler_seed = int(seed)
        self._trial, self._proposal, self._history = None, None, []
        self._new_rustuna_study()
        for kind, row, value in zip(kinds.tolist(), params.tolist(), values.tolist()):
            saved = dict(zip(names, row))
            if kind == _ASK:
                self.propose()
                if self.params_from_ordering(self._proposal) != saved:
                    raise ValueError("state's trials are not what this seed's sampler asks: not a state of this "
                                     "learner (or of another rustuna version)")
            elif kind == _TELL and self._trial is None:
                raise ValueError("state's study tells a trial it never asked: not a state of this learner")
            else:
                self._tell(kind == _TELL, saved, float(value))

"""The exhaustive ranking of every ordering of a task: the oracle (``docs/design.md`` §3).

:func:`exhaustive_ranking` runs all ``n!`` orderings of a :class:`~ppssa_envs.core.task.Task` (the
lifting task by default; a registered name, or any task object such as a
:class:`~ppssa_envs.core.behavior_task.BehaviorTask`) through ``task.run`` on the **same** episode
seeds (common random numbers: the seeds come from ``np.random.SeedSequence(seed)``, and every
ordering runs every one of them). The value of an ordering is its mean ``episode_reward`` (for
the lifting task the team's mean per-step reward, the paper's ``V_T``); the per-ordering means of
the task's :meth:`~ppssa_envs.core.task.Task.oracle_outcomes` are ``Ranking.outcomes``.

**Top equivalence class**: the best ordering is the one with the highest mean (the lowest index
on a tie). An ordering is in the top class when the 95% confidence interval of its paired
per-episode difference to the best contains 0 (Student-t interval of the mean difference); one
with the same per-episode rewards as the best is in. :func:`top_equivalence_class` is that
computation as a pure function of the rewards matrix.

Caching: with ``cache_dir`` (every command's default :data:`DEFAULT_CACHE_DIR`), the ranking is
stored as ``oracle-<hash>.npz`` (the arrays) and ``oracle-<hash>.json`` (task, parameters, shapes,
the npz file's SHA-256), where the hash covers the task's name and ``config()``, ``n_episodes``,
``seed``, :data:`FORMAT_VERSION` and :func:`task_fingerprint` (the source of the task's
``source_modules()``: a change to the model invalidates the cache instead of silently reusing
results of the old one). Both are written atomically, the JSON last. On load the JSON's
identity, the checksum, every array's shape and finiteness and the orderings/seeds are verified;
a corrupt or mismatched cache is reported with an :class:`OracleCacheWarning` naming the reason,
recomputed and rewritten, never used.

Confidence intervals use the Student-t quantile (``scipy.stats.t`` when scipy is installed,
otherwise a Cornish-Fisher expansion accurate to about 1e-4 for 10 or more episodes).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.stats import (  # noqa: F401  (re-exported: the oracle's statistics)
    CONFIDENCE, mean_and_ci, mean_ci, paired_difference, t_critical, top_equivalence_class)
from benchmarks.common import (
    as_ordering,
    ordering_to_str,
    params_from_dict,
    to_jsonable,
    write_bytes_atomic,
    write_json_atomic,
)
from ppssa_envs import LiftingParams, all_orderings, encode
from ppssa_envs.core.orderings import encode_array
from ppssa_envs.core.task import Task, make_task
from ppssa_envs.lifting.task import LiftingTask

__all__ = [
    "FORMAT_VERSION",
    "CONFIDENCE",
    "OracleCacheWarning",
    "Ranking",
    "t_critical",
    "mean_ci",
    "paired_difference",
    "top_equivalence_class",
    "episode_seeds",
    "cache_key",
    "task_fingerprint",
    "DEFAULT_CACHE_DIR",
    "add_cache_arguments",
    "cache_dir_from_args",
    "cache_paths",
    "exhaustive_ranking",
]

FORMAT_VERSION = 2  # 2: one layout for every task (task name and per-ordering array names in the JSON)
DEFAULT_CHUNK = 4096
#: where every command (rank, compare, flat, suite, ...) caches the oracle unless told otherwise
DEFAULT_CACHE_DIR = "results/cache"


def add_cache_arguments(parser: Any) -> None:
    """``--cache-dir DIR`` (default :data:`DEFAULT_CACHE_DIR`, shared by every command) and
    ``--no-cache``, as every command that computes the oracle takes them."""
    cache = parser.add_mutually_exclusive_group()
    cache.add_argument("--cache-dir", default=DEFAULT_CACHE_DIR, metavar="DIR",
                       help=f"where the oracle is cached, shared by every command (default {DEFAULT_CACHE_DIR})")
    cache.add_argument("--no-cache", action="store_true", help="neither read nor write the oracle cache")


def cache_dir_from_args(args: Any) -> Path | None:
    """The cache folder chosen by :func:`add_cache_arguments` options (None: ``--no-cache``)."""
    return None if getattr(args, "no_cache", False) else Path(args.cache_dir)


class OracleCacheWarning(UserWarning):
    """A cached oracle was unusable (corrupt, truncated, mismatched) and is being recomputed."""


def episode_seeds(seed: int, n_episodes: int) -> np.ndarray:
    """The ``n_episodes`` common episode seeds derived from ``seed`` (non-negative int64 range)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 2:
        raise ValueError(f"n_episodes must be an integer >= 2 (a confidence interval needs two), got {n_episodes!r}")
    state = np.random.SeedSequence(int(seed)).generate_state(int(n_episodes), dtype=np.uint64)
    return (state >> np.uint64(1)).astype(np.int64)


# --------------------------------------------------------------------------- the ranking
@dataclass
class Ranking:
    """Every ordering's value on common random episodes, with confidence intervals.

    Arrays are indexed like ``orderings`` (``ppssa_envs.all_orderings(n)``, index = ``encode``).

    Attributes:
        orderings: (n!, n) int, top layer first.
        rewards: (n!, n_episodes) per-episode reward (``EpisodeBatch.episode_reward``).
        mean, ci95: (n!,) value of each ordering and the 95% half-width of the mean.
        diff_to_best, diff_ci95: (n!,) mean paired difference to the best and its half-width.
        top_class: (n!,) bool, the top equivalence class.
        outcomes: name -> (n!,) per-ordering mean of the task's
            :meth:`~ppssa_envs.core.task.Task.oracle_outcomes` (for the lifting task
            ``success_rate``, ``failure_rate``, ``mean_tilt``, ``max_tilt``).
        task, behavior_names: the task's name and behaviour names.
        params: the task's ``config()`` without its ``"task"`` entry.
        n_episodes, seed: the common episodes; episode_seeds (n_episodes,) the seeds themselves.
        best_index: index of the best ordering.
        elapsed_s: seconds the evaluation took (when computed, not loaded).
        from_cache: whether this ranking was loaded from a cache.
    """

    orderings: np.ndarray
    rewards: np.ndarray
    mean: np.ndarray
    ci95: np.ndarray
    diff_to_best: np.ndarray
    diff_ci95: np.ndarray
    top_class: np.ndarray
    outcomes: dict[str, np.ndarray] = field(repr=False)
    task: str
    behavior_names: tuple[str, ...]
    params: dict[str, Any]
    n_episodes: int
    seed: int
    episode_seeds: np.ndarray
    best_index: int
    elapsed_s: float | None = None
    from_cache: bool = False
    cache_path: str | None = field(default=None, repr=False)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_arrays(cls, rewards: np.ndarray, outcomes: dict[str, np.ndarray], params: dict[str, Any],
                    n_episodes: int, seed: int, *, task: str, behavior_names: Any, **extra: Any) -> "Ranking":
        """A ranking from its rewards matrix ``(n!, n_episodes)`` and the per-ordering outcome
        means (``name -> (n!,)``)."""
        rewards = np.asarray(rewards, dtype=np.float64)
        top = top_equivalence_class(rewards)
        mean, ci95 = mean_ci(rewards, axis=1)
        names = tuple(behavior_names)
        return cls(
            orderings=np.array(all_orderings(len(names))),
            rewards=rewards,
            mean=mean,
            ci95=ci95,
            diff_to_best=top["diff"],
            diff_ci95=top["diff_ci"],
            top_class=top["mask"],
            outcomes={name: np.asarray(values, dtype=np.float64) for name, values in outcomes.items()},
            task=str(task),
            behavior_names=names,
            params=dict(params),
            n_episodes=int(n_episodes),
            seed=int(seed),
            episode_seeds=episode_seeds(seed, n_episodes),
            best_index=top["best"],
            **extra,
        )

    # ----------------------------------------------------------------- queries
    def index_of(self, ordering: Any) -> int:
        """Row of an ordering given as an index, indices, names or an ``"a>b>c"`` string."""
        if isinstance(ordering, (int, np.integer)) and not isinstance(ordering, bool):
            if not 0 <= ordering < len(self.orderings):
                raise ValueError(f"ordering index {ordering} is out of range [0, {len(self.orderings)})")
            return int(ordering)
        return encode(as_ordering(ordering, self.behavior_names), len(self.behavior_names))

    def value_of(self, ordering: Any) -> float:
        """Mean episode reward of ``ordering``."""
        return float(self.mean[self.index_of(ordering)])

    def ci_of(self, ordering: Any) -> float:
        return float(self.ci95[self.index_of(ordering)])

    def rank_of(self, ordering: Any) -> int:
        """1 + the number of orderings with a strictly higher value (equal values share a rank)."""
        return int((self.mean > self.mean[self.index_of(ordering)]).sum()) + 1

    def in_top_class(self, ordering: Any) -> bool:
        return bool(self.top_class[self.index_of(ordering)])

    def regret_of(self, ordering: Any) -> float:
        """Value of the best ordering minus the value of ``ordering`` (>= 0)."""
        return float(self.mean[self.best_index] - self.mean[self.index_of(ordering)])

    def difference(self, ordering_a: Any, ordering_b: Any) -> tuple[float, float]:
        """Mean paired per-episode difference ``a - b`` and its 95% half-width."""
        return paired_difference(self.rewards[self.index_of(ordering_a)], self.rewards[self.index_of(ordering_b)])

    @property
    def best(self) -> tuple[int, ...]:
        """The best ordering (highest mean; lowest index on ties)."""
        return tuple(int(b) for b in self.orderings[self.best_index])

    @property
    def best_value(self) -> float:
        return float(self.mean[self.best_index])

    @property
    def top_class_size(self) -> int:
        return int(self.top_class.sum())

    def order(self) -> np.ndarray:
        """Row indices sorted by value, best first (stable: lower index first on ties)."""
        return np.argsort(-self.mean, kind="stable")

    def ranks(self) -> np.ndarray:
        """Rank of every row (see :meth:`rank_of`)."""
        return (self.mean[None, :] > self.mean[:, None]).sum(axis=1) + 1

    def top_class_orderings(self) -> list[tuple[int, ...]]:
        return [tuple(int(b) for b in self.orderings[i]) for i in self.order() if self.top_class[i]]

    def lifting_params(self) -> LiftingParams:
        """The :class:`~ppssa_envs.LiftingParams` of a ranking of the lifting task."""
        try:
            return params_from_dict(self.params)
        except (TypeError, ValueError) as error:
            raise ValueError(f"this ranking is of task {self.task!r}, not of the lifting task ({error})") from None

    def label(self, ordering: Any) -> str:
        return self.labels()[self.index_of(ordering)]

    def labels(self) -> list[str]:
        """Every row's ``"a>b>c"`` label, in row order (built once: the ledgers label every episode)."""
        cached = self.__dict__.get("_labels")
        if cached is None or len(cached) != len(self.orderings):
            cached = [ordering_to_str(row, self.behavior_names) for row in self.orderings]
            self.__dict__["_labels"] = cached
        return cached

    def indices_of(self, orderings: np.ndarray) -> np.ndarray:
        """Rows of an ``(N, m)`` array of orderings (behaviour indices), as an ``(N,)`` int64 array."""
        return encode_array(orderings, len(self.behavior_names))


# --------------------------------------------------------------------------- cache
def task_fingerprint(task: Task) -> str:
    """SHA-256 (16 hex digits) of what simulates a task's episodes other than its config: the
    source of ``task.source_modules()`` and of the arbitration and ordering modules, and the
    Gymnasium version. A module whose source cannot be read (a REPL) counts by name only."""
    import importlib
    import inspect

    import gymnasium

    digest = hashlib.sha256(f"gymnasium {gymnasium.__version__}".encode())
    for name in sorted(set(task.source_modules()) | {"ppssa_envs.core.ppssa", "ppssa_envs.core.orderings"}):
        digest.update(name.encode())
        try:
            digest.update(inspect.getsource(importlib.import_module(name)).encode("utf-8"))
        except (OSError, TypeError, ImportError):
            pass
    return digest.hexdigest()[:16]


def _identity(task_name: str, params: dict[str, Any], n_episodes: int, seed: int, simulator: str) -> dict[str, Any]:
    return {"format": FORMAT_VERSION, "task": task_name, "params": params, "n_episodes": int(n_episodes),
            "seed": int(seed), "simulator": simulator}


def cache_key(task_name: str, params: dict[str, Any], n_episodes: int, seed: int, simulator: str) -> str:
    """Hash of everything that determines a ranking: the task's name and parameters, episodes,
    seed, format and the simulator fingerprint (:func:`task_fingerprint`)."""
    payload = json.dumps(_identity(task_name, params, n_episodes, seed, simulator), sort_keys=True,
                         separators=(",", ":"))
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()[:16]


def _task_identity(task: Task) -> tuple[str, dict[str, Any], str]:
    """The task's name, parameters (``config()`` without ``"task"``) and fingerprint."""
    params = {k: v for k, v in to_jsonable(task.config()).items() if k != "task"}
    return task.name, params, task_fingerprint(task)


def cache_paths(cache_dir: str | Path, task: Task, n_episodes: int, seed: int) -> tuple[Path, Path]:
    """``(npz, json)`` paths of the cache entry of ``task``'s ranking on these episodes."""
    name, params, simulator = _task_identity(task)
    stem = f"oracle-{cache_key(name, params, n_episodes, seed, simulator)}"
    directory = Path(cache_dir)
    return directory / f"{stem}.npz", directory / f"{stem}.json"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class _CacheProblem(Exception):
    pass


def _load_cache(npz_path: Path, json_path: Path, task: Task, n_episodes: int, seed: int) -> Ranking:
    """Load and verify the cache entry of ``task``; raise :class:`_CacheProblem` with the reason otherwise."""
    if not json_path.exists() or not npz_path.exists():
        missing = json_path if not json_path.exists() else npz_path
        raise _CacheProblem(f"{missing.name} is missing")
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise _CacheProblem(f"{json_path.name} is not readable JSON ({error})") from None
    if not isinstance(meta, dict):
        raise _CacheProblem(f"{json_path.name} does not hold a JSON object")
    name, params, simulator = _task_identity(task)
    expected = _identity(name, params, n_episodes, seed, simulator)
    for key, value in expected.items():
        if meta.get(key) != value:
            if key == "params" and isinstance(meta.get(key), dict):
                stored = meta[key]
                changed = sorted(k for k in set(stored) | set(value) if stored.get(k) != value.get(k))
                raise _CacheProblem(f"stored parameters differ in {changed}")
            raise _CacheProblem(f"stored {key} is {meta.get(key)!r}, expected {value!r}")
    checksum = meta.get("npz_sha256")
    if not isinstance(checksum, str):
        raise _CacheProblem(f"{json_path.name} has no npz checksum")
    try:
        actual = _sha256(npz_path)
    except OSError as error:
        raise _CacheProblem(f"{npz_path.name} cannot be read ({error})") from None
    if actual != checksum:
        raise _CacheProblem(f"{npz_path.name} does not match its checksum (corrupt or truncated)")
    outcome_names = meta.get("per_ordering")
    if not isinstance(outcome_names, list) or not all(isinstance(n, str) for n in outcome_names):
        raise _CacheProblem(f"{json_path.name} does not list the per-ordering arrays")
    n_behaviors = task.n_behaviors
    n_orderings = len(all_orderings(n_behaviors))
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in data.files}
    except Exception as error:  # zipfile.BadZipFile, ValueError, OSError, EOFError, ...
        raise _CacheProblem(f"{npz_path.name} cannot be loaded ({type(error).__name__}: {error})") from None
    shapes = {"orderings": (n_orderings, n_behaviors), "rewards": (n_orderings, n_episodes),
              "episode_seeds": (n_episodes,), **{name: (n_orderings,) for name in outcome_names}}
    for name, shape in shapes.items():
        if name not in arrays:
            raise _CacheProblem(f"{npz_path.name} lacks the array {name!r}")
        if arrays[name].shape != shape:
            raise _CacheProblem(f"array {name!r} has shape {arrays[name].shape}, expected {shape}")
        if not np.issubdtype(arrays[name].dtype, np.number):
            raise _CacheProblem(f"array {name!r} has dtype {arrays[name].dtype}, expected numbers")
        if not np.isfinite(arrays[name]).all():
            raise _CacheProblem(f"array {name!r} contains NaN or infinite values")
    if not np.array_equal(arrays["orderings"], all_orderings(n_behaviors)):
        raise _CacheProblem(f"stored orderings are not all_orderings({n_behaviors}) in index order")
    if not np.array_equal(arrays["episode_seeds"], episode_seeds(seed, n_episodes)):
        raise _CacheProblem("stored episode seeds differ from the ones the seed gives")
    for name in (n for n in outcome_names if n.endswith("_rate")):
        if ((arrays[name] < 0) | (arrays[name] > 1)).any():
            raise _CacheProblem(f"array {name!r} has values outside [0, 1]")
    return Ranking.from_arrays(
        arrays["rewards"], {name: arrays[name] for name in outcome_names}, params, n_episodes, seed,
        task=task.name, behavior_names=task.behavior_names,
        elapsed_s=meta.get("elapsed_s"), from_cache=True, cache_path=str(npz_path),
    )


def _save_cache(ranking: Ranking, npz_path: Path, json_path: Path, task: Task) -> None:
    import io

    npz_path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez(buffer, orderings=ranking.orderings, rewards=ranking.rewards, episode_seeds=ranking.episode_seeds,
             **ranking.outcomes)
    data = buffer.getvalue()
    write_bytes_atomic(npz_path, data)
    name, params, simulator = _task_identity(task)
    write_json_atomic(json_path, {
        **_identity(name, params, ranking.n_episodes, ranking.seed, simulator),
        "per_ordering": list(ranking.outcomes),
        "npz": npz_path.name,
        "npz_sha256": hashlib.sha256(data).hexdigest(),
        "shapes": {"rewards": list(ranking.rewards.shape), "orderings": list(ranking.orderings.shape)},
        "elapsed_s": ranking.elapsed_s,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })


# --------------------------------------------------------------------------- evaluation
def _chunk(start: int, task: Task, seeds: np.ndarray, chunk: int) -> dict[str, np.ndarray]:
    """Episodes ``start .. start + chunk`` of the (ordering, episode) grid of ``task``, flattened:
    rewards and the task's :meth:`~ppssa_envs.core.task.Task.oracle_outcomes` (a unit of the
    oracle: the same here or on a Ray worker)."""
    orderings = all_orderings(task.n_behaviors)
    total = len(orderings) * len(seeds)
    flat = np.arange(start, min(start + chunk, total))
    batch = task.run(orderings[flat // len(seeds)], seeds[flat % len(seeds)], record="none")
    return {"reward": np.asarray(batch.episode_reward, dtype=np.float64), **task.oracle_outcomes(batch)}


def _grid(function: Any, common: tuple, n_orderings: int, n_episodes: int, chunk: int, progress: bool,
          executor: Any, desc: str) -> dict[str, np.ndarray]:
    """Every chunk of the (ordering, episode) grid through ``executor`` (default: this process),
    assembled into flat arrays ``(n_orderings * n_episodes,)`` per field, in the order of the
    first chunk's fields."""
    from benchmarks.executor import make_executor, raise_for_failures

    total = n_orderings * n_episodes
    starts = list(range(0, total, chunk))
    owned = executor is None
    executor = make_executor("local", progress=progress) if owned else executor
    out: dict[str, np.ndarray] = {}
    finished = []
    with (executor if owned else contextlib.nullcontext(executor)) as running:
        for result in running.run(function, starts, common=common, desc=desc, bar_unit="ep",
                                  weight=lambda start: min(start + chunk, total) - start):
            finished.append(result)
            if result.ok:
                flat = np.arange(result.unit, min(result.unit + chunk, total))
                for name, values in result.value.items():
                    out.setdefault(name, np.empty(total))[flat] = values
    raise_for_failures(finished, "oracle chunks")
    return out


def _evaluate(task: Task, seeds: np.ndarray, chunk: int, progress: bool,
              executor: Any = None) -> tuple[np.ndarray, dict]:
    """Every ordering of ``task`` on every seed: the rewards matrix and the per-ordering means of
    the task's oracle outcomes."""
    n_orderings, n_episodes = len(all_orderings(task.n_behaviors)), len(seeds)
    grid = _grid(_chunk, (task, seeds, chunk), n_orderings, n_episodes, chunk, progress, executor,
                 f"oracle: {n_orderings} orderings")
    shape = (n_orderings, n_episodes)
    rewards = grid.pop("reward").reshape(shape)
    return rewards, {name: values.reshape(shape).mean(axis=1) for name, values in grid.items()}


def exhaustive_ranking(
    params: LiftingParams | None = None,
    n_episodes: int = 500,
    seed: int = 0,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    chunk: int = DEFAULT_CHUNK,
    *,
    task: Task | str | None = None,
    task_kwargs: dict[str, Any] | None = None,
    executor: Any = None,
) -> Ranking:
    """Evaluate every ordering of a task on the same ``n_episodes`` episodes and rank them.

    Args:
        params: shorthand for ``task=LiftingTask(params=params)``.
        n_episodes: common episodes per ordering (>= 2).
        seed: seeds the episode seeds (:func:`episode_seeds`).
        cache_dir: when given, load the ranking from / store it in this folder (see module doc).
        progress: show a tqdm bar.
        chunk: episodes per ``task.run`` call.
        task: a :class:`~ppssa_envs.core.task.Task`, or a registered task name (built with
            ``task_kwargs``); default the lifting task (``params``, or ``LiftingTask(**task_kwargs)``).
        executor: a started :mod:`benchmarks.executor` executor that runs the chunks (e.g. on
            Ray); default: one after another in this process. The ranking does not depend on it.
    """
    if params is not None:
        if task is not None:
            raise ValueError("params= is the lifting task's; pass a task's parameters as task_kwargs")
        if not isinstance(params, LiftingParams):
            raise TypeError(f"params must be a LiftingParams or None, got {type(params).__name__}")
        task = LiftingTask(params=params, **(task_kwargs or {}))
    elif task is None:
        task = LiftingTask(**(task_kwargs or {}))
    elif isinstance(task, str):
        task = make_task(task, **(task_kwargs or {}))
    elif task_kwargs:
        raise ValueError("task_kwargs need a task name, not a task object")
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    seeds = episode_seeds(seed, n_episodes)
    paths = None
    if cache_dir is not None:
        paths = cache_paths(cache_dir, task, n_episodes, seed)
        if paths[0].exists() or paths[1].exists():
            try:
                return _load_cache(*paths, task, n_episodes, seed)
            except _CacheProblem as problem:
                warnings.warn(f"oracle cache {paths[0]} is unusable ({problem}); recomputing it",
                              OracleCacheWarning, stacklevel=2)
    started = time.perf_counter()
    rewards, outcomes = _evaluate(task, seeds, int(chunk), progress, executor)
    ranking = Ranking.from_arrays(rewards, outcomes, _task_identity(task)[1], n_episodes, seed,
                                  task=task.name, behavior_names=task.behavior_names,
                                  elapsed_s=time.perf_counter() - started)
    if paths is not None:
        _save_cache(ranking, *paths, task=task)
        ranking.cache_path = str(paths[0])
    return ranking

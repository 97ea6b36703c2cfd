"""The exhaustive ranking of every ordering of a task (the lifting task by default): the oracle.

Any registered task works (``exhaustive_ranking(task="lunar_lander")``, or a task object such as
a :class:`ppssa_envs.core.behavior_task.BehaviorTask`): its ``n!`` orderings run through ``task.run``
on the same episode seeds, the value is the batch's ``episode_reward``, and the per-ordering
means of the task's per-episode outcomes land in ``Ranking.outcomes``. Its cache key covers
``task.config()`` and :func:`task_fingerprint` in place of the lifting parameters and simulator
fingerprint; the lifting task's keys and files are what they always were.

:func:`exhaustive_ranking` evaluates all ``5! = 120`` orderings on the **same** random episodes
(common random numbers: the episode seeds come from ``np.random.SeedSequence(seed)`` and every
ordering runs every one of them; :func:`ppssa_envs.lifting.simulator.sample_episodes` makes an episode
seed name the same object and starting heights whatever else is in the batch). The value of an
ordering is its mean episode reward, the team's mean per-step reward (the paper's ``V_T``).

**Top equivalence class** (docs/design.md §3): the best ordering is the one with the highest mean
(the lowest index on a tie). An ordering is in the top class when the 95% confidence interval
of its paired per-episode difference to the best contains 0 (Student-t interval of the mean
difference). An ordering with the same per-episode rewards as the best (difference identically
0, interval of width 0) is in. :func:`top_equivalence_class` is that computation as a pure
function of the rewards matrix.

Caching: with ``cache_dir``, the ranking is stored as ``oracle-<hash>.npz`` (the arrays) and
``oracle-<hash>.json`` (parameters, shapes, the npz file's SHA-256), where the hash covers the
task parameters, ``n_episodes``, ``seed``, :data:`FORMAT_VERSION` and a fingerprint of the
simulator's source (:func:`simulator_fingerprint`: a change to the lifting model invalidates the
cache instead of silently reusing results of the old model). Both are written atomically,
the JSON last. On load the JSON's parameters, the file checksum, every array's shape and
finiteness and the orderings/seeds are verified; a corrupt or mismatched cache is reported with
an :class:`OracleCacheWarning` naming the reason, recomputed and rewritten, never used.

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
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.stats import (  # noqa: F401  (re-exported: the oracle's statistics)
    CONFIDENCE, mean_and_ci, mean_ci, paired_difference, t_critical, top_equivalence_class)
from benchmarks.common import (
    as_ordering,
    ordering_to_str,
    params_from_dict,
    params_to_dict,
    to_jsonable,
    write_bytes_atomic,
    write_json_atomic,
)
from ppssa_envs import BEHAVIOR_NAMES, LiftingParams, all_orderings, encode
from ppssa_envs.lifting import simulator as lifting_task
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
    "simulator_fingerprint",
    "task_fingerprint",
    "cache_paths",
    "exhaustive_ranking",
]

FORMAT_VERSION = 1
DEFAULT_CHUNK = 4096
N_BEHAVIORS = len(BEHAVIOR_NAMES)

#: per-ordering arrays stored in the cache next to ``rewards`` (120, n_episodes)
_PER_ORDERING = ("success_rate", "failure_rate", "mean_tilt", "max_tilt")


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

    Arrays are indexed like ``orderings`` (``ppssa_envs.all_orderings(5)``, index = ``encode``).

    Attributes:
        orderings: (120, 5) int, top layer first.
        rewards: (120, n_episodes) per-episode team mean per-step reward.
        mean, ci95: (120,) value of each ordering and the 95% half-width of the mean.
        diff_to_best, diff_ci95: (120,) mean paired difference to the best and its half-width.
        top_class: (120,) bool, the top equivalence class.
        success_rate, failure_rate: (120,) fraction of episodes that succeeded / slipped.
        mean_tilt: (120,) mean over episodes of the episode's mean tilt (degrees).
        max_tilt: (120,) mean over episodes of the episode's maximum tilt (degrees).
        params: the task parameters as a dict (:func:`benchmarks.common.params_to_dict`).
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
    success_rate: np.ndarray
    failure_rate: np.ndarray
    mean_tilt: np.ndarray
    max_tilt: np.ndarray
    params: dict[str, Any]
    n_episodes: int
    seed: int
    episode_seeds: np.ndarray
    best_index: int
    elapsed_s: float | None = None
    from_cache: bool = False
    cache_path: str | None = field(default=None, repr=False)
    task: str = "lifting"
    behavior_names: tuple[str, ...] = BEHAVIOR_NAMES
    outcomes: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_arrays(cls, rewards: np.ndarray, per_ordering: dict[str, np.ndarray], params: dict[str, Any],
                    n_episodes: int, seed: int, **extra: Any) -> "Ranking":
        """A ranking from its rewards matrix. For the lifting task ``per_ordering`` holds the four
        lifting arrays; for another task (``task=``, ``behavior_names=`` in ``extra``) it holds
        the task's per-ordering outcome means (kept in :attr:`outcomes`; ``success_rate`` /
        ``failure_rate`` are taken from ``success_rate`` / ``failed_rate`` when present, the
        lifting-only tilt arrays are NaN)."""
        rewards = np.asarray(rewards, dtype=np.float64)
        top = top_equivalence_class(rewards)
        mean, ci95 = mean_ci(rewards, axis=1)
        names = tuple(extra.get("behavior_names", BEHAVIOR_NAMES))
        if extra.get("task", "lifting") != "lifting":
            nan = np.full(rewards.shape[0], np.nan)
            outcomes = {name: np.asarray(values, dtype=np.float64) for name, values in per_ordering.items()}
            extra["outcomes"] = outcomes
            per_ordering = {"success_rate": outcomes.get("success_rate", nan),
                            "failure_rate": outcomes.get("failed_rate", nan), "mean_tilt": nan, "max_tilt": nan}
        return cls(
            orderings=np.array(all_orderings(len(names))),
            rewards=rewards,
            mean=mean,
            ci95=ci95,
            diff_to_best=top["diff"],
            diff_ci95=top["diff_ci"],
            top_class=top["mask"],
            **{name: np.asarray(per_ordering[name], dtype=np.float64) for name in _PER_ORDERING},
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
        if self.task != "lifting":
            raise ValueError(f"this ranking is of task {self.task!r}, not of the lifting task")
        return params_from_dict(self.params)

    def label(self, ordering: Any) -> str:
        return ordering_to_str(self.orderings[self.index_of(ordering)], self.behavior_names)


# --------------------------------------------------------------------------- cache
_SIMULATOR_MODULES = ("ppssa_envs.lifting.simulator", "ppssa_envs.lifting.model", "ppssa_envs.core.ppssa", "ppssa_envs.core.orderings", "ppssa_envs.core.seeding")


@lru_cache(maxsize=1)
def simulator_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the source of the modules that simulate an episode.

    Read once per process, so that it describes the code that was imported.
    """
    import importlib
    import inspect

    digest = hashlib.sha256()
    for name in _SIMULATOR_MODULES:
        digest.update(name.encode())
        digest.update(inspect.getsource(importlib.import_module(name)).encode("utf-8"))
    return digest.hexdigest()[:16]


def task_fingerprint(task: Any) -> str:
    """SHA-256 (16 hex digits) of what simulates a task's episodes other than its config: the
    source of ``task.source_modules()`` (default: the module of the task's class) and the
    Gymnasium version. A module whose source cannot be read (a REPL) counts by name only."""
    import importlib
    import inspect

    import gymnasium

    modules = task.source_modules() if hasattr(task, "source_modules") else (type(task).__module__,)
    digest = hashlib.sha256(f"gymnasium {gymnasium.__version__}".encode())
    for name in sorted(set(modules) | {"ppssa_envs.core.ppssa", "ppssa_envs.core.orderings"}):
        digest.update(name.encode())
        try:
            digest.update(inspect.getsource(importlib.import_module(name)).encode("utf-8"))
        except (OSError, TypeError, ImportError):
            pass
    return digest.hexdigest()[:16]


def _identity(params: dict[str, Any], n_episodes: int, seed: int, simulator: str | None) -> dict[str, Any]:
    return {"format": FORMAT_VERSION, "params": params, "n_episodes": int(n_episodes), "seed": int(seed),
            "simulator": simulator_fingerprint() if simulator is None else simulator}


def cache_key(params: dict[str, Any], n_episodes: int, seed: int, simulator: str | None = None) -> str:
    """Hash of everything that determines a ranking: parameters, episodes, seed, format and the
    simulator fingerprint (the current one when ``simulator`` is None)."""
    payload = json.dumps(_identity(params, n_episodes, seed, simulator), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()[:16]


def cache_paths(cache_dir: str | Path, params: dict[str, Any], n_episodes: int, seed: int,
                simulator: str | None = None) -> tuple[Path, Path]:
    """``(npz, json)`` paths of the cache entry for this configuration (the current lifting
    simulator when ``simulator`` is None; another task passes :func:`task_fingerprint`)."""
    stem = f"oracle-{cache_key(params, n_episodes, seed, simulator)}"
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


def _load_cache(npz_path: Path, json_path: Path, params: dict[str, Any], n_episodes: int, seed: int,
                task: Any = None) -> Ranking:
    """Load and verify a cache entry; raise :class:`_CacheProblem` with the reason otherwise.

    ``task``: None for the lifting task, else the task object the entry must belong to."""
    if not json_path.exists() or not npz_path.exists():
        missing = json_path if not json_path.exists() else npz_path
        raise _CacheProblem(f"{missing.name} is missing")
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise _CacheProblem(f"{json_path.name} is not readable JSON ({error})") from None
    if not isinstance(meta, dict):
        raise _CacheProblem(f"{json_path.name} does not hold a JSON object")
    expected = _identity(params, n_episodes, seed, None if task is None else task_fingerprint(task))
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
    n_behaviors = N_BEHAVIORS if task is None else task.n_behaviors
    per_ordering_names = _PER_ORDERING
    if task is not None:
        per_ordering_names = meta.get("per_ordering")
        if not isinstance(per_ordering_names, list) or not all(isinstance(n, str) for n in per_ordering_names):
            raise _CacheProblem(f"{json_path.name} does not list the per-ordering arrays")
    n_orderings = len(all_orderings(n_behaviors))
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in data.files}
    except Exception as error:  # zipfile.BadZipFile, ValueError, OSError, EOFError, ...
        raise _CacheProblem(f"{npz_path.name} cannot be loaded ({type(error).__name__}: {error})") from None
    shapes = {"orderings": (n_orderings, n_behaviors), "rewards": (n_orderings, n_episodes),
              "episode_seeds": (n_episodes,), **{name: (n_orderings,) for name in per_ordering_names}}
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
    for name in ("success_rate", "failure_rate") if task is None else [n for n in per_ordering_names if n.endswith("_rate")]:
        if ((arrays[name] < 0) | (arrays[name] > 1)).any():
            raise _CacheProblem(f"array {name!r} has values outside [0, 1]")
    extra = {} if task is None else {"task": task.name, "behavior_names": tuple(task.behavior_names)}
    return Ranking.from_arrays(
        arrays["rewards"], {name: arrays[name] for name in per_ordering_names}, params, n_episodes, seed,
        elapsed_s=meta.get("elapsed_s"), from_cache=True, cache_path=str(npz_path), **extra,
    )


def _save_cache(ranking: Ranking, npz_path: Path, json_path: Path, task: Any = None) -> None:
    import io

    npz_path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    per_ordering = ({name: getattr(ranking, name) for name in _PER_ORDERING} if task is None
                    else dict(ranking.outcomes))
    np.savez(buffer, orderings=ranking.orderings, rewards=ranking.rewards, episode_seeds=ranking.episode_seeds,
             **per_ordering)
    data = buffer.getvalue()
    write_bytes_atomic(npz_path, data)
    extra = {} if task is None else {"task": task.name, "per_ordering": list(per_ordering)}
    write_json_atomic(json_path, {
        **_identity(ranking.params, ranking.n_episodes, ranking.seed,
                    None if task is None else task_fingerprint(task)),
        **extra,
        "npz": npz_path.name,
        "npz_sha256": hashlib.sha256(data).hexdigest(),
        "shapes": {"rewards": list(ranking.rewards.shape), "orderings": list(ranking.orderings.shape)},
        "elapsed_s": ranking.elapsed_s,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })


# --------------------------------------------------------------------------- evaluation
def _lifting_chunk(start: int, params: LiftingParams, seeds: np.ndarray, chunk: int) -> dict[str, np.ndarray]:
    """Episodes ``start .. start + chunk`` of the (ordering, episode) grid, flattened: rewards and
    per-episode outcomes (a unit of the oracle: the same here or on a Ray worker)."""
    orderings = all_orderings(N_BEHAVIORS)
    total = len(orderings) * len(seeds)
    flat = np.arange(start, min(start + chunk, total))
    trace = lifting_task.simulate(orderings[flat // len(seeds)], seeds[flat % len(seeds)], params, record="none")
    return {"reward": trace.episode_reward, "success": trace.success, "failed": trace.failed,
            "mean_tilt": trace.mean_tilt, "max_tilt": trace.max_tilt}


def _grid(function: Any, common: tuple, n_orderings: int, n_episodes: int, chunk: int, progress: bool,
          executor: Any, desc: str) -> dict[str, np.ndarray]:
    """Every chunk of the (ordering, episode) grid through ``executor`` (default: this process),
    assembled into flat arrays ``(n_orderings * n_episodes,)`` per field."""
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


def _evaluate(params: LiftingParams, seeds: np.ndarray, chunk: int, progress: bool,
              executor: Any = None) -> tuple[np.ndarray, dict]:
    n_orderings, n_episodes = len(all_orderings(N_BEHAVIORS)), len(seeds)
    grid = _grid(_lifting_chunk, (params, seeds, chunk), n_orderings, n_episodes, chunk, progress, executor,
                 "oracle: 120 orderings")
    shape = (n_orderings, n_episodes)
    per_ordering = {
        "success_rate": grid["success"].reshape(shape).mean(axis=1),
        "failure_rate": grid["failed"].reshape(shape).mean(axis=1),
        "mean_tilt": grid["mean_tilt"].reshape(shape).mean(axis=1),
        "max_tilt": grid["max_tilt"].reshape(shape).mean(axis=1),
    }
    return grid["reward"].reshape(shape), per_ordering


def _task_chunk(start: int, task: Any, seeds: np.ndarray, chunk: int) -> dict[str, np.ndarray]:
    """One chunk of the (ordering, episode) grid of ``task``: rewards, the numeric and boolean
    per-episode outcomes (``<key>_rate`` / ``mean_<key>``) and the steps run (``mean_steps``)."""
    orderings = all_orderings(task.n_behaviors)
    total = len(orderings) * len(seeds)
    flat = np.arange(start, min(start + chunk, total))
    batch = task.run(orderings[flat // len(seeds)], seeds[flat % len(seeds)], record="none")
    values = {"reward": np.asarray(batch.episode_reward, dtype=np.float64)}
    for key, value in batch.outcome.items():
        value = np.asarray(value)
        if value.shape == (len(flat),) and (value.dtype == bool or np.issubdtype(value.dtype, np.number)):
            values[f"{key}_rate" if value.dtype == bool else f"mean_{key}"] = value.astype(np.float64)
    values["mean_steps"] = np.asarray(batch.n_steps, dtype=np.float64)
    return values


def _evaluate_task(task: Any, seeds: np.ndarray, chunk: int, progress: bool,
                   executor: Any = None) -> tuple[np.ndarray, dict]:
    """Every ordering of ``task`` on every seed: the rewards matrix and the per-ordering means of
    the task's per-episode outcomes (``<key>_rate`` for a boolean outcome, ``mean_<key>``
    otherwise) and of the steps run (``mean_steps``)."""
    n_orderings, n_episodes = len(all_orderings(task.n_behaviors)), len(seeds)
    grid = _grid(_task_chunk, (task, seeds, chunk), n_orderings, n_episodes, chunk, progress, executor,
                 f"oracle: {n_orderings} orderings")
    shape = (n_orderings, n_episodes)
    rewards = grid.pop("reward").reshape(shape)
    return rewards, {name: values.reshape(shape).mean(axis=1) for name, values in grid.items()}


def _task_ranking(task: Any, n_episodes: int, seed: int, cache_dir: str | Path | None, progress: bool,
                  chunk: int, executor: Any = None) -> Ranking:
    seeds = episode_seeds(seed, n_episodes)
    params_dict = to_jsonable(task.config())
    simulator = task_fingerprint(task)
    extra = {"task": task.name, "behavior_names": tuple(task.behavior_names)}
    paths = None
    if cache_dir is not None:
        paths = cache_paths(cache_dir, params_dict, n_episodes, seed, simulator)
        if paths[0].exists() or paths[1].exists():
            try:
                return _load_cache(*paths, params_dict, n_episodes, seed, task=task)
            except _CacheProblem as problem:
                warnings.warn(f"oracle cache {paths[0]} is unusable ({problem}); recomputing it",
                              OracleCacheWarning, stacklevel=3)
    started = time.perf_counter()
    rewards, per_ordering = _evaluate_task(task, seeds, int(chunk), progress, executor)
    ranking = Ranking.from_arrays(rewards, per_ordering, params_dict, n_episodes, seed,
                                  elapsed_s=time.perf_counter() - started, **extra)
    if paths is not None:
        _save_cache(ranking, *paths, task=task)
        ranking.cache_path = str(paths[0])
    return ranking


def exhaustive_ranking(
    params: LiftingParams | None = None,
    n_episodes: int = 500,
    seed: int = 0,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    chunk: int = DEFAULT_CHUNK,
    *,
    task: Any = None,
    task_kwargs: dict[str, Any] | None = None,
    executor: Any = None,
) -> Ranking:
    """Evaluate every ordering on the same ``n_episodes`` episodes and rank them.

    Args:
        params: lifting-task parameters (``LiftingParams()`` when None).
        n_episodes: common episodes per ordering (>= 2).
        seed: seeds the episode seeds (:func:`episode_seeds`).
        cache_dir: when given, load the ranking from / store it in this folder (see module doc).
        progress: show a tqdm bar.
        chunk: episodes per :func:`ppssa_envs.lifting.simulator.simulate` (or ``task.run``) call.
        task: None or ``"lifting"`` for the lifting task (with ``params``); otherwise a registered
            task name (built with ``task_kwargs``) or a :class:`~ppssa_envs.core.task.Task` object.
            Its value is ``task.run(...).episode_reward``, its cache key covers ``task.config()``
            and :func:`task_fingerprint`; per-ordering outcome means are in ``Ranking.outcomes``.
        executor: a started :mod:`benchmarks.executor` executor that runs the chunks (e.g. on
            Ray); default: one after another in this process. The ranking does not depend on it.
    """
    if task is not None and not (task == "lifting" if isinstance(task, str) else False):
        if params is not None:
            raise ValueError("params= is the lifting task's; pass a task's parameters as task_kwargs")
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
        if isinstance(task, str):
            from ppssa_envs.core.task import make_task

            task = make_task(task, **(task_kwargs or {}))
        elif task_kwargs:
            raise ValueError("task_kwargs need a task name, not a task object")
        if isinstance(task, LiftingTask):
            params = task.params
        else:
            return _task_ranking(task, n_episodes, seed, cache_dir, progress, chunk, executor)
    elif task_kwargs:
        params = (LiftingParams() if params is None else params).replace(**task_kwargs)
    params = LiftingParams() if params is None else params
    if not isinstance(params, LiftingParams):
        raise TypeError(f"params must be a LiftingParams or None, got {type(params).__name__}")
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    seeds = episode_seeds(seed, n_episodes)
    params_dict = params_to_dict(params)

    paths = None
    if cache_dir is not None:
        paths = cache_paths(cache_dir, params_dict, n_episodes, seed)
        if paths[0].exists() or paths[1].exists():
            try:
                return _load_cache(*paths, params_dict, n_episodes, seed)
            except _CacheProblem as problem:
                warnings.warn(
                    f"oracle cache {paths[0]} is unusable ({problem}); recomputing it",
                    OracleCacheWarning, stacklevel=2,
                )

    started = time.perf_counter()
    rewards, per_ordering = _evaluate(params, seeds, int(chunk), progress, executor)
    ranking = Ranking.from_arrays(rewards, per_ordering, params_dict, n_episodes, seed,
                                  elapsed_s=time.perf_counter() - started)
    if paths is not None:
        _save_cache(ranking, *paths)
        ranking.cache_path = str(paths[0])
    return ranking

"""Compare every method at equal budgets of lifting episodes (``docs/baselines.md``).

How many lifting episodes does each method need to find a good hierarchy, and how good is what
it finds? ZO and FO (the paper's learners, default options) see the per-step trace; every
baseline — the plain bandits (``random``, ``egreedy``, ``ucb1``, ``thompson``), Stable-Baselines3
(``ppo``, ``a2c``, ``dqn``) and Optuna's TPE (``optuna``) — sees only the episode reward.

Protocol: every method runs ``--seeds`` independent learning runs (seed index ``s``) under the same
task parameters (the :class:`~ppssa_envs.LiftingParams` defaults, δz = 0.2, unless overridden),
and run ``s`` of every method plays the same episodes (:func:`ppssa_learners.common.loop.episode_seed_table`
row ``s``). One run of length ``max(--budgets)`` per (method, seed) serves every budget: the
metrics at budget ``b`` are read from its first ``b`` episodes — honest because none of these
learners knows its budget, except DQN, whose ε schedule spans a fraction of ``total_timesteps``:
DQN gets one run per budget (``run_budget`` in ``runs.csv``). Runs are batched: ``--batch``
(method, seed) runs at a time learn in lockstep with one batch-core call per episode index (SB3
runs too, see :class:`ppssa_learners.baselines.sb3_baselines.SB3Learner`); a run's results do not depend on
which runs share its batch. Every chosen and greedy ordering is scored by its true value from the
exhaustive ranking (:func:`benchmarks.oracle.exhaustive_ranking`, cached under ``--cache-dir``; a
corrupt or mismatched cache is detected and recomputed).

Metrics, per method and budget ``b`` (over seeds):

* **performance**: the mean episode reward over the last 10% of the ``b`` episodes (at least one),
  exploration included, mean over seeds ± 95% Student-t half-width;
* **simple regret**: best ordering's value minus the true value of the greedy ordering after
  episode ``b``; mean over seeds with a 95% percentile-bootstrap interval (9999 resamples, seeded);
* **in top class**: the share of seeds whose final greedy ordering is in the top equivalence class;
* **episodes to 95%**: with ``V_rand`` the mean value of all orderings (a uniformly random
  ordering's expected value) and ``V*`` the best value, a run *reaches* 95% at the first episode
  ``e`` whose greedy ordering has ``(V(greedy) - V_rand) / (V* - V_rand) >= 0.95`` (95% of the way
  from random to the best; values can be negative, so "95% of V*" alone would be meaningless).
  Reported: the median over seeds (runs that do not reach it within ``b`` count as later than
  ``b``, so the median is "> b" when half of them do not) and the share that reach it;
* **... and stay**: the same, but the first episode from which the greedy ordering stays above
  that threshold up to episode ``b`` (a lucky greedy ordering that is later dropped does not count);
* **wall s/run**: seconds per run up to episode ``b``: the learner's own computing time
  (propose, learn, greedy) plus its share of the batched simulation.

Writes to ``--out``: ``runs.csv`` (one row per method, seed, run budget and episode: the chosen
ordering, its reward, the greedy ordering after the episode and the greedy ordering's true value),
``progress.jsonl`` (the ledger: the configuration, then one line per finished run), ``summary.json``,
``table.md``, ``regret.png`` and ``learning_curves.png``. Rows are appended per finished run and
the ledger after them, so an interrupted comparison continues with ``--resume`` (same options)
without redoing finished runs; the final ``runs.csv`` is written in a fixed order and is
identical to an uninterrupted run's.

Where the runs are computed: ``--executor local`` (default) runs the batches one after another in
this process; ``--executor ray`` runs each batch as a Ray task on a local Ray instance or on the
cluster at ``--ray-address`` / ``RAY_ADDRESS`` (:mod:`benchmarks.executor`, ``docs/ray.md``). Batches
are written as they finish, in any order, and the final files are sorted, so ``runs.csv`` is
byte-identical for both executors; with Ray, the batches (at most ``--batch`` runs, each mixing the
methods) come in rounds of one per worker. A batch whose worker dies is retried, then reported; the
other batches are recorded and ``--resume`` redoes only the failed ones. ``summary.json`` records the
executor, its workers and the wall time under ``execution``. ``--optuna-storage`` keeps every optuna
run's study in an Optuna storage (one study per run, started afresh when the run is redone).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import (BenchmarkError, add_params_arguments, is_wall_time_table, machine_info,
                               parse_task_arg, nonnegative_int, params_from_args, params_to_dict, positive_int, prepare_out_dir,
                               write_bytes_atomic, write_json_atomic, write_text_atomic)
from benchmarks.executor import add_executor_arguments, balanced_batches, make_executor, raise_for_failures
from benchmarks.oracle import Ranking, exhaustive_ranking
from benchmarks.stats import mean_and_ci
from ppssa_envs import LiftingParams, all_orderings
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.core.task import TASKS, make_task, unknown_task_message
from ppssa_envs.lifting.task import LiftingTask
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.common.registry import EXTRA_INSTALL

HELP = "compare ZO/FO with plain bandits, SB3 (PPO, A2C, DQN) and Optuna at equal budgets of lifting episodes"


def known_methods() -> list[str]:
    """Every registered learner, in the registry's order (:func:`ppssa_learners.available`)."""
    return ppssa_learners.available()


def trace_methods(methods: Sequence[str]) -> list[str]:
    """The methods that read the trace (the paper's and this project's own learners)."""
    return [m for m in methods if ppssa_learners.spec(m).uses_trace]


DEFAULT_BUDGETS = (50, 200, 1000)
RUNS_FIELDS = ("method", "seed", "run_budget", "episode", "ordering", "reward", "greedy", "greedy_value")
RUNS_HEADER = ",".join(RUNS_FIELDS) + "\n"
LEDGER = "progress.jsonl"
FORMAT_VERSION = 1
REACH_FRACTION = 0.95
LAST_FRACTION = 0.10
N_BOOTSTRAP = 9999


# --------------------------------------------------------------------------- configuration
@dataclass
class CompareConfig:
    """Everything a comparison depends on (and what only steers how it runs)."""

    methods: tuple[str, ...] = field(default_factory=lambda: tuple(known_methods()))
    budgets: tuple[int, ...] = DEFAULT_BUDGETS
    seeds: int = 20
    sb3_seeds: int | None = None  # None: as many as ``seeds``
    seed: int = 0
    oracle_episodes: int = 500
    params: LiftingParams = field(default_factory=LiftingParams)
    task: str = "lifting"  # a registered task; other than lifting, built with task_kwargs
    task_kwargs: dict[str, Any] = field(default_factory=dict)
    out: str | os.PathLike = "results/compare"
    cache_dir: str | os.PathLike | None = "results/cache"
    resume: bool = False
    batch: int = 40
    progress: bool = True
    executor: str = "local"  # where the runs are computed (benchmarks.executor); not in identity()
    ray_address: str | None = None  # None: RAY_ADDRESS, else a local Ray instance
    ray_workers: int | None = None  # None: every CPU
    ray_retries: int = 2
    optuna_storage: str | None = None  # where the optuna runs keep their studies; not in identity()

    def __post_init__(self) -> None:
        self.methods = tuple(parse_methods(",".join(self.methods)) if not isinstance(self.methods, str)
                             else parse_methods(self.methods))
        self.budgets = parse_budgets(self.budgets)
        for name in ("seeds", "batch"):
            _require_positive(name, getattr(self, name))
        if self.sb3_seeds is not None:
            _require_positive("sb3_seeds", self.sb3_seeds)
        _require_positive("oracle_episodes", self.oracle_episodes, minimum=2)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise BenchmarkError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.task != "lifting" and self.params != LiftingParams():
            raise BenchmarkError(f"lifting parameters apply to the lifting task, not to {self.task!r}; "
                                 "use --task-arg NAME=VALUE")
        if self.task not in TASKS:
            raise BenchmarkError(unknown_task_message(self.task))

    def make_task(self):
        """The task the comparison runs (built once per call)."""
        if self.task == "lifting":
            return LiftingTask(params=self.params)
        try:
            return make_task(self.task, **self.task_kwargs)
        except ImportError as error:
            raise BenchmarkError(str(error)) from error
        except (TypeError, ValueError) as error:
            raise BenchmarkError(f"invalid arguments for task {self.task!r}: {error}") from error

    def n_seeds(self, method: str) -> int:
        if ppssa_learners.spec(method).group == "sb3" and self.sb3_seeds is not None:
            return self.sb3_seeds
        return self.seeds

    def identity(self) -> dict[str, Any]:
        """What determines the results: a resumed run must have the same."""
        return {"format": FORMAT_VERSION, "methods": list(self.methods), "budgets": list(self.budgets),
                "seeds": self.seeds, "sb3_seeds": self.sb3_seeds, "seed": int(self.seed),
                "oracle_episodes": self.oracle_episodes, "params": params_to_dict(self.params),
                **({} if self.task == "lifting" else {"task": self.task, "task_kwargs": dict(self.task_kwargs)})}


def _require_positive(name: str, value: Any, minimum: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise BenchmarkError(f"{name} must be an integer >= {minimum}, got {value!r}")


def parse_methods(text: str) -> list[str]:
    """``"zo,ucb1"`` (or ``"all"``) -> method names in the canonical order; unknown names list the known."""
    known = known_methods()
    names = [part.strip().lower() for part in str(text).split(",") if part.strip()]
    if not names:
        raise BenchmarkError(f"no method given; known methods: {', '.join(known)}")
    if "all" in names:
        return known
    unknown = [n for n in names if n not in known]
    if unknown:
        raise BenchmarkError(f"unknown method(s) {', '.join(unknown)}; known methods: {', '.join(known)}")
    return [n for n in known if n in names]


def parse_budgets(values: Any) -> tuple[int, ...]:
    """Budgets (episodes) as sorted unique positive integers; ``"50,200"`` or a sequence."""
    items = values.split(",") if isinstance(values, str) else list(values)
    budgets = []
    for item in items:
        try:
            if isinstance(item, str):
                item = item.strip()
                budget = int(item)
            elif isinstance(item, (int, np.integer)) and not isinstance(item, bool):
                budget = int(item)
            else:
                raise ValueError
        except ValueError:
            raise BenchmarkError(f"budgets must be positive integers (episodes), got {item!r}") from None
        if budget <= 0:
            raise BenchmarkError(f"budgets must be positive integers (episodes), got {budget}")
        budgets.append(budget)
    if not budgets:
        raise BenchmarkError("no budget given")
    return tuple(sorted(set(budgets)))


def _cli(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def convert(text: str) -> Any:
        try:
            return parse(text)
        except BenchmarkError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    convert.__name__ = parse.__name__
    return convert


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", type=_cli(parse_methods), default=known_methods(), metavar="M,M,...",
                        help=f"methods to compare, comma-separated, or 'all' (default all: {', '.join(known_methods())})")
    parser.add_argument("--budgets", type=_cli(parse_budgets), default=None, metavar="B,B,...",
                        help="budgets in episodes, comma-separated (default 50,200,1000; other tasks than "
                             "lifting: 50,200)")
    parser.add_argument("--seeds", type=positive_int, default=None,
                        help="learning runs per method (default 20; other tasks: 5)")
    parser.add_argument("--sb3-seeds", type=positive_int, default=None,
                        help="learning runs for ppo, a2c and dqn (default: as --seeds)")
    parser.add_argument("--seed", type=nonnegative_int, default=0,
                        help="seed of the episodes, the learners and the oracle's episodes (default 0)")
    parser.add_argument("--out", default="results/compare", help="output folder (default results/compare)")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted comparison in --out (same options) without redoing finished runs")
    parser.add_argument("--oracle-episodes", type=positive_int, default=None,
                        help="episodes per ordering of the exhaustive ranking, the oracle (default 500; other "
                             "tasks: 100)")
    parser.add_argument("--cache-dir", default="results/cache", help="where the oracle is cached (default results/cache)")
    parser.add_argument("--batch", type=positive_int, default=40,
                        help="(method, seed) runs learning in lockstep per batch (default 40); "
                             "results do not depend on it")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--task", default="lifting",
                        help="a registered task (default lifting; e.g. lunar_lander, with the box2d extra)")
    parser.add_argument("--task-arg", action="append", type=parse_task_arg, default=[], metavar="NAME=VALUE",
                        help="a keyword argument of a task other than lifting, VALUE as JSON (repeatable)")
    parser.add_argument("--optuna-storage", default=None, metavar="URL",
                        help="keep the optuna runs' studies in this Optuna storage: sqlite:///FILE.db or a journal "
                             "file path (one study per run, named compare-<options hash>/optuna/<seed>/<budget>, "
                             "started afresh on a rerun; results do not depend on it)")
    add_params_arguments(parser)
    add_executor_arguments(parser)


#: the defaults of a task other than lifting, whose episodes cost far more: minutes here
OTHER_TASK_DEFAULTS = {"budgets": (50, 200), "seeds": 5, "oracle_episodes": 100}


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    defaults = ({"budgets": DEFAULT_BUDGETS, "seeds": 20, "oracle_episodes": 500} if args.task == "lifting"
                else OTHER_TASK_DEFAULTS)
    chosen = {k: (defaults[k] if getattr(args, k) is None else getattr(args, k)) for k in defaults}
    return CompareConfig(methods=tuple(args.methods), budgets=tuple(chosen["budgets"]), seeds=chosen["seeds"],
                         sb3_seeds=args.sb3_seeds, seed=args.seed, oracle_episodes=chosen["oracle_episodes"],
                         params=params_from_args(args), task=args.task, task_kwargs=dict(args.task_arg),
                         out=args.out, cache_dir=args.cache_dir,
                         resume=args.resume, batch=args.batch, progress=not args.no_progress,
                         executor=args.executor, ray_address=args.ray_address, ray_workers=args.ray_workers,
                         ray_retries=args.ray_retries, optuna_storage=args.optuna_storage)


def main(args: argparse.Namespace) -> int:
    summary = run_compare(config_from_args(args))
    print(summary["text"])
    return 0


# --------------------------------------------------------------------------- runs
@dataclass(frozen=True, order=True)
class Unit:
    """One learning run: a method, a seed index and the budget it was given."""

    method: str
    seed: int
    run_budget: int

    @property
    def key(self) -> tuple[str, int, int]:
        return self.method, self.seed, self.run_budget


def plan_units(config: CompareConfig) -> list[Unit]:
    """Every run of the comparison, in the canonical order of ``runs.csv``."""
    units = []
    for method in config.methods:
        run_budgets = config.budgets if ppssa_learners.spec(method).budget_dependent else (max(config.budgets),)
        for s in range(config.n_seeds(method)):
            units += [Unit(method, s, b) for b in run_budgets]
    return units


def learner_seed(seed: int, method: str, index: int) -> int:
    """The learner's seed of run ``index`` of ``method``: independent of the other methods chosen."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(method.encode()), int(index)]).generate_state(1)[0])


def check_extras(methods: Sequence[str]) -> None:
    """Import what the chosen methods need; a :class:`BenchmarkError` says which pip install brings it."""
    groups = {ppssa_learners.spec(m).extra for m in methods} - {None}
    for group in sorted(groups):
        try:
            if group == "sb3":
                from ppssa_learners.baselines.sb3_baselines import require_sb3

                require_sb3()
            else:
                from ppssa_learners.baselines.optuna_search import require_optuna

                require_optuna()
        except ImportError as error:
            users = ", ".join(m for m in methods if ppssa_learners.spec(m).extra == group)
            raise BenchmarkError(f"methods {users} need the '{group}' extra ({EXTRA_INSTALL[group]}): {error}") from None


def make_learner(unit: Unit, config: CompareConfig, n: int = lifting_task.N_BEHAVIORS):
    seed = learner_seed(config.seed, unit.method, unit.seed)
    options = {"budget": unit.run_budget} if ppssa_learners.spec(unit.method).needs_budget else {}
    if ppssa_learners.spec(unit.method).group == "optuna" and config.optuna_storage is not None:
        # one study per run, replaced when the run is redone (a resume), so it learns as in memory
        options.update(storage=config.optuna_storage, study_name=optuna_study_name(unit, config),
                       if_exists="replace")
    return ppssa_learners.make(unit.method, n_behaviors=n, seed=seed, **options)


def optuna_study_name(unit: Unit, config: CompareConfig) -> str:
    """The study of an optuna run in ``--optuna-storage``: the comparison's options (hashed), the run."""
    options = _sha(json.dumps(config.identity(), sort_keys=True))[:12]
    return f"compare-{options}/{unit.method}/{unit.seed}/{unit.run_budget}"


class _Timed:
    """A learner with its computing time per episode (``seconds``) and a share of the simulation (``sim``)."""

    def __init__(self, learner, n_episodes: int) -> None:
        self.learner = learner
        self.uses_trace = learner.uses_trace
        self.n_layers = learner.n_layers
        self.seconds = np.zeros(n_episodes)
        self.sim = np.zeros(n_episodes)
        self._learned = 0

    def _timed(self, index: int, call, *args):
        start = time.perf_counter()
        try:
            return call(*args)
        finally:
            self.seconds[min(index, len(self.seconds) - 1)] += time.perf_counter() - start

    def propose(self):
        return self._timed(self._learned, self.learner.propose)

    def learn(self, ordering, reward, info):
        self._timed(self._learned, self.learner.learn, ordering, reward, info)
        self._learned += 1

    def greedy(self):
        return self._timed(max(self._learned - 1, 0), self.learner.greedy)

    def close(self) -> None:
        close = getattr(self.learner, "close", None)
        if close is not None:
            close()


def _unit_lines(unit: Unit, rewards: np.ndarray, chosen: np.ndarray, greedy: np.ndarray, oracle: Ranking) -> str:
    lines = []
    for e in range(len(rewards)):
        g = oracle.index_of(tuple(int(b) for b in greedy[e]))
        lines.append(",".join([unit.method, str(unit.seed), str(unit.run_budget), str(e + 1),
                               oracle.label(chosen[e]), repr(float(rewards[e])), oracle.label(greedy[e]),
                               repr(float(oracle.mean[g]))]) + "\n")
    return "".join(lines)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _append(path: Path, text: str) -> None:
    with open(path, "a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def _read_text(path: Path) -> str:
    """A ledger or CSV file's text; what cannot be read is one line naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else type(error).__name__
        raise BenchmarkError(f"{path} cannot be read ({reason}); it is not a file this command wrote: "
                             "remove it, or rerun with --force to start afresh") from None


def _read_runs(path: Path) -> dict[tuple[str, int, int], list[str]]:
    """The lines of ``runs.csv`` grouped by run; a truncated last line is dropped."""
    groups: dict[tuple[str, int, int], list[str]] = {}
    if not path.exists():
        return groups
    text = _read_text(path)
    lines = text.splitlines(keepends=True)
    if lines and lines[0] == RUNS_HEADER:
        lines = lines[1:]
    elif lines:
        raise BenchmarkError(f"{path} does not start with the runs.csv header; rerun with --force to start afresh")
    for line in lines:
        parts = line.rstrip("\n").split(",")
        if not line.endswith("\n") or len(parts) != len(RUNS_FIELDS):
            continue  # a line cut short by an interrupt
        try:
            key = (parts[0], int(parts[1]), int(parts[2]))
        except ValueError:
            continue
        groups.setdefault(key, []).append(line)
    return groups


def _load_ledger(out: Path, config: CompareConfig) -> dict[tuple[str, int, int], dict[str, Any]] | None:
    """Finished runs recorded in the ledger (None when there is none); a mismatch is an error."""
    path = out / LEDGER
    if not path.exists():
        return None
    lines = _read_text(path).splitlines(keepends=True)
    try:
        header = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or not isinstance(header.get("config"), dict):
        raise BenchmarkError(f"{path} has no readable configuration line; rerun with --force to start afresh")
    expected = json.loads(json.dumps(config.identity()))
    if header["config"] != expected:
        differ = sorted(k for k in set(expected) | set(header["config"])
                        if header["config"].get(k) != expected.get(k))
        raise BenchmarkError(
            f"the comparison in {out} was started with other options (they differ in {', '.join(differ)}: "
            f"{ {k: header['config'].get(k) for k in differ} }); resume with the same options or use another --out")
    done = {}
    for number, line in enumerate(lines[1:], start=2):
        try:
            entry = json.loads(line)
            key = (entry["method"], int(entry["seed"]), int(entry["run_budget"]))
            if not (isinstance(entry["rows"], int) and isinstance(entry["sha256"], str)
                    and is_wall_time_table(entry["wall_s"], config.budgets, key[2])
                    and isinstance(entry["learner_s"], (int, float))):
                raise TypeError("a field of the wrong type")
            done[key] = entry
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if number == len(lines) and not line.endswith("\n"):
                break  # the last line, cut short by an interrupt
            raise BenchmarkError(f"{path} line {number} is corrupt; rerun with --force to start afresh") from None
    return done


def _start_fresh(out: Path, config: CompareConfig) -> None:
    write_text_atomic(out / "runs.csv", RUNS_HEADER)
    write_text_atomic(out / LEDGER, json.dumps({"config": config.identity()}) + "\n")


def _recover(out: Path, config: CompareConfig, done: dict) -> dict:
    """Keep the finished runs whose rows in runs.csv are complete and match the ledger; rewrite both."""
    groups = _read_runs(out / "runs.csv")
    planned = {u.key for u in plan_units(config)}
    kept = {}
    for key, entry in done.items():
        lines = groups.get(key, [])
        if key in planned and len(lines) == entry["rows"] and _sha("".join(lines)) == entry["sha256"]:
            kept[key] = entry
    order = [u.key for u in plan_units(config) if u.key in kept]
    write_text_atomic(out / "runs.csv", RUNS_HEADER + "".join("".join(groups[k]) for k in order))
    write_text_atomic(out / LEDGER, json.dumps({"config": config.identity()}) + "\n"
                      + "".join(json.dumps(kept[k]) + "\n" for k in order))
    return kept


def _batches(units: list[Unit], size: int) -> list[list[Unit]]:
    """Consecutive runs of the same length, at most ``size`` per batch, in the given order."""
    by_length: dict[int, list[Unit]] = {}
    for unit in units:
        by_length.setdefault(unit.run_budget, []).append(unit)
    return [group[i:i + size] for group in by_length.values() for i in range(0, len(group), size)]


def run_batch(batch: list[Unit], config: CompareConfig, oracle: Ranking) -> list[tuple[Unit, str, dict[str, Any]]]:
    """Run ``batch`` (runs of the same length) in lockstep; per run its ``runs.csv`` rows and ledger entry.

    A function of its arguments only (every run is seeded from its own seed index), so it gives the
    same rows in this process or on a Ray worker, in any batch.
    """
    length = batch[0].run_budget
    task = config.make_task()
    # row u.seed of episode_seed_table(seed, max_seeds, max(budgets)), as every run reads it
    seeds = np.concatenate([episode_seed_table(int(config.seed), 1, max(config.budgets), first_run=u.seed)
                            for u in batch])[:, :length]
    learners = [_Timed(make_learner(u, config, task.n_behaviors), length) for u in batch]
    try:
        clock = [time.perf_counter()]

        def on_episode(e: int) -> None:
            now = time.perf_counter()
            own = sum(t.seconds[e] for t in learners)
            share = max(now - clock[0] - own, 0.0) / len(learners)
            for t in learners:
                t.sim[e] = share
            clock[0] = now

        result = run_learning(task, learners, seeds, on_episode=on_episode)
    finally:
        for t in learners:
            t.close()
    records = []
    for i, unit in enumerate(batch):
        text = _unit_lines(unit, result.rewards[i], result.chosen[i], result.greedy[i], oracle)
        cumulative = np.cumsum(learners[i].seconds + learners[i].sim)
        entry = {"method": unit.method, "seed": unit.seed, "run_budget": unit.run_budget,
                 "rows": length, "sha256": _sha(text),
                 "wall_s": {str(b): float(cumulative[b - 1]) for b in config.budgets if b <= length},
                 "learner_s": float(learners[i].seconds.sum())}
        records.append((unit, text, entry))
    return records


def run_compare(config: CompareConfig, on_unit: Callable[[Unit], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the comparison; write every output file; return the summary.

    ``on_unit`` is called after each run has been recorded (tests use it to interrupt).
    """
    started = time.perf_counter()
    check_extras(config.methods)
    if config.optuna_storage is not None and any(ppssa_learners.spec(m).group == "optuna" for m in config.methods):
        from ppssa_learners.baselines.optuna_search import make_storage

        try:
            make_storage(config.optuna_storage)
        except (TypeError, ValueError) as error:
            raise BenchmarkError(f"--optuna-storage: {error}") from None
    out = prepare_out_dir(config.out)
    executor = make_executor(config.executor, address=config.ray_address, workers=config.ray_workers,
                             max_retries=config.ray_retries, progress=config.progress)  # bad options fail here
    task = config.make_task()
    if config.task == "lifting":
        oracle = exhaustive_ranking(config.params, n_episodes=config.oracle_episodes, seed=int(config.seed),
                                    cache_dir=config.cache_dir, progress=config.progress)
    else:
        oracle = exhaustive_ranking(n_episodes=config.oracle_episodes, seed=int(config.seed), cache_dir=config.cache_dir,
                                    progress=config.progress, task=task)
    notes = []
    done = _load_ledger(out, config) if config.resume else None
    if done is None:
        if config.resume:
            notes.append(f"nothing to resume in {out}: started afresh")
        _start_fresh(out, config)
        done = {}
    else:
        done = _recover(out, config, done)
        notes.append(f"resumed: {len(done)} finished runs reused")
    units = plan_units(config)
    pending = [u for u in units if u.key not in done]

    with executor:
        batches = _batches(pending, config.batch)
        if executor.workers > 1:
            # rounds of one batch per worker, each batch mixing the methods (seed-major) so that they
            # cost about the same; batches stay as big as --batch allows, since a lockstep batch is
            # far cheaper per run than small ones; results do not depend on the batching
            batches = balanced_batches(sorted(pending, key=lambda u: (u.run_budget, u.seed)), config.batch,
                                       executor.workers, group=lambda u: u.run_budget)
        results = []
        for result in executor.run(run_batch, batches, common=(config, oracle), desc="compare",
                                   weight=lambda batch: sum(u.run_budget for u in batch), bar_unit="ep"):
            results.append(result)
            if not result.ok:
                continue
            for unit, text, entry in result.value:
                _append(out / "runs.csv", text)
                _append(out / LEDGER, json.dumps(entry) + "\n")
                done[unit.key] = entry
                if on_unit is not None:
                    on_unit(unit)
        execution = executor.report()
    raise_for_failures(results, "batches of runs", resumable=True)

    # the final runs.csv: every run in the canonical order (identical after a resume)
    groups = _read_runs(out / "runs.csv")
    write_text_atomic(out / "runs.csv", RUNS_HEADER + "".join("".join(groups[u.key]) for u in units))
    data = {u.key: _parse_lines(groups[u.key], oracle) for u in units}
    summary = summarize(config, oracle, data, {u.key: done[u.key] for u in units})
    if config.sb3_seeds is not None and config.sb3_seeds != config.seeds:
        notes.append(f"the SB3 methods ran {config.sb3_seeds} seeds, the others {config.seeds}")
    summary["notes"] = notes + summary["notes"]
    summary["elapsed_s"] = time.perf_counter() - started
    summary["execution"] = execution
    summary["machine"] = machine_info()
    text = render_table(summary)
    summary["text"] = text
    write_json_atomic(out / "summary.json", {k: v for k, v in summary.items() if k != "text"})
    write_text_atomic(out / "table.md", text)
    plot(out, config, oracle, data)
    return summary


def _parse_lines(lines: list[str], oracle: Ranking) -> dict[str, np.ndarray]:
    index = {oracle.label(o): i for i, o in enumerate(oracle.orderings)}
    parts = [line.rstrip("\n").split(",") for line in lines]
    return {"reward": np.array([float(p[5]) for p in parts]),
            "chosen": np.array([index[p[4]] for p in parts], dtype=np.int64),
            "greedy": np.array([index[p[6]] for p in parts], dtype=np.int64)}


# --------------------------------------------------------------------------- metrics
def normalized_value(values: np.ndarray, oracle: Ranking) -> np.ndarray:
    """``(V - V_rand) / (V* - V_rand)``: 0 for a random ordering's expected value, 1 for the best."""
    random_value = float(oracle.mean.mean())
    return (np.asarray(values, dtype=np.float64) - random_value) / (oracle.best_value - random_value)


def episodes_to_reach(greedy_values: np.ndarray, oracle: Ranking, fraction: float = REACH_FRACTION,
                      stay: bool = False) -> float:
    """The first episode (1-based) whose greedy ordering reaches ``fraction`` of the way from
    random to the best value (``stay``: from which on every greedy ordering up to the last one
    given does); ``inf`` when there is none."""
    good = normalized_value(greedy_values, oracle) >= fraction
    if stay:
        bad = np.flatnonzero(~good)
        if not good.size or not good[-1]:
            return math.inf
        return float(bad[-1] + 2) if bad.size else 1.0
    hit = np.flatnonzero(good)
    return float(hit[0] + 1) if hit.size else math.inf


def _reach_stats(reach: np.ndarray) -> dict[str, Any]:
    median = float(np.median(reach))
    return {"median": median if math.isfinite(median) else None,
            "reached_share": float(np.isfinite(reach).mean()),
            "per_run": [int(r) if math.isfinite(r) else None for r in reach]}


def bootstrap_ci(samples: np.ndarray, seed: int = 0, confidence: float = 0.95) -> tuple[float | None, float | None]:
    """95% percentile-bootstrap interval of the mean (``None`` with fewer than two samples)."""
    samples = np.asarray(samples, dtype=np.float64)
    if samples.size < 2:
        return None, None
    from scipy import stats

    result = stats.bootstrap((samples,), np.mean, n_resamples=N_BOOTSTRAP, method="percentile",
                             confidence_level=confidence, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def budget_metrics(rewards: np.ndarray, greedy: np.ndarray, oracle: Ranking, budget: int,
                   wall_s: Sequence[float] | None = None, seed: int = 0) -> dict[str, Any]:
    """The metrics of one method at one budget from its runs' first ``budget`` episodes.

    ``rewards`` (runs, >= budget) episode rewards; ``greedy`` (runs, >= budget) greedy ordering
    indices; ``wall_s`` seconds per run up to ``budget``.
    """
    rewards, greedy = np.asarray(rewards)[:, :budget], np.asarray(greedy)[:, :budget]
    if rewards.shape[1] < budget:
        raise ValueError(f"runs of {rewards.shape[1]} episodes cannot be scored at a budget of {budget}")
    last = max(1, math.ceil(LAST_FRACTION * budget))
    performance = rewards[:, -last:].mean(axis=1)
    final_value = oracle.mean[greedy[:, -1]]
    regret = oracle.best_value - final_value
    low, high = bootstrap_ci(regret, seed=seed)
    reach = np.array([episodes_to_reach(oracle.mean[g], oracle) for g in greedy])
    settle = np.array([episodes_to_reach(oracle.mean[g], oracle, stay=True) for g in greedy])
    return {
        "runs": int(rewards.shape[0]),
        "last_episodes": last,
        "performance": mean_and_ci(performance),
        "simple_regret": {"mean": float(regret.mean()), "ci95_low": low, "ci95_high": high},
        "final_greedy_value": float(final_value.mean()),
        "final_greedy_normalized": float(normalized_value(final_value, oracle).mean()),
        "top_class_share": float(oracle.top_class[greedy[:, -1]].mean()),
        "episodes_to_95": _reach_stats(reach),
        "episodes_to_95_stay": _reach_stats(settle),
        "wall_s_per_run": None if wall_s is None else float(np.mean(wall_s)),
    }


def summarize(config: CompareConfig, oracle: Ranking, data: dict, ledger: dict) -> dict[str, Any]:
    """Per method and budget metrics, the fastest method and the definitions, JSON-ready."""
    random_value = float(oracle.mean.mean())
    methods: dict[str, Any] = {}
    for method in config.methods:
        n = config.n_seeds(method)
        per_budget = {}
        for budget in config.budgets:
            run_budget = budget if ppssa_learners.spec(method).budget_dependent else max(config.budgets)
            keys = [(method, s, run_budget) for s in range(n)]
            per_budget[str(budget)] = budget_metrics(
                np.array([data[key]["reward"] for key in keys]), np.array([data[key]["greedy"] for key in keys]),
                oracle, budget, [ledger[key]["wall_s"][str(budget)] for key in keys],
                seed=learner_seed(config.seed, f"bootstrap/{method}", budget))
        spec = ppssa_learners.spec(method)
        methods[method] = {"group": spec.group, "description": spec.description, "uses_trace": spec.uses_trace,
                           "seeds": n, "budget_dependent": spec.budget_dependent,
                           "budgets": per_budget}
    summary = {
        "config": {**config.identity(), "out": str(config.out), "batch": config.batch},
        "oracle": {"best": oracle.label(oracle.best), "best_value": oracle.best_value,
                   "random_value": random_value,
                   "reach_threshold_value": random_value + REACH_FRACTION * (oracle.best_value - random_value),
                   "top_class_size": oracle.top_class_size, "n_episodes": oracle.n_episodes,
                   "seed": oracle.seed, "from_cache": oracle.from_cache},
        "definitions": {
            "performance": "mean episode reward (team mean per-step reward) over the last 10% of the budget's "
                           "episodes (at least 1), exploration included; mean over seeds ± 95% t half-width",
            "simple_regret": "best ordering's value minus the true value of the greedy ordering after the "
                             "budget's last episode; mean over seeds, 95% percentile bootstrap (9999 resamples)",
            "top_class_share": "share of seeds whose final greedy ordering is in the top equivalence class",
            "episodes_to_95": "first episode whose greedy ordering's value V has (V - V_rand)/(V* - V_rand) >= 0.95, "
                              "V_rand = mean value of all orderings, V* = best value; median over seeds, runs "
                              "that do not reach it within the budget count as later (median None: not reached "
                              "by half of the runs)",
            "episodes_to_95_stay": "as episodes_to_95, but the first episode from which the greedy ordering stays "
                                   ">= 0.95 up to the budget's last episode",
            "wall_s_per_run": "seconds per run up to the budget: the learner's own computing time plus its "
                              "share of the batched simulation",
            "budgets": "one run of length max(budgets) per (method, seed); metrics at budget b use its first b "
                       "episodes, except for budget-dependent methods (DQN), which get one run per budget",
        },
        "methods": methods,
        "notes": [],
    }
    summary["fastest"] = {metric: fastest(summary, max(config.budgets), metric) for metric in REACH_METRICS}
    return summary


REACH_METRICS = {"episodes_to_95": "first reach", "episodes_to_95_stay": "reach and stay"}


def _speed_key(entry: dict[str, Any]) -> tuple[float, float, float]:
    median, share = entry["median"], entry["reached_share"]
    reached = [r for r in entry.get("per_run", []) if r is not None]
    return (math.inf if median is None else median, -share, float(np.mean(reached)) if reached else math.inf)


def fastest(summary: dict[str, Any], budget: int, metric: str = "episodes_to_95") -> dict[str, Any]:
    """Which method needs the fewest episodes (median of ``metric``) at ``budget``; the best
    baseline (a method that sees only rewards), the best trace learner, and the ratio of their medians
    (baseline / trace learner: above 1 means the trace learner is faster)."""
    entries = {m: s["budgets"][str(budget)][metric] for m, s in summary["methods"].items()}
    if not entries:
        return {}
    ranked = sorted(entries, key=lambda m: _speed_key(entries[m]))
    papers = trace_methods(ranked)
    baselines = [m for m in ranked if m not in papers]

    def info(m: str | None) -> dict[str, Any] | None:
        if m is None:
            return None
        return {"method": m, "median_episodes": entries[m]["median"], "reached_share": entries[m]["reached_share"]}

    result = {"budget": budget, "metric": metric, "fastest": info(ranked[0]),
              "best_baseline": info(baselines[0] if baselines else None),
              "best_trace_method": info(papers[0] if papers else None)}
    if baselines and papers:
        paper, base = entries[papers[0]]["median"], entries[baselines[0]]["median"]
        if paper is not None and base is not None:
            result["baseline_over_trace_ratio"] = base / paper
        elif paper is not None:  # the best baseline's median run does not reach it within the budget
            result["baseline_over_trace_ratio_at_least"] = budget / paper
        elif base is not None:
            result["trace_over_baseline_ratio_at_least"] = budget / base
    return result


# --------------------------------------------------------------------------- outputs
def _fmt_reach(e: dict[str, Any], budget: int) -> str:
    median = e["median"]
    text = f"> {budget}" if median is None else f"{median:g}"
    return f"{text} ({e['reached_share']:.0%})"


def _fastest_sentence(f: dict[str, Any]) -> str:
    label = REACH_METRICS.get(f.get("metric"), "")
    if not f or f.get("fastest") is None or f["fastest"]["median_episodes"] is None:
        return f"By {label}: no method's median run reaches 95% within the largest budget."
    best, base, paper = f["fastest"], f["best_baseline"], f["best_trace_method"]
    text = (f"By {label} (budget {f['budget']}): **{best['method']}** needs the fewest episodes to reach 95% of "
            f"the best value (median {best['median_episodes']:g}, {best['reached_share']:.0%} of its runs reach it).")
    if base is None or paper is None:
        return text

    def median(entry: dict[str, Any]) -> str:
        return f"> {f['budget']}" if entry["median_episodes"] is None else f"{entry['median_episodes']:g}"

    text += (f" Best trace learner: {paper['method']} ({median(paper)}); best baseline: {base['method']} "
             f"({median(base)})")
    if "baseline_over_trace_ratio" in f:
        ratio = f["baseline_over_trace_ratio"]
        text += (f": the baseline needs {ratio:.2f}× the episodes of the trace learner." if ratio >= 1 else
                 f": the trace learner needs {1 / ratio:.2f}× the episodes of the baseline.")
    elif "baseline_over_trace_ratio_at_least" in f:
        text += f": the baseline needs more than {f['baseline_over_trace_ratio_at_least']:.1f}× the episodes."
    elif "trace_over_baseline_ratio_at_least" in f:
        text += f": the trace learner needs more than {f['trace_over_baseline_ratio_at_least']:.1f}× the episodes."
    else:
        text += "."
    return text


def render_table(summary: dict[str, Any]) -> str:
    o, c = summary["oracle"], summary["config"]
    lines = [f"# Comparison at equal budgets of {'lifting ' if 'task' not in c else ''}episodes", "",
             (f"Task: the lifting task, δz = {c['params']['delta_z']}, horizon {c['params']['horizon']} steps. "
              if "task" not in c else f"Task: `{c['task']}` ({c['task_kwargs'] or 'default arguments'}). ") +
             f"Oracle: every ordering on {o['n_episodes']} common episodes; best `{o['best']}` "
             f"(value {o['best_value']:.3f}), top class of {o['top_class_size']}, mean value of a random ordering "
             f"{o['random_value']:.3f}, so '95%' means a value of at least {o['reach_threshold_value']:.3f}.", "",
             "Performance: mean episode reward over the last 10% of the budget (± 95% CI over seeds). "
             "Regret: best value minus the true value of the final greedy ordering (mean, 95% bootstrap CI). "
             "Episodes to 95%: median over seeds of the first episode whose greedy ordering is 95% of the way "
             "from a random ordering's value to the best (share of runs that reach it); 'and stay': the first "
             "episode from which the greedy ordering stays there until the budget's end. Wall: seconds per run "
             "(learner + its share of the batched simulation).", ""]
    for note in summary["notes"]:
        lines.append(f"* {note}")
    if summary["notes"]:
        lines.append("")
    for budget in c["budgets"]:
        lines += [f"## Budget {budget} episodes", "",
                  "| method | seeds | performance | simple regret [95% CI] | in top class | episodes to 95% "
                  "| ... and stay | wall s/run |",
                  "|---|---|---|---|---|---|---|---|"]
        for method, s in summary["methods"].items():
            e = s["budgets"][str(budget)]
            r = e["simple_regret"]
            ci = "" if r["ci95_low"] is None else f" [{r['ci95_low']:.3f}, {r['ci95_high']:.3f}]"
            wall = "" if e["wall_s_per_run"] is None else f"{e['wall_s_per_run']:.2f}"
            perf = e["performance"]
            perf_text = f"{perf['mean']:.3f}" + ("" if not math.isfinite(perf["ci95"]) else f" ± {perf['ci95']:.3f}")
            lines.append(f"| {method} | {s['seeds']} | {perf_text} | {r['mean']:.3f}{ci} | "
                         f"{e['top_class_share']:.0%} | {_fmt_reach(e['episodes_to_95'], budget)} "
                         f"| {_fmt_reach(e['episodes_to_95_stay'], budget)} | {wall} |")
        lines.append("")
    for f in summary.get("fastest", {}).values():
        lines += [_fastest_sentence(f), ""]
    if "elapsed_s" in summary:
        resumed = any(note.startswith("resumed") for note in summary["notes"])
        execution = summary.get("execution") or {"executor": "local", "workers": 1}
        lines += [f"Wall time of this invocation of the command: {summary['elapsed_s']:.0f} s "
                  f"({execution['executor']} executor, {execution['workers']} worker"
                  f"{'s' if execution['workers'] != 1 else ''})"
                  + (" (resumed: the runs it reused took their time earlier)." if resumed else "."), ""]
    lines += ["![regret](regret.png)", "", "![learning curves](learning_curves.png)", ""]
    return "\n".join(lines)


def _moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving mean along the last axis (shorter windows at the start)."""
    if window <= 1:
        return values
    total = np.cumsum(values, axis=-1)
    shifted = np.concatenate([np.zeros(values.shape[:-1] + (window,)), total[..., :-window]], axis=-1)
    return (total - shifted) / np.minimum(np.arange(1, values.shape[-1] + 1), window)


def plot(out: Path, config: CompareConfig, oracle: Ranking, data: dict) -> None:
    """``regret.png`` (regret of the greedy ordering against episodes, log x) and
    ``learning_curves.png`` (episode reward, smoothed), mean over seeds with 95% bands."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.stats import mean_ci

    length = max(config.budgets)
    episodes = np.arange(1, length + 1)
    colors = plt.get_cmap("tab10")
    window = max(1, length // 50)
    figures = {"regret.png": plt.subplots(figsize=(9, 5.5)), "learning_curves.png": plt.subplots(figsize=(9, 5.5))}
    for k, method in enumerate(config.methods):
        keys = [(method, s, length) for s in range(config.n_seeds(method))]
        regret = oracle.best_value - oracle.mean[np.array([data[key]["greedy"] for key in keys])]
        rewards = np.array([data[key]["reward"] for key in keys])
        rewards = _moving_mean(rewards, window)
        style = "-" if ppssa_learners.spec(method).uses_trace else "--"
        for name, values in (("regret.png", regret), ("learning_curves.png", rewards)):
            ax = figures[name][1]
            mean, half = mean_ci(values.T) if len(keys) > 1 else (values[0], np.zeros(length))
            ax.plot(episodes, mean, style, color=colors(k % 10), label=method, lw=1.6 if style == "-" else 1.2)
            ax.fill_between(episodes, mean - half, mean + half, color=colors(k % 10), alpha=0.12)
    ax = figures["regret.png"][1]
    ax.set_xscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("simple regret of the greedy ordering (oracle value)")
    ax.set_title(f"Regret against episodes (mean over seeds, 95% bands); best {oracle.best_value:.3f}",
                 fontsize=10)
    ax = figures["learning_curves.png"][1]
    ax.axhline(oracle.best_value, color="black", ls=":", lw=1, label="best ordering")
    ax.axhline(float(oracle.mean.mean()), color="grey", ls=":", lw=1, label="random ordering (mean)")
    ax.set_xscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward (mean per-step reward)" + (f", moving mean of {window}" if window > 1 else ""))
    ax.set_title("Learning curves (mean over seeds, 95% bands; exploration included)", fontsize=10)
    for name, (fig, ax) in figures.items():
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, ncol=2)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        write_bytes_atomic(out / name, buffer.getvalue())

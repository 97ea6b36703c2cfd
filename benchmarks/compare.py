"""Compare every method at equal budgets of episodes of a task (``docs/baselines.md``).

``python -m benchmarks compare [--task NAME] [--methods M,M] [--budgets B,B] [--runs R]
[--oracle-episodes N] [--seed S] [--out DIR] [--resume]``: ``R`` learning runs per method; run
``r`` of every method plays the same episodes; one run of length ``max(budgets)`` serves every
budget (DQN, whose schedule knows its budget, gets one per budget); every chosen and greedy
ordering is scored by its true value from the oracle (:mod:`benchmarks.oracle`). The protocol,
metrics and files are in ``docs/baselines.md``; the ledger that makes ``--resume`` work is
:mod:`benchmarks.ledger`, the metrics :mod:`benchmarks.metrics`, the table and plots
:mod:`benchmarks.report`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import (BenchmarkError, add_params_arguments, machine_info, nonnegative_int, positive_int,
                               prepare_out_dir, write_json_atomic, write_text_atomic)
from benchmarks.executor import add_executor_arguments, balanced_batches, raise_for_failures
from benchmarks.ledger import (LEDGER, RUNS_HEADER, append_synced, load_ledger, parse_lines, read_runs, recover,
                               run_lines, sha256_text, start_fresh)
from benchmarks.metrics import budget_metrics, episodes_to_reach, fastest, summarize  # noqa: F401  (re-exported)
from benchmarks.options import (ExecutorOptions, TaskChoice, add_deprecated_alias, add_optuna_backend_argument,
                                add_task_arguments, check_optuna_backend, learner_seed,
                                optuna_backend_identity, optuna_backend_options)
from benchmarks.oracle import DEFAULT_CACHE_DIR, Ranking, add_cache_arguments, cache_dir_from_args, exhaustive_ranking
from benchmarks.report import plot, render_table
from ppssa_learners.common.batch import LearnerBatch
from ppssa_learners.common.loop import episode_seed_table, run_learning
from ppssa_learners.common.registry import EXTRA_INSTALL

__all__ = ["CompareConfig", "Unit", "run_compare", "plan_units", "run_batch", "learner_seed", "parse_methods",
           "parse_budgets", "known_methods", "trace_methods"]

HELP = "compare the learners and baselines at equal budgets of episodes of a task"
DESCRIPTION = ("Run every chosen method (ZO, FO, the bandits, SB3, Optuna, ...) for --runs learning runs "
               "on the same episodes, score every greedy ordering by its true value from the oracle, and "
               "write runs.csv, summary.json, table.md and two plots into --out (--resume continues an "
               "interrupted comparison). Details: docs/baselines.md.")


def known_methods() -> list[str]:
    """Every registered learner, in the registry's order (:func:`ppssa_learners.available`)."""
    return ppssa_learners.available()


def trace_methods(methods: Sequence[str]) -> list[str]:
    """The methods that read the trace (the paper's and this project's own learners)."""
    return [m for m in methods if ppssa_learners.spec(m).uses_trace]


FORMAT_VERSION = 2  # 2: the task and its arguments in every identity; runs instead of seeds


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class CompareConfig:
    """Everything a comparison depends on (and what only steers how it runs).

    ``budgets``, ``runs`` and ``oracle_episodes`` None: the task's ``benchmark_budgets``,
    ``benchmark_runs`` and ``oracle_episodes`` (for the lifting task 50,200,1000, 20 and 500).
    """

    methods: tuple[str, ...] = field(default_factory=lambda: tuple(known_methods()))
    budgets: tuple[int, ...] | None = None
    runs: int | None = None
    sb3_runs: int | None = None  # None: as many as ``runs``
    seed: int = 0
    oracle_episodes: int | None = None
    task: TaskChoice = field(default_factory=TaskChoice)
    out: str | os.PathLike = "results/compare"
    cache_dir: str | os.PathLike | None = DEFAULT_CACHE_DIR
    resume: bool = False
    batch: int = 40
    progress: bool = True
    executor: ExecutorOptions = field(default_factory=ExecutorOptions)  # not in identity()
    optuna_storage: str | None = None  # where the optuna runs keep their studies; not in identity()
    optuna_backend: str = "optuna"  # the optuna runs' TPE: Optuna's or Rustuna's (in identity() when not Optuna's)

    def __post_init__(self) -> None:
        if isinstance(self.task, str):
            object.__setattr__(self, "task", TaskChoice(self.task))
        if not isinstance(self.task, TaskChoice):
            raise BenchmarkError(f"task must be a TaskChoice or a task name, got {self.task!r}")
        methods = parse_methods(self.methods if isinstance(self.methods, str) else ",".join(self.methods))
        object.__setattr__(self, "methods", tuple(methods))
        if None in (self.budgets, self.runs, self.oracle_episodes):
            task = self.make_task()
            for name, default in (("budgets", task.benchmark_budgets), ("runs", task.benchmark_runs),
                                  ("oracle_episodes", task.oracle_episodes)):
                if getattr(self, name) is None:
                    object.__setattr__(self, name, default)
        object.__setattr__(self, "budgets", parse_budgets(self.budgets))
        for name in ("runs", "batch"):
            _require_positive(name, getattr(self, name))
        if self.sb3_runs is not None:
            _require_positive("sb3_runs", self.sb3_runs)
        _require_positive("oracle_episodes", self.oracle_episodes, minimum=2)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise BenchmarkError(f"seed must be an integer >= 0, got {self.seed!r}")
        check_optuna_backend(self.optuna_backend)
        if self.optuna_backend != "optuna" and self.optuna_storage is not None:
            raise BenchmarkError(f"--optuna-storage needs --optuna-backend optuna (a {self.optuna_backend} study "
                                 f"lives in memory), got --optuna-backend {self.optuna_backend}")

    def make_task(self):
        """The task the comparison runs (built anew per call: on a Ray worker too)."""
        return self.task.build()

    def n_runs(self, method: str) -> int:
        if ppssa_learners.spec(method).group == "sb3" and self.sb3_runs is not None:
            return self.sb3_runs
        return self.runs

    def identity(self) -> dict[str, Any]:
        """What determines the results: a resumed run must have the same."""
        return {"format": FORMAT_VERSION, "methods": list(self.methods), "budgets": list(self.budgets),
                "runs": self.runs, "sb3_runs": self.sb3_runs, "seed": int(self.seed),
                "oracle_episodes": self.oracle_episodes, **optuna_backend_identity(self.optuna_backend),
                **self.task.identity()}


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
    add_task_arguments(parser)
    parser.add_argument("--methods", type=_cli(parse_methods), default=known_methods(), metavar="M,M,...",
                        help="methods to compare, comma-separated, or 'all' (default all)")
    parser.add_argument("--budgets", type=_cli(parse_budgets), default=None, metavar="B,B,...",
                        help="budgets in episodes per run, comma-separated (default: the task's, lifting 50,200,1000)")
    parser.add_argument("--runs", type=positive_int, default=None,
                        help="learning runs per method (default: the task's, lifting 20)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--sb3-runs", type=positive_int, default=None,
                        help="learning runs of ppo, a2c and dqn (default: as --runs)")
    add_deprecated_alias(parser, "--sb3-seeds", "--sb3-runs", "sb3_runs", type=positive_int)
    parser.add_argument("--oracle-episodes", type=positive_int, default=None,
                        help="common episodes per ordering of the oracle (default: the task's, lifting 500)")
    parser.add_argument("--seed", type=nonnegative_int, default=0,
                        help="seed of the episodes, the learners and the oracle (default 0)")
    parser.add_argument("--out", default="results/compare", help="output folder (default results/compare)")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted comparison in --out (same options)")
    add_cache_arguments(parser)
    parser.add_argument("--batch", type=positive_int, default=40,
                        help="runs learning in lockstep per batch (default 40; results do not depend on it)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--optuna-storage", default=None, metavar="URL",
                        help="keep the optuna runs' studies in this Optuna storage (sqlite:///FILE.db or a "
                             "journal file; results do not depend on it)")
    add_optuna_backend_argument(parser)
    add_params_arguments(parser)
    add_executor_arguments(parser, default="processes")  # as reproduce: both cores, the same files


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    return CompareConfig(methods=tuple(args.methods), budgets=args.budgets, runs=args.runs, sb3_runs=args.sb3_runs,
                         seed=args.seed, oracle_episodes=args.oracle_episodes, task=TaskChoice.from_args(args),
                         out=args.out, cache_dir=cache_dir_from_args(args), resume=args.resume, batch=args.batch,
                         progress=not args.no_progress, executor=ExecutorOptions.from_args(args),
                         optuna_storage=args.optuna_storage, optuna_backend=args.optuna_backend)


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
        for s in range(config.n_runs(method)):
            units += [Unit(method, s, b) for b in run_budgets]
    return units


def check_extras(methods: Sequence[str], optuna_backend: str = "optuna") -> None:
    """Import what the chosen methods need; a :class:`BenchmarkError` says which pip install brings it."""
    groups = {ppssa_learners.spec(m).extra for m in methods} - {None}
    for group in sorted(groups):
        try:
            if group == "sb3":
                from ppssa_learners.baselines.sb3_baselines import require_sb3

                require_sb3()
            else:
                from ppssa_learners.baselines.optuna_search import require_optuna, require_rustuna

                require_optuna() if optuna_backend == "optuna" else require_rustuna()
        except ImportError as error:
            users = ", ".join(m for m in methods if ppssa_learners.spec(m).extra == group)
            raise BenchmarkError(f"methods {users} need the '{group}' extra ({EXTRA_INSTALL[group]}): {error}") from None


def make_learner(unit: Unit, config: CompareConfig, n: int):
    """The learner of ``unit`` for a task of ``n`` behaviours, seeded by :func:`learner_seed`."""
    seed = learner_seed(config.seed, unit.method, unit.seed)
    options = {"budget": unit.run_budget} if ppssa_learners.spec(unit.method).needs_budget else {}
    options.update(optuna_backend_options(unit.method, config.optuna_backend))
    if ppssa_learners.spec(unit.method).group == "optuna" and config.optuna_storage is not None:
        # one study per run, replaced when the run is redone (a resume), so it learns as in memory
        options.update(storage=config.optuna_storage, study_name=optuna_study_name(unit, config),
                       if_exists="replace")
    return ppssa_learners.make(unit.method, n_behaviors=n, seed=seed, **options)


def optuna_study_name(unit: Unit, config: CompareConfig) -> str:
    """The study of an optuna run in ``--optuna-storage``: the comparison's options (hashed), the run."""
    options = sha256_text(json.dumps(config.identity(), sort_keys=True))[:12]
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

    # learners of one batched form act as one batch (ppssa_learners.common.batch); each run is
    # then charged an equal share of the batch's time
    def batch_key(self):
        key = self.learner.batch_key()
        return None if key is None else ("timed", key)

    @classmethod
    def make_batch(cls, timed: list["_Timed"]) -> "_TimedBatch":
        return _TimedBatch(timed)


class _TimedBatch(LearnerBatch):
    """The batch of the learners inside ``_Timed`` wrappers, its time shared equally by its runs."""

    def __init__(self, timed: list[_Timed]) -> None:
        super().__init__(timed)
        inner = [t.learner for t in timed]
        self.inner = type(inner[0]).make_batch(inner)

    def _timed(self, index: int, call, *args):
        start = time.perf_counter()
        try:
            return call(*args)
        finally:
            share = (time.perf_counter() - start) / self.size
            for t in self.learners:
                t.seconds[min(index, len(t.seconds) - 1)] += share

    def propose(self):
        return self._timed(self.learners[0]._learned, self.inner.propose)

    def learn(self, orderings, rewards, episodes, rows) -> None:
        self._timed(self.learners[0]._learned, self.inner.learn, orderings, rewards, episodes, rows)
        for t in self.learners:
            t._learned += 1

    def greedy(self):
        return self._timed(max(self.learners[0]._learned - 1, 0), self.inner.greedy)

    def finish(self) -> None:
        self.inner.finish()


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
    # row u.seed of episode_seed_table(seed, runs, max(budgets)), as every run reads it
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
        text = run_lines(unit.key, result.rewards[i], result.chosen[i], result.greedy[i], oracle)
        cumulative = np.cumsum(learners[i].seconds + learners[i].sim)
        entry = {"method": unit.method, "seed": unit.seed, "run_budget": unit.run_budget,
                 "rows": length, "sha256": sha256_text(text),
                 "wall_s": {str(b): float(cumulative[b - 1]) for b in config.budgets if b <= length},
                 "learner_s": float(learners[i].seconds.sum())}
        records.append((unit, text, entry))
    return records


def run_compare(config: CompareConfig, on_unit: Callable[[Unit], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the comparison; write every output file; return the summary.

    ``on_unit`` is called after each run has been recorded (tests use it to interrupt).
    """
    started = time.perf_counter()
    check_extras(config.methods, config.optuna_backend)
    if config.optuna_storage is not None and any(ppssa_learners.spec(m).group == "optuna" for m in config.methods):
        from ppssa_learners.baselines.optuna_search import make_storage

        try:
            make_storage(config.optuna_storage)
        except (TypeError, ValueError) as error:
            raise BenchmarkError(f"--optuna-storage: {error}") from None
    out = prepare_out_dir(config.out)
    executor = config.executor.make(progress=config.progress)  # bad options fail here
    oracle = exhaustive_ranking(n_episodes=config.oracle_episodes, seed=int(config.seed), cache_dir=config.cache_dir,
                                progress=config.progress, task=config.make_task())
    identity = config.identity()
    notes = []
    done = load_ledger(out, identity) if config.resume else None
    if done is None:
        if config.resume:
            notes.append(f"nothing to resume in {out}: started afresh")
        start_fresh(out, identity)
        done = {}
    else:
        done = recover(out, identity, [u.key for u in plan_units(config)], done)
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
                append_synced(out / "runs.csv", text)
                append_synced(out / LEDGER, json.dumps(entry) + "\n")
                done[unit.key] = entry
                if on_unit is not None:
                    on_unit(unit)
        execution = executor.report()
    raise_for_failures(results, "batches of runs", resumable=True)

    # the final runs.csv: every run in the canonical order (identical after a resume)
    groups = read_runs(out / "runs.csv")
    write_text_atomic(out / "runs.csv", RUNS_HEADER + "".join("".join(groups[u.key]) for u in units))
    data = {u.key: parse_lines(groups[u.key], oracle) for u in units}
    summary = summarize(config, oracle, data, {u.key: done[u.key] for u in units})
    if config.sb3_runs is not None and config.sb3_runs != config.runs:
        notes.append(f"the SB3 methods ran {config.sb3_runs} runs, the others {config.runs}")
    summary["notes"] = notes + summary["notes"]
    summary["execution"] = execution
    summary["machine"] = machine_info()
    write_json_atomic(out / "summary.json", summary)
    plot(out, config, oracle, data)
    summary["elapsed_s"] = time.perf_counter() - started  # the whole command but Python's start-up
    text = render_table(summary)
    summary["text"] = text
    write_json_atomic(out / "summary.json", {k: v for k, v in summary.items() if k != "text"})
    write_text_atomic(out / "table.md", text)
    return summary

"""The suite: every method on every world of a declared list (``docs/suite.md``).

``python -m benchmarks suite [--worlds W,...] [--methods M,...] [--runs 20] [--budgets 50,200,1000]
[--quick] [--executor local|ray] [--resume] [--out results/suite]``

Every world is declared once, in :data:`WORLDS` below: a registered task, its keyword arguments,
an optional constant added to every step reward (:class:`ppssa_envs.core.wrappers.ShiftedTask`),
the optional extra it needs, and its caps (at most ``max_episodes`` episodes and ``max_seeds``
seeds where its episodes are expensive; said in the report). Its **oracle** is exact where the
task has exact values (``task.exact_values(orderings)``, or the synthetic task's ``value``), and
otherwise the exhaustive ranking of every ordering on common episodes
(:func:`benchmarks.oracle.exhaustive_ranking`, cached under ``--cache-dir``). Each world's
``controlling_sequence_reward`` (whether its reward is a function of the controlling-behaviour
sequence, issue 17 item 3) is reported beside it as the task declares it (``None``: undeclared).

Protocol: on a world, run ``s`` of every method plays the same episodes (its row of
:func:`ppssa_learners.common.loop.episode_seed_table` under a seed of the world's own), and
learner ``s`` of a method is seeded by :func:`benchmarks.compare.learner_seed`. One run of
``max(budgets)`` episodes per (method, seed) gives every budget (the greedy ordering is recorded
after every episode); a method whose first ``b`` episodes depend on its budget (DQN) gets a run
per budget. The runs of one (world, method, run length) are one **unit**, learning in lockstep
through :func:`~ppssa_learners.common.loop.run_learning`; units run through ``--executor``
(:mod:`benchmarks.executor`) and their results are written in the planned order whichever
executor ran them. Each finished unit is appended to the ledger ``progress.jsonl`` (the
configuration first), so ``--resume`` continues an interrupted run without redoing finished
units, and the final files are byte-identical to an uninterrupted run's.

A world whose task is not registered in this installation or whose extra is missing, and a
method that cannot run on a world (a bandit with one arm per ordering at ``n = 10``, a missing
extra), are skipped and listed in the report when the world/method lists are the defaults;
named explicitly in ``--worlds`` / ``--methods`` they are an error naming the fix.

The metrics and the outputs are :mod:`benchmarks.suite_report`'s.
"""

from __future__ import annotations

import argparse
import json
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import (BenchmarkError, machine_info, nonnegative_int, positive_int, prepare_out_dir,
                               write_text_atomic)
from benchmarks.compare import check_extras, learner_seed, parse_budgets
from benchmarks.ledger import append_synced, ledger_lines
from benchmarks.options import (add_deprecated_alias, add_optuna_backend_argument, check_optuna_backend,
                                optuna_backend_identity, optuna_backend_options)
from benchmarks.executor import add_executor_arguments, executor_from_args, raise_for_failures
from ppssa_envs.core.orderings import all_orderings, n_orderings
from ppssa_envs.core.task import TASKS, make_task
from ppssa_envs.lifting.model import LIFTING8_BEHAVIORS
from ppssa_learners.common.loop import episode_seed_table, run_learning

HELP = "every method on every world of a declared list: regret, top class, cumulative regret, rliable aggregates"

FORMAT_VERSION = 1
LEDGER = "progress.jsonl"
DEFAULT_BUDGETS = (50, 200, 1000)
DEFAULT_RUNS = 20
DEFAULT_SEEDS = DEFAULT_RUNS  # the name before --seeds became --runs
#: a world's exact oracle enumerates every ordering up to this many (8!); beyond, task.best()
ENUMERATE_LIMIT = 40_320
#: where a missing extra comes from
EXTRA_INSTALL = {"box2d": "pip install -e .[box2d]", "mpe": "pip install -e .[mpe]"}
#: common episodes per ordering of an exhaustive ranking when neither the world nor its task says
DEFAULT_ORACLE_EPISODES = 100


# --------------------------------------------------------------------------- the declared worlds
@dataclass(frozen=True)
class World:
    """One world of the suite, declared once in :data:`WORLDS`.

    ``task``/``kwargs``: the registered task and its arguments; ``shift``: a constant added to
    every step reward (0: none); ``extra``: the optional extra its task needs; ``max_episodes`` /
    ``max_seeds``: caps where its episodes are expensive; ``oracle_episodes``: common episodes per
    ordering of its exhaustive ranking (unused where it has exact values; ``None``: the task's own
    ``oracle_episodes``, else :data:`DEFAULT_ORACLE_EPISODES`); ``quick``: in ``--quick``.
    """

    name: str
    task: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    shift: float = 0.0
    extra: str | None = None
    max_episodes: int | None = None
    max_seeds: int | None = None
    oracle_episodes: int | None = None
    quick: bool = False

    def declaration(self) -> dict[str, Any]:
        """JSON-ready: everything that defines the world (part of the run's identity)."""
        return {"name": self.name, "task": self.task, "kwargs": dict(self.kwargs), "shift": self.shift,
                "extra": self.extra, "max_episodes": self.max_episodes, "max_seeds": self.max_seeds,
                "oracle_episodes": self.oracle_episodes}


#: reward shift of the shifted copies (issue 17: "a constant added to every step reward")
SHIFT = 2.0
SYNTHETIC_SIZES = (5, 7, 10, 20)
SYNTHETIC_NOISES = (0.5, 2.0)
NEW_SHAPES = ("synthetic-higher-order", "synthetic-state-feedback")
NEW_SHAPE_SIZES = (5, 6)


def _synthetic_caps(n: int) -> dict[str, Any]:
    # the decomposition learners enumerate 7! orderings per greedy call, the trace learner more:
    # about 0.2 s per episode and run at n = 7 on these cores, so 200 episodes from n = 7 on
    return {} if n <= 6 else {"max_episodes": 200}


def _declare() -> tuple[World, ...]:
    worlds: list[World] = []
    for dz in (0.2, 0.05):
        worlds.append(World(f"lifting-dz{dz:g}", "lifting", {"delta_z": dz}, oracle_episodes=500, quick=dz == 0.2))
    # lifting with eight behaviours (docs/worlds.md): 8! = 40 320 orderings, ranked exhaustively on
    # 200 common episodes by the compiled kernel (about 40 s here); the decomposition learners
    # enumerate 8! orderings per greedy call, so 200 episodes, as the synthetic worlds from n = 7
    for dz in (0.2, 0.05):
        worlds.append(World(f"lifting8-dz{dz:g}", "lifting", {"delta_z": dz, "behaviors": list(LIFTING8_BEHAVIORS)},
                            max_episodes=200, oracle_episodes=200))
    for shape in ("zo", "fo"):
        for n in SYNTHETIC_SIZES:
            for noise in SYNTHETIC_NOISES:
                worlds.append(World(f"synthetic-{shape}-n{n}-noise{noise:g}", "synthetic",
                                    {"n_behaviors": n, "instance_seed": 0, "shape": shape, "noise": noise,
                                     "horizon": 20}, quick=(n, noise) == (5, 0.5), **_synthetic_caps(n)))
    for task in NEW_SHAPES:
        for n in NEW_SHAPE_SIZES:
            worlds.append(World(f"{task.removeprefix('synthetic-')}-n{n}", task,
                                {"n_behaviors": n, "instance_seed": 0, "noise": 0.5, "horizon": 20}))
    shifted = ["lifting-dz0.2", "lifting-dz0.05", "lifting8-dz0.2"] + [f"synthetic-{s}-n{n}-noise0.5" for s in ("zo", "fo")
                                                    for n in (5, 7)]
    shifted += [f"{t.removeprefix('synthetic-')}-n{n}" for t in NEW_SHAPES for n in NEW_SHAPE_SIZES]
    by_name = {w.name: w for w in worlds}
    for name in shifted:
        base = by_name[name]
        worlds.append(World(f"{name}+shift{SHIFT:g}", base.task, base.kwargs, SHIFT, base.extra,
                            base.max_episodes, base.max_seeds, base.oracle_episodes))
    # Gymnasium / PettingZoo worlds: about 0.1 s per LunarLander episode here, so fewer episodes and
    # seeds; their rankings use each task's own oracle_episodes (LunarLander: 100)
    worlds += [
        World("lunar_lander", "lunar_lander", {}, extra="box2d", max_episodes=200, max_seeds=5, oracle_episodes=100),
        World("cartpole", "cartpole", {}, max_episodes=200, max_seeds=10),
        World("mountaincar", "mountaincar", {}, max_episodes=200, max_seeds=10),
        World("simple-spread", "simple-spread", {}, extra="mpe", max_episodes=200, max_seeds=5),
    ]
    return tuple(worlds)


#: every world of the suite, in the order of the report
WORLDS: tuple[World, ...] = _declare()
WORLD_NAMES = tuple(w.name for w in WORLDS)
_BY_NAME = {w.name: w for w in WORLDS}
#: ``--quick``: a handful of worlds, few seeds, short budgets, the methods that need no extra
QUICK = {"runs": 3, "budgets": (10, 30), "oracle_episodes": 100, "bootstrap_reps": 200}
DEFAULT_BOOTSTRAP_REPS = 2000


def world(name: str) -> World:
    """The declared world ``name``; unknown names list the known ones."""
    if name not in _BY_NAME:
        raise BenchmarkError(f"unknown world {name!r}; known worlds: {', '.join(WORLD_NAMES)}")
    return _BY_NAME[name]


def build_task(w: World) -> Any:
    """The task of world ``w`` (with its reward shift); a missing extra or an unregistered task
    is a :class:`BenchmarkError` naming the fix."""
    problem = world_problem(w)
    if problem is not None:
        raise BenchmarkError(problem)
    return _build(w)


def _build(w: World) -> Any:
    task = make_task(w.task, **w.kwargs)
    if w.shift:
        from ppssa_envs.core.wrappers import ShiftedTask

        task = ShiftedTask(task, w.shift)
    return task


def world_problem(w: World) -> str | None:
    """Why world ``w`` cannot run here (one line naming the fix), or ``None``."""
    if w.task not in TASKS:
        return (f"world {w.name!r}: task {w.task!r} is not registered in this installation (known tasks: "
                f"{', '.join(TASKS.names())}); update the project, or leave the world out of --worlds")
    if w.shift:
        try:
            from ppssa_envs.core.wrappers import ShiftedTask  # noqa: F401
        except ImportError:
            return (f"world {w.name!r}: the reward-shift wrapper ppssa_envs.core.wrappers.ShiftedTask is not in "
                    "this installation; update the project, or leave the world out of --worlds")
    try:
        _build(w)
    except ImportError as error:
        fix = EXTRA_INSTALL.get(w.extra or "", "install what it names")
        return f"world {w.name!r} needs the {w.extra or 'missing'} extra ({fix}): {str(error).splitlines()[0]}"
    except (TypeError, ValueError) as error:
        return f"world {w.name!r}: invalid task arguments {w.kwargs}: {error}"
    return None


def controlling_sequence_reward(task: Any) -> bool | None:
    """What the task declares (``None`` where it declares nothing yet)."""
    value = getattr(task, "controlling_sequence_reward", None)
    return None if value is None else bool(value)


# --------------------------------------------------------------------------- oracles
@dataclass
class Oracle:
    """A world's values: exact (``kind="exact"``: computed from the task in each unit) or the
    exhaustive ranking's (``kind="ranking"``: ``mean`` and ``top`` per ordering index).

    ``best_value`` and ``random_value`` (the mean value of a uniformly random ordering) set the
    normalisation ``(V* - V) / (V* - V_rand)``; ``top_class_size`` is ``None`` where unknown, as
    are ``within_5pct`` (how many orderings have a normalised regret <= 0.05: how saturated the
    world is) where not every ordering's value is known, ``top_class_behaviours`` (how many
    distinct per-episode reward rows the top class holds: orderings that play every common
    episode alike are behavioural clones) where the oracle is not a ranking, and ``oracle_s``
    (seconds the ranking took when computed, here or before its cache was written).
    """

    kind: str
    best_value: float
    random_value: float
    best: tuple[int, ...]
    top_class_size: int | None
    n_orderings: int
    random_is_exact: bool
    mean: np.ndarray | None = None
    top: np.ndarray | None = None
    n_episodes: int | None = None
    within_5pct: int | None = None
    top_class_behaviours: int | None = None
    oracle_s: float | None = None

    def info(self, names: Sequence[str]) -> dict[str, Any]:
        return {"kind": self.kind, "best": ">".join(names[b] for b in self.best), "best_value": self.best_value,
                "random_value": self.random_value, "random_value_is_exact": self.random_is_exact,
                "top_class_size": self.top_class_size, "n_orderings": self.n_orderings,
                "oracle_episodes": self.n_episodes, "within_5pct": self.within_5pct,
                "top_class_behaviours": self.top_class_behaviours, "oracle_s": self.oracle_s}


def _within_5pct(values: np.ndarray, best: float, random: float) -> int:
    """How many of ``values`` have a normalised regret ``(best - v) / (best - random)`` <= 0.05."""
    from benchmarks.suite_report import WITHIN

    spread = best - random
    return int((values >= best).sum()) if spread <= 0 else int(((best - values) / spread <= WITHIN).sum())


def exact_value_function(task: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    """``task.value`` (the exact ``V_T`` of any batch of orderings) where the task has exact
    values: it declares ``exact_values``, or it is the paper-shaped synthetic task (whose closed
    form is ``value``), also inside a reward wrapper (which transforms ``value`` itself); else None."""
    from ppssa_envs.synthetic.paper_shapes import SyntheticTask

    base = task
    while not isinstance(base, SyntheticTask) and hasattr(base, "shift") and hasattr(base, "task"):
        base = base.task  # a reward wrapper (ppssa_envs.core.wrappers)
    exact = callable(getattr(task, "exact_values", None)) or isinstance(base, SyntheticTask)
    value = getattr(task, "value", None)
    return value if exact and callable(value) else None


def _exact_top(values: np.ndarray, best: float) -> np.ndarray:
    """Exact values tie with the best up to rounding: the exact top class."""
    return values >= best - 1e-9 * max(1.0, abs(best))


def build_oracle(w: World, task: Any, oracle_episodes: int | None, seed: int, cache_dir: str | None,
                 progress: bool, executor: Any = None) -> Oracle:
    """World ``w``'s oracle (exact values where the task has them, else the exhaustive ranking on
    ``oracle_episodes`` common episodes: None for the world's, else the task's own number)."""
    n = task.n_behaviors
    count = n_orderings(n)
    values_of = exact_value_function(task)
    if values_of is not None:
        if count <= ENUMERATE_LIMIT:
            values = np.asarray(values_of(all_orderings(n)), dtype=np.float64)
            best = int(np.argmax(values))
            return Oracle("exact", float(values[best]), float(values.mean()),
                          tuple(int(b) for b in all_orderings(n)[best]),
                          int(_exact_top(values, float(values[best])).sum()), count, True,
                          within_5pct=_within_5pct(values, float(values[best]), float(values.mean())))
        best_ordering = tuple(int(b) for b in task.best()[0])
        best_value = float(values_of(np.array([best_ordering]))[0])
        rng = np.random.default_rng(seed)  # a random ordering's mean value, over 4096 random orderings
        samples = np.argsort(rng.random((4096, n)), axis=1)
        return Oracle("exact", best_value, float(np.mean(values_of(samples))), tuple(best_ordering), None,
                      count, False)
    from benchmarks.oracle import exhaustive_ranking

    oracle_episodes = (oracle_episodes or w.oracle_episodes or getattr(task, "oracle_episodes", None)
                       or DEFAULT_ORACLE_EPISODES)
    ranking = exhaustive_ranking(n_episodes=int(oracle_episodes), seed=seed, cache_dir=cache_dir, progress=progress,
                                 task=task, executor=executor)
    random_value = float(ranking.mean.mean())
    clones = len(np.unique(ranking.rewards[ranking.top_class], axis=0))
    return Oracle("ranking", ranking.best_value, random_value, ranking.best,
                  ranking.top_class_size, count, True, mean=ranking.mean, top=ranking.top_class,
                  n_episodes=ranking.n_episodes, within_5pct=_within_5pct(ranking.mean, ranking.best_value, random_value),
                  top_class_behaviours=clones,
                  oracle_s=None if ranking.elapsed_s is None else round(float(ranking.elapsed_s), 1))


def _values(oracle: Oracle, task: Any, orderings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True values of ``orderings`` (..., m) and whether each is in the top class."""
    shape = orderings.shape[:-1]
    flat = orderings.reshape(-1, orderings.shape[-1])
    if oracle.kind == "ranking":
        from ppssa_envs.core.orderings import encode_array

        index = encode_array(flat, task.n_behaviors)
        return oracle.mean[index].reshape(shape), oracle.top[index].reshape(shape)
    unique, inverse = np.unique(flat, axis=0, return_inverse=True)
    values = np.asarray(exact_value_function(task)(unique), dtype=np.float64)[inverse.reshape(-1)]
    return values.reshape(shape), _exact_top(values, oracle.best_value).reshape(shape)


# --------------------------------------------------------------------------- configuration
@dataclass
class SuiteConfig:
    """What a suite run depends on (``identity()``) and what only steers how it runs."""

    worlds: tuple[str, ...] = WORLD_NAMES
    methods: tuple[str, ...] = field(default_factory=lambda: tuple(ppssa_learners.available()))
    runs: int = DEFAULT_RUNS  # learning runs per method and world (--runs)
    budgets: tuple[int, ...] = DEFAULT_BUDGETS
    seed: int = 0
    oracle_episodes: int | None = None  # None: each world's declared number
    explicit_worlds: bool = False  # named by the user: a problem is an error, not a skip
    explicit_methods: bool = False
    quick: bool = False
    out: str = "results/suite"
    cache_dir: str | None = "results/cache"
    resume: bool = False
    progress: bool = True
    bootstrap_reps: int = DEFAULT_BOOTSTRAP_REPS
    optuna_backend: str = "optuna"  # the optuna method's TPE (compare's --optuna-backend)

    def __post_init__(self) -> None:
        self.worlds = tuple(self.worlds)
        if not self.worlds:
            raise BenchmarkError(f"no world given; known worlds: {', '.join(WORLD_NAMES)}")
        for name in self.worlds:
            world(name)  # names the known ones
        self.methods = tuple(parse_list(",".join(self.methods), ppssa_learners.available(), "method"))
        self.budgets = parse_budgets(self.budgets)
        for name in ("runs", "bootstrap_reps") + (("oracle_episodes",) if self.oracle_episodes is not None else ()):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise BenchmarkError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise BenchmarkError(f"seed must be an integer >= 0, got {self.seed!r}")
        check_optuna_backend(self.optuna_backend)

    def learner_options(self, method: str) -> dict[str, Any]:
        """Options the suite gives ``method``'s learners beyond its budget: the optuna backend."""
        return optuna_backend_options(method, self.optuna_backend)

    def world_list(self) -> list[World]:
        return [world(name) for name in self.worlds]

    def runs_of(self, w: World) -> int:
        return min(self.runs, w.max_seeds or self.runs)

    def budgets_of(self, w: World) -> tuple[int, ...]:
        return tuple(sorted({min(b, w.max_episodes or b) for b in self.budgets}))

    def identity(self) -> dict[str, Any]:
        """What determines the results: a resumed run must have the same."""
        return {"format": FORMAT_VERSION, "worlds": [world(n).declaration() for n in self.worlds],
                "methods": list(self.methods), "runs": self.runs, "budgets": list(self.budgets),
                "seed": self.seed, "oracle_episodes": self.oracle_episodes, "quick": self.quick,
                **optuna_backend_identity(self.optuna_backend)}


def parse_list(text: str, known: Sequence[str], what: str) -> list[str]:
    """``"a,b"`` or ``"all"`` -> names in the canonical order; unknown names list the known."""
    names = [part.strip() for part in str(text).split(",") if part.strip()]
    if not names:
        raise BenchmarkError(f"no {what} given; known {what}s: {', '.join(known)}")
    if "all" in names:
        return list(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise BenchmarkError(f"unknown {what}(s) {', '.join(unknown)}; known {what}s: {', '.join(known)}")
    return [n for n in known if n in names]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", default=None, metavar="W,W,...",
                        help="worlds, comma-separated, or 'all' (default: every declared world whose task is "
                             "registered here; those that are not are skipped and listed)")
    parser.add_argument("--methods", default=None, metavar="M,M,...",
                        help="methods, comma-separated, or 'all' (default: every registered learner)")
    parser.add_argument("--runs", type=positive_int, default=None,
                        help=f"learning runs per method and world (default {DEFAULT_RUNS}; capped per world)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--budgets", default=None, metavar="B,B,...",
                        help="budgets in episodes (default 50,200,1000; capped per world)")
    parser.add_argument("--quick", action="store_true",
                        help=f"CI-sized: the quick worlds, {QUICK['runs']} runs, budgets "
                             f"{','.join(map(str, QUICK['budgets']))}, methods without an extra")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="base seed (default 0)")
    parser.add_argument("--oracle-episodes", type=positive_int, default=None,
                        help="episodes per ordering of the exhaustive rankings (default: each world's)")
    parser.add_argument("--bootstrap-reps", type=positive_int, default=None,
                        help=f"stratified bootstrap replications of the rliable intervals (default "
                             f"{DEFAULT_BOOTSTRAP_REPS}; --quick: {QUICK['bootstrap_reps']})")
    parser.add_argument("--out", default="results/suite", help="output folder (default results/suite)")
    parser.add_argument("--cache-dir", default="results/cache", help="oracle cache (default results/cache)")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted suite in --out (same options) without redoing finished units")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_optuna_backend_argument(parser)
    add_executor_arguments(parser)


def config_from_args(args: argparse.Namespace) -> SuiteConfig:
    known_methods = ppssa_learners.available()
    if args.quick:
        default_worlds = [w.name for w in WORLDS if w.quick]
        default_methods = [m for m in known_methods if ppssa_learners.spec(m).extra is None]
    else:
        default_worlds, default_methods = list(WORLD_NAMES), known_methods
    worlds = parse_list(args.worlds, WORLD_NAMES, "world") if args.worlds is not None else default_worlds
    methods = parse_list(args.methods, known_methods, "method") if args.methods is not None else default_methods
    budgets = parse_budgets(args.budgets) if args.budgets is not None else (
        QUICK["budgets"] if args.quick else DEFAULT_BUDGETS)
    runs = args.runs if args.runs is not None else (QUICK["runs"] if args.quick else DEFAULT_RUNS)
    oracle_episodes = args.oracle_episodes if args.oracle_episodes is not None else (
        QUICK["oracle_episodes"] if args.quick else None)
    return SuiteConfig(worlds=tuple(worlds), methods=tuple(methods), runs=runs, budgets=tuple(budgets),
                       seed=args.seed, oracle_episodes=oracle_episodes, explicit_worlds=args.worlds is not None,
                       explicit_methods=args.methods is not None, quick=args.quick, out=args.out,
                       cache_dir=args.cache_dir, resume=args.resume, progress=not args.no_progress,
                       bootstrap_reps=args.bootstrap_reps if args.bootstrap_reps is not None else (
                           QUICK["bootstrap_reps"] if args.quick else DEFAULT_BOOTSTRAP_REPS),
                       optuna_backend=args.optuna_backend)


# --------------------------------------------------------------------------- planning
@dataclass(frozen=True, order=True)
class Unit:
    """The runs of one method on one world, of one length, every seed in lockstep."""

    world: str
    method: str
    run_budget: int
    seeds: int

    @property
    def key(self) -> tuple[str, str, int]:
        return self.world, self.method, self.run_budget


def world_seed(seed: int, name: str) -> int:
    """The seed of a world's episodes: the same for every method, independent of the other worlds."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]).generate_state(1)[0] >> 1)


def method_problem(method: str, n_behaviors: int, optuna_backend: str = "optuna") -> str | None:
    """Why ``method`` cannot run with ``n_behaviors`` behaviours (one line), or None."""
    try:
        check_extras([method], optuna_backend)
    except BenchmarkError as error:
        return str(error)
    try:
        options = {"budget": 10} if ppssa_learners.spec(method).needs_budget else {}
        options.update(optuna_backend_options(method, optuna_backend))
        learner = ppssa_learners.make(method, n_behaviors=n_behaviors, seed=0, **options)
    except (ValueError, MemoryError) as error:
        return f"{method} cannot run with n = {n_behaviors} behaviours: {str(error).split(';')[0]}"
    close = getattr(learner, "close", None)
    if close is not None:
        close()
    return None


def plan(config: SuiteConfig, n_behaviors: dict[str, int]) -> tuple[list[Unit], dict[str, str]]:
    """The units of the worlds that run, in the report's order, and the (world, method) pairs
    skipped with the reason (an error instead when both were named explicitly)."""
    units, skipped = [], {}
    checked: dict[tuple[str, int], str | None] = {}
    for w in config.world_list():
        if w.name not in n_behaviors:
            continue
        n = n_behaviors[w.name]
        budgets = config.budgets_of(w)
        for method in config.methods:
            problem = checked.setdefault((method, n), method_problem(method, n, config.optuna_backend))
            if problem is not None:
                if config.explicit_methods and config.explicit_worlds:
                    raise BenchmarkError(f"{problem}; drop {method} from --methods or {w.name} from --worlds")
                skipped[f"{w.name}/{method}"] = problem
                continue
            run_budgets = budgets if ppssa_learners.spec(method).budget_dependent else (max(budgets),)
            units += [Unit(w.name, method, b, config.runs_of(w)) for b in run_budgets]
    return units, skipped


# --------------------------------------------------------------------------- one unit
def run_unit(unit: Unit, config: SuiteConfig, oracles: dict[str, Oracle]) -> dict[str, Any]:
    """Every seed of ``unit`` in lockstep; per seed the per-budget metrics and the curves
    (:func:`benchmarks.suite_report.run_record`). A function of its arguments only, so it gives
    the same record in this process or on a Ray worker."""
    from benchmarks.suite_report import run_record

    w = world(unit.world)
    task = _build(w)
    oracle = oracles[w.name]
    length = unit.run_budget
    base = world_seed(config.seed, w.name)
    seeds = episode_seed_table(base, unit.seeds, max(config.budgets_of(w)))[:, :length]
    spec = ppssa_learners.spec(unit.method)
    options = {"budget": length} if spec.needs_budget else {}
    options.update(config.learner_options(unit.method))
    learners = [ppssa_learners.make(unit.method, n_behaviors=task.n_behaviors,
                                    seed=learner_seed(config.seed, f"{w.name}/{unit.method}", s), **options)
                for s in range(unit.seeds)]
    try:
        result = run_learning(task, learners, seeds)
    finally:
        for learner in learners:
            close = getattr(learner, "close", None)
            if close is not None:
                close()
    greedy_value, greedy_top = _values(oracle, task, result.greedy)
    played_value, _ = _values(oracle, task, result.chosen)
    budgets = [b for b in config.budgets_of(w) if b <= length]
    if spec.budget_dependent:
        budgets = [length]
    names = task.behavior_names
    runs = [run_record(greedy_value[s], greedy_top[s], played_value[s], oracle, budgets,
                       [">".join(names[b] for b in result.greedy[s, b - 1]) for b in budgets])
            for s in range(unit.seeds)]
    return {"world": w.name, "method": unit.method, "run_budget": length, "runs": runs}


# --------------------------------------------------------------------------- the ledger
def _load_ledger(out: Path, identity: dict[str, Any]) -> dict[tuple[str, str, int], str] | None:
    """Finished units' ledger lines by key (None: no ledger); other options are an error."""
    lines = ledger_lines(out, identity, what="suite")
    if lines is None:
        return None
    path = out / LEDGER
    done = {}
    for number, line in enumerate(lines[1:], start=2):
        try:
            entry = json.loads(line)
            done[(entry["world"], entry["method"], int(entry["run_budget"]))] = line
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if number == len(lines) and not line.endswith("\n"):
                break  # the last line, cut short by an interrupt
            raise BenchmarkError(f"{path} line {number} is corrupt; rerun with --force to start afresh") from None
    return done


def _ledger_line(record: dict[str, Any]) -> str:
    return json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n"


# --------------------------------------------------------------------------- running
def run_suite(config: SuiteConfig, on_unit: Callable[[Unit], None] | None = None,
              executor_args: argparse.Namespace | None = None) -> dict[str, Any]:
    """Run (or resume) the suite; write every output file; return the summary.

    ``on_unit`` is called after each unit has been recorded (tests use it to interrupt)."""
    from benchmarks import suite_report

    suite_report.require_rliable()  # before hours of runs, not after them
    out = prepare_out_dir(config.out)
    executor = (executor_from_args(executor_args, progress=config.progress) if executor_args is not None
                else executor_from_args(argparse.Namespace(executor="local", ray_address=None, ray_workers=None,
                                                           ray_retries=2), progress=config.progress))
    skipped_worlds: dict[str, str] = {}
    tasks: dict[str, Any] = {}
    for w in config.world_list():
        problem = world_problem(w)
        if problem is None:
            tasks[w.name] = _build(w)
        elif config.explicit_worlds:
            raise BenchmarkError(problem)
        else:
            skipped_worlds[w.name] = problem
    if not tasks:
        raise BenchmarkError("none of the chosen worlds can run here: " + "; ".join(skipped_worlds.values()))
    units, skipped_pairs = plan(config, {name: task.n_behaviors for name, task in tasks.items()})
    identity = config.identity()
    done = _load_ledger(out, identity) if config.resume else None
    notes = []
    if done is None:
        if config.resume:
            notes.append(f"nothing to resume in {out}: started afresh")
        done = {}
    planned = {u.key for u in units}
    kept = {k: v for k, v in done.items() if k in planned}
    write_text_atomic(out / LEDGER, json.dumps({"config": identity}) + "\n"
                      + "".join(kept[u.key] for u in units if u.key in kept))
    pending = [u for u in units if u.key not in kept]
    with executor:
        oracles = {name: build_oracle(world(name), task, config.oracle_episodes,
                                      config.seed, config.cache_dir,
                                      config.progress, executor if executor.workers > 1 else None)
                   for name, task in tasks.items()}
        results = []
        for result in executor.run(run_unit, pending, common=(config, oracles), desc="suite",
                                   weight=lambda u: u.seeds * u.run_budget, bar_unit="ep"):
            results.append(result)
            if not result.ok:
                continue
            line = _ledger_line(result.value)
            append_synced(out / LEDGER, line)
            kept[result.unit.key] = line
            if on_unit is not None:
                on_unit(result.unit)
        execution = executor.report()
    raise_for_failures(results, "units (world, method)", resumable=True)
    # the ledger in the planned order (units finish in any order on Ray), and the results from its
    # text, so that they are byte-identical after a resume and whichever executor ran the units
    write_text_atomic(out / LEDGER, json.dumps({"config": identity}) + "\n" + "".join(kept[u.key] for u in units))
    records = [json.loads(kept[u.key]) for u in units]
    worlds_info = {}
    for name, task in tasks.items():
        w = world(name)
        worlds_info[name] = {**w.declaration(), "n_behaviors": task.n_behaviors,
                             "behavior_names": list(task.behavior_names),
                             "controlling_sequence_reward": controlling_sequence_reward(task),
                             "seeds": config.runs_of(w), "budgets": list(config.budgets_of(w)),
                             "oracle": oracles[name].info(task.behavior_names)}
    summary = suite_report.write_outputs(out, config, worlds_info, records,
                                         skipped={"worlds": skipped_worlds, "pairs": skipped_pairs})
    suite_report.write_execution(out, {**execution, "machine": machine_info()}, notes)
    return summary


def main(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    summary = run_suite(config, executor_args=args)
    print(summary["text_short"])
    return 0

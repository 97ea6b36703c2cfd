"""The synthetic benchmark: ZO, FO, bandits and random search on instances with exact values.

``python -m benchmarks synthetic [--sizes 5,8,12,16,20] [--instances 2] [--seeds 2] [--episodes 80]``

On synthetic instances (:mod:`ppssa_envs.synthetic.paper_shapes`) of ``n`` behaviours (``m = n`` layers), of
both shapes (a ZO-shaped world, where the reward depends on the controlling behaviour and its
layer, and an FO-shaped one, where it depends on the controlling and the next active behaviour),
every method learns for ``--episodes`` episodes on the same episode seeds:

* ``zo-conditional``, ``zo-pooled``, ``fo-conditional``, ``fo-pooled``, ``fo-weighted``: the paper's
  learners under each reading of ``P(L_i controls)`` (:mod:`ppssa_learners.common.scores`), sample-mean updates
  (``--schedule count``), exploration ``--explore``; greedy selection by ``--search``
  (default ``scalable``: the exact assignment or DP over placed sets where it fits, local search
  beyond, never enumeration; ``auto``: the learners' default, which enumerates up to 8!);
* every registered trace learner of this project's own and every plain bandit (the registry's
  ``"trace"`` and ``"bandit"`` groups); a bandit that refuses the number of arms (one per
  ordering) is skipped, and said so; ``random-search`` keeps no arm table and runs at every ``n``.

Measured per run: the exact value ``V_T`` of the greedy ordering after every episode; **regret**
of the final greedy ordering against the exact optimum (the DP of
:meth:`~ppssa_envs.synthetic.paper_shapes.SyntheticTask.best`; beyond its size the best final ordering of any
method, and then said so); **normalised regret** ``(V* - V) / (V* - V_rand)`` with ``V_rand`` the
mean value of a uniformly random ordering; **episodes to 95%**: the first episode after which the
greedy ordering closes 95% of the gap from ``V_rand`` to ``V*``; **selection time**: wall time of
each greedy selection after an update. A separate **selection table** times every search method
on the final tables of one run per rule and size, and the heuristic's gap to the exact optimum.

Writes ``summary.json``, ``table.md`` and ``synthetic.png`` (regret and selection time against
``n``) to ``--out`` (default ``results/synthetic``).
"""

from __future__ import annotations

import argparse
import math
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.executor import add_executor_arguments, executor_from_args, raise_for_failures
from benchmarks.options import add_deprecated_alias, command_config
from benchmarks.common import (BenchmarkError, machine_info, nonnegative_int, positive_int, probability, write_bytes_atomic,
                               write_json_atomic, write_text_atomic)
from ppssa_envs.synthetic.paper_shapes import MAX_EXACT_BEHAVIORS, SyntheticTask
from ppssa_learners.common.base import Learner
from ppssa_envs.core.seeding import derived_seed
from ppssa_learners.common.loop import episode_seed_table
from ppssa_learners.common.search import ENUMERATION_LIMIT, resolve_search, select

HELP = "synthetic instances with exact values: regret and selection time of ZO, FO and baselines against n"
DESCRIPTION = ("Run ZO, FO and the baselines on synthetic tasks of --sizes behaviours whose values are known "
               "exactly, for --runs runs of --episodes episodes per instance; writes summary.json, table.md and "
               "synthetic.png into --out. Details: docs/synthetic.md.")

#: the paper's learners under each reading of P(L_i controls) (ZO has no inner sum to weight)
DECOMPOSITION = ("zo-conditional", "zo-pooled", "fo-conditional", "fo-pooled", "fo-weighted")


def all_methods() -> tuple[str, ...]:
    """The decomposition variants, then every registered trace learner and bandit (the registry's
    SB3 and Optuna baselines are left out: they need an extra and minutes per instance)."""
    others = [m for m in ppssa_learners.available() if ppssa_learners.spec(m).group in ("trace", "bandit")]
    return DECOMPOSITION + tuple(others)


REACH = 0.95


# --------------------------------------------------------------------------- options
def _int_list(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _methods(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    known = all_methods()
    unknown = [x for x in names if x not in known]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown method(s) {unknown}; known: {', '.join(known)}")
    return names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=_int_list, default=[5, 8, 12, 16, 20],
                        help="numbers of behaviours n (m = n layers) (default 5,8,12,16,20)")
    parser.add_argument("--shapes", default="zo,fo", help="instance shapes, zo and/or fo (default zo,fo)")
    parser.add_argument("--instances", type=positive_int, default=2, help="instances per n and shape (default 2)")
    parser.add_argument("--runs", type=positive_int, default=2, help="learning runs per instance (default 2)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--episodes", type=positive_int, default=80, help="episodes per run (default 80)")
    parser.add_argument("--horizon", type=positive_int, default=20, help="steps per episode (default 20)")
    parser.add_argument("--noise", type=float, default=0.5, help="per-step reward noise σ (default 0.5)")
    parser.add_argument("--correlation", type=probability, default=0.0,
                        help="latent-factor correlation of the activations (default 0: independent)")
    parser.add_argument("--explore", type=probability, default=0.3,
                        help="ZO/FO probability of a random change of the greedy ordering (default 0.3)")
    parser.add_argument("--schedule", choices=["paper", "constant", "count"], default="count",
                        help="ZO/FO learning-rate schedule (default count: sample means)")
    parser.add_argument("--search", choices=["scalable", "auto"], default="scalable",
                        help="ZO/FO greedy selection: scalable = exact assignment/DP where it fits, local search "
                             "beyond, never enumeration (default); auto = the learners' default")
    parser.add_argument("--methods", type=_methods, default=list(all_methods()),
                        help=f"methods to run (default all: {','.join(all_methods())})")
    parser.add_argument("--timing-repeats", type=positive_int, default=3,
                        help="repeats per entry of the selection-time table (default 3; the median is kept)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="base seed of instances, episodes and learners")
    parser.add_argument("--out", default="results/synthetic", help="output folder (default results/synthetic)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_executor_arguments(parser)


# --------------------------------------------------------------------------- running
@dataclass
class Run:
    method: str
    n: int
    shape: str
    instance: int
    seed: int
    values: np.ndarray  # (E,) exact value of the greedy ordering after each episode
    final: tuple[int, ...]
    select_ms: np.ndarray  # (E,) wall time of each greedy selection
    selection_method: str | None


def _make_learner(method: str, n: int, seed: int, args: argparse.Namespace) -> Learner:
    if method in DECOMPOSITION:
        kind, form = method.split("-")
        options = {"selection": form, "explore": args.explore, "schedule": args.schedule}
        if args.search == "auto":
            return ppssa_learners.make(kind, n_behaviors=n, seed=seed, search="auto", **options)
        probe = ppssa_learners.make(kind, n_behaviors=n, seed=seed, search="exact", **options)
        try:
            resolve_search(probe.objective(), "exact")
            return probe
        except ValueError:  # no exact method fits: the heuristic
            return ppssa_learners.make(kind, n_behaviors=n, seed=seed, search="local", **options)
    return ppssa_learners.make(method, n_behaviors=n, seed=seed)


def _run_group(task: SyntheticTask, learners: dict[str, list[Learner]], seeds: np.ndarray,
               bar: Any) -> dict[str, tuple[np.ndarray, np.ndarray, list[tuple[int, ...]]]]:
    """All learners of one instance in lockstep: one task.run per episode for every run."""
    flat = [(method, r, learner) for method, group in learners.items() for r, learner in enumerate(group)]
    n_episodes = seeds.shape[1]
    record = "trace" if any(learner.uses_trace for _, _, learner in flat) else "none"
    values = {method: np.zeros((len(group), n_episodes)) for method, group in learners.items()}
    timing = {method: np.zeros((len(group), n_episodes)) for method, group in learners.items()}
    row_seeds = np.array([seeds[r] for _, r, _ in flat])
    for e in range(n_episodes):
        proposals = [learner.propose() for _, _, learner in flat]
        batch = task.run(np.array(proposals), row_seeds[:, e], record=record)
        greedy = []
        for i, (method, r, learner) in enumerate(flat):
            learner.learn(proposals[i], float(batch.episode_reward[i]), batch.info(i))
            start = time.perf_counter()
            greedy.append(learner.greedy())
            timing[method][r, e] = (time.perf_counter() - start) * 1e3
        exact = task.value(np.array(greedy))
        for i, (method, r, _) in enumerate(flat):
            values[method][r, e] = exact[i]
        bar.update(len(flat))
    return {method: (values[method], timing[method], [g.greedy() for g in group])
            for method, group in learners.items()}


class _NoBar:
    """Progress is the executor's, per finished instance."""

    def update(self, _: int) -> None:
        pass


def run_instance(unit: tuple[int, str, int], args: argparse.Namespace, methods: tuple[str, ...]) -> dict[str, Any]:
    """One instance (n, shape, index): every method's runs on it, in lockstep. A function of its
    arguments only, so it gives the same runs in this process or on a Ray worker."""
    n, shape, inst = unit
    instance_seed = derived_seed(args.seed, 1000, inst)
    task = SyntheticTask(n_behaviors=n, shape=shape, instance_seed=instance_seed, horizon=args.horizon,
                         noise=args.noise, correlation=args.correlation)
    exact = n <= MAX_EXACT_BEHAVIORS
    t0 = time.perf_counter()
    best, best_value = task.best() if exact else (None, np.nan)
    exact_s = time.perf_counter() - t0
    rand_value = task.random_value(seed=instance_seed)
    seeds = episode_seed_table(derived_seed(args.seed, 7919, n * 101 + inst * 13 + (shape == "fo")), args.runs, args.episodes)
    learners: dict[str, list[Learner]] = {}
    skipped: dict[str, str] = {}
    for method in methods:
        group = []
        for r in range(args.runs):
            try:
                group.append(_make_learner(method, n, derived_seed(args.seed, 100_003, r), args))
            except (ValueError, MemoryError) as error:
                skipped.setdefault(f"{method}@n={n}", str(error).split(";")[0])
                group = []
                break
        if group:
            learners[method] = group
    result = _run_group(task, learners, seeds, _NoBar())
    finals = [v[:, -1].max() for v, _, _ in result.values()]
    reference = best_value if exact else float(max(finals))
    instance = {"n": n, "shape": shape, "instance": inst, "instance_seed": instance_seed,
                "optimum": best_value if exact else None, "optimum_ordering": best,
                "reference": reference, "reference_is_exact": exact,
                "random_value": rand_value, "exact_seconds": exact_s}
    runs, snapshots = [], {}
    for method, (values, timing, finals_) in result.items():
        for r in range(values.shape[0]):
            learner = learners[method][r]
            runs.append(Run(method, n, shape, inst, r, values[r], finals_[r], timing[r],
                            getattr(learner, "last_selection", None)))
        if method in DECOMPOSITION and shape == method[:2]:
            snapshots.setdefault((n, method), learners[method][0])
    return {"instance": instance, "runs": runs, "snapshots": snapshots, "skipped": skipped}


#: the options of ``synthetic`` as one frozen value (``main`` reads only it)
SyntheticConfig = command_config("SyntheticConfig", add_arguments, __name__)


def main(args: argparse.Namespace) -> int:
    args = SyntheticConfig.from_args(args)
    out = Path(args.out)
    started = time.perf_counter()
    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    if not shapes or any(s not in ("zo", "fo") for s in shapes):
        raise BenchmarkError(f"--shapes takes zo and/or fo, got {args.shapes!r}")
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise BenchmarkError(f"--noise must be a finite number >= 0, got {args.noise}")
    skipped: dict[str, str] = {}
    methods = list(args.methods)

    units = [(n, shape, inst) for n in args.sizes for shape in shapes for inst in range(args.instances)]
    results: dict[tuple[int, str, int], dict[str, Any]] = {}
    finished = []
    with executor_from_args(args, progress=not args.no_progress) as executor:
        for result in executor.run(run_instance, units, common=(args, tuple(methods)), desc="synthetic",
                                   weight=lambda unit: len(methods) * args.runs * args.episodes, bar_unit="ep"):
            finished.append(result)
            if result.ok:
                results[result.unit] = result.value
        execution = executor.report()
    raise_for_failures(finished, "instances")
    runs: list[Run] = []
    instances: list[dict[str, Any]] = []
    snapshots: dict[tuple[int, str], Learner] = {}  # (n, method) -> a learner after learning
    for unit in units:  # in the planned order, whichever executor ran them and in whatever order
        done = results[unit]
        instances.append(done["instance"])
        runs.extend(done["runs"])
        for key, learner in done["snapshots"].items():
            snapshots.setdefault(key, learner)
        for key, reason in done["skipped"].items():
            skipped.setdefault(key, reason)
    summary = _summarise(runs, instances, methods, args)
    summary["skipped"] = skipped
    summary["selection_table"] = _selection_table(snapshots, args.timing_repeats)
    summary["elapsed_s"] = time.perf_counter() - started
    summary["execution"] = execution
    summary["machine"] = machine_info()
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "table.md", _table(summary))
    _plot(out, summary)
    print(_table(summary, short=True))
    print(f"wrote {out}/summary.json, table.md, synthetic.png in {summary['elapsed_s']:.1f} s")
    return 0


# --------------------------------------------------------------------------- summaries
def _ci(samples: np.ndarray) -> float:
    samples = np.asarray(samples, dtype=float)
    if samples.size < 2:
        return float("nan")
    from benchmarks.stats import t_critical

    return float(t_critical(samples.size - 1) * samples.std(ddof=1) / np.sqrt(samples.size))


def _summarise(runs: list[Run], instances: list[dict[str, Any]], methods: list[str], args) -> dict[str, Any]:
    info = {(i["n"], i["shape"], i["instance"]): i for i in instances}
    rows = []
    for n in args.sizes:
        for shape in sorted({r.shape for r in runs}, key=["zo", "fo"].index):
            for method in methods:
                group = [r for r in runs if (r.method, r.n, r.shape) == (method, n, shape)]
                if not group:
                    continue
                regret, normalised, reach, optimal = [], [], [], []
                for run in group:
                    inst = info[(n, shape, run.instance)]
                    ref, rand = inst["reference"], inst["random_value"]
                    regret.append(ref - run.values[-1])
                    gap = ref - rand
                    normalised.append((ref - run.values[-1]) / gap if gap > 0 else 0.0)
                    reached = np.flatnonzero(run.values >= rand + REACH * gap - 1e-12)
                    reach.append(int(reached[0]) + 1 if reached.size else None)
                    optimal.append(bool(abs(ref - run.values[-1]) <= 1e-9 * max(1.0, abs(ref))))
                times = np.concatenate([run.select_ms for run in group])
                hit = [x for x in reach if x is not None]
                rows.append({
                    "n": n, "shape": shape, "method": method, "runs": len(group),
                    "reference_is_exact": all(info[(n, shape, r.instance)]["reference_is_exact"] for r in group),
                    "regret": float(np.mean(regret)), "regret_ci95": _ci(np.array(regret)),
                    "normalised_regret": float(np.mean(normalised)),
                    "optimalprobability": float(np.mean(optimal)),
                    "reach95probability": len(hit) / len(reach),
                    "episodes_to_95_median": float(np.median(hit)) if hit else None,
                    "select_ms_median": float(np.median(times)), "select_ms_mean": float(times.mean()),
                    "selection_method": sorted({str(r.selection_method) for r in group if r.selection_method}),
                })
    return {
        "protocol": {"sizes": args.sizes, "shapes": sorted({r.shape for r in runs}, key=["zo", "fo"].index),
                     "instances": args.instances,
                     "seeds": args.runs, "episodes": args.episodes, "horizon": args.horizon, "noise": args.noise,
                     "correlation": args.correlation, "explore": args.explore, "schedule": args.schedule,
                     "search": args.search, "seed": args.seed, "reach": REACH},
        "instances": instances,
        "results": rows,
    }


def _time(fn, repeats: int) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times)), result


def _selection_table(snapshots: dict[tuple[int, str], Learner], repeats: int) -> list[dict[str, Any]]:
    """Every search method on the final tables of one run per (n, rule)."""
    rows = []
    for (n, method), learner in sorted(snapshots.items()):
        objective = learner.objective()
        entry: dict[str, Any] = {"n": n, "rule": method}
        exact_score = None
        candidates = []
        if objective.n_orderings <= ENUMERATION_LIMIT:
            candidates.append("enumerate")
        try:
            candidates.append(resolve_search(objective, "exact"))
        except ValueError:
            pass
        candidates.append("local")
        for search in dict.fromkeys(candidates):
            ms, result = _time(lambda: select(objective, search), repeats)
            entry[f"{search}_ms"] = ms
            entry[f"{search}_score"] = result.score
            if result.exact:
                exact_score = result.score if exact_score is None else max(exact_score, result.score)
        warm_ms, warm = _time(lambda: select(objective, "local", start=learner.greedy(), beam_width=0), repeats)
        entry["local_warm_ms"] = warm_ms
        if "enumerate_score" in entry:  # the batched learners' enumeration from index tables
            entry.update(_tables_entry(learner, repeats, entry["enumerate_score"]))
        if exact_score is not None:
            scale = max(1e-12, abs(exact_score))
            entry["local_gap"] = (exact_score - entry["local_score"]) / scale
        rows.append(entry)
    return rows


def _tables_entry(learner: Learner, repeats: int, enumerate_score: float) -> dict[str, Any]:
    """Every ordering scored from the batch's index tables (:class:`ppssa_learners.common.batch.EnumeratedRule`,
    what ``run_learning`` runs for the learners that enumerate), one run: the time of one selection
    with the index columns of the patterns rebuilt (the first selection after a new pattern; the
    one-time build of the tables excluded), and whether its best score is the enumeration's."""
    from ppssa_learners.decomposition.batched import DecompositionBatch

    batch = DecompositionBatch([learner])

    def cold() -> np.ndarray:
        batch._cache.clear()
        return batch.select(batch.values)

    ms, chosen = _time(cold, repeats)
    warm_ms, _ = _time(lambda: batch.select(batch.values), repeats)
    score = float(learner.scores(chosen[:1])[0])
    return {"tables_ms": ms, "tables_warm_ms": warm_ms, "tables_score": score,
            "tables_score_is_enumerations": score == enumerate_score}


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _table(summary: dict[str, Any], short: bool = False) -> str:
    protocol = summary["protocol"]
    lines = []
    if not short:
        lines += [
            "# Synthetic benchmark",
            "",
            f"Instances: n in {protocol['sizes']} behaviours, m = n layers, shapes {protocol['shapes']}, "
            f"{protocol['instances']} instance(s) per n and shape, {protocol['seeds']} learning run(s) each, "
            f"{protocol['episodes']} episodes of {protocol['horizon']} steps, noise σ = {protocol['noise']}, "
            f"correlation {protocol['correlation']}; ZO/FO with schedule {protocol['schedule']}, explore "
            f"{protocol['explore']}, search {protocol['search']}.",
            "",
            "Regret: exact optimum (DP over placed sets) minus the exact value of the final greedy ordering; "
            "normalised by the gap between the optimum and the mean random ordering. Episodes to 95%: the "
            "first episode at whose end the greedy ordering closes 95% of that gap (median over the runs that "
            "did; the fraction that did in brackets). Selection: median wall time of one greedy selection.",
            "",
        ]
        inexact = sorted({r["n"] for r in summary["results"] if not r["reference_is_exact"]})
        if inexact:
            lines += [f"For n in {inexact} the optimum is not known: regret is against the best final ordering "
                      "of any method.", ""]
    lines += ["| n | shape | method | regret (±95%) | normalised | optimal | episodes to 95% | selection ms | via |",
              "|---|---|---|---|---|---|---|---|---|"]
    for row in summary["results"]:
        lines.append(
            f"| {row['n']} | {row['shape']} | {row['method']} | {_fmt(row['regret'])} ± {_fmt(row['regret_ci95'])} "
            f"| {_fmt(row['normalised_regret'])} | {_fmt(row['optimalprobability'], 2)} "
            f"| {_fmt(row['episodes_to_95_median'], 0)} ({_fmt(row['reach95probability'], 2)}) "
            f"| {_fmt(row['select_ms_median'], 2)} | {','.join(row['selection_method']) or '–'} |")
    if short:
        return "\n".join(lines)
    lines += ["", "## Selection methods on the final tables (one run per n and rule; ms, median of repeats)", "",
              "Index tables: every ordering scored as the batched learners score them (ppssa_learners.common.batch; "
              "cold: the seen patterns' index columns rebuilt, warm: kept), one run.", "",
              "| n | rule | enumerate | index tables (cold / warm) | assignment | dp | local (cold) | local (warm) "
              "| local gap to exact |",
              "|---|---|---|---|---|---|---|---|---|"]
    for row in summary["selection_table"]:
        tables = (f"{_fmt(row.get('tables_ms'), 1)} / {_fmt(row.get('tables_warm_ms'), 1)}"
                  if row.get("tables_ms") is not None else "–")
        lines.append(f"| {row['n']} | {row['rule']} | {_fmt(row.get('enumerate_ms'), 1)} | {tables} | "
                     f"{_fmt(row.get('assignment_ms'), 1)} | {_fmt(row.get('dp_ms'), 1)} | "
                     f"{_fmt(row.get('local_ms'), 1)} | {_fmt(row.get('local_warm_ms'), 1)} | "
                     f"{_fmt(row.get('local_gap'), 4)} |")
    if summary.get("skipped"):
        lines += ["", "## Skipped", ""] + [f"* {name}: {why}" for name, why in summary["skipped"].items()]
    lines += ["", f"Elapsed: {summary.get('elapsed_s', float('nan')):.1f} s.", ""]
    return "\n".join(lines)


def _plot(out: Path, summary: dict[str, Any]) -> None:
    try:
        import matplotlib
    except ImportError:  # pragma: no cover
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["results"]
    shapes = summary["protocol"]["shapes"]
    fig, axes = plt.subplots(1, len(shapes) + 1, figsize=(5.2 * (len(shapes) + 1), 4.2), squeeze=False)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    for col, shape in enumerate(shapes):
        ax = axes[0, col]
        for method in methods:
            pts = [r for r in rows if r["method"] == method and r["shape"] == shape]
            if pts:
                ax.plot([r["n"] for r in pts], [r["normalised_regret"] for r in pts], "o-", color=colors[method],
                        label=method)
        ax.set_title(f"{shape.upper()}-shaped instances")
        ax.set_xlabel("behaviours n (m = n)")
        ax.set_ylabel("normalised regret of the final greedy ordering")
        ax.axhline(0, color="black", lw=0.5)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    ax = axes[0, -1]
    for method in DECOMPOSITION:
        pts = [r for r in rows if r["method"] == method and r["shape"] == method[:2]]
        if pts:
            ax.semilogy([r["n"] for r in pts], [max(r["select_ms_median"], 1e-3) for r in pts], "o-",
                        color=colors[method], label=f"{method} (learning runs)")
    table = summary.get("selection_table", [])
    for key, style in (("enumerate_ms", ":"), ("local_ms", "--")):
        for method in DECOMPOSITION:
            pts = [r for r in table if r["rule"] == method and r.get(key) is not None]
            if pts:
                ax.semilogy([r["n"] for r in pts], [max(r[key], 1e-3) for r in pts], style, color=colors.get(method),
                            alpha=0.6, label=f"{method} {key[:-3]}")
    ax.set_title("time per greedy selection")
    ax.set_xlabel("behaviours n (m = n)")
    ax.set_ylabel("ms")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(out / "synthetic.png", buffer.getvalue())

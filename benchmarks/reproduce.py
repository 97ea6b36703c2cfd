"""Reproduce the paper's experiment (§III, Fig. 3-5): ZO and FO learning the lifting hierarchy.

Protocol (paper §III, ``docs/design.md`` §6): ``--runs`` (100) learning runs of ``--episodes`` (50) episodes,
each episode from a random object configuration; α0 = 0.1 decaying by (36); performance = the
episode's mean per-step reward. ZO runs with δz = 0.2 and FO with δz = 0.05 as in the paper, and
both again under the other δz, so that the methods are also compared under the same reward. The
hand-designed ordering is evaluated on the same episodes. Every method sees the same episode
seeds (run ``r``, episode ``e``), so curves are paired. The chunks of runs go to a pool of worker
processes on this machine (``--executor processes``, the default; ``local``: one after another in
this process; ``ray``): the files are the same byte for byte whichever runs them.

Writes to ``--out``: ``curves.csv`` (appended per finished chunk of runs, so an interrupted run
leaves the finished runs readable), ``summary.json`` (rewritten atomically after each method),
``fig3.png`` (learning curves, 95% bands, hand-designed lines), ``fig4.png`` / ``fig5.png``
(heights and tilt of the three robots under a learned ordering) and ``report.md``.
"""

from __future__ import annotations

import argparse
import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import (add_params_arguments, at_least_two, machine_info, nonnegative_int, ordering_to_str, params_from_args,
                               positive_int, probability, start_pyplot_import, write_json_atomic, write_text_atomic)
from benchmarks.options import command_config
from benchmarks.executor import add_executor_arguments, executor_from_args, raise_for_failures
from benchmarks.oracle import add_cache_arguments, cache_dir_from_args, exhaustive_ranking
from benchmarks.stats import mean_and_ci, mean_ci
from ppssa_envs import HAND_DESIGNED
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.core.seeding import derived_seed
from ppssa_learners.common.loop import episode_seed_table, evaluate_orderings, run_learning
from ppssa_envs.lifting.task import LiftingTask

HELP = "reproduce the paper's experiment (Fig. 3-5): ZO and FO vs the hand-designed ordering"
DESCRIPTION = ("Run ZO and FO on the lifting task for --runs runs of --episodes episodes, each at the paper's δz "
               "(and its variants), against the hand-designed ordering and the oracle; writes the figures, report.md and "
               "summary.json into --out. Details: docs/design.md, section 6.")

PAPER_DELTA_Z = {"zo": 0.2, "fo": 0.05}
CURVE_FIELDS = ["method", "learner", "variant", "delta_z", "run", "episode", "performance",
                "ordering", "greedy"]
#: the learners' defaults for the choices the paper leaves open (``docs/design.md`` §5)
DEFAULTS: dict[str, Any] = {"ties": "random", "selection": "conditional", "schedule": "paper",
                            "lost_steps": "per_step", "initial_value": 0.0, "explore": 0.2}
#: the sensitivity table: each open choice varied one at a time around the defaults
VARIANTS: tuple[tuple[str, Any], ...] = (
    ("ties", "lowest"), ("selection", "pooled"), ("selection", "weighted"),
    ("schedule", "count"), ("schedule", "per_episode"), ("lost_steps", "lump"), ("lost_steps", "none"),
    ("initial_value", 1.0), ("initial_value", -2.0), ("explore", 0.05), ("explore", 0.5),
)
LAST = 5  # "final" = the last LAST episodes
EARLY = 10  # "early" = the first EARLY episodes
NEAR = 0.01  # "within NEAR of the best" (per step)


@dataclass(frozen=True)
class Method:
    learner: str  # "zo" or "fo"
    delta_z: float
    change: tuple[str, Any] | None = None  # one open choice away from DEFAULTS, or None

    @property
    def variant(self) -> str:
        return "default" if self.change is None else f"{self.change[0]}={self.change[1]}"

    @property
    def label(self) -> str:
        return f"{self.learner}[dz={self.delta_z:g},{self.variant}]"

    def options(self, explore: float) -> dict[str, Any]:
        options = {**DEFAULTS, "explore": explore}
        if self.change is not None:
            options[self.change[0]] = self.change[1]
        return options

    @property
    def uses_paper_delta_z(self) -> bool:
        return PAPER_DELTA_Z[self.learner] == self.delta_z

    @property
    def is_paper_setting(self) -> bool:
        return self.change is None and self.uses_paper_delta_z


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=positive_int, default=100, help="learning runs per method (default 100)")
    parser.add_argument("--episodes", type=positive_int, default=50, help="episodes per run (default 50)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the episodes and learners (default 0)")
    parser.add_argument("--out", default="results/reproduce", help="output folder (default results/reproduce)")
    parser.add_argument("--no-sensitivity", action="store_true",
                        help="only the defaults (skip the sensitivity table's one-at-a-time variants)")
    parser.add_argument("--explore", type=probability, default=0.2,
                        help="probability of a random change of the greedy ordering per episode (default 0.2)")
    parser.add_argument("--eval-episodes", type=positive_int, default=20,
                        help="fresh episodes per run to evaluate the final greedy ordering (default 20)")
    parser.add_argument("--oracle-episodes", type=at_least_two, default=500,
                        help="episodes per ordering of the exhaustive ranking (default 500)")
    add_cache_arguments(parser)
    parser.add_argument("--chunk", type=positive_int, default=50,
                        help="runs per batch; curves.csv is appended after each (default 50)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_params_arguments(parser)
    add_executor_arguments(parser, default="processes")  # --delta-z: every method under that δz only (default: both, crossed)


def _methods(sensitivity: bool, delta_z: float | None = None) -> list[Method]:
    """ZO with δz = 0.2 and FO with δz = 0.05 (the paper's), and each under the other δz too
    (with ``delta_z``: both under that δz only); with ``sensitivity``, every variant of each."""
    pairs = ([("zo", delta_z), ("fo", delta_z)] if delta_z is not None
             else [("zo", 0.2), ("fo", 0.05), ("zo", 0.05), ("fo", 0.2)])
    methods = [Method(learner, dz) for learner, dz in pairs]
    if sensitivity:
        for change in VARIANTS:
            # ZO has no inner sum to weight: its weighted reading is its conditional one
            methods += [Method(learner, dz, change) for learner, dz in pairs
                        if not (learner == "zo" and change == ("selection", "weighted"))]
    return methods


def _csv_line(values: list[Any]) -> str:
    return _csv_lines([values])


def _csv_lines(rows: list[list[Any]]) -> str:
    """The CSV lines of ``rows`` (one writer for all: the same text as one line at a time)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return buffer.getvalue()


def _append(path: Path, text: str) -> None:
    with open(path, "a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()


#: the options of ``reproduce`` as one frozen value (``main`` reads only it)
ReproduceConfig = command_config("ReproduceConfig", add_arguments, __name__)


def main(args: argparse.Namespace) -> int:
    args = ReproduceConfig.from_args(args)
    out = Path(args.out)
    started = time.perf_counter()
    methods = _methods(not args.no_sensitivity, args.delta_z)
    n_runs, n_episodes = args.runs, args.episodes
    seeds = episode_seed_table(args.seed, n_runs, n_episodes)
    eval_seeds = episode_seed_table(derived_seed(args.seed, 1, 1_000_003), n_runs, args.eval_episodes)
    delta_zs = sorted({m.delta_z for m in methods})

    base = params_from_args(args)  # the methods set δz themselves
    tasks = {dz: LiftingTask(params=base.replace(delta_z=dz)) for dz in delta_zs}
    rankings = {dz: exhaustive_ranking(tasks[dz].params, n_episodes=args.oracle_episodes, seed=args.seed,
                                       cache_dir=cache_dir_from_args(args), progress=not args.no_progress)
                for dz in delta_zs}
    hand = {dz: evaluate_orderings(tasks[dz], np.array([HAND_DESIGNED] * n_runs), seeds) for dz in delta_zs}
    hand_eval = {dz: evaluate_orderings(tasks[dz], np.array([HAND_DESIGNED] * n_runs), eval_seeds) for dz in delta_zs}

    curves_path = out / "curves.csv"
    write_text_atomic(curves_path, _csv_line(CURVE_FIELDS))
    hand_label = ordering_to_str(HAND_DESIGNED)
    hand_lines = [_csv_lines([["hand_designed", "hand_designed", "", dz, r, e, repr(float(hand[dz][r, e])),
                               hand_label, hand_label]
                              for dz in delta_zs for r in range(n_runs) for e in range(n_episodes)])]
    _append(curves_path, "".join(hand_lines))

    summary: dict[str, Any] = {
        "protocol": {"runs": n_runs, "episodes": n_episodes, "seed": args.seed, "alpha0": 0.1, "decay": 0.99,
                     "defaults": {**DEFAULTS, "explore": args.explore}, "eval_episodes": args.eval_episodes,
                     "oracle_episodes": args.oracle_episodes, "task": tasks[delta_zs[0]].params.to_dict(),
                     "final_episodes": LAST, "early_episodes": EARLY, "near_best": NEAR},
        "oracle": {str(dz): {"best": ordering_to_str(rankings[dz].best), "best_value": rankings[dz].best_value,
                             "top_class_size": rankings[dz].top_class_size,
                             "hand_designed_value": rankings[dz].value_of(HAND_DESIGNED),
                             "hand_designed_in_top_class": rankings[dz].in_top_class(HAND_DESIGNED)}
                   for dz in delta_zs},
        "methods": {},
        "machine": machine_info(),
    }
    results: dict[Method, dict[str, np.ndarray]] = {}
    # units: chunks of runs per δz; every method that shares a δz learns in lockstep in a chunk
    units = [(dz, start) for dz in delta_zs for start in range(0, n_runs, args.chunk)]
    chunks: dict[tuple[float, int], dict[str, Any]] = {}
    finished = []
    with executor_from_args(args, progress=not args.no_progress) as executor:
        for done in executor.run(run_chunk, units, common=(methods, tasks, seeds, args), desc="reproduce",
                                 weight=lambda unit: sum(m.delta_z == unit[0] for m in methods)
                                 * (min(unit[1] + args.chunk, n_runs) - unit[1]) * n_episodes, bar_unit="episode"):
            finished.append(done)
            if len(finished) == 1 and args.executor != "local":
                start_pyplot_import()  # the workers exist now; the plots need it after the last chunk
            if not done.ok:
                continue
            chunks[done.unit] = done.value
            _append(curves_path, done.value["lines"])
            dz = done.unit[0]
            if all((dz, start) in chunks for d, start in units if d == dz):  # the δz group is complete
                group = [m for m in methods if m.delta_z == dz]
                for m in group:
                    rewards = np.concatenate([chunks[u]["rewards"][m] for u in units if u[0] == dz])
                    greedy = np.concatenate([chunks[u]["greedy"][m] for u in units if u[0] == dz])
                    greedy_eval = evaluate_orderings(tasks[dz], greedy[:, -1], eval_seeds)
                    split = _gap_split(tasks[dz], greedy, seeds, rewards, hand[dz])
                    results[m] = {"rewards": rewards, "greedy_final": greedy[:, -1], "greedy_eval": greedy_eval}
                    summary["methods"][m.label] = _method_summary(
                        m, rewards, greedy[:, -1], greedy_eval, hand[dz], hand_eval[dz], rankings[dz], split)
                write_json_atomic(out / "summary.json", summary)
        summary["execution"] = executor.report()
    raise_for_failures(finished, "chunks of runs")
    # the final curves.csv in the planned order (the same file whichever executor ran the chunks)
    write_text_atomic(curves_path, _csv_line(CURVE_FIELDS) + "".join(hand_lines) + "".join(chunks[u]["lines"] for u in units))
    summary["methods"] = {m.label: summary["methods"][m.label] for m in methods}  # the methods' order

    summary["early_fo_minus_zo"] = _early_differences(methods, results)
    summary["claims"] = _claims(summary, methods)
    write_json_atomic(out / "summary.json", summary)
    _plots(out, [m for m in methods if m.change is None], results, hand, tasks, args)
    summary["elapsed_s"] = time.perf_counter() - started  # the whole command but Python's start-up
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "report.md", _report(summary, methods))
    print(_report_short(summary, methods))
    print(f"wrote {out}/curves.csv, summary.json, fig3.png, fig4.png, fig5.png, report.md "
          f"in {summary['elapsed_s']:.1f} s")
    return 0


def run_chunk(unit: tuple[float, int], methods: list[Method], tasks: dict[float, LiftingTask], seeds: np.ndarray,
              args: argparse.Namespace) -> dict[str, Any]:
    """Runs ``start .. start + chunk`` of every method of one δz, in lockstep: their rewards and
    greedy orderings, and their curves.csv lines. A function of its arguments only (every learner
    is seeded from its run index), so it gives the same chunk here or on a Ray worker."""
    dz, start = unit
    n_runs, n_episodes = seeds.shape
    runs = range(start, min(start + args.chunk, n_runs))
    group = [m for m in methods if m.delta_z == dz]
    learners = [ppssa_learners.make(m.learner, n_behaviors=lifting_task.N_BEHAVIORS,
                                    seed=derived_seed(args.seed, 100_003, r), **m.options(args.explore))
                for m in group for r in runs]
    result = run_learning(tasks[dz], learners, np.tile(seeds[start:runs.stop], (len(group), 1)))
    rewards, greedy, lines = {}, {}, []
    chosen_labels, greedy_labels = _ordering_labels(result.chosen), _ordering_labels(result.greedy)
    for g, m in enumerate(group):
        rows = slice(g * len(runs), (g + 1) * len(runs))
        rewards[m], greedy[m] = result.rewards[rows], result.greedy[rows]
        chosen, greedy_str = chosen_labels[rows].tolist(), greedy_labels[rows].tolist()
        values = rewards[m].tolist()  # Python floats: repr() as of float(numpy value)
        # the method's own fields once, quoted by the csv writer as csv.writer quotes them; the
        # rest (integers, float reprs, behaviour names joined by '>') never needs quoting
        prefix = _csv_line([m.label, m.learner, m.variant, m.delta_z])[:-1]
        lines += [f"{prefix},{r},{e},{values[i][e]!r},{chosen[i][e]},{greedy_str[i][e]}\n"
                  for i, r in enumerate(runs) for e in range(n_episodes)]
    return {"rewards": rewards, "greedy": greedy, "lines": "".join(lines)}


def _ordering_labels(orderings: np.ndarray) -> np.ndarray:
    """:func:`ordering_to_str` of every ordering of an ``(..., m)`` array (each distinct one
    converted once): an object array of the leading shape."""
    orderings = np.asarray(orderings, dtype=np.int64)
    flat = orderings.reshape(-1, orderings.shape[-1])
    unique, inverse = np.unique(flat, axis=0, return_inverse=True)
    names = [ordering_to_str(row) for row in unique]
    plain = [name for name in names if _csv_line([name]) == name + "\n"]
    if len(plain) != len(names):  # a behaviour name the csv writer would quote
        raise ValueError(f"ordering names must not need CSV quoting, got {sorted(set(names) - set(plain))[:3]}")
    labels = np.array(names + [""], dtype=object)[:-1]
    return labels[np.asarray(inverse).reshape(-1)].reshape(orderings.shape[:-1])


def _gap_split(task: LiftingTask, greedy: np.ndarray, seeds: np.ndarray, rewards: np.ndarray,
               hand: np.ndarray) -> dict[str, np.ndarray]:
    """The gap to the hand-designed ordering over the last episodes, split exactly on the same
    episodes: exploration (what the random changes lost against the greedy ordering in force at
    each episode), greedy drift (that greedy ordering against the final one) and learning error
    (the final greedy ordering against the hand-designed one). Per run."""
    n_runs, n_episodes, _ = greedy.shape
    last = min(LAST, n_episodes)
    window = range(n_episodes - last, n_episodes)
    # the greedy ordering in force at episode e is the one after episode e-1 (the first: before any)
    in_force = np.stack([greedy[:, e - 1] if e > 0 else greedy[:, 0] for e in window], axis=1)
    final = np.repeat(greedy[:, -1][:, None], last, axis=1)
    window_seeds = seeds[:, n_episodes - last:]
    played = rewards[:, n_episodes - last:].mean(axis=1)
    greedy_in_force = task.run(in_force.reshape(-1, greedy.shape[2]), window_seeds.reshape(-1),
                               record="none").episode_reward.reshape(n_runs, last).mean(axis=1)
    final_greedy = task.run(final.reshape(-1, greedy.shape[2]), window_seeds.reshape(-1),
                            record="none").episode_reward.reshape(n_runs, last).mean(axis=1)
    hand_window = hand[:, n_episodes - last:].mean(axis=1)
    return {"gap": hand_window - played, "exploration": greedy_in_force - played,
            "drift": final_greedy - greedy_in_force, "learning_error": hand_window - final_greedy}


def _method_summary(method: Method, rewards, greedy_final, greedy_eval, hand, hand_eval, ranking,
                    split) -> dict[str, Any]:
    last = min(LAST, rewards.shape[1])
    early = min(EARLY, rewards.shape[1])
    final = rewards[:, -last:].mean(axis=1)
    hand_final = hand[:, -last:].mean(axis=1)
    greedy_perf = greedy_eval.mean(axis=1)
    in_top = np.array([ranking.in_top_class(tuple(g)) for g in greedy_final], dtype=float)
    values = np.array([ranking.value_of(tuple(g)) for g in greedy_final])
    near = (values >= ranking.best_value - NEAR).astype(float)
    hand_row = ranking.rewards[ranking.index_of(HAND_DESIGNED)]
    like_hand = np.array([np.array_equal(ranking.rewards[ranking.index_of(tuple(g))], hand_row) for g in greedy_final])
    exact_hand = np.array([tuple(g) == HAND_DESIGNED for g in greedy_final])
    blind = np.array([list(g).index(0) < min(list(g).index(3), list(g).index(4)) for g in greedy_final])
    labels, counts = np.unique([ordering_to_str(g) for g in greedy_final], return_counts=True)
    top = np.argsort(-counts)[:5]
    return {
        "learner": method.learner, "variant": method.variant, "delta_z": method.delta_z,
        "options": method.options(DEFAULTS["explore"]) if method.change is None or method.change[0] != "explore"
        else method.options(method.change[1]),
        "paper_setting": method.is_paper_setting,
        "final_performance": float(final.mean()),
        "final_performance_ci95": mean_and_ci(final)["ci95"],
        "greedy_final_performance": float(greedy_perf.mean()),
        "greedy_final_performance_ci95": mean_and_ci(greedy_perf)["ci95"],
        "hand_designed_performance": float(hand_final.mean()),
        "hand_designed_performance_all_episodes": float(hand.mean()),
        "hand_designed_greedy_eval_performance": float(hand_eval.mean()),
        "optimal_class_fraction": float(in_top.mean()),
        "optimal_class": mean_and_ci(in_top),
        "near_best": mean_and_ci(near),
        "final_greedy_value": mean_and_ci(values),
        "tilt_blind_fraction": float(blind.mean()),
        "hand_designed_fraction": float(exact_hand.mean()),
        "hand_equivalent_fraction": float(like_hand.mean()),
        "gap_to_hand_designed": mean_and_ci(split["gap"]),
        "exploration_cost": mean_and_ci(split["exploration"]),
        "greedy_drift": mean_and_ci(split["drift"]),
        "learning_error": mean_and_ci(split["learning_error"]),
        "early_performance": mean_and_ci(rewards[:, :early].mean(axis=1)),
        "mean_regret_of_final_greedy": float(np.mean(ranking.best_value - values)),
        "most_common_final_greedy": {str(labels[i]): int(counts[i]) for i in top},
    }


def _early_differences(methods: list[Method], results) -> dict[str, Any]:
    """FO minus ZO over the first episodes, paired by run (the same episodes), per δz and variant."""
    out: dict[str, Any] = {}
    for m in methods:
        if m.learner != "fo":
            continue
        zo = Method("zo", m.delta_z, m.change if m.change != ("selection", "weighted") else None)
        if zo not in results or m not in results:
            continue
        early = min(EARLY, results[m]["rewards"].shape[1])
        diff = results[m]["rewards"][:, :early].mean(1) - results[zo]["rewards"][:, :early].mean(1)
        stat = mean_and_ci(diff)
        out[f"dz={m.delta_z:g},{m.variant}"] = {**stat, "episodes": early, "delta_z": m.delta_z,
                                                 "variant": m.variant, "zo": zo.label, "fo": m.label,
                                                 "fo_faster_early": bool(stat["mean"] - stat["ci95"] > 0),
                                                 "zo_faster_early": bool(stat["mean"] + stat["ci95"] < 0)}
    return out


def _claims(summary: dict[str, Any], methods: list[Method]) -> dict[str, Any]:
    """The paper's three claims, checked on every row of the sensitivity table."""
    rows = summary["methods"]
    approach = {label: s["gap_to_hand_designed"] for label, s in rows.items()}
    usually = {label: s["hand_equivalent_fraction"] for label, s in rows.items()}
    early = summary["early_fo_minus_zo"]
    return {
        "approach_hand_designed": {
            "statement": "both methods approach the hand-designed performance (final gap below 0.1 per step)",
            "holds_in": sorted(k for k, v in approach.items() if v["mean"] < 0.1),
            "fails_in": sorted(k for k, v in approach.items() if v["mean"] >= 0.1)},
        "usually_like_hand_designed": {
            "statement": "the final greedy ordering is usually (in more than half of the runs) behaviourally "
                         "identical to the hand-designed one",
            "holds_in": sorted(k for k, v in usually.items() if v > 0.5),
            "fails_in": sorted(k for k, v in usually.items() if v <= 0.5)},
        "fo_faster_early": {
            "statement": f"FO earns more than ZO over the first {EARLY} episodes (paired 95% interval above 0)",
            "holds_in": sorted(k for k, v in early.items() if v["fo_faster_early"]),
            "reversed_in": sorted(k for k, v in early.items() if v["zo_faster_early"]),
            "undecided_in": sorted(k for k, v in early.items() if not (v["fo_faster_early"] or v["zo_faster_early"]))},
    }


def _band(rewards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if rewards.shape[0] < 2:
        return rewards.mean(0), np.zeros(rewards.shape[1])
    mean, half = mean_ci(rewards.T)
    return np.asarray(mean), np.asarray(half)


def _plots(out: Path, methods, results, hand, tasks, args) -> None:
    """Fig. 3 here and Figs. 4/5 in a forked child at the same time (``run_forked_alongside``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.common import run_forked_alongside

    run_forked_alongside([lambda: _fig3(plt, out, methods, results, hand, args),
                          lambda: _fig45(plt, out, methods, results, tasks, args)])


def _save(plt, fig, path: Path) -> None:
    from benchmarks.common import write_bytes_atomic

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def _fig3(plt, out: Path, methods, results, hand, args) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), squeeze=False)
    colors = {"zo": "tab:blue", "fo": "tab:red"}
    panels = [("the paper's settings: ZO with δz=0.2, FO with δz=0.05", [m for m in methods if m.uses_paper_delta_z])]
    panels += [(f"the same δz = {dz:g} for both", [m for m in methods if m.delta_z == dz])
               for dz in sorted({m.delta_z for m in methods}, reverse=True)]
    for col, (title, group) in enumerate(panels):
        ax = axes[0, col]
        episodes = np.arange(1, args.episodes + 1)
        for m in group:
            mean, half = _band(results[m]["rewards"])
            style = "-" if m.delta_z == 0.2 else "--"
            ax.plot(episodes, mean, style, color=colors[m.learner], label=f"{m.learner.upper()} (δz={m.delta_z:g})")
            ax.fill_between(episodes, mean - half, mean + half, color=colors[m.learner], alpha=0.15)
        for dz in sorted({m.delta_z for m in group}):
            ax.plot(episodes, hand[dz].mean(0), ":" if dz == 0.2 else "-.", color="black",
                    label=f"hand-designed (δz={dz:g})")
        ax.set_title(f"{title}\n(default options: P(L_i | T), random ties)", fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel("performance (mean per-step reward)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"Fig. 3 — learning curves, {args.runs} runs, 95% confidence bands")
    fig.tight_layout()
    _save(plt, fig, out / "fig3.png")


def _fig45(plt, out: Path, methods, results, tasks, args) -> None:
    # Fig. 4/5: a learned ordering (the paper used ZO), on a fresh episode
    zo = next(m for m in methods if m.learner == "zo")
    learned = results[zo]["greedy_final"]
    labels, counts = np.unique(learned, axis=0, return_counts=True)
    ordering = tuple(int(x) for x in labels[np.argmax(counts)])
    params = tasks[zo.delta_z].params
    # the shown episode: the first of a fixed list of fresh seeds in which the team succeeded and
    # the tilt passed τ0 (so the tilt behaviours had to act); else the first success; else the first
    candidates = episode_seed_table(derived_seed(args.seed, 1, 7), 1, 200)[0]
    runs = lifting_task.simulate(ordering, candidates, params, record="none")
    interesting = np.flatnonzero(runs.success & (runs.max_tilt > params.tau0))
    pick = interesting[0] if interesting.size else (np.flatnonzero(runs.success)[:1].tolist() or [0])[0]
    trace = lifting_task.simulate(ordering, [int(candidates[pick])], params, record="full")
    t = np.arange(trace.z.shape[1]) * params.dt
    steps = int(trace.n_steps[0]) + 1
    caption = f"{ordering_to_str(ordering)}, episode seed {int(candidates[pick])}"
    figures = [
        ("fig4.png", "Fig. 4 — heights", "contact height z",
         [(trace.z[0, :steps, i], {"label": f"robot {i}"}) for i in range(lifting_task.N_ROBOTS)],
         [(params.z_goal, {"color": "grey", "ls": "--", "label": "z_goal"})]),
        ("fig5.png", "Fig. 5 — tilt", "tilt (degrees)",
         [(trace.tilt[0, :steps], {"color": "tab:purple", "label": "tilt τ"})],
         [(params.tau0, {"color": "grey", "ls": "--", "label": "τ0"}),
          (params.tilt_limit, {"color": "tab:red", "ls": ":", "label": "stability limit"})]),
    ]
    for name, title, ylabel, curves, levels in figures:
        fig, ax = plt.subplots(figsize=(7, 4))
        for values, style in curves:
            ax.plot(t[:steps], values, **style)
        for level, style in levels:
            ax.axhline(level, **style)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{title} under the learned ordering (most common final ZO greedy)\n{caption}", fontsize=10)
        ax.legend()
        ax.grid(alpha=0.3)
        _save(plt, fig, out / name)


def _fmt(stat: dict[str, float]) -> str:
    return f"{stat['mean']:+.3f} ± {stat['ci95']:.3f}"


def _pm(stat: dict[str, float], digits: int = 3) -> str:
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


def _report_short(summary: dict[str, Any], methods: list[Method]) -> str:
    lines = [f"{'method':34s} {'final':>7s} {'greedy':>7s} {'hand':>7s} {'top cls':>7s} {'=hand':>6s}"]
    for m in methods:
        if m.change is not None:
            continue
        s = summary["methods"][m.label]
        lines.append(f"{m.label:34s} {s['final_performance']:7.3f} {s['greedy_final_performance']:7.3f} "
                     f"{s['hand_designed_performance']:7.3f} {s['optimal_class_fraction']:7.2f} "
                     f"{s['hand_equivalent_fraction']:6.2f}")
    return "\n".join(lines)


def _report(summary: dict[str, Any], methods: list[Method]) -> str:
    p = summary["protocol"]
    d = p["defaults"]
    rows = summary["methods"]
    lines = [
        "# Reproduction of the paper's experiment",
        "",
        f"{p['runs']} runs × {p['episodes']} episodes, α0 = {p['alpha0']} decaying by (36), seed {p['seed']}. "
        f"Defaults: P(L_i controls) read as `{d['selection']}` (P(L_i | T)), ties `{d['ties']}`, learning rate "
        f"`{d['schedule']}`, lost steps `{d['lost_steps']}`, initial values {d['initial_value']:g}, exploration "
        f"{d['explore']:g} (a random change of the greedy ordering). Performance is the episode's mean per-step "
        f"reward. Final = mean of the last {p['final_episodes']} episodes; greedy = the final greedy ordering "
        f"evaluated without exploration on {p['eval_episodes']} fresh episodes per run. Top class from the "
        f"exhaustive ranking ({p['oracle_episodes']} episodes per ordering). All ± are 95% intervals over runs.",
        "",
        "## The defaults",
        "",
        "| method | final | greedy (no exploration) | hand-designed | in top class | ≡ hand-designed | = hand-designed |",
        "|---|---|---|---|---|---|---|",
    ]
    defaults = [m for m in methods if m.change is None]
    for m in defaults:
        s = rows[m.label]
        lines.append(
            f"| {m.label}{' (paper)' if s['paper_setting'] else ''} | {s['final_performance']:.3f} ± "
            f"{s['final_performance_ci95']:.3f} | {s['greedy_final_performance']:.3f} ± "
            f"{s['greedy_final_performance_ci95']:.3f} | {s['hand_designed_performance']:.3f} "
            f"| {s['optimal_class_fraction']:.2f} | {s['hand_equivalent_fraction']:.2f} | {s['hand_designed_fraction']:.2f} |")
    lines += ["", "≡ hand-designed: the final greedy ordering gives exactly the hand-designed ordering's reward "
              "on every oracle episode (behaviourally identical); = : the same permutation.", "",
              f"### The gap to the hand-designed ordering over the last {p['final_episodes']} episodes", "",
              "Split exactly, on the same episodes: exploration = the greedy ordering in force at each episode "
              "minus what was played; greedy drift = the final greedy ordering minus the one in force; learning "
              "error = the hand-designed ordering minus the final greedy one.", "",
              "| method | gap | exploration | greedy drift | learning error |", "|---|---|---|---|---|"]
    for m in defaults:
        s = rows[m.label]
        lines.append(f"| {m.label} | {_fmt(s['gap_to_hand_designed'])} | {_fmt(s['exploration_cost'])} "
                     f"| {_fmt(s['greedy_drift'])} | {_fmt(s['learning_error'])} |")
    early = summary.get("early_fo_minus_zo", {})
    lines += ["", "## Sensitivity: each open choice varied one at a time around the defaults", "",
              f"Top class share, share within {p['near_best']} per step of the best, true value of the final "
              f"greedy ordering, and FO − ZO over episodes 1-{p['early_episodes']} (paired by run, same δz and "
              "variant; ZO's weighted reading is its conditional one).", "",
              "| δz | variant | ZO top class | FO top class | ZO within 0.01 | FO within 0.01 | ZO final value | FO final value | FO − ZO early |",
              "|---|---|---|---|---|---|---|---|---|"]
    for dz in sorted({m.delta_z for m in methods}, reverse=True):
        variants = ["default"] + [f"{k}={v}" for k, v in VARIANTS]
        for variant in variants:
            fo = rows.get(f"fo[dz={dz:g},{variant}]")
            zo = rows.get(f"zo[dz={dz:g},{variant}]") or (rows.get(f"zo[dz={dz:g},default]")
                                                         if variant == "selection=weighted" else None)
            if fo is None or zo is None:
                continue
            e = early.get(f"dz={dz:g},{variant}")
            lines.append(f"| {dz:g} | {variant} | {_pm(zo['optimal_class'], 2)} | {_pm(fo['optimal_class'], 2)} "
                         f"| {_pm(zo['near_best'], 2)} | {_pm(fo['near_best'], 2)} | {_pm(zo['final_greedy_value'])} "
                         f"| {_pm(fo['final_greedy_value'])} | {_fmt(e) if e else '—'} |")
    claims = summary.get("claims", {})
    if claims:
        lines += ["", "## The paper's claims, across every row of the sensitivity table", ""]
        for key, c in claims.items():
            held = len(c["holds_in"])
            total = held + len(c.get("fails_in", [])) + len(c.get("reversed_in", [])) + len(c.get("undecided_in", []))
            lines.append(f"* **{c['statement']}**: holds in {held} of {total} settings.")
            for name in ("fails_in", "reversed_in", "undecided_in"):
                if c.get(name):
                    shown = ", ".join(f"`{x}`" for x in c[name][:12]) + (" ..." if len(c[name]) > 12 else "")
                    lines.append(f"  {name.replace('_', ' ')}: {shown}")
    lines += ["", "## Most common final greedy orderings (defaults)", ""]
    for m in defaults:
        common = ", ".join(f"`{k}` ({v})" for k, v in rows[m.label]["most_common_final_greedy"].items())
        lines.append(f"* {m.label}: {common}")
    lines += ["", "## Oracle", ""]
    for dz, o in summary["oracle"].items():
        lines.append(f"* δz = {dz}: best `{o['best']}` ({o['best_value']:.3f}); top class of {o['top_class_size']}; "
                     f"hand-designed {o['hand_designed_value']:.3f}, in top class: {o['hand_designed_in_top_class']}")
    lines += ["", "![Fig. 3](fig3.png)", "", "![Fig. 4](fig4.png) ![Fig. 5](fig5.png)", ""]
    return "\n".join(lines)

"""Rank every ordering of a task exhaustively (the oracle) and report where the hand-designed one stands.

``python -m benchmarks rank [--task NAME] [--oracle-episodes N] [--seed S] [--out DIR]``; the
options, outputs and checks are in ``docs/design.md`` §8 ("rank").
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    BenchmarkError,
    add_params_arguments,
    nonnegative_int,
    ordering_to_str,
    prepare_out_dir,
    write_bytes_atomic,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from benchmarks.executor import add_executor_arguments
from benchmarks.options import ExecutorOptions, TaskChoice, add_deprecated_alias, add_task_arguments
from benchmarks.oracle import (DEFAULT_CACHE_DIR, Ranking, add_cache_arguments, cache_dir_from_args,
                               exhaustive_ranking, task_fingerprint)

HELP = "rank every ordering of a task on common random episodes (the oracle)"
DESCRIPTION = ("Evaluate every ordering of the task on the same episodes, rank them with 95% confidence "
               "intervals, and report where the hand-designed ordering stands (the task's calibration "
               "checks, where it declares them). Writes rank.csv, rank.md, rank.json and rank.png into "
               "--out. Details: docs/design.md, section 8.")

#: the columns of rank.csv before the task's per-ordering outcomes
CSV_COLUMNS = ("rank", "ordering", "index", "value", "ci95", "diff_to_best", "diff_ci95", "in_top_class")
N_TOP, N_BOTTOM = 10, 5


@dataclass(frozen=True)
class RankConfig:
    """Everything ``rank`` depends on. ``oracle_episodes`` None: the task's ``oracle_episodes``."""

    task: TaskChoice = field(default_factory=TaskChoice)
    oracle_episodes: int | None = None
    seed: int = 0
    out: str = "results/rank"
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR
    progress: bool = True
    executor: ExecutorOptions = field(default_factory=ExecutorOptions)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "RankConfig":
        return cls(TaskChoice.from_args(args), args.oracle_episodes, args.seed, args.out, cache_dir_from_args(args),
                   not args.no_progress, ExecutorOptions.from_args(args))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_task_arguments(parser)
    parser.add_argument("--oracle-episodes", type=int, default=None, metavar="N",
                        help="common random episodes per ordering (default: the task's, 500 for lifting)")
    add_deprecated_alias(parser, "--episodes", "--oracle-episodes", "oracle_episodes", type=int)
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the episode seeds (default 0)")
    parser.add_argument("--out", default="results/rank", metavar="DIR", help="output folder (default results/rank)")
    add_cache_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_params_arguments(parser)
    add_executor_arguments(parser)


def default_out(args: argparse.Namespace) -> str:
    """The output folder without ``--out`` (the CLI locks and guards it like any other)."""
    return "results/rank"


# --------------------------------------------------------------------------- checks
def _row(ranking: Ranking, index: int) -> dict[str, Any]:
    """One ordering's line of rank.csv (and of the checks): value, CI, top class, outcome means."""
    return {
        "rank": ranking.rank_of(int(index)),
        "ordering": ranking.label(int(index)),
        "index": int(index),
        "value": float(ranking.mean[index]),
        "ci95": float(ranking.ci95[index]),
        "diff_to_best": float(ranking.diff_to_best[index]),
        "diff_ci95": float(ranking.diff_ci95[index]),
        "in_top_class": bool(ranking.top_class[index]),
        **{name: float(values[index]) for name, values in ranking.outcomes.items()},
    }


def calibration_checks(ranking: Ranking, task: Any) -> dict[str, Any]:
    """Where the task's hand-designed ordering ranks and, for each of its
    :meth:`~ppssa_envs.core.task.Task.calibration_groups`, whether the group's best scores clearly
    lower (the 95% CI of the paired difference below 0), as a JSON-ready dict.

    ``calibrated`` is whether the task declares groups: only then are the checks a calibration
    with a verdict (``passed``); otherwise the hand-designed ordering's rank is a finding and
    ``passed`` is None."""
    hand_ordering = task.hand_designed
    if hand_ordering is None:
        return {"hand_designed": None, "calibrated": False, "passed": None, "groups": {}}
    hand = ranking.index_of(tuple(int(b) for b in hand_ordering))
    checks: dict[str, Any] = {"hand_designed": _row(ranking, hand),
                              "hand_designed_in_top_class": bool(ranking.top_class[hand]), "groups": {}}
    passed = checks["hand_designed_in_top_class"]
    for name, (title, mask) in task.calibration_groups(ranking.orderings).items():
        members = np.flatnonzero(mask)
        best = int(members[np.argmax(ranking.mean[members])])  # lowest index on ties
        diff, half = ranking.difference(best, hand)
        checks["groups"][name] = {
            "title": title,
            "n_orderings": int(len(members)),
            "n_in_top_class": int(ranking.top_class[members].sum()),
            "best": _row(ranking, best),
            "diff_to_hand_designed": diff,
            "diff_to_hand_designed_ci95": half,
            "clearly_lower_than_hand_designed": bool(diff + half < 0),
        }
        passed = passed and diff + half < 0
    checks["calibrated"] = bool(checks["groups"])
    checks["passed"] = bool(passed) if checks["calibrated"] else None
    return checks


def verdict(ranking: Ranking, checks: dict[str, Any]) -> str:
    """One line: the calibration's verdict, or the hand-designed ordering's rank as a finding."""
    h = checks["hand_designed"]
    if h is None:
        return "the task has no hand-designed ordering"
    where = "in" if checks["hand_designed_in_top_class"] else "not in"
    if checks["calibrated"]:
        return (f"hand-designed rank {h['rank']}, {where} the top class; "
                f"calibration {'passed' if checks['passed'] else 'FAILED'}")
    return (f"your hand-designed ordering ranks {h['rank']} of {len(ranking.orderings)}, "
            f"{where} the top class of {ranking.top_class_size}")


# --------------------------------------------------------------------------- outputs
def _fmt(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}f}"


def _pm(value: float, half: float, digits: int = 4) -> str:
    return f"{value:+.{digits}f} ± {half:.{digits}f}"


def _table(ranking: Ranking, rows: list[int | None], hand: int | None) -> list[str]:
    outcome_names = list(ranking.outcomes)
    lines = ["| rank | ordering (top layer first) | index | value ± 95% CI | diff to best ± 95% CI | top class | "
             + " | ".join(outcome_names) + " |",
             "|---:|---|---:|---|---|:---:|" + "---:|" * len(outcome_names)]
    for index in rows:
        if index is None:
            lines.append("| … " + "| " * (6 + len(outcome_names)) + "|")
            continue
        r = _row(ranking, index)
        name = f"`{r['ordering']}`" + (" **(hand-designed)**" if index == hand else "")
        cells = [f"{r[n]:.1%}" if n.endswith("_rate") else f"{r[n]:.2f}" for n in outcome_names]
        lines.append(f"| {r['rank']} | {name} | {index} | {_fmt(r['value'])} ± {_fmt(r['ci95'])} "
                     f"| {_pm(r['diff_to_best'], r['diff_ci95'])} | {'yes' if r['in_top_class'] else 'no'} | "
                     + " | ".join(cells) + " |")
    return lines


def _shown_rows(ranking: Ranking, hand: int) -> list[int | None]:
    order = [int(i) for i in ranking.order()]
    n = len(order)
    shown = set(order[:N_TOP]) | set(order[max(N_TOP, n - N_BOTTOM):]) | {hand}
    rows: list[int | None] = []
    previous = -1
    for position, index in enumerate(order):
        if index in shown:
            if position != previous + 1:
                rows.append(None)
            rows.append(index)
            previous = position
    return rows


def _parameters_and_result(ranking: Ranking, best: dict[str, Any]) -> list[str]:
    """The report's parameter table and result lines, down to the hand-designed ordering's heading."""
    return [
        "## Parameters",
        "",
        "| parameter | value |",
        "|---|---|",
        f"| episodes per ordering | {ranking.n_episodes} |",
        f"| seed | {ranking.seed} |",
        *(f"| `{k}` | {v} |" for k, v in ranking.params.items()),
        "",
        "## Result",
        "",
        f"* Best ordering: `{best['ordering']}` (index {best['index']}), value {_fmt(best['value'])} ± "
        f"{_fmt(best['ci95'])}.",
        f"* Top-class size: **{ranking.top_class_size}** of {len(ranking.orderings)}.",
        "",
        "## The hand-designed ordering and the calibration",
        "",
    ]


def render_markdown(ranking: Ranking, checks: dict[str, Any], command: str, wall_s: float | None = None) -> str:
    hand = None if checks["hand_designed"] is None else checks["hand_designed"]["index"]
    best = _row(ranking, ranking.best_index)
    n = len(ranking.orderings)
    lines = [
        f"# Exhaustive ranking of the `{ranking.task}` orderings",
        "",
        f"`{command}`: all {n} orderings, each evaluated on the same {ranking.n_episodes} episodes "
        f"(common random numbers; episode seeds from `SeedSequence({ranking.seed})`). "
        "Value = the episode reward the meta-env pays (the task's mean per-step reward over the horizon), "
        "averaged over the episodes, ± the 95% confidence half-width. *diff to best* is the mean paired "
        "per-episode difference to the best ordering; the **top class** holds the orderings whose 95% CI of "
        "that difference contains 0. Rates and means after it are per ordering over its episodes.",
        "",
        *_parameters_and_result(ranking, best),
    ]
    if hand is None:
        lines.append("* The task has no hand-designed ordering: no checks.")
    else:
        h = checks["hand_designed"]
        lines.append(
            f"* Hand-designed `{h['ordering']}`: rank {h['rank']} of {n}, value {_fmt(h['value'])} ± "
            f"{_fmt(h['ci95'])}, diff to best {_pm(h['diff_to_best'], h['diff_ci95'])} — "
            f"**{'in' if checks['hand_designed_in_top_class'] else 'NOT in'} the top class**.")
        for c in checks["groups"].values():
            b = c["best"]
            lower = "clearly lower" if c["clearly_lower_than_hand_designed"] else "NOT clearly lower"
            lines.append(
                f"* {c['title']}: {c['n_orderings']} orderings, {c['n_in_top_class']} of them in the top class. "
                f"Best: `{b['ordering']}` (rank {b['rank']}, value {_fmt(b['value'])} ± {_fmt(b['ci95'])}); paired "
                f"difference to the hand-designed {_pm(c['diff_to_hand_designed'], c['diff_to_hand_designed_ci95'])} "
                f"— **{lower}** than the hand-designed.")
        if checks["calibrated"]:
            lines += ["", f"Calibration **{'passed' if checks['passed'] else 'FAILED'}** (hand-designed in the top "
                      "class, and every group's best clearly lower: the 95% CI of the paired difference below 0)."]
        else:
            lines += ["", f"Finding: {verdict(ranking, checks)}. The task declares no calibration groups, so "
                      "this is where your guess stands, not a check that can fail."]
    rows = _shown_rows(ranking, ranking.best_index if hand is None else hand)
    lines += ["", f"## Top {N_TOP}, the hand-designed ordering, bottom {N_BOTTOM}", ""]
    lines += _table(ranking, rows, hand)
    lines += ["", "Every ordering is in `rank.csv`; the checks as numbers are in `rank.json`; the plot is "
              "`rank.png`."]
    if wall_s is not None:
        source = "loaded from the cache" if ranking.from_cache else "computed"
        lines.append(f"Oracle {source}; the command took {wall_s:.1f} s.")
    return "\n".join(lines) + "\n"


def write_csv(ranking: Ranking, path: Path) -> None:
    """Every ordering, best first: the columns of :data:`CSV_COLUMNS`, then the outcome means."""
    rows = [_row(ranking, int(index)) for index in ranking.order()]
    write_csv_atomic(path, rows, list(CSV_COLUMNS) + list(ranking.outcomes))


def plot(ranking: Ranking, hand: int | None, path: Path) -> None:
    """Every ordering's value with its 95% interval, sorted, the top class and the hand-designed
    ordering (when there is one) marked."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = ranking.order()
    x = np.arange(1, len(order) + 1)
    values, errors, top = ranking.mean[order], ranking.ci95[order], ranking.top_class[order]
    fig, ax = plt.subplots(figsize=(12, 5), dpi=110)
    for mask, colour, label in ((~top, "0.6", "other orderings"),
                                (top, "tab:green", f"top class ({int(top.sum())})")):
        ax.errorbar(x[mask], values[mask], yerr=errors[mask], fmt="o", ms=3.5, color=colour,
                    ecolor=colour, elinewidth=1, capsize=1.5, label=label)
    if hand is not None:
        where = int(np.flatnonzero(order == hand)[0])
        ax.plot(x[where], values[where], marker="*", ms=16, color="tab:red", mec="k", ls="none",
                label=f"hand-designed (rank {ranking.rank_of(hand)})", zorder=5)
    ax.set_xlabel("orderings, sorted by value")
    ax.set_ylabel("episode reward (mean per-step reward over the horizon, 95% CI)")
    ax.set_title(f"{ranking.task}: all {len(order)} orderings on {ranking.n_episodes} common episodes "
                 f"(horizon {ranking.params.get('horizon')})")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def run_rank(config: RankConfig, command: str = "python -m benchmarks rank") -> dict[str, Any]:
    """Rank every ordering of the task, write the four files, return ``rank.json``'s content."""
    started = time.perf_counter()
    task = config.task.build()
    episodes = config.oracle_episodes if config.oracle_episodes is not None else int(task.oracle_episodes)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 2:
        raise BenchmarkError(f"--oracle-episodes must be at least 2 (a confidence interval needs two), got {episodes}")
    out = prepare_out_dir(config.out)
    if config.cache_dir is not None:
        prepare_out_dir(config.cache_dir)
    with config.executor.make(progress=config.progress) as executor:
        ranking = exhaustive_ranking(n_episodes=episodes, seed=config.seed, cache_dir=config.cache_dir,
                                     progress=config.progress, task=task, executor=executor)
    checks = calibration_checks(ranking, task)
    hand = None if checks["hand_designed"] is None else checks["hand_designed"]["index"]
    write_csv(ranking, out / "rank.csv")
    plot(ranking, hand, out / "rank.png")
    wall_s = time.perf_counter() - started
    report = {
        "task": ranking.task,
        "params": ranking.params,
        "n_episodes": ranking.n_episodes,
        "seed": ranking.seed,
        "n_orderings": len(ranking.orderings),
        "best": _row(ranking, ranking.best_index),
        "top_class_size": ranking.top_class_size,
        "top_class": [ranking.label(o) for o in ranking.top_class_orderings()],
        "checks": checks,
        "oracle_elapsed_s": ranking.elapsed_s,
        "from_cache": ranking.from_cache,
        "cache": ranking.cache_path,
        "simulator_fingerprint": task_fingerprint(task),
        "wall_s": wall_s,
    }
    write_json_atomic(out / "rank.json", report)
    write_text_atomic(out / "rank.md", render_markdown(ranking, checks, command, wall_s))
    report["text"] = (f"best {ranking.label(ranking.best)} value {ranking.best_value:.4f}; top class "
                      f"{ranking.top_class_size}/{len(ranking.orderings)}; {verdict(ranking, checks)}\n"
                      f"wrote {out / 'rank.md'}, rank.csv, rank.json, rank.png in {wall_s:.1f} s")
    return report


def main(args: argparse.Namespace) -> int:
    config = RankConfig.from_args(args)
    print(run_rank(config, f"python -m benchmarks rank --task {config.task.name}")["text"])
    return 0

"""Rank every ordering of the lifting task exhaustively and check the calibration (docs/design.md §3).

``python -m benchmarks rank [--episodes 500] [--seed 0] [--out results/rank] [--horizon H]
[--delta-z DZ] [--hurry-up-literal] [--param NAME=VALUE ...] [--cache-dir DIR | --no-cache]``

Evaluates all 120 orderings on the same episodes (:func:`benchmarks.oracle.exhaustive_ranking`)
and writes into ``--out``:

* ``rank.csv``: every ordering, best first: rank (ties share one), ordering (names, top layer
  first), index (``ppssa_envs.encode``), value (mean per-step team reward) and its 95% CI
  half-width, paired difference to the best and its half-width, top-class membership, success
  and failure rates, mean tilt and mean of the per-episode maximum tilt (degrees);
* ``rank.md``: the parameters, the top-class size, the calibration checks and a table of the
  top 10, the hand-designed ordering wherever it ranks and the bottom 5;
* ``rank.json``: the same checks as numbers;
* ``rank.png``: all 120 values sorted, with CI bars, the top class and the hand-designed
  ordering highlighted.

Calibration checks: (1) the hand-designed ordering ``ppssa_envs.HAND_DESIGNED`` is in the top
class; (2) the best *tilt-blind* ordering — ``push_more`` above both ``hurry_up`` and
``slow_down``; since ``push_more`` is always active, a tilt behaviour below it never controls,
so this is the task with the tilt behaviours left out — scores clearly lower than the
hand-designed one (the 95% CI of the paired difference lies below 0); (3) likewise the best
ordering with ``push_more`` above ``dont_go_fast``.

The ranking is cached in ``--cache-dir`` (default ``OUT/cache``) keyed by the parameters, the
number of episodes and the seed.

**Other tasks** (``--task NAME``, any name registered with :func:`ppssa_envs.core.task.register_task`,
e.g. ``--task lunar_lander``; ``--task-arg NAME=VALUE`` sets the task's keyword arguments, the
value read as JSON when it parses, else as a string; ``--horizon`` is passed on as
``horizon=``): all ``n!`` orderings on common episodes the same way, default ``--episodes`` the
task's ``oracle_episodes`` (else 100) and ``--out results/rank_NAME``. The CSV/Markdown columns
after the top class are the task's per-ordering outcome means (``Ranking.outcomes``). The checks
are the hand-designed ordering (the task's ``hand_designed``, when it has one) in the top class,
and, for each group of the task's ``calibration_groups(orderings)`` (``name -> (title, mask)``),
the group's best clearly lower than the hand-designed ordering.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    BenchmarkError,
    add_params_arguments,
    ordering_to_str,
    params_from_args,
    prepare_out_dir,
    write_bytes_atomic,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic, parse_task_arg, nonnegative_int)
from benchmarks.executor import add_executor_arguments, executor_from_args
from benchmarks.oracle import Ranking, exhaustive_ranking, simulator_fingerprint, task_fingerprint
from ppssa_envs import BEHAVIOR_NAMES, HAND_DESIGNED, encode

HELP = "rank all 120 orderings on common random episodes (the oracle) and check the calibration"

PUSH_MORE, DONT_GO_FAST, STOP_AT_GOAL, HURRY_UP, SLOW_DOWN = (BEHAVIOR_NAMES.index(n) for n in (
    "push_more", "dont_go_fast", "stop_at_goal", "hurry_up", "slow_down"))

CSV_COLUMNS = ("rank", "ordering", "index", "value", "ci95", "diff_to_best", "diff_ci95", "in_top_class",
               "success_rate", "failure_rate", "mean_tilt", "max_tilt")
N_TOP, N_BOTTOM = 10, 5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="lifting", metavar="NAME",
                        help="a registered task (default lifting; e.g. lunar_lander)")
    parser.add_argument("--task-arg", action="append", type=parse_task_arg, default=[], metavar="NAME=VALUE",
                        help="a keyword argument of a task other than lifting (repeatable; value read as JSON)")
    parser.add_argument("--episodes", type=int, default=None, metavar="N",
                        help="common random episodes per ordering (default 500; another task: its "
                             "oracle_episodes, else 100)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the episode seeds (default 0)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="output folder (default results/rank; another task: results/rank_NAME)")
    cache = parser.add_mutually_exclusive_group()
    cache.add_argument("--cache-dir", default=None, metavar="DIR",
                       help="where the oracle is cached (default OUT/cache)")
    cache.add_argument("--no-cache", action="store_true", help="neither read nor write the oracle cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_params_arguments(parser)
    add_executor_arguments(parser)


def default_out(args: argparse.Namespace) -> str:
    """The output folder without ``--out`` (the CLI locks and guards it like any other)."""
    return "results/rank" if getattr(args, "task", "lifting") == "lifting" else f"results/rank_{args.task}"


# --------------------------------------------------------------------------- checks
def _position(orderings: np.ndarray, behavior: int) -> np.ndarray:
    return np.argmax(orderings == behavior, axis=1)


def group_masks(orderings: np.ndarray) -> dict[str, np.ndarray]:
    """The calibration groups as boolean masks over the rows of ``orderings``."""
    push = _position(orderings, PUSH_MORE)
    return {
        "tilt_blind": (push < _position(orderings, HURRY_UP)) & (push < _position(orderings, SLOW_DOWN)),
        "push_more_above_dont_go_fast": push < _position(orderings, DONT_GO_FAST),
    }


def _row(ranking: Ranking, index: int) -> dict[str, Any]:
    return {
        "ordering": ordering_to_str(ranking.orderings[index], ranking.behavior_names),
        "index": int(index),
        "rank": ranking.rank_of(int(index)),
        "value": float(ranking.mean[index]),
        "ci95": float(ranking.ci95[index]),
        "diff_to_best": float(ranking.diff_to_best[index]),
        "diff_ci95": float(ranking.diff_ci95[index]),
        "in_top_class": bool(ranking.top_class[index]),
        "success_rate": float(ranking.success_rate[index]),
        "failure_rate": float(ranking.failure_rate[index]),
        "mean_tilt": float(ranking.mean_tilt[index]),
        "max_tilt": float(ranking.max_tilt[index]),
    }


def calibration_checks(ranking: Ranking) -> dict[str, Any]:
    """The calibration checks of docs/design.md §3 as a JSON-ready dict (see the module docstring)."""
    hand = encode(HAND_DESIGNED, len(BEHAVIOR_NAMES))
    checks: dict[str, Any] = {
        "hand_designed": _row(ranking, hand),
        "hand_designed_in_top_class": bool(ranking.top_class[hand]),
    }
    passed = checks["hand_designed_in_top_class"]
    for name, mask in group_masks(ranking.orderings).items():
        members = np.flatnonzero(mask)
        best = int(members[np.argmax(ranking.mean[members])])  # lowest index on ties
        diff, half = ranking.difference(best, hand)
        clearly_lower = diff + half < 0
        checks[name] = {
            "n_orderings": int(len(members)),
            "n_in_top_class": int(ranking.top_class[members].sum()),
            "best": _row(ranking, best),
            "diff_to_hand_designed": diff,
            "diff_to_hand_designed_ci95": half,
            "clearly_lower_than_hand_designed": bool(clearly_lower),
        }
        passed = passed and clearly_lower
    checks["passed"] = bool(passed)
    return checks


# --------------------------------------------------------------------------- outputs
def _fmt(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}f}"


def _pm(value: float, half: float, digits: int = 4) -> str:
    return f"{value:+.{digits}f} ± {half:.{digits}f}"


def _table(ranking: Ranking, rows: list[int | None], hand: int) -> list[str]:
    lines = [
        "| rank | ordering (top layer first) | index | value ± 95% CI | diff to best ± 95% CI | top class "
        "| success | failure | mean tilt | max tilt |",
        "|---:|---|---:|---|---|:---:|---:|---:|---:|---:|",
    ]
    for index in rows:
        if index is None:
            lines.append("| … | | | | | | | | | |")
            continue
        r = _row(ranking, index)
        name = f"`{r['ordering']}`" + (" **(hand-designed)**" if index == hand else "")
        lines.append(
            f"| {r['rank']} | {name} | {index} | {_fmt(r['value'])} ± {_fmt(r['ci95'])} "
            f"| {_pm(r['diff_to_best'], r['diff_ci95'])} | {'yes' if r['in_top_class'] else 'no'} "
            f"| {r['success_rate']:.1%} | {r['failure_rate']:.1%} | {r['mean_tilt']:.2f}° | {r['max_tilt']:.2f}° |"
        )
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
    """The report's parameter table and result lines, down to the calibration heading."""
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
        "## Calibration checks",
        "",
    ]


def render_markdown(ranking: Ranking, checks: dict[str, Any], wall_s: float | None = None) -> str:
    hand = checks["hand_designed"]["index"]
    best = _row(ranking, ranking.best_index)
    lines = [
        "# Exhaustive ranking of the lifting-task orderings",
        "",
        f"All {len(ranking.orderings)} orderings, each evaluated on the same {ranking.n_episodes} random "
        f"episodes (common random numbers; episode seeds from `SeedSequence({ranking.seed})`). Value = mean "
        "per-step team reward of an episode (the paper's V_T), averaged over the episodes, ± the 95% "
        "confidence half-width. *diff to best* is the mean paired per-episode difference to the best "
        "ordering; the **top class** holds the orderings whose 95% CI of that difference contains 0.",
        "",
        *_parameters_and_result(ranking, best),
    ]
    h = checks["hand_designed"]
    lines.append(
        f"* Hand-designed `{h['ordering']}`: rank {h['rank']}, value {_fmt(h['value'])} ± {_fmt(h['ci95'])}, "
        f"diff to best {_pm(h['diff_to_best'], h['diff_ci95'])} — "
        f"**{'in' if checks['hand_designed_in_top_class'] else 'NOT in'} the top class**."
    )
    titles = {
        "tilt_blind": "Tilt-blind (`push_more` above both `hurry_up` and `slow_down`: the tilt behaviours "
                      "never control)",
        "push_more_above_dont_go_fast": "`push_more` above `dont_go_fast` (the speed limit never controls)",
    }
    for name, title in titles.items():
        c = checks[name]
        b = c["best"]
        verdict = "clearly lower" if c["clearly_lower_than_hand_designed"] else "NOT clearly lower"
        lines.append(
            f"* {title}: {c['n_orderings']} orderings, {c['n_in_top_class']} of them in the top class. Best: "
            f"`{b['ordering']}` (rank {b['rank']}, value {_fmt(b['value'])} ± {_fmt(b['ci95'])}); paired "
            f"difference to the hand-designed {_pm(c['diff_to_hand_designed'], c['diff_to_hand_designed_ci95'])} "
            f"— **{verdict}** than the hand-designed."
        )
    lines += [
        "",
        f"Calibration **{'passed' if checks['passed'] else 'FAILED'}** (hand-designed in the top class, and "
        "both groups' best clearly lower: the 95% CI of the paired difference below 0).",
        "",
        f"## Top {N_TOP}, the hand-designed ordering, bottom {N_BOTTOM}",
        "",
    ]
    lines += _table(ranking, _shown_rows(ranking, hand), hand)
    lines += ["", "Every ordering is in `rank.csv`; the checks as numbers are in `rank.json`; the plot is "
              "`rank.png`."]
    if wall_s is not None:
        source = "loaded from the cache" if ranking.from_cache else "computed"
        lines.append(f"Oracle {source}; the command took {wall_s:.1f} s.")
    return "\n".join(lines) + "\n"


def write_csv(ranking: Ranking, path: Path) -> None:
    rows = []
    for index in ranking.order():
        row = _row(ranking, int(index))
        rows.append({column: row[column] for column in CSV_COLUMNS})
    write_csv_atomic(path, rows, CSV_COLUMNS)


def plot(ranking: Ranking, hand: int | None, path: Path, ylabel: str | None = None,
         title: str | None = None) -> None:
    """Every ordering's value with its 95% interval, sorted, the top class and the hand-designed
    ordering marked (the lifting task's labels unless ``ylabel`` / ``title`` are given)."""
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
    ax.set_ylabel(ylabel or "mean per-step team reward (95% CI)")
    ax.set_title(title or (f"All {len(order)} orderings on {ranking.n_episodes} common episodes "
                           f"(horizon {ranking.params.get('horizon')}, δz {ranking.params.get('delta_z')})"))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def main(args: argparse.Namespace) -> int:
    if getattr(args, "task", "lifting") != "lifting":
        return task_main(args)
    if getattr(args, "task_arg", None):
        raise BenchmarkError("--task-arg is for tasks other than lifting; use --param NAME=VALUE")
    if args.episodes is None:
        args.episodes = 500
    if args.out is None:
        args.out = "results/rank"
    started = time.perf_counter()
    params = params_from_args(args)
    out = prepare_out_dir(args.out)
    if args.episodes < 2:
        raise BenchmarkError(f"--episodes must be at least 2 (a confidence interval needs two), got {args.episodes}")
    cache_dir = None if args.no_cache else (Path(args.cache_dir) if args.cache_dir else out / "cache")
    if cache_dir is not None:
        prepare_out_dir(cache_dir)
    with executor_from_args(args, progress=not args.no_progress) as executor:
        ranking = exhaustive_ranking(params, n_episodes=args.episodes, seed=args.seed, cache_dir=cache_dir,
                                     progress=not args.no_progress, executor=executor)
    checks = calibration_checks(ranking)
    hand = checks["hand_designed"]["index"]

    write_csv(ranking, out / "rank.csv")
    plot(ranking, hand, out / "rank.png")
    wall_s = time.perf_counter() - started
    write_json_atomic(out / "rank.json", {
        "params": ranking.params,
        "n_episodes": ranking.n_episodes,
        "seed": ranking.seed,
        "n_orderings": len(ranking.orderings),
        "best": _row(ranking, ranking.best_index),
        "top_class_size": ranking.top_class_size,
        "top_class": [ordering_to_str(o) for o in ranking.top_class_orderings()],
        "checks": checks,
        "oracle_elapsed_s": ranking.elapsed_s,
        "from_cache": ranking.from_cache,
        "cache": ranking.cache_path,
        "simulator_fingerprint": simulator_fingerprint(),
        "wall_s": wall_s,
    })
    write_text_atomic(out / "rank.md", render_markdown(ranking, checks, wall_s))

    h = checks["hand_designed"]
    print(f"best {ordering_to_str(ranking.best)} value {ranking.best_value:.4f}; top class {ranking.top_class_size}"
          f"/{len(ranking.orderings)}; hand-designed rank {h['rank']}, "
          f"{'in' if checks['hand_designed_in_top_class'] else 'NOT in'} the top class; "
          f"calibration {'passed' if checks['passed'] else 'FAILED'}")
    print(f"wrote {out / 'rank.md'}, rank.csv, rank.json, rank.png in {wall_s:.1f} s")
    return 0


# --------------------------------------------------------------------------- other tasks
def build_task(args: argparse.Namespace) -> Any:
    """The task named by ``--task`` with its ``--task-arg`` (and ``--horizon``) keyword arguments."""
    from ppssa_envs.core.task import TASKS, make_task, unknown_task_message

    lifting_only = [flag for flag, value in (("--delta-z", args.delta_z), ("--hurry-up-literal", args.hurry_up_literal),
                                             ("--param", args.param)) if value]
    if lifting_only:
        raise BenchmarkError(f"{', '.join(lifting_only)} set lifting parameters; for task {args.task!r} use "
                             "--task-arg NAME=VALUE")
    if args.task not in TASKS:
        raise BenchmarkError(unknown_task_message(args.task))
    kwargs = dict(args.task_arg)
    if args.horizon is not None:
        kwargs["horizon"] = args.horizon
    try:
        return make_task(args.task, **kwargs)
    except ImportError as error:
        raise BenchmarkError(str(error)) from error
    except (TypeError, ValueError) as error:
        raise BenchmarkError(f"invalid arguments for task {args.task!r}: {error}") from error


def _task_row(ranking: Ranking, index: int) -> dict[str, Any]:
    row = {key: value for key, value in _row(ranking, index).items()
           if key not in ("success_rate", "failure_rate", "mean_tilt", "max_tilt")}
    row["ordering"] = ordering_to_str(ranking.orderings[index], ranking.behavior_names)
    row.update({name: float(values[index]) for name, values in ranking.outcomes.items()})
    return row


def task_calibration_checks(ranking: Ranking, task: Any) -> dict[str, Any]:
    """The checks for a task other than lifting (see the module docstring) as a JSON-ready dict."""
    hand_ordering = getattr(task, "hand_designed", None)
    if hand_ordering is None:
        return {"hand_designed": None, "passed": None}
    hand = ranking.index_of(tuple(int(b) for b in hand_ordering))
    checks: dict[str, Any] = {"hand_designed": _task_row(ranking, hand),
                              "hand_designed_in_top_class": bool(ranking.top_class[hand])}
    passed = checks["hand_designed_in_top_class"]
    groups = task.calibration_groups(ranking.orderings) if hasattr(task, "calibration_groups") else {}
    checks["groups"] = {}
    for name, (title, mask) in groups.items():
        members = np.flatnonzero(mask)
        best = int(members[np.argmax(ranking.mean[members])])
        diff, half = ranking.difference(best, hand)
        checks["groups"][name] = {
            "title": title,
            "n_orderings": int(len(members)),
            "n_in_top_class": int(ranking.top_class[members].sum()),
            "best": _task_row(ranking, best),
            "diff_to_hand_designed": diff,
            "diff_to_hand_designed_ci95": half,
            "clearly_lower_than_hand_designed": bool(diff + half < 0),
        }
        passed = passed and diff + half < 0
    checks["passed"] = bool(passed)
    return checks


def _task_table(ranking: Ranking, rows: list[int | None], hand: int | None) -> list[str]:
    outcome_names = list(ranking.outcomes)
    lines = ["| rank | ordering (top layer first) | index | value ± 95% CI | diff to best ± 95% CI | top class | "
             + " | ".join(outcome_names) + " |",
             "|---:|---|---:|---|---|:---:|" + "---:|" * len(outcome_names)]
    for index in rows:
        if index is None:
            lines.append("| … " + "| " * (6 + len(outcome_names)) + "|")
            continue
        r = _task_row(ranking, index)
        name = f"`{r['ordering']}`" + (" **(hand-designed)**" if index == hand else "")
        cells = [f"{r[n]:.1%}" if n.endswith("_rate") else f"{r[n]:.2f}" for n in outcome_names]
        lines.append(f"| {r['rank']} | {name} | {index} | {_fmt(r['value'])} ± {_fmt(r['ci95'])} "
                     f"| {_pm(r['diff_to_best'], r['diff_ci95'])} | {'yes' if r['in_top_class'] else 'no'} | "
                     + " | ".join(cells) + " |")
    return lines


def render_task_markdown(ranking: Ranking, checks: dict[str, Any], command: str, wall_s: float | None = None) -> str:
    hand = None if checks["hand_designed"] is None else checks["hand_designed"]["index"]
    best = _task_row(ranking, ranking.best_index)
    n = len(ranking.orderings)
    lines = [
        f"# Exhaustive ranking of the `{ranking.task}` orderings",
        "",
        f"`{command}`: all {n} orderings, each evaluated on the same {ranking.n_episodes} episodes "
        f"(common random numbers; episode seeds from `SeedSequence({ranking.seed})`, `env.reset(seed=...)`). "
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
            f"* Hand-designed `{h['ordering']}`: rank {h['rank']}, value {_fmt(h['value'])} ± {_fmt(h['ci95'])}, "
            f"diff to best {_pm(h['diff_to_best'], h['diff_ci95'])} — "
            f"**{'in' if checks['hand_designed_in_top_class'] else 'NOT in'} the top class**.")
        for c in checks["groups"].values():
            b = c["best"]
            verdict = "clearly lower" if c["clearly_lower_than_hand_designed"] else "NOT clearly lower"
            lines.append(
                f"* {c['title']}: {c['n_orderings']} orderings, {c['n_in_top_class']} of them in the top class. "
                f"Best: `{b['ordering']}` (rank {b['rank']}, value {_fmt(b['value'])} ± {_fmt(b['ci95'])}); paired "
                f"difference to the hand-designed {_pm(c['diff_to_hand_designed'], c['diff_to_hand_designed_ci95'])} "
                f"— **{verdict}** than the hand-designed.")
        lines += ["", f"Calibration **{'passed' if checks['passed'] else 'FAILED'}** (hand-designed in the top "
                  "class, and every group's best clearly lower: the 95% CI of the paired difference below 0)."]
    rows = _shown_rows(ranking, ranking.best_index if hand is None else hand)
    lines += ["", f"## Top {N_TOP}, the hand-designed ordering, bottom {N_BOTTOM}", ""]
    lines += _task_table(ranking, rows, hand)
    lines += ["", "Every ordering is in `rank.csv`; the checks as numbers are in `rank.json`; the plot is "
              "`rank.png`."]
    if wall_s is not None:
        source = "loaded from the cache" if ranking.from_cache else "computed"
        lines.append(f"Oracle {source}; the command took {wall_s:.1f} s.")
    return "\n".join(lines) + "\n"


def _task_plot(ranking: Ranking, hand: int | None, path: Path) -> None:
    plot(ranking, hand, path, ylabel="episode reward (mean per-step reward over the horizon, 95% CI)",
         title=f"{ranking.task}: all {len(ranking.orderings)} orderings on {ranking.n_episodes} common episodes "
               f"(horizon {ranking.params.get('horizon')})")


def task_main(args: argparse.Namespace) -> int:
    """``rank --task NAME`` for a task other than lifting."""
    started = time.perf_counter()
    task = build_task(args)
    episodes = args.episodes if args.episodes is not None else int(getattr(task, "oracle_episodes", 100))
    if episodes < 2:
        raise BenchmarkError(f"--episodes must be at least 2 (a confidence interval needs two), got {episodes}")
    out = prepare_out_dir(args.out if args.out is not None else f"results/rank_{args.task}")
    cache_dir = None if args.no_cache else (Path(args.cache_dir) if args.cache_dir else out / "cache")
    if cache_dir is not None:
        prepare_out_dir(cache_dir)
    with executor_from_args(args, progress=not args.no_progress) as executor:
        ranking = exhaustive_ranking(n_episodes=episodes, seed=args.seed, cache_dir=cache_dir,
                                     progress=not args.no_progress, task=task, executor=executor)
    checks = task_calibration_checks(ranking, task)
    hand = None if checks["hand_designed"] is None else checks["hand_designed"]["index"]
    rows = [_task_row(ranking, int(i)) for i in ranking.order()]
    write_csv_atomic(out / "rank.csv", rows, list(CSV_COLUMNS[:8]) + list(ranking.outcomes))
    _task_plot(ranking, hand, out / "rank.png")
    wall_s = time.perf_counter() - started
    write_json_atomic(out / "rank.json", {
        "task": ranking.task,
        "params": ranking.params,
        "n_episodes": ranking.n_episodes,
        "seed": ranking.seed,
        "n_orderings": len(ranking.orderings),
        "best": _task_row(ranking, ranking.best_index),
        "top_class_size": ranking.top_class_size,
        "top_class": [ordering_to_str(o, ranking.behavior_names) for o in ranking.top_class_orderings()],
        "checks": checks,
        "oracle_elapsed_s": ranking.elapsed_s,
        "from_cache": ranking.from_cache,
        "cache": ranking.cache_path,
        "simulator_fingerprint": task_fingerprint(task),
        "wall_s": wall_s,
    })
    command = f"python -m benchmarks rank --task {args.task}" + (f" --episodes {args.episodes}" if args.episodes else "")
    write_text_atomic(out / "rank.md", render_task_markdown(ranking, checks, command, wall_s))
    verdict = ("no hand-designed ordering" if hand is None else
               f"hand-designed rank {checks['hand_designed']['rank']}, "
               f"{'in' if checks['hand_designed_in_top_class'] else 'NOT in'} the top class; "
               f"calibration {'passed' if checks['passed'] else 'FAILED'}")
    print(f"best {ranking.label(ranking.best)} value {ranking.best_value:.4f}; top class {ranking.top_class_size}"
          f"/{len(ranking.orderings)}; {verdict}")
    print(f"wrote {out / 'rank.md'}, rank.csv, rank.json, rank.png in {wall_s:.1f} s")
    return 0

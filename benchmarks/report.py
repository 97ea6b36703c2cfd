"""The reports of ``compare``: ``table.md`` (:func:`render_table`) and the plots ``regret.png`` and
``learning_curves.png`` (:func:`plot`), from the summary of :func:`benchmarks.metrics.summarize`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import write_bytes_atomic
from benchmarks.metrics import REACH_METRICS

__all__ = ["render_table", "plot"]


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


def _arguments(kwargs: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in kwargs.items()) if kwargs else "default arguments"


def render_table(summary: dict[str, Any]) -> str:
    o, c = summary["oracle"], summary["config"]
    lines = [f"# Comparison at equal budgets of `{c['task']}` episodes", "",
             f"Task: `{c['task']}` ({_arguments(c['task_kwargs'])}; horizon {o['params'].get('horizon')} steps). " +
             f"Oracle: every ordering on {o['n_episodes']} common episodes; best `{o['best']}` "
             f"(value {o['best_value']:.3f}), top class of {o['top_class_size']}, mean value of a random ordering "
             f"{o['random_value']:.3f}, so '95%' means a value of at least {o['reach_threshold_value']:.3f}.", "",
             "Performance: mean episode reward over the last 10% of the budget (± 95% CI over runs). "
             "Regret: best value minus the true value of the final greedy ordering (mean, 95% bootstrap CI). "
             "Episodes to 95%: median over runs of the first episode whose greedy ordering is 95% of the way "
             "from a random ordering's value to the best (share of runs that reach it); 'and stay': the first "
             "episode from which the greedy ordering stays there until the budget's end. Wall: seconds per run "
             "(learner + its share of the batched simulation).", ""]
    for note in summary["notes"]:
        lines.append(f"* {note}")
    if summary["notes"]:
        lines.append("")
    for budget in c["budgets"]:
        lines += [f"## Budget {budget} episodes", "",
                  "| method | runs | performance | simple regret [95% CI] | in top class | episodes to 95% "
                  "| ... and stay | wall s/run |",
                  "|---|---|---|---|---|---|---|---|"]
        for method, s in summary["methods"].items():
            e = s["budgets"][str(budget)]
            r = e["simple_regret"]
            ci = "" if r["ci95_low"] is None else f" [{r['ci95_low']:.3f}, {r['ci95_high']:.3f}]"
            wall = "" if e["wall_s_per_run"] is None else f"{e['wall_s_per_run']:.2f}"
            perf = e["performance"]
            perf_text = f"{perf['mean']:.3f}" + ("" if not math.isfinite(perf["ci95"]) else f" ± {perf['ci95']:.3f}")
            lines.append(f"| {method} | {s['runs']} | {perf_text} | {r['mean']:.3f}{ci} | "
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


def plot(out: Path, config: Any, oracle: Any, data: dict) -> None:
    """``regret.png`` (regret of the greedy ordering against episodes, log x) and
    ``learning_curves.png`` (episode reward, smoothed), mean over runs with 95% bands."""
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
        keys = [(method, s, length) for s in range(config.n_runs(method))]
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
    ax.set_title(f"Regret against episodes (mean over runs, 95% bands); best {oracle.best_value:.3f}",
                 fontsize=10)
    ax = figures["learning_curves.png"][1]
    ax.axhline(oracle.best_value, color="black", ls=":", lw=1, label="best ordering")
    ax.axhline(float(oracle.mean.mean()), color="grey", ls=":", lw=1, label="random ordering (mean)")
    ax.set_xscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward (mean per-step reward)" + (f", moving mean of {window}" if window > 1 else ""))
    ax.set_title("Learning curves (mean over runs, 95% bands; exploration included)", fontsize=10)
    for name, (fig, ax) in figures.items():
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, ncol=2)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        write_bytes_atomic(out / name, buffer.getvalue())

"""The suite's metrics and outputs (:mod:`benchmarks.suite`, ``docs/suite.md``).

Per run, from the true value ``V`` of the greedy ordering after every episode and of every played
ordering (:func:`run_record`), with ``V*`` the best value and ``V_rand`` the mean value of a
uniformly random ordering (the normalisation of ``benchmarks/synthetic.py`` and ``compare``):

* **simple regret** at budget ``b``: ``(V* - V(greedy after episode b)) / (V* - V_rand)``
  (0: the best; 1: a random ordering's expected value);
* **within 5%**: simple regret <= 0.05 (95% of the way from random to the best);
* **in top class**: the greedy ordering is in the exact top class (exact values: equal to the
  best up to rounding; an exhaustive ranking: the top equivalence class of
  :func:`benchmarks.stats.top_equivalence_class`);
* **episodes to 95%** (first reach) and **... and stay** (the first episode from which the greedy
  ordering stays within 5% up to episode ``b``), and **episodes to the top class and stay**;
  ``None`` when not reached;
* **cumulative regret** at ``b``: ``Σ_{e <= b} (V* - V(played ordering e)) / (V* - V_rand)``: the
  online cost of learning in episodes of random play (the played ordering's true value, so the
  episode noise does not enter: the pseudo-regret of the bandit literature).

Per (world, method, budget): the mean simple regret with a 95% percentile-bootstrap interval,
the shares within 5% and in the top class, the medians of the episode counts (runs that do not
reach count as later than ``b``: a median of ``None`` is "> b"), the mean cumulative regret.

Across worlds (:func:`aggregates`), with ``rliable`` (Agarwal et al., NeurIPS 2021; the optional
extra ``suite``): on the worlds where every chosen method ran, the normalised score
``1 - simple regret`` per (run, world): its **IQM** (interquartile mean) with a stratified
bootstrap 95% interval, the **performance profile** (share of runs whose score exceeds ``τ``,
``τ`` in 0, 0.05, ..., 1) and the **probability of improvement** ``P(X > Y)`` of every method that
reads the trace over every other method, each with its interval (seeded: reproducible).

Outputs: ``summary.json``, ``table.md``, ``table.csv`` (per world, method, budget), ``runs.csv``
(per world, method, seed, budget), ``curves.csv`` (mean normalised simple and cumulative regret at
log-spaced episodes), ``curves.png`` (per world) and ``performance_profile.png``; none of them
depends on timing, so a resumed run writes the same bytes. Wall times go to ``execution.json``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.common import (BenchmarkError, to_jsonable, write_bytes_atomic, write_csv_atomic,
                               write_json_atomic, write_text_atomic)

__all__ = ["RLIABLE_INSTALL", "require_rliable", "first_stay", "run_record", "summarise", "aggregates",
           "iqm", "probability_of_improvement", "write_outputs", "write_execution"]

RLIABLE_INSTALL = "pip install -e .[suite]"
WITHIN = 0.05
#: τ of the performance profile (normalised score)
TAUS = tuple(round(t, 2) for t in np.linspace(0.0, 1.0, 21))
CURVE_POINTS = 40
N_BOOTSTRAP = 9999


def require_rliable():
    """``rliable.library`` and ``rliable.metrics``, or a :class:`BenchmarkError` naming the extra."""
    try:
        from rliable import library, metrics
    except Exception as error:  # ImportError, or arch failing on pandas 3 (AttributeError, TypeError)
        raise BenchmarkError(f"the suite's aggregates need rliable 1.2.0 with pandas < 3: {RLIABLE_INSTALL} "
                             f"(import failed: {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''})"
                             ) from None
    return library, metrics


# --------------------------------------------------------------------------- per run
def first_stay(good: np.ndarray) -> int | None:
    """The first episode (1-based) from which ``good`` holds to the end; None when its last is false."""
    good = np.asarray(good, dtype=bool)
    if not good.size or not good[-1]:
        return None
    bad = np.flatnonzero(~good)
    return int(bad[-1] + 2) if bad.size else 1


def _first(good: np.ndarray) -> int | None:
    hit = np.flatnonzero(good)
    return int(hit[0] + 1) if hit.size else None


def curve_episodes(length: int) -> list[int]:
    """Log-spaced episodes 1..length (at most :data:`CURVE_POINTS`) where curves are recorded."""
    return sorted({int(round(x)) for x in np.geomspace(1, length, CURVE_POINTS)} | {length})


def run_record(greedy_value: np.ndarray, greedy_top: np.ndarray, played_value: np.ndarray, oracle: Any,
               budgets: Sequence[int], greedy_labels: Sequence[str]) -> dict[str, Any]:
    """One run's metrics at each budget and its curves (module docstring), JSON-ready."""
    gap = oracle.best_value - oracle.random_value
    scale = gap if gap > 0 else 1.0  # every ordering equally good: regret 0 everywhere
    simple = (oracle.best_value - np.asarray(greedy_value, dtype=np.float64)) / scale
    cumulative = np.cumsum((oracle.best_value - np.asarray(played_value, dtype=np.float64)) / scale)
    top = np.asarray(greedy_top, dtype=bool)
    per_budget = {}
    for budget, label in zip(budgets, greedy_labels):
        good = simple[:budget] <= WITHIN
        per_budget[str(budget)] = {
            "simple_regret": float(simple[budget - 1]), "within_5pct": bool(good[-1]),
            "in_top_class": bool(top[budget - 1]), "episodes_to_95": _first(good),
            "episodes_to_95_stay": first_stay(good), "episodes_to_top_stay": first_stay(top[:budget]),
            "cumulative_regret": float(cumulative[budget - 1]), "greedy": label,
            "greedy_value": float(greedy_value[budget - 1])}
    episodes = curve_episodes(len(simple))
    return {"budgets": per_budget, "curve": {"episodes": episodes,
                                             "simple": [float(simple[e - 1]) for e in episodes],
                                             "cumulative": [float(cumulative[e - 1]) for e in episodes]}}


# --------------------------------------------------------------------------- per world
def _bootstrap(samples: np.ndarray, seed: int) -> tuple[float | None, float | None]:
    from benchmarks.metrics import bootstrap_ci

    if np.ptp(samples) == 0:  # a constant sample: its mean, exactly (scipy warns on degenerate samples)
        return (float(samples[0]), float(samples[0])) if samples.size > 1 else (None, None)
    return bootstrap_ci(samples, seed=seed)


def _median_episodes(values: list[int | None]) -> float | None:
    median = float(np.median([math.inf if v is None else v for v in values]))
    return median if math.isfinite(median) else None


def _records_by_cell(records: Sequence[dict[str, Any]]) -> dict[tuple[str, str, int], list[dict[str, Any]]]:
    """Per (world, method, budget): the runs' metrics at that budget (from the unit that ran that
    long: a budget-dependent method's own run, else the longest)."""
    cells: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
    for record in records:
        for run in record["runs"]:
            for budget, metrics in run["budgets"].items():
                cells.setdefault((record["world"], record["method"], int(budget)), []).append(metrics)
    return cells


def summarise(records: Sequence[dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """One row per (world, method, budget), in the records' order."""
    rows = []
    for k, ((world, method, budget), runs) in enumerate(_records_by_cell(records).items()):
        simple = np.array([r["simple_regret"] for r in runs])
        cumulative = np.array([r["cumulative_regret"] for r in runs])
        low, high = _bootstrap(simple, seed + k)
        rows.append({
            "world": world, "method": method, "budget": budget, "seeds": len(runs),
            "simple_regret": float(simple.mean()), "simple_regret_ci95_low": low, "simple_regret_ci95_high": high,
            "within_5pct_share": float(np.mean([r["within_5pct"] for r in runs])),
            "top_class_share": float(np.mean([r["in_top_class"] for r in runs])),
            "episodes_to_95_median": _median_episodes([r["episodes_to_95"] for r in runs]),
            "episodes_to_95_stay_median": _median_episodes([r["episodes_to_95_stay"] for r in runs]),
            "episodes_to_top_stay_median": _median_episodes([r["episodes_to_top_stay"] for r in runs]),
            "cumulative_regret": float(cumulative.mean()),
        })
    return rows


def _rank_key(row: dict[str, Any]) -> tuple[float, float]:
    return row["simple_regret"], row["cumulative_regret"]


def best_per_world(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per world at its largest budget: the best method (lowest mean simple regret, then lowest
    cumulative regret) and the place of each method that reads the trace."""
    result = []
    for world in dict.fromkeys(r["world"] for r in rows):
        mine = [r for r in rows if r["world"] == world]
        budget = max(r["budget"] for r in mine)
        ranked = sorted((r for r in mine if r["budget"] == budget), key=_rank_key)
        places = {r["method"]: i + 1 for i, r in enumerate(ranked)}
        trace = [m for m in places if ppssa_learners.spec(m).uses_trace]
        result.append({"world": world, "budget": budget, "best": ranked[0]["method"],
                       "best_simple_regret": ranked[0]["simple_regret"], "methods": len(ranked),
                       "trace_places": {m: places[m] for m in trace}})
    return result


# --------------------------------------------------------------------------- across worlds (rliable)
def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of every (run, world) score: ``rliable.metrics.aggregate_iqm``."""
    _, metrics = require_rliable()
    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=np.float64)))


def score_matrices(records: Sequence[dict[str, Any]], methods: Sequence[str], budget: int
                   ) -> tuple[list[str], int, dict[str, np.ndarray]]:
    """The worlds where every method has runs at ``budget``, the runs per world used (the fewest
    any of them has: the first ones), and per method the ``(runs, worlds)`` normalised scores."""
    cells = _records_by_cell(records)
    worlds = [w for w in dict.fromkeys(r["world"] for r in records)
              if all((w, m, budget) in cells for m in methods)]
    if not worlds:
        return [], 0, {}
    runs = min(len(cells[(w, m, budget)]) for w in worlds for m in methods)
    matrices = {m: np.array([[1.0 - cells[(w, m, budget)][r]["simple_regret"] for w in worlds]
                             for r in range(runs)]) for m in methods}
    return worlds, runs, matrices


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """``P(X > Y)`` (ties count one half) per world, averaged over the worlds: what
    ``rliable.metrics.probability_of_improvement`` computes (a Mann-Whitney U statistic per world
    through scipy, about 3 ms each), in one vectorised step, so that thousands of bootstrap
    replications take seconds (``tests/test_suite.py`` checks that the two agree)."""
    difference = np.asarray(scores_x, dtype=np.float64)[:, None, :] - np.asarray(scores_y, dtype=np.float64)[None]
    return float(((difference > 0) + 0.5 * (difference == 0)).mean(axis=(0, 1)).mean())


def _interval_estimates(library: Any, scores: dict[str, Any], function: Any, reps: int, seed: int):
    """``rliable.library.get_interval_estimates`` (stratified bootstrap over runs, per world),
    seeded. rliable 1.2.0 draws its resamples from NumPy's global generator
    (``StratifiedBootstrap.update_indices`` calls ``np.random.choice``, whatever ``random_state``
    says), so the global state is seeded for the call and restored after it."""
    import warnings

    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch's notice that random_state will change: rliable's to heed
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            return library.get_interval_estimates(scores, function, reps=reps,
                                                  random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(saved)


def aggregates(records: Sequence[dict[str, Any]], methods: Sequence[str], budgets: Sequence[int],
               reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Per budget: IQM, performance profile and probability of improvement with stratified
    bootstrap intervals (``rliable``), on the worlds every method ran at that budget."""
    library, metrics = require_rliable()
    result: dict[str, Any] = {}
    trace = [m for m in methods if ppssa_learners.spec(m).uses_trace]
    for k, budget in enumerate(budgets):
        worlds, runs, scores = score_matrices(records, methods, budget)
        if not worlds or runs < 2:
            result[str(budget)] = {"worlds": worlds, "runs": runs,
                                   "note": "fewer than two runs on the worlds every method ran"}
            continue
        base = seed * 1000 + k * 10
        point, interval = _interval_estimates(library, scores, lambda s: np.array([metrics.aggregate_iqm(s)]),
                                              reps, base)
        profile, profile_ci = _interval_estimates(
            library, scores, lambda s: np.array([np.mean(s > tau) for tau in TAUS]), reps, base + 1)
        pairs = {f"{x},{y}": (scores[x], scores[y]) for x in trace for y in methods if y != x}
        improvement, improvement_ci = (_interval_estimates(library, pairs, probability_of_improvement, reps, base + 2)
                                       if pairs else ({}, {}))

        def bounds(ci: Any) -> list[float]:
            low, high = np.ravel(ci[0]), np.ravel(ci[1])
            return [float(low[0]), float(high[0])]

        result[str(budget)] = {
            "worlds": worlds, "runs": runs,
            "iqm": {m: {"value": float(np.ravel(point[m])[0]), "ci95": bounds(interval[m])} for m in methods},
            "performance_profile": {"tau": list(TAUS), **{m: {"share": np.ravel(profile[m]).tolist(),
                                                              "ci95_low": np.ravel(profile_ci[m][0]).tolist(),
                                                              "ci95_high": np.ravel(profile_ci[m][1]).tolist()}
                                                          for m in methods}},
            "probability_of_improvement": {p: {"value": float(np.ravel(improvement[p])[0]),
                                               "ci95": bounds(improvement_ci[p])} for p in pairs},
        }
    return result


# --------------------------------------------------------------------------- outputs
RUN_FIELDS = ("world", "method", "seed", "budget", "simple_regret", "within_5pct", "in_top_class",
              "episodes_to_95", "episodes_to_95_stay", "episodes_to_top_stay", "cumulative_regret",
              "greedy", "greedy_value")


def _run_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for record in records:
        for seed, run in enumerate(record["runs"]):
            for budget, metrics in run["budgets"].items():
                rows.append({"world": record["world"], "method": record["method"], "seed": seed,
                             "budget": int(budget), **{k: ("" if v is None else v) for k, v in metrics.items()}})
    return rows


def _curve_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    longest: dict[tuple[str, str], dict[str, Any]] = {}
    for record in records:
        key = (record["world"], record["method"])
        if key not in longest or record["run_budget"] > longest[key]["run_budget"]:
            longest[key] = record
    rows = []
    for (world, method), record in longest.items():
        episodes = record["runs"][0]["curve"]["episodes"]
        simple = np.array([run["curve"]["simple"] for run in record["runs"]])
        cumulative = np.array([run["curve"]["cumulative"] for run in record["runs"]])
        for i, episode in enumerate(episodes):
            rows.append({"world": world, "method": method, "episode": episode,
                         "simple_regret": float(simple[:, i].mean()), "cumulative_regret": float(cumulative[:, i].mean())})
    return rows


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _episodes(value: float | None, budget: int) -> str:
    return f"> {budget}" if value is None else f"{value:g}"


def render(summary: dict[str, Any], short: bool = False) -> str:
    """``table.md`` (``short``: the closing lines only, for the terminal)."""
    closing = ["## Best method per world (largest budget; lowest mean simple regret)", "",
               "| world | budget | best | its simple regret | places of the trace-reading methods |", "|---|---|---|---|---|"]
    for b in summary["best_per_world"]:
        places = ", ".join(f"{m} {p}/{b['methods']}" for m, p in b["trace_places"].items()) or "–"
        closing.append(f"| {b['world']} | {b['budget']} | {b['best']} | {b['best_simple_regret']:.3f} | {places} |")
    if short:
        return "\n".join(closing)
    p = summary["protocol"]
    lines = ["# Suite", "",
             f"Methods: {', '.join(p['methods'])}. Seeds {p['seeds']}, budgets {p['budgets']} (capped per world "
             f"below), base seed {p['seed']}{', --quick' if p['quick'] else ''}.", "",
             "Simple regret: (V* - V(greedy)) / (V* - V_rand), mean over seeds [95% bootstrap]; within 5%: "
             "simple regret <= 0.05; top: the greedy ordering is in the exact top class; to 95% / to top "
             "'and stay': median first episode from which the greedy ordering stays there up to the budget "
             "('> b': not reached by half the runs); cumulative: Σ (V* - V(played)) / (V* - V_rand) over the "
             "budget's episodes. Definitions: docs/suite.md.", "",
             "## Worlds", "",
             "| world | task | n | shift | oracle | best | V* | V_rand | top class | orderings within 5% | reward of "
             "the controlling sequence | seeds | budgets |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, w in summary["worlds"].items():
        o = w["oracle"]
        oracle = "exact" if o["kind"] == "exact" else f"ranking, {o['oracle_episodes']} episodes"
        lines.append(f"| {name} | {w['task']} | {w['n_behaviors']} | {w['shift']:g} | {oracle} | `{o['best']}` | "
                     f"{o['best_value']:.4f} | {o['random_value']:.4f} | {_fmt(o['top_class_size'])} | "
                     f"{_fmt(o.get('within_5pct'))} | {_fmt(w['controlling_sequence_reward'])} | {w['seeds']} | {w['budgets']} |")
    lines.append("")
    for name in summary["worlds"]:
        lines += [f"## {name}", "", "| method | budget | seeds | simple regret [95% CI] | within 5% | top | "
                  "to 95% and stay | to top and stay | cumulative |", "|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in summary["table"] if r["world"] == name):
            ci = ("" if r["simple_regret_ci95_low"] is None else
                  f" [{r['simple_regret_ci95_low']:.3f}, {r['simple_regret_ci95_high']:.3f}]")
            lines.append(f"| {r['method']} | {r['budget']} | {r['seeds']} | {r['simple_regret']:.3f}{ci} | "
                         f"{r['within_5pct_share']:.0%} | {r['top_class_share']:.0%} | "
                         f"{_episodes(r['episodes_to_95_stay_median'], r['budget'])} | "
                         f"{_episodes(r['episodes_to_top_stay_median'], r['budget'])} | {r['cumulative_regret']:.1f} |")
        lines.append("")
    lines += closing + [""]
    lines += ["## Across worlds (rliable: stratified bootstrap 95% intervals)", "",
              "Normalised score 1 - simple regret, on the worlds where every method ran (the first runs of each, "
              "as many as the fewest), IQM and probability of improvement P(X > Y) of each trace-reading method "
              "X over each other method Y.", ""]
    for budget, a in summary["aggregates"].items():
        if "iqm" not in a:
            lines += [f"Budget {budget}: {a['note']} ({len(a['worlds'])} worlds).", ""]
            continue
        lines += [f"### Budget {budget}: {len(a['worlds'])} worlds, {a['runs']} runs each", "",
                  "| method | IQM [95% CI] |", "|---|---|"]
        for method, v in sorted(a["iqm"].items(), key=lambda item: -item[1]["value"]):
            lines.append(f"| {method} | {v['value']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}] |")
        if a["probability_of_improvement"]:
            lines += ["", "| X | Y | P(X > Y) [95% CI] |", "|---|---|---|"]
            for pair, v in a["probability_of_improvement"].items():
                x, y = pair.split(",")
                lines.append(f"| {x} | {y} | {v['value']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}] |")
        lines.append("")
    skipped = summary["skipped"]
    if skipped["worlds"] or skipped["pairs"]:
        lines += ["## Skipped", ""] + [f"* {why}" for why in skipped["worlds"].values()]
        lines += [f"* {pair}: {why}" for pair, why in skipped["pairs"].items()] + [""]
    lines += ["![curves](curves.png)", "", "![performance profile](performance_profile.png)", ""]
    return "\n".join(lines)


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def plot(out: Path, summary: dict[str, Any], curves: list[dict[str, Any]]) -> None:
    """``curves.png``: mean normalised simple regret against episodes, one panel per world;
    ``performance_profile.png``: the largest budget's profile with its intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(summary["worlds"])
    methods = summary["protocol"]["methods"]
    colors = {m: plt.get_cmap("tab20")(i % 20) for i, m in enumerate(methods)}
    cols = min(4, len(worlds))
    rows = -(-len(worlds) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax, world in zip(axes.flat, worlds):
        for method in methods:
            points = [c for c in curves if c["world"] == world and c["method"] == method]
            if points:
                style = "-" if ppssa_learners.spec(method).uses_trace else "--"
                ax.plot([c["episode"] for c in points], [c["simple_regret"] for c in points], style,
                        color=colors[method], label=method, lw=1.3)
        ax.set_xscale("log")
        ax.set_title(world, fontsize=9)
        ax.set_xlabel("episode", fontsize=8)
        ax.set_ylabel("normalised simple regret", fontsize=8)
        ax.grid(alpha=0.3, which="both")
    for ax in list(axes.flat)[len(worlds):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, ncol=2)
    write_bytes_atomic(out / "curves.png", _png(fig))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    budgets = [b for b, a in summary["aggregates"].items() if "performance_profile" in a]
    if budgets:
        budget = budgets[-1]
        profile = summary["aggregates"][budget]["performance_profile"]
        for method in methods:
            entry = profile[method]
            ax.plot(profile["tau"], entry["share"], color=colors[method], label=method, lw=1.3)
            ax.fill_between(profile["tau"], entry["ci95_low"], entry["ci95_high"], color=colors[method], alpha=0.15)
        ax.set_title(f"Performance profile at budget {budget} "
                     f"({len(summary['aggregates'][budget]['worlds'])} worlds; 95% stratified bootstrap)", fontsize=9)
    ax.set_xlabel("normalised score τ (1 - simple regret)")
    ax.set_ylabel("share of runs with score > τ")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    write_bytes_atomic(out / "performance_profile.png", _png(fig))


def write_outputs(out: Path, config: Any, worlds: dict[str, Any], records: Sequence[dict[str, Any]],
                  skipped: dict[str, dict[str, str]], notes: Sequence[str] = ()) -> dict[str, Any]:
    """Every output file of the suite from the unit records (in the planned order); the summary."""
    methods = [m for m in config.methods if any(r["method"] == m for r in records)]
    budgets = sorted({int(b) for r in records for run in r["runs"] for b in run["budgets"]})
    table = summarise(records, seed=config.seed)
    summary = {
        "protocol": {"worlds": list(worlds), "methods": methods, "seeds": config.runs,
                     "budgets": list(config.budgets), "seed": config.seed, "quick": config.quick,
                     "bootstrap_reps": config.bootstrap_reps, "within": WITHIN},
        "worlds": worlds, "table": table, "best_per_world": best_per_world(table),
        "aggregates": aggregates(records, methods, budgets, reps=config.bootstrap_reps, seed=config.seed),
        "skipped": skipped, "notes": list(notes),
    }
    summary = to_jsonable(summary)
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "table.md", render(summary))
    write_csv_atomic(out / "table.csv", [{k: ("" if v is None else v) for k, v in r.items()} for r in table])
    write_csv_atomic(out / "runs.csv", _run_rows(records), header=RUN_FIELDS)
    curves = _curve_rows(records)
    write_csv_atomic(out / "curves.csv", curves, header=("world", "method", "episode", "simple_regret",
                                                         "cumulative_regret"))
    plot(out, summary, curves)
    summary["text_short"] = render(summary, short=True)
    return summary


def write_execution(out: Path, execution: dict[str, Any], notes: Sequence[str] = ()) -> None:
    """``execution.json``: where and how long the units ran (varies between runs, unlike the results)."""
    write_json_atomic(out / "execution.json", {**execution, "notes": list(notes)})


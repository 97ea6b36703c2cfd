"""The metrics of ``compare`` (definitions: ``docs/baselines.md``): per method and budget, from the
runs' first ``b`` episodes and the oracle's true values (a :class:`~benchmarks.oracle.Ranking`).

:func:`budget_metrics` (performance, simple regret with a bootstrap interval, top-class share,
episodes to 95% and to 95% for good), :func:`summarize` (every method and budget, JSON-ready) and
:func:`fastest` (which method needs the fewest episodes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

import ppssa_learners
from benchmarks.options import learner_seed
from benchmarks.stats import mean_and_ci

__all__ = ["REACH_FRACTION", "LAST_FRACTION", "N_BOOTSTRAP", "REACH_METRICS", "normalized_value",
           "episodes_to_reach", "bootstrap_ci", "budget_metrics", "summarize", "fastest"]

REACH_FRACTION = 0.95
LAST_FRACTION = 0.10
N_BOOTSTRAP = 9999
REACH_METRICS = {"episodes_to_95": "first reach", "episodes_to_95_stay": "reach and stay"}


def _trace_methods(methods: Sequence[str]) -> list[str]:
    return [m for m in methods if ppssa_learners.spec(m).uses_trace]


def normalized_value(values: np.ndarray, oracle: Any) -> np.ndarray:
    """``(V - V_rand) / (V* - V_rand)``: 0 for a random ordering's expected value, 1 for the best."""
    random_value = float(oracle.mean.mean())
    return (np.asarray(values, dtype=np.float64) - random_value) / (oracle.best_value - random_value)


def episodes_to_reach(greedy_values: np.ndarray, oracle: Any, fraction: float = REACH_FRACTION,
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


def budget_metrics(rewards: np.ndarray, greedy: np.ndarray, oracle: Any, budget: int,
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


def summarize(config: Any, oracle: Any, data: dict, ledger: dict) -> dict[str, Any]:
    """Per method and budget metrics, the fastest method and the definitions, JSON-ready."""
    random_value = float(oracle.mean.mean())
    methods: dict[str, Any] = {}
    for method in config.methods:
        n = config.n_runs(method)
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
                           "runs": n, "budget_dependent": spec.budget_dependent,
                           "budgets": per_budget}
    summary = {
        "config": {**config.identity(), "out": str(config.out), "batch": config.batch},
        "oracle": {"best": oracle.label(oracle.best), "best_value": oracle.best_value,
                   "random_value": random_value,
                   "reach_threshold_value": random_value + REACH_FRACTION * (oracle.best_value - random_value),
                   "top_class_size": oracle.top_class_size, "n_episodes": oracle.n_episodes,
                   "seed": oracle.seed, "from_cache": oracle.from_cache, "task": oracle.task,
                   "params": oracle.params},
        "definitions": {
            "performance": "mean episode reward (team mean per-step reward) over the last 10% of the budget's "
                           "episodes (at least 1), exploration included; mean over runs ± 95% t half-width",
            "simple_regret": "best ordering's value minus the true value of the greedy ordering after the "
                             "budget's last episode; mean over runs, 95% percentile bootstrap (9999 resamples)",
            "top_class_share": "share of runs whose final greedy ordering is in the top equivalence class",
            "episodes_to_95": "first episode whose greedy ordering's value V has (V - V_rand)/(V* - V_rand) >= 0.95, "
                              "V_rand = mean value of all orderings, V* = best value; median over runs, runs "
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
    papers = _trace_methods(ranked)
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

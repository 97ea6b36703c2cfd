"""How many worlds meet issue 18's per-world targets for trace-eb, in the committed 20-run suite
runs (main20, rest20, n10_20, lifting8_20, n20_20), read strictly: trace-eb's mean simple regret
no more than 0.05 (at 50 episodes) or 0.01 (at 200 and 1000) above the best other method's mean,
with no interval; its mean cumulative regret at 200 no more than 1.1 times the lowest other
method's. Prints the counts per run and in all, and the largest misses.

    python docs/results/suite/targets.py
"""

from pathlib import Path

import pandas as pd

HERE = Path(__file__).parent
SETS = ("main20", "rest20", "n10_20", "lifting8_20", "n20_20")

rows = []
for name in SETS:
    runs = pd.read_csv(HERE / name / "runs.csv")
    means = runs.groupby(["world", "budget", "method"]).agg(simple=("simple_regret", "mean"),
                                                            cumulative=("cumulative_regret", "mean")).reset_index()
    for (world, budget), group in means.groupby(["world", "budget"]):
        own, others = group[group.method == "trace-eb"], group[group.method != "trace-eb"]
        if own.empty:
            continue
        best = others.loc[others.simple.idxmin()]
        tolerance = 0.05 if budget == 50 else 0.01
        rows.append((name, world, budget, "simple", own.simple.iloc[0] <= best.simple + tolerance,
                     own.simple.iloc[0], best.simple, best.method))
        if budget == 200:
            lowest = others.loc[others.cumulative.idxmin()]
            rows.append((name, world, budget, "cumulative", own.cumulative.iloc[0] <= 1.1 * lowest.cumulative,
                         own.cumulative.iloc[0], lowest.cumulative, lowest.method))
table = pd.DataFrame(rows, columns=["run", "world", "budget", "target", "met", "trace_eb", "best", "best_method"])
print(table.groupby(["run", "target", "budget"]).met.agg(["sum", "count"]).to_string())
print(table.groupby(["target", "budget"]).met.agg(["sum", "count"]).to_string())
misses = table[~table.met & (table.target == "simple")].assign(gap=lambda t: t.trace_eb - t.best)
print(misses.sort_values("gap", ascending=False).head(12).round(3).to_string(index=False))
cumulative = table[table.target == "cumulative"]
ratio = cumulative.trace_eb / cumulative.best
print(f"cumulative ratio to the lowest: median {ratio.median():.2f}, range {ratio.min():.2f}-{ratio.max():.2f}")

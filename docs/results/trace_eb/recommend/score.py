"""Score the recommendation variants in ``runs.csv`` against the 14 other methods of
docs/results/suite/main20: per budget, the worlds where trace-eb's mean simple regret is within
0.05 (at 50) or 0.01 (at 200, 1000) of the best other method's mean, the mean over the worlds,
higher-order-n5's, and the median episode from which the greedy stays in the exact top class on
lifting (1000 episodes).

    python docs/results/trace_eb/recommend/score.py
"""

from pathlib import Path

import pandas as pd

HERE = Path(__file__).parent
ref = pd.read_csv(HERE.parents[1] / "suite" / "main20" / "runs.csv")
others = ref[ref.method != "trace-eb"]
runs = pd.read_csv(HERE / "runs.csv")
print("| variant | at 50: worlds met, mean | at 200: worlds met, mean, higher-order-n5 | at 1000: worlds met, mean, "
      "higher-order-n5 | lifting: stays in the top class from (median) | cumulative regret at 200, mean over the worlds |")
print("|---|---|---|---|---|---|")
for variant, d in runs.groupby("variant", sort=False):
    cells = []
    for budget, tolerance in ((50, 0.05), (200, 0.01), (1000, 0.01)):
        best = others[others.budget == budget].groupby(["world", "method"]).simple_regret.mean().groupby("world").min()
        mean = d[d.budget == budget].groupby("world").simple_regret.mean()
        cell = f"{int((mean <= best[mean.index] + tolerance).sum())} / {mean.size}, {mean.mean():.3f}"
        if budget > 50:
            cell += f", {mean['higher-order-n5']:.3f}"
        cells.append(cell)
    lifting = d[(d.budget == 1000) & (d.world == "lifting-dz0.2")].episodes_to_top_stay.median()
    cumulative = d[d.budget == 200].groupby("world").cumulative_regret.mean().mean()
    print(f"| {variant} | {' | '.join(cells)} | {lifting:g} | {cumulative:.2f} |")

"""The trade-off of trace-eb's variants: online cost against simple regret, on the 13 main worlds.

Scratch analysis, not part of the package. For every variant in ``runs.csv`` (or /tmp/exp_NAME
folders named on the command line), against the 14 other methods of docs/results/suite/main20:

* the median over the 13 worlds of its mean cumulative regret at 200 episodes divided by the
  lowest other method's, and the worlds where that ratio is at most 1.1 (the issue's target);
* its largest excess of mean simple regret at 200 over the best other method's, and the world.

With no arguments the corral of ``../corral`` is placed beside the variants (a method of its own).

Writes ``frontier.csv`` and ``frontier.png`` here (only with no arguments).

    python docs/results/trace_eb/cumulative/frontier.py
"""

import sys
import warnings
from pathlib import Path

import pandas as pd

warnings.filterwarnings("ignore")
HERE = Path(__file__).parent
ref = pd.read_csv(HERE.parents[1] / "suite" / "main20" / "runs.csv")
others = ref[(ref.method != "trace-eb") & (ref.budget == 200)].groupby(["world", "method"]).mean(numeric_only=True)
BEST = others.simple_regret.groupby("world").min()
LOWEST = others.cumulative_regret.groupby("world").min()

if len(sys.argv) > 1:
    runs = pd.concat([pd.read_csv(f"/tmp/exp_{n}/runs.csv").assign(variant=n) for n in sys.argv[1:]])
    runs = runs[runs.method == "trace-eb"]
else:
    runs = pd.read_csv(HERE / "runs.csv")
    runs = runs[runs.method == "trace-eb"]
    # the corral of ../corral (its own methods, not variants of trace-eb): each method a point
    corral = pd.read_csv(HERE.parent / "corral" / "runs.csv")
    runs = pd.concat([runs, corral.assign(variant=corral.method)])
rows = []
for variant, d in runs[runs.budget == 200].groupby("variant", sort=False):
    mean = d.groupby("world").mean(numeric_only=True)
    ratio = mean.cumulative_regret / LOWEST[mean.index]
    excess = mean.simple_regret - BEST[mean.index]
    rows.append({"id": len(rows) + 1, "variant": variant, "median_cumulative_ratio": round(ratio.median(), 3),
                 "worlds_within_10pct": int((ratio <= 1.1).sum()),
                 "worst_simple_excess_200": round(excess.max(), 3), "worst_world": excess.idxmax(),
                 "worlds_simple_met_200": int((excess <= 0.01).sum()), "worlds": int(ratio.size)})
table = pd.DataFrame(rows)
print(table.to_string(index=False))
if len(sys.argv) == 1:
    table.to_csv(HERE / "frontier.csv", index=False)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    ax.scatter(table.median_cumulative_ratio, table.worst_simple_excess_200, color="tab:blue")
    for _, r in table.iterrows():
        ax.annotate(str(r.id), (r.median_cumulative_ratio, r.worst_simple_excess_200), fontsize=8,
                    xytext=(4, 3), textcoords="offset points")
    ax.axvline(1.1, color="grey", ls="--", lw=1, label="cumulative target (1.1 × the lowest)")
    ax.axhline(0.01, color="grey", ls=":", lw=1, label="simple-regret target (0.01 over the best)")
    ax.set_xlabel("median over 13 worlds: cumulative regret at 200 ÷ the lowest other method's")
    ax.set_ylabel("worst world: simple regret at 200 − the best other method's")
    ax.set_title("trace-eb variants and the corral (the ids of frontier.csv), 13 worlds, 20 runs: lower left is better",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "frontier.png", dpi=120)

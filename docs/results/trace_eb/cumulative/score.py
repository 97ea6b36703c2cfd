"""Score trace-eb variants (``runs.csv`` here, or /tmp/exp_NAME folders) against the other 14
methods of docs/results/suite/main20: per budget, the worlds where trace-eb's mean simple regret
is within the issue's tolerance of the best other method's mean (0.05 at 50, 0.01 at 200; no
interval, so stricter than the suite's "met"), and the worlds where its cumulative regret at 200
is within 10% of the lowest other method's.

    python docs/results/trace_eb/cumulative/score.py            # the variants in runs.csv
"""

import sys
import warnings
from pathlib import Path

import pandas as pd

warnings.filterwarnings("ignore")
HERE = Path(__file__).parent
ref = pd.read_csv(HERE.parents[1] / "suite" / "main20" / "runs.csv")
others = ref[ref.method != "trace-eb"]


def best(column, budget):
    return others[others.budget == budget].groupby(["world", "method"])[column].mean().groupby("world").min()


BEST = {b: best("simple_regret", b) for b in (50, 200)}
LOWEST = best("cumulative_regret", 200)
if len(sys.argv) > 1:
    frames = [pd.read_csv(f"/tmp/exp_{n}/runs.csv").assign(variant=n) for n in sys.argv[1:]]
    runs = pd.concat(frames)
else:
    runs = pd.read_csv(HERE / "runs.csv")
print("| variant | simple regret at 50: worlds met, mean | at 200: worlds met, mean | cumulative at 200 "
      "within 10%: worlds | median ratio to the lowest |")
print("|---|---|---|---|---|")
for variant, d in runs[runs.method == "trace-eb"].groupby("variant", sort=False):
    cells = []
    for b, tol in ((50, 0.05), (200, 0.01)):
        m = d[d.budget == b].groupby("world").simple_regret.mean()
        cells.append(f"{(m <= BEST[b][m.index] + tol).sum()} / {m.size}, {m.mean():.3f}")
    c = d[d.budget == 200].groupby("world").cumulative_regret.mean()
    ratio = c / LOWEST[c.index]
    print(f"| {variant} | {cells[0]} | {cells[1]} | {(ratio <= 1.1).sum()} / {ratio.size} | {ratio.median():.2f} |")

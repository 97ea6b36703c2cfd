"""How far trace-eb's final greedy orderings on lifting8-dz0.2 are from better ones, by true value
(the figures of docs/trace_learner.md, "A break-away prior and local probes").

Scratch analysis, not part of the package. From the repository's root, after the suite has ranked
lifting8-dz0.2 into the cache (any suite run on that world does):

    python docs/results/trace_eb/breakaway/landscape.py docs/results/suite/lifting8_20/runs.csv trace-eb 200

For each run of METHOD at BUDGET on lifting8-dz0.2 in RUNS_CSV: the normalised regret ``(best - v) / (best - mean)``
of its greedy ordering, of its best one-move neighbour (one behaviour moved to another layer: 56
neighbours at n = 8), how many neighbours are better, and where a hill-climb on the oracle's values
(the best one-move step, until none is better) ends.
"""

import csv
import glob
import json
import sys

import numpy as np


def oracle(cache_dir: str = "results/cache"):
    for path in sorted(glob.glob(f"{cache_dir}/oracle-*.json")):
        meta = json.load(open(path))
        params = meta.get("params", {})
        if (len(params.get("behaviors", [])) == 8 and params.get("delta_z") == 0.2
                and params.get("reward_shift", 0.0) == 0.0 and meta.get("n_episodes") == 200):
            data = np.load(path.replace(".json", ".npz"))
            return params["behaviors"], data["orderings"], data["rewards"].mean(1)
    raise SystemExit(f"no lifting8-dz0.2 ranking in {cache_dir}: run the suite on that world first")


def neighbours(ordering):
    for i in range(len(ordering)):
        for j in range(len(ordering)):
            if i != j:
                moved = list(ordering)
                moved.insert(j, moved.pop(i))
                yield tuple(moved)


def main(argv: list[str]) -> int:
    runs_csv, method, budget = argv[0], argv[1], argv[2]
    names, orderings, values = oracle(*argv[3:4])
    index = {tuple(o): i for i, o in enumerate(orderings.tolist())}
    best, mean = values.max(), values.mean()
    value = lambda o: values[index[o]]  # noqa: E731
    regret = lambda v: (best - v) / (best - mean)  # noqa: E731
    for row in csv.DictReader(open(runs_csv)):
        if row["world"] != "lifting8-dz0.2" or row["method"] != method or row["budget"] != budget:
            continue
        greedy = tuple(names.index(x) for x in row["greedy"].split(">"))
        around = [value(o) for o in neighbours(greedy)]
        climbed, steps = greedy, 0
        while True:
            step = max(neighbours(climbed), key=value)
            if value(step) <= value(climbed):
                break
            climbed, steps = step, steps + 1
        print(f"seed {row['seed']:>2}: greedy {regret(value(greedy)):.3f}, best neighbour {regret(max(around)):.3f}, "
              f"{sum(v > value(greedy) for v in around)} of {len(around)} better, hill-climb {regret(value(climbed)):.3f} "
              f"after {steps} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Per-world figures of a suite's ``runs.csv``, as the READMEs in this folder quote them.

Not part of the package; from the repository's root:

    python docs/results/suite/per_world.py docs/results/suite/main_all18/runs.csv            # places
    python docs/results/suite/per_world.py docs/results/suite/main_all18/runs.csv --means    # every mean
    python docs/results/suite/per_world.py docs/results/suite/main_all18/runs.csv --cumulative 200
    python docs/results/suite/per_world.py docs/results/suite/lifting8_20/runs.csv --layer-of wait_for_others

* places (default): per world and budget, the Markdown row of the READMEs: the lowest mean
  normalised simple regret (on ties, the first name in alphabetical order), trace-eb's with its
  place (1 + the methods with a strictly lower mean), and the SB3 three's where they ran;
* ``--means``: the mean simple and cumulative regret of every (world, budget, method);
* ``--cumulative B``: per method, the median over the worlds of the mean cumulative regret at B;
* ``--layer-of NAME``: per method, how often NAME sits in each layer (1 = top) of the final
  greedy orderings at the largest budget, over every world and run.
"""

from __future__ import annotations

import argparse
import collections
import csv
import statistics

SB3 = ("ppo", "a2c", "dqn")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs_csv")
    parser.add_argument("--means", action="store_true")
    parser.add_argument("--cumulative", type=int, default=None, metavar="B")
    parser.add_argument("--layer-of", default=None, metavar="NAME")
    args = parser.parse_args()
    rows = list(csv.DictReader(open(args.runs_csv, encoding="utf-8")))
    regret, cumulative = collections.defaultdict(list), collections.defaultdict(list)
    for row in rows:
        key = (row["world"], int(row["budget"]), row["method"])
        regret[key].append(float(row["simple_regret"]))
        cumulative[key].append(float(row["cumulative_regret"]))
    worlds = list(dict.fromkeys(row["world"] for row in rows))
    budgets = sorted({key[1] for key in regret})
    if args.means:
        for key in sorted(regret):
            print(f"{key[0]:32s} {key[1]:5d} {key[2]:16s} simple {statistics.mean(regret[key]):.3f}  "
                  f"cumulative {statistics.mean(cumulative[key]):8.1f}")
        return
    if args.cumulative is not None:
        methods = sorted({key[2] for key in cumulative if key[1] == args.cumulative})
        for method in methods:
            means = [statistics.mean(cumulative[(w, args.cumulative, method)]) for w in worlds
                     if (w, args.cumulative, method) in cumulative]
            print(f"{method:16s} {statistics.median(means):.1f}")
        return
    if args.layer_of is not None:
        largest = max(budgets)
        layers = collections.defaultdict(collections.Counter)
        for row in rows:
            if int(row["budget"]) == largest:
                layers[row["method"]][row["greedy"].split(">").index(args.layer_of) + 1] += 1
        for method in sorted(layers):
            print(f"{method:16s} {sorted(layers[method].items())}")
        return
    for world in worlds:
        for budget in budgets:
            means = {key[2]: statistics.mean(v) for key, v in regret.items() if key[:2] == (world, budget)}
            if not means:
                continue
            best_value, best = min((v, m) for m, v in means.items())

            def place(method: str) -> int:
                return 1 + sum(v < means[method] - 1e-12 for v in means.values())

            cells = [f"{best} {best_value:.3f}", f"{means['trace-eb']:.3f}, #{place('trace-eb')}"]
            sb3 = [f"{m} {means[m]:.3f} #{place(m)}" for m in SB3 if m in means]
            print(f"| {world} | {budget} | " + " | ".join(cells + ([", ".join(sb3)] if sb3 else [])) + " |")


if __name__ == "__main__":
    main()

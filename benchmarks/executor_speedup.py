"""Wall time of the same learning runs on the local executor and on Ray (``docs/ray.md``).

``python -m benchmarks executor_speedup [options]`` plans the learning runs of a reduced
comparison (:func:`benchmarks.compare.plan_units`: ``--methods`` × ``--runs`` runs of ``--budget``
lifting episodes, each seeded as ``compare`` seeds it), cuts them into batches that learn in
lockstep exactly as ``compare`` does for each executor (at most ``--batch`` runs; locally in plan
order, for Ray in rounds of one batch per worker, each mixing the methods:
:func:`benchmarks.executor.balanced_batches`), runs them on the local executor and then on Ray (a
local instance of ``--workers`` CPUs, or the cluster at ``--ray-address`` / ``RAY_ADDRESS``), checks that both give
the same rewards and orderings bit for bit, and writes ``speedup.json`` to ``--out``: the workload,
per trial (``--repeat`` local/Ray pairs, alternating) both executors' reports
(:meth:`benchmarks.executor.Executor.report`) and the speed-up of the runs (local wall time / Ray
wall time, Ray's start-up excluded) and with the start-up included, the medians, and the machine. Every option is echoed in the JSON, so a figure can be reproduced from it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.common import (machine_info, nonnegative_int, positive_int, prepare_out_dir,
                               write_json_atomic)
from benchmarks.compare import CompareConfig, Unit, _batches, check_extras, make_learner, parse_methods, plan_units
from benchmarks.executor import RAY_EXTRA, balanced_batches, make_executor, raise_for_failures
from benchmarks.options import add_deprecated_alias
from ppssa_learners.common.loop import episode_seed_table, run_learning

DEFAULT_METHODS = "zo,fo,ucb1,thompson,optuna,ppo"


def learning_batch(batch: list[Unit], config: CompareConfig) -> dict[tuple, dict[str, np.ndarray]]:
    """The runs of ``batch`` (same length) in lockstep: per run key its rewards, chosen and greedy orderings."""
    length = batch[0].run_budget
    seeds = np.concatenate([episode_seed_table(int(config.seed), 1, length, first_run=u.seed) for u in batch])
    task = config.make_task()
    learners = [make_learner(u, config, task.n_behaviors) for u in batch]
    try:
        result = run_learning(task, learners, seeds)
    finally:
        for learner in learners:
            getattr(learner, "close", lambda: None)()
    return {u.key: {"rewards": result.rewards[i], "chosen": result.chosen[i], "greedy": result.greedy[i]}
            for i, u in enumerate(batch)}


def _load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def _run(executor, batches: list[list[Unit]], config: CompareConfig) -> tuple[dict, dict[str, Any]]:
    before = _load_average()
    begin = time.perf_counter()
    with executor:
        results = list(executor.run(learning_batch, batches, common=(config,), desc=executor.name,
                                    weight=lambda b: sum(u.run_budget for u in b), bar_unit="ep"))
        report = executor.report()
    raise_for_failures(results, "batches")
    # where the time went: per batch (completion order) its runs and its seconds inside the worker
    report["batches"] = [{"runs": len(r.unit), "seconds": r.seconds, "cpu_seconds": r.cpu_seconds} for r in results]
    report["total_s"] = time.perf_counter() - begin  # start-up, runs and shut-down
    # the machine's 1-, 5- and 15-minute load averages before and after: how shared it was
    report["load_average_before"], report["load_average_after"] = before, _load_average()
    return {k: v for r in results for k, v in r.value.items()}, report


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        np.asarray(a[k][f]).tobytes() == np.asarray(b[k][f]).tobytes() for k in a for f in a[k])


HELP = "wall time of the same learning runs on the local executor and on Ray"
DESCRIPTION = ("Run the learning runs of a reduced comparison on the local executor and on Ray, check that "
               "both give the same results bit for bit, and write the speed-up into --out/speedup.json. "
               "Needs the ray extra. Details: docs/ray.md.")


@dataclass(frozen=True)
class SpeedupConfig:
    """Everything ``executor_speedup`` depends on (the runs are seeded as ``compare`` seeds them)."""

    methods: str = DEFAULT_METHODS
    runs: int = 6
    budget: int = 200
    batch: int = 40
    workers: int = 2
    ray_address: str | None = None
    seed: int = 0
    out: str = "results/executor_speedup"
    repeat: int = 1
    progress: bool = True

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "SpeedupConfig":
        return cls(args.methods, args.runs, args.budget, args.batch, args.workers, args.ray_address, args.seed,
                   args.out, args.repeat, not args.no_progress)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", default=DEFAULT_METHODS, help=f"compare's methods (default {DEFAULT_METHODS})")
    parser.add_argument("--runs", type=positive_int, default=6, help="learning runs per method (default 6)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--budget", type=positive_int, default=200, help="lifting episodes per run (default 200)")
    parser.add_argument("--batch", type=positive_int, default=40, help="runs in lockstep per batch, at most (default 40)")
    parser.add_argument("--workers", type=positive_int, default=2, help="Ray workers (default 2)")
    parser.add_argument("--ray-address", default=None, help="Ray cluster to join (default: $RAY_ADDRESS, else local)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the episodes and learners (default 0)")
    parser.add_argument("--out", default="results/executor_speedup", help="output folder")
    parser.add_argument("--repeat", type=positive_int, default=1,
                        help="local/Ray pairs, alternating; the JSON has each and the medians (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    options = SpeedupConfig.from_args(args)
    config = CompareConfig(methods=tuple(parse_methods(options.methods)), budgets=(options.budget,),
                           runs=options.runs, seed=options.seed, oracle_episodes=2, out=options.out,
                           cache_dir=None)
    check_extras(config.methods)
    out = prepare_out_dir(options.out)
    units = plan_units(config)
    # the batches of compare --executor local and --executor ray --ray-workers N (see run_compare)
    local_batches = _batches(units, options.batch)
    ray_batches = balanced_batches(sorted(units, key=lambda u: (u.run_budget, u.seed)), options.batch,
                                   options.workers, group=lambda u: u.run_budget)
    trials = []
    for _ in range(options.repeat):  # alternating, so that a change in the machine's load hits both
        local_values, local = _run(make_executor("local", progress=options.progress), local_batches, config)
        ray_values, remote = _run(make_executor("ray", address=options.ray_address, workers=options.workers,
                                                progress=options.progress), ray_batches, config)
        trials.append({"local": local, "ray": remote, "identical_results": _same(local_values, ray_values),
                       "speedup_runs": local["wall_s"] / remote["wall_s"],
                       "speedup_with_startup": local["total_s"] / remote["total_s"]})
    identical = all(t["identical_results"] for t in trials)
    result = {
        "command": "python -m benchmarks executor_speedup " + " ".join(sys.argv[2:]),
        "workload": {"methods": list(config.methods), "runs_per_method": config.runs, "budget": options.budget,
                     "runs": len(units), "seed": options.seed, "batch": options.batch,
                     "local_batch_sizes": [len(b) for b in local_batches],
                     "ray_batch_sizes": [len(b) for b in ray_batches],
                     **config.task.identity()},
        "trials": trials,
        "median": {"local_wall_s": float(np.median([t["local"]["wall_s"] for t in trials])),
                   "ray_wall_s": float(np.median([t["ray"]["wall_s"] for t in trials])),
                   "ray_startup_s": float(np.median([t["ray"]["startup_s"] for t in trials])),
                   "speedup_runs": float(np.median([t["speedup_runs"] for t in trials])),
                   "speedup_with_startup": float(np.median([t["speedup_with_startup"] for t in trials]))},
        "identical_results": identical,
        "machine": machine_info(),
        "notes": ["wall times on a machine shared with other processes are noisy: see the load averages",
                  f"the ray executor needs {RAY_EXTRA}"],
    }
    write_json_atomic(out / "speedup.json", result)
    for t in trials:
        print(f"{len(units)} runs: local {t['local']['wall_s']:.1f} s, ray "
              f"({t['ray']['workers']} workers) {t['ray']['wall_s']:.1f} s + {t['ray']['startup_s']:.1f} s start-up; "
              f"speed-up {t['speedup_runs']:.2f}x ({t['speedup_with_startup']:.2f}x with start-up)")
    print(f"identical results: {identical}; written to {out / 'speedup.json'}")
    return 0 if identical else 1


if __name__ == "__main__":  # the command through the CLI: its output lock and one-line errors
    from benchmarks.__main__ import main as cli

    sys.exit(cli(["executor_speedup", *sys.argv[1:]]))

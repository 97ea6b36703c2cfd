"""The learners' own cost per episode and run: batched (the default) against run by run.

``python -m benchmarks learner_speed [--learners zo,fo,cucb-zo,...] [--sizes 5,8] [--batches 1,100]``

For each learner, number of behaviours ``n`` (``m = n`` layers) and batch size ``R``, ``R`` runs
learn in lockstep through :func:`~ppssa_learners.common.loop.run_learning` on a synthetic task
(:class:`~ppssa_envs.synthetic.paper_shapes.SyntheticTask`, FO shape; at ``n = 5`` the lifting
task too), once batched (learners of one class act as one
:class:`~ppssa_learners.common.batch.LearnerBatch`) and once run by run (``batched=False``, each
learner's own ``propose / learn / greedy``: the reference), side by side in one process. The
learner's cost is the loop's wall time less the task's (``Task.run`` is timed), per episode and
run: the median of ``--repeats`` repetitions, each with fresh learners (the index tables of the
batched selection are built once per process, before timing; their build time is reported).
The reference is timed at ``R = 1`` only when ``n = 8`` (its cost per run does not depend on
``R``: it is a loop over the runs). Both paths' proposals and greedy orderings are compared:
``identical`` says whether they were equal bit for bit.

Writes ``learner_speed.json`` to ``--out`` (default ``results/learner_speed``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

import ppssa_learners
from benchmarks.common import machine_info, positive_int, write_json_atomic
from ppssa_envs.core.task import make_task
from ppssa_learners.common.batch import batch_groups
from ppssa_learners.common.loop import episode_seed_table, run_learning

HELP = "per-episode cost of the learners per run, batched against run by run (JSON)"
DEFAULT_LEARNERS = "zo,fo,trace,trace-eb,cucb-zo,cucb-fo,cts-zo,cts-fo,cascade-klucb,egreedy,ucb1,thompson"


def _names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated learner names, got {text!r}")
    return names


def _ints(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 1, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--learners", type=_names, default=_names(DEFAULT_LEARNERS),
                        help=f"registered learner names (default {DEFAULT_LEARNERS})")
    parser.add_argument("--sizes", type=_ints, default=[5, 8], help="numbers of behaviours n (default 5,8)")
    parser.add_argument("--batches", type=_ints, default=[1, 100], help="runs per batch R (default 1,100)")
    parser.add_argument("--episodes", type=positive_int, default=20, help="episodes per run at n <= 6 (default 20)")
    parser.add_argument("--episodes-large", type=positive_int, default=4,
                        help="episodes per run at n >= 7 (default 4)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="repetitions, median reported (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes and learners (default 0)")
    parser.add_argument("--out", default="results/learner_speed", help="output folder (default results/learner_speed)")


class _TimedTask:
    """A task whose ``run`` calls are timed (what the learners' cost is measured without)."""

    def __init__(self, task: Any) -> None:
        self.task, self.seconds = task, 0.0

    def run(self, *args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        try:
            return self.task.run(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - started


#: the tasks measured, by registered name: the make_task keyword arguments at n behaviours (None
#: where the task does not come in that size: lifting has the paper's five)
TASKS_MEASURED: dict[str, Callable[[int], dict[str, Any] | None]] = {
    "lifting": lambda n: {} if n == 5 else None,
    "synthetic": lambda n: {"n_behaviors": n, "shape": "fo"},
}


def _task(kind: str, n: int) -> Any:
    return make_task(kind, **TASKS_MEASURED[kind](n))


def _timed(task: Any, name: str, n: int, runs: int, episodes: int, seed: int, batched: bool) -> tuple[float, float, Any]:
    """(learner seconds, task seconds, result) of one run of ``runs`` fresh learners."""
    learners = [ppssa_learners.make(name, n_behaviors=n, seed=[seed, r]) for r in range(runs)]
    timed = _TimedTask(task)
    seeds = episode_seed_table(seed, runs, episodes)
    started = time.perf_counter()
    result = run_learning(timed, learners, seeds, batched=batched)
    total = time.perf_counter() - started
    return total - timed.seconds, timed.seconds, result


def measure(name: str, kind: str, n: int, runs: int, episodes: int, repeats: int, seed: int,
            reference: bool) -> dict[str, Any]:
    """One row: the median learner cost per episode and run, batched and (``reference``) not."""
    task = _task(kind, n)
    probe = [ppssa_learners.make(name, n_behaviors=n, seed=[seed, r]) for r in range(2)]
    groups, singles = batch_groups(probe)
    started = time.perf_counter()
    _timed(task, name, n, 1, 1, seed, True)  # builds the batch's index tables (once per process)
    warm_s = time.perf_counter() - started
    row: dict[str, Any] = {"learner": name, "task": kind, "n": n, "runs": runs, "episodes": episodes,
                           "batched_form": bool(groups) and not singles, "first_call_s": warm_s}
    for label, batched in (("batched", True), ("reference", False)):
        if label == "reference" and not reference:
            continue
        learner_s, task_s, results = [], [], []
        for _ in range(repeats):
            own, sim, result = _timed(task, name, n, runs, episodes, seed, batched)
            learner_s.append(own)
            task_s.append(sim)
            results.append(result)
        row[f"{label}_ms_per_run_episode"] = 1e3 * statistics.median(learner_s) / (runs * episodes)
        row[f"{label}_task_ms_per_run_episode"] = 1e3 * statistics.median(task_s) / (runs * episodes)
        row[f"_{label}_result"] = results[0]
    if reference:
        a, b = row.pop("_batched_result"), row.pop("_reference_result")
        row["identical"] = bool(np.array_equal(a.chosen, b.chosen) and np.array_equal(a.greedy, b.greedy))
        row["speedup"] = row["reference_ms_per_run_episode"] / max(row["batched_ms_per_run_episode"], 1e-12)
    else:
        row.pop("_batched_result")
    return row


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    rows = []
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    for n in args.sizes:
        episodes = args.episodes if n <= 6 else args.episodes_large
        for kind in [kind for kind, kwargs in TASKS_MEASURED.items() if kwargs(n) is not None]:
            for name in args.learners:
                for runs in args.batches:
                    reference = n <= 6 or runs == 1
                    try:
                        row = measure(name, kind, n, runs, episodes, args.repeats, args.seed, reference)
                    except ValueError as error:  # e.g. a bandit that refuses the number of arms
                        row = {"learner": name, "task": kind, "n": n, "runs": runs, "skipped": str(error)}
                    rows.append(row)
                    shown = (f"{row['batched_ms_per_run_episode']:8.3f} ms batched"
                             + (f", {row['reference_ms_per_run_episode']:8.3f} ms run by run"
                                if "reference_ms_per_run_episode" in row else "")
                             if "skipped" not in row else f"skipped: {row['skipped']}")
                    print(f"{name:10s} {kind:9s} n={n} R={runs:<4d} {shown}", flush=True)
    summary = {"command": "learner_speed", "rows": rows, "load_average_before": load_before,
               "load_average_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
               "machine": machine_info(),
               "note": "ms per run-episode: the learner's propose + learn + greedy per episode and run, the task's "
                       "own time (Task.run) excluded; median of the repeats"}
    write_json_atomic(out / "learner_speed.json", summary)
    print(f"wrote {out}/learner_speed.json")
    return 0

"""Measure the simulator's throughput: the single PettingZoo env and the batch core.

``python -m benchmarks throughput [--out results/throughput] [--repeats 5] [--env-steps 20000]
[--min-time 0.25] [--no-pin] [--profile]``

Writes ``throughput.json`` into ``--out`` and prints a short table:

* **single env**: env-steps/s of ``ppssa_envs.lifting_v0.parallel_env()`` (one ``step`` call,
  all three agents, is one env-step), stepped with fixed valid actions (every robot commands
  ``--action`` (4.0)), reset whenever the episode ends; resets are inside the timing. Median
  over ``--repeats`` runs of ``--env-steps`` steps.
* **batch core**: robot-steps/s of ``ppssa_envs.lifting_task.simulate(..., record="none")`` at
  batch sizes 1, 4, 16, 64, 256, 1024, 4096, and of ``record="full"`` at 4096. Each episode gets
  an ordering drawn at random from the 120 (fixed seed) and its own episode seed, as in the
  oracle. Robot-steps = the steps each episode actually ran (episodes end early when the
  object slips) × 3 robots, summed. Each repeat calls ``simulate`` until ``--min-time`` seconds
  have passed (at least once); the reported rate is the median over repeats. Episode sampling
  and validation are part of ``simulate`` and therefore of the timing.
* the machine (platform, numpy version, CPU count) and the targets: single env >= 10,000
  env-steps/s; batch core >= 20,000,000 robot-steps/s at batch 4096; whether each was met.

The process is pinned to one CPU core while measuring (``os.sched_setaffinity``, where the OS
has it; ``--no-pin`` to skip). The work is elementwise numpy on small arrays, which numpy runs
on one thread; the report records the pinning and the thread count.

``--profile`` adds ``throughput-profile.txt``: a cProfile of one ``simulate`` call at batch 4096
(``record="none"``), sorted by own time.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import os
import pstats
import statistics
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError, machine_info, prepare_out_dir, write_json_atomic, write_text_atomic

HELP = "measure env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator"

BATCH_SIZES = (1, 4, 16, 64, 256, 1024, 4096)
FULL_RECORD_BATCH = 4096
TARGET_SINGLE_ENV = 10_000  # env-steps/s
TARGET_BATCH = 20_000_000  # robot-steps/s at batch 4096


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/throughput", metavar="DIR",
                        help="output folder (default results/throughput)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per measurement, median reported (default 5)")
    parser.add_argument("--env-steps", type=int, default=20_000, metavar="N",
                        help="env-steps per repeat of the single-env measurement (default 20000)")
    parser.add_argument("--min-time", type=float, default=0.25, metavar="S",
                        help="least seconds per repeat of a batch measurement (default 0.25)")
    parser.add_argument("--action", type=float, default=4.0, metavar="V",
                        help="the fixed velocity every robot commands in the single env (default 4.0)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=list(BATCH_SIZES), metavar="B",
                        help=f"batch sizes of the batch-core measurement (default {' '.join(map(str, BATCH_SIZES))})")
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU core")
    parser.add_argument("--profile", action="store_true",
                        help="also write throughput-profile.txt (cProfile of simulate at batch 4096)")


@contextlib.contextmanager
def pinned_to_one_core(enabled: bool = True) -> Iterator[int | None]:
    """Pin this process to one of its allowed cores for the block; yields the core (or None)."""
    if not enabled or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    core = max(before)  # the last allowed core: core 0 usually takes more interrupts
    try:
        os.sched_setaffinity(0, {core})
    except OSError:
        yield None
        return
    try:
        yield core
    finally:
        os.sched_setaffinity(0, before)


# --------------------------------------------------------------------------- measurements
def measure_single_env(n_steps: int, repeats: int, action: float) -> dict[str, Any]:
    """Env-steps/s of the PettingZoo env under fixed actions (median over repeats)."""
    from ppssa_envs import lifting_v0

    env = lifting_v0.parallel_env()
    actions = {agent: np.array([action]) for agent in env.possible_agents}
    rates, episodes = [], []
    env.reset(seed=0)
    for _ in range(50):  # warm-up
        env.step(actions)
        if not env.agents:
            env.reset()
    for repeat in range(repeats):
        env.reset(seed=repeat)
        n_episodes = 1
        started = time.perf_counter()
        for _ in range(n_steps):
            env.step(actions)
            if not env.agents:
                env.reset()
                n_episodes += 1
        elapsed = time.perf_counter() - started
        rates.append(n_steps / elapsed)
        episodes.append(n_episodes)
    env.close()
    return {
        "env_steps_per_s": statistics.median(rates),
        "env_steps_per_s_all": rates,
        "robot_steps_per_s": 3 * statistics.median(rates),
        "steps_per_repeat": n_steps,
        "episodes_per_repeat": episodes,
        "action": action,
        "horizon": env.params.horizon,
    }


WORKLOADS = ("random", "hand_designed")


def _batch_inputs(batch: int, seed: int = 0, workload: str = "random") -> tuple[np.ndarray, np.ndarray]:
    """Episode orderings and seeds: uniformly random orderings (many episodes end early when
    the object slips), or the hand-designed ordering for every episode (few end early)."""
    from ppssa_envs import HAND_DESIGNED, all_orderings

    rng = np.random.default_rng(seed)
    orderings = all_orderings(5)[rng.integers(0, 120, size=batch)]
    if workload == "hand_designed":
        orderings = np.array([HAND_DESIGNED] * batch)
    seeds = rng.integers(0, 2**62, size=batch)
    return orderings, seeds


def measure_batch(batch: int, repeats: int, min_time: float, record: str = "none",
                  workload: str = "random") -> dict[str, Any]:
    """Robot-steps/s of ``simulate`` at one batch size (median over repeats)."""
    from ppssa_envs import lifting_task

    orderings, seeds = _batch_inputs(batch, workload=workload)
    trace = lifting_task.simulate(orderings, seeds, record=record)  # warm-up; also fixes the work
    robot_steps = int(trace.n_steps.sum()) * lifting_task.N_ROBOTS
    rates, calls = [], []
    for _ in range(repeats):
        n_calls, started = 0, time.perf_counter()
        while True:
            lifting_task.simulate(orderings, seeds, record=record)
            n_calls += 1
            elapsed = time.perf_counter() - started
            if elapsed >= min_time:
                break
        rates.append(n_calls * robot_steps / elapsed)
        calls.append(n_calls)
    median = statistics.median(rates)
    return {
        "batch": batch,
        "record": record,
        "workload": workload,
        "robot_steps_per_s": median,
        "robot_steps_per_s_all": rates,
        "episodes_per_s": median / robot_steps * batch,
        "robot_steps_per_call": robot_steps,
        "mean_steps_per_episode": robot_steps / lifting_task.N_ROBOTS / batch,
        "seconds_per_call": robot_steps / median,
        "calls_per_repeat": calls,
    }


def profile_simulate(batch: int = FULL_RECORD_BATCH, top: int = 30) -> str:
    """cProfile text of one ``simulate(record="none")`` call at ``batch``, by own time."""
    from ppssa_envs import lifting_task

    orderings, seeds = _batch_inputs(batch)
    lifting_task.simulate(orderings, seeds, record="none")
    profiler = cProfile.Profile()
    profiler.enable()
    lifting_task.simulate(orderings, seeds, record="none")
    profiler.disable()
    buffer = io.StringIO()
    stats = pstats.Stats(profiler, stream=buffer)
    stats.sort_stats("tottime").print_stats(top)
    return f"cProfile of lifting_task.simulate(record='none') at batch {batch}\n" + buffer.getvalue()


# --------------------------------------------------------------------------- report
def _table(result: dict[str, Any]) -> str:
    lines = [f"{'measurement':<48} {'rate':>12}  unit", "-" * 74]
    single = result["single_env"]
    lines.append(f"{'single env (PettingZoo)':<48} {single['env_steps_per_s']:>12,.0f}  env-steps/s")
    for row in result["batch_core"]:
        workload = "" if row.get("workload", "random") == "random" else f", {row['workload']}"
        label = f"simulate batch {row['batch']} (record={row['record']}{workload})"
        lines.append(f"{label:<48} {row['robot_steps_per_s']:>12,.0f}  robot-steps/s")
    lines.append("-" * 74)
    for name, target in result["targets"].items():
        verdict = "met" if target["met"] else "NOT met"
        lines.append(f"target {name}: {target['measured']:,.0f} vs >= {target['target']:,} {target['unit']}: {verdict}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    for name in ("repeats", "env_steps"):
        if getattr(args, name) < 1:
            raise BenchmarkError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if any(b < 1 for b in args.batch_sizes):
        raise BenchmarkError(f"--batch-sizes must be positive, got {args.batch_sizes}")
    out = prepare_out_dir(args.out)
    started = time.perf_counter()
    with pinned_to_one_core(not args.no_pin) as core:
        single = measure_single_env(args.env_steps, args.repeats, args.action)
        batch_rows = [measure_batch(b, args.repeats, args.min_time) for b in args.batch_sizes]
        batch_rows.append(measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time, record="full"))
        batch_rows.append(measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time, workload="hand_designed"))
        profile = profile_simulate() if args.profile else None
        threads = threading.active_count()
    at_target = next((r for r in batch_rows if r["batch"] == FULL_RECORD_BATCH and r["record"] == "none"
                      and r["workload"] == "random"), None)
    result: dict[str, Any] = {
        "single_env": single,
        "batch_core": batch_rows,
        "targets": {
            "single_env": {"unit": "env-steps/s", "target": TARGET_SINGLE_ENV,
                           "measured": single["env_steps_per_s"],
                           "met": single["env_steps_per_s"] >= TARGET_SINGLE_ENV},
        },
        "machine": {
            **machine_info(),
            "pinned_core": core,
            "python_threads": threads,
            "thread_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
            "note": "pinned to one core; the hot path is elementwise numpy on small arrays, single-threaded",
        },
        "settings": {"repeats": args.repeats, "env_steps": args.env_steps, "min_time_s": args.min_time,
                     "action": args.action, "batch_sizes": list(args.batch_sizes)},
    }
    if at_target is not None:
        result["targets"]["batch_core_4096"] = {
            "unit": "robot-steps/s", "target": TARGET_BATCH, "measured": at_target["robot_steps_per_s"],
            "met": at_target["robot_steps_per_s"] >= TARGET_BATCH,
        }
    result["wall_s"] = time.perf_counter() - started
    write_json_atomic(out / "throughput.json", result)
    if profile is not None:
        write_text_atomic(out / "throughput-profile.txt", profile)
    print(_table(result))
    pinned = f"pinned to core {core}" if core is not None else "not pinned"
    print(f"({pinned}; wrote {out / 'throughput.json'} in {result['wall_s']:.1f} s)")
    return 0

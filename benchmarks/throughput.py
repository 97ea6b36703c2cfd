"""Measure the simulator's throughput: the single PettingZoo env, the batch core (numpy and
compiled), and Gymnasium's vectorised CartPole as a yardstick.

``python -m benchmarks throughput [--out results/throughput] [--repeats 5] [--env-steps 20000]
[--min-time 0.25] [--no-pin] [--profile]``

Writes ``throughput.json`` into ``--out`` and prints a short table:

* **single env**: env-steps/s of ``ppssa_envs.lifting.lifting.parallel_env()`` (one ``step`` call,
  all three agents, is one env-step), stepped with fixed valid actions (every robot commands
  ``--action`` (4.0)), reset whenever the episode ends; resets are inside the timing. Median
  over ``--repeats`` runs of ``--env-steps`` steps.
* **batch core**: robot-steps/s of ``ppssa_envs.lifting.simulator.simulate(..., record="none")`` at
  batch sizes 1, 4, 16, 64, 256, 1024, 4096, for each backend: ``numpy`` (the reference) and
  ``compiled`` (the numba kernel, :mod:`ppssa_envs.lifting.kernel`); at 4096 also with the trace
  (``record="trace"``, compiled only), the full record (``"full"``) and the hand-designed
  ordering for every episode. Each episode gets an ordering drawn at random from the 120 (fixed
  seed) and its own episode seed, as in the oracle. Robot-steps = the steps each episode
  actually ran (episodes end early when the object slips) × 3 robots, summed; env-steps (an
  episode's step, all three robots) = robot-steps / 3. Each repeat calls ``simulate`` until
  ``--min-time`` seconds have passed (at least once); the reported rate is the median over
  repeats. Episode sampling, validation and the arbitration tables are part of ``simulate``
  and therefore of the timing; compiling the kernel is not (the first, untimed call loads it;
  ``compiled_core.load_s`` is how long that took, from numba's cache when it is warm).
* **CartPole vector env**: env-steps/s of Gymnasium's own
  ``gymnasium.envs.classic_control.cartpole.CartPoleVectorEnv(num_envs=4096)`` stepped with
  random actions drawn beforehand (auto-reset inside, as it comes), measured the same way in
  the same run, and the ratio of the compiled core's env-steps/s at batch 4096 to it.
* the machine (platform, numpy and numba versions, CPU count) and the targets: single env
  >= 10,000 env-steps/s; numpy batch core >= 20,000,000 robot-steps/s at batch 4096; compiled
  core >= 50,000,000 (stretch 100,000,000) robot-steps/s at batch 4096; compiled core >= 2x
  CartPoleVectorEnv's env-steps/s at the same batch; whether each was met.

Every rate is by the wall clock (``time.perf_counter``, the figure the targets use) and, as
``*_per_cpu_s``, by this process's CPU time (``time.process_time``): on a shared machine the
wall clock also counts the time other processes held the core, the CPU time does not.

The process is pinned to one CPU core while measuring (``os.sched_setaffinity``, where the OS
has it; ``--no-pin`` to skip). The work is single-threaded: elementwise numpy on small arrays,
and the compiled kernel is one thread (no ``parallel=True``); the report records the pinning
and the thread count.

``--profile`` adds ``throughput-profile.txt``: a cProfile of one ``simulate`` call at batch 4096
(``record="none"``) for each backend, sorted by own time.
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
from benchmarks.options import command_config
from ppssa_envs.core.validation import check_number

HELP = "measure env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator"
DESCRIPTION = ("Measure env steps per second of the PettingZoo env and robot steps per second of the batch "
               "simulator at several batch sizes; writes throughput.json into --out. Details: README, 'Throughput'.")

BATCH_SIZES = (1, 4, 16, 64, 256, 1024, 4096)
FULL_RECORD_BATCH = 4096
TARGET_SINGLE_ENV = 30_000  # env-steps/s (the first round asked for 10,000)
TARGET_BATCH = 20_000_000  # robot-steps/s at batch 4096, numpy core
TARGET_COMPILED = 50_000_000  # robot-steps/s at batch 4096, compiled core
STRETCH_COMPILED = 100_000_000
#: the most seconds a repeat may be asked to last (an hour: a measurement, not a soak test)
MAX_MIN_TIME_S = 3600.0
TARGET_CARTPOLE_RATIO = 2.0  # compiled core env-steps/s over CartPoleVectorEnv's, same batch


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
    parser.add_argument("--cartpole-batch", type=int, default=FULL_RECORD_BATCH, metavar="N",
                        help=f"num_envs of the CartPoleVectorEnv yardstick (default {FULL_RECORD_BATCH})")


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
    from ppssa_envs.lifting import lifting as lifting_v0

    env = lifting_v0.parallel_env()
    actions = {agent: np.array([action]) for agent in env.possible_agents}
    rates, cpu_rates, episodes = [], [], []
    env.reset(seed=0)
    for _ in range(50):  # warm-up
        env.step(actions)
        if not env.agents:
            env.reset()
    for repeat in range(repeats):
        env.reset(seed=repeat)
        n_episodes = 1
        started, cpu_started = time.perf_counter(), time.process_time()
        for _ in range(n_steps):
            env.step(actions)
            if not env.agents:
                env.reset()
                n_episodes += 1
        elapsed, cpu_elapsed = time.perf_counter() - started, time.process_time() - cpu_started
        rates.append(n_steps / elapsed)
        cpu_rates.append(n_steps / cpu_elapsed if cpu_elapsed > 0 else float("nan"))
        episodes.append(n_episodes)
    env.close()
    return {
        "env_steps_per_s": statistics.median(rates),
        "env_steps_per_s_all": rates,
        "robot_steps_per_s": 3 * statistics.median(rates),
        "env_steps_per_cpu_s": statistics.median(cpu_rates),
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


def _repeat_rate(call: Any, work: int, repeats: int, min_time: float) -> tuple[list[float], list[float], list[int]]:
    """Per repeat, ``work`` units per call × calls / seconds, calling until ``min_time`` passed:
    ``(rates by the wall clock, rates by this process's CPU time, calls)``."""
    check_number("min_time", min_time, 0, MAX_MIN_TIME_S)
    rates, cpu_rates, calls = [], [], []
    for _ in range(repeats):
        n_calls, started, cpu_started = 0, time.perf_counter(), time.process_time()
        while True:
            call()
            n_calls += 1
            elapsed = time.perf_counter() - started
            if elapsed >= min_time:
                break
        cpu_elapsed = time.process_time() - cpu_started
        rates.append(n_calls * work / elapsed)
        cpu_rates.append(n_calls * work / cpu_elapsed if cpu_elapsed > 0 else float("nan"))
        calls.append(n_calls)
    return rates, cpu_rates, calls


def measure_batch(batch: int, repeats: int, min_time: float, record: str = "none",
                  workload: str = "random", backend: str = "numpy") -> dict[str, Any]:
    """Robot-steps/s of ``simulate`` at one batch size (median over repeats)."""
    from ppssa_envs.lifting import simulator as lifting_task

    orderings, seeds = _batch_inputs(batch, workload=workload)

    def call() -> Any:
        return lifting_task.simulate(orderings, seeds, record=record, backend=backend)

    trace = call()  # warm-up (loads the compiled kernel); also fixes the work
    robot_steps = int(trace.n_steps.sum()) * lifting_task.N_ROBOTS
    rates, cpu_rates, calls = _repeat_rate(call, robot_steps, repeats, min_time)
    median = statistics.median(rates)
    return {
        "batch": batch,
        "backend": backend,
        "record": record,
        "workload": workload,
        "robot_steps_per_s": median,
        "env_steps_per_s": median / lifting_task.N_ROBOTS,
        "robot_steps_per_cpu_s": statistics.median(cpu_rates),
        "robot_steps_per_s_all": rates,
        "episodes_per_s": median / robot_steps * batch,
        "robot_steps_per_call": robot_steps,
        "mean_steps_per_episode": robot_steps / lifting_task.N_ROBOTS / batch,
        "seconds_per_call": robot_steps / median,
        "calls_per_repeat": calls,
    }


def measure_cartpole_vector(num_envs: int, repeats: int, min_time: float, seed: int = 0) -> dict[str, Any]:
    """Env-steps/s of Gymnasium's ``CartPoleVectorEnv`` under pre-drawn random actions."""
    import gymnasium
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    env = CartPoleVectorEnv(num_envs=num_envs)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 2, size=(256, num_envs))
    position = [0]

    def call() -> None:
        env.step(actions[position[0] % len(actions)])
        position[0] += 1

    for _ in range(20):  # warm-up
        call()
    rates, cpu_rates, calls = _repeat_rate(call, num_envs, repeats, min_time)
    env.close()
    return {
        "env": "gymnasium.envs.classic_control.cartpole.CartPoleVectorEnv",
        "gymnasium": gymnasium.__version__,
        "num_envs": num_envs,
        "env_steps_per_s": statistics.median(rates),
        "env_steps_per_s_all": rates,
        "env_steps_per_cpu_s": statistics.median(cpu_rates),
        "calls_per_repeat": calls,
    }


def profile_simulate(batch: int = FULL_RECORD_BATCH, top: int = 30, backends: tuple[str, ...] = ("numpy",)) -> str:
    """cProfile text of one ``simulate(record="none")`` call at ``batch`` per backend, by own time."""
    from ppssa_envs.lifting import simulator as lifting_task

    orderings, seeds = _batch_inputs(batch)
    parts = []
    for backend in backends:
        lifting_task.simulate(orderings, seeds, record="none", backend=backend)
        profiler = cProfile.Profile()
        profiler.enable()
        lifting_task.simulate(orderings, seeds, record="none", backend=backend)
        profiler.disable()
        buffer = io.StringIO()
        stats = pstats.Stats(profiler, stream=buffer)
        stats.sort_stats("tottime").print_stats(top)
        parts.append(f"cProfile of lifting_task.simulate(record='none', backend={backend!r}) at batch {batch}\n"
                     + buffer.getvalue())
    return "\n".join(parts)


def load_compiled_core() -> dict[str, Any]:
    """Load (compile, or read from numba's cache) the compiled kernel; how long, or why not."""
    from ppssa_envs.lifting import simulator as lifting_task

    started = time.perf_counter()
    available = lifting_task.compiled_core_available()
    info: dict[str, Any] = {"available": available, "load_s": time.perf_counter() - started}
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None
    if available:
        module, loops = lifting_task._COMPILED_CORE.kernel
        info.update(lanes=module.LANES, inline_hypot=bool(loops.inline_hypot))
    else:
        info["reason"] = repr(lifting_task._COMPILED_CORE.error)
    return info


# --------------------------------------------------------------------------- report
def _table(result: dict[str, Any]) -> str:
    lines = [f"{'measurement':<48} {'rate':>12}  {'per CPU s':>12}  unit", "-" * 88]
    single = result["single_env"]
    lines.append(f"{'single env (PettingZoo)':<48} {single['env_steps_per_s']:>12,.0f}  "
                 f"{single['env_steps_per_cpu_s']:>12,.0f}  env-steps/s")
    for row in result["batch_core"]:
        workload = "" if row.get("workload", "random") == "random" else f", {row['workload']}"
        label = f"{row['backend']} batch {row['batch']} (record={row['record']}{workload})"
        lines.append(f"{label:<48} {row['robot_steps_per_s']:>12,.0f}  {row['robot_steps_per_cpu_s']:>12,.0f}  "
                     "robot-steps/s")
    cartpole = result["cartpole_vector"]
    label = f"CartPoleVectorEnv num_envs={cartpole['num_envs']}"
    lines.append(f"{label:<48} {cartpole['env_steps_per_s']:>12,.0f}  {cartpole['env_steps_per_cpu_s']:>12,.0f}  "
                 "env-steps/s")
    if result.get("compiled_vs_cartpole") is not None:
        versus = result["compiled_vs_cartpole"]
        lines.append(f"{'compiled core / CartPoleVectorEnv (env-steps/s)':<48} "
                     f"{versus['ratio']:>12.2f}  {versus['ratio_cpu_time']:>12.2f}  x")
    lines.append("-" * 88)
    for name, target in result["targets"].items():
        verdict = "met" if target["met"] else "NOT met"
        stretch = ""
        if "stretch" in target:
            stretch = f" (stretch {target['stretch']:,}: {'met' if target['stretch_met'] else 'not met'})"
        measured = f"{target['measured']:,.2f}" if target["measured"] < 100 else f"{target['measured']:,.0f}"
        lines.append(f"target {name}: {measured} vs >= {target['target']:,} {target['unit']}: {verdict}{stretch}")
    return "\n".join(lines)


#: the options of ``throughput`` as one frozen value (``main`` reads only it)
ThroughputConfig = command_config("ThroughputConfig", add_arguments, __name__)


def main(args: argparse.Namespace) -> int:
    args = ThroughputConfig.from_args(args)
    for name in ("repeats", "env_steps"):
        if getattr(args, name) < 1:
            raise BenchmarkError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if any(b < 1 for b in args.batch_sizes):
        raise BenchmarkError(f"--batch-sizes must be positive, got {args.batch_sizes}")
    if args.cartpole_batch < 1:
        raise BenchmarkError(f"--cartpole-batch must be positive, got {args.cartpole_batch}")
    # nan compares False with every elapsed time, and inf is never reached: the loop would not end
    check_number("--min-time (seconds per repeat)", args.min_time, 0, MAX_MIN_TIME_S)
    out = prepare_out_dir(args.out)
    started = time.perf_counter()
    with pinned_to_one_core(not args.no_pin) as core:
        compiled = load_compiled_core()
        backends = ("numpy", "compiled") if compiled["available"] else ("numpy",)
        single = measure_single_env(args.env_steps, args.repeats, args.action)
        batch_rows = []
        for backend in backends:
            batch_rows += [measure_batch(b, args.repeats, args.min_time, backend=backend) for b in args.batch_sizes]
            records = ("trace", "full") if backend == "compiled" else ("full",)
            batch_rows += [measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time, record=record,
                                         backend=backend) for record in records]
            batch_rows.append(measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time,
                                            workload="hand_designed", backend=backend))
        cartpole = measure_cartpole_vector(args.cartpole_batch, args.repeats, args.min_time)
        profile = profile_simulate(backends=backends) if args.profile else None
        threads = threading.active_count()

    def row(backend: str, batch: int = FULL_RECORD_BATCH, record: str = "none") -> dict[str, Any] | None:
        return next((r for r in batch_rows if r["backend"] == backend and r["batch"] == batch
                     and r["record"] == record and r["workload"] == "random"), None)

    result: dict[str, Any] = {
        "single_env": single,
        "batch_core": batch_rows,
        "compiled_core": compiled,
        "cartpole_vector": cartpole,
        "compiled_vs_cartpole": None,
        "targets": {
            "single_env": {"unit": "env-steps/s", "target": TARGET_SINGLE_ENV,
                           "measured": single["env_steps_per_s"],
                           "met": single["env_steps_per_s"] >= TARGET_SINGLE_ENV},
        },
        "machine": {
            **machine_info(),
            "numba": compiled["numba"],
            "pinned_core": core,
            "python_threads": threads,
            "thread_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
            "note": "pinned to one core; numpy's elementwise work and the compiled kernel are single-threaded",
        },
        "settings": {"repeats": args.repeats, "env_steps": args.env_steps, "min_time_s": args.min_time,
                     "action": args.action, "batch_sizes": list(args.batch_sizes),
                     "cartpole_batch": args.cartpole_batch},
    }
    numpy_4096, compiled_4096 = row("numpy"), row("compiled")
    if numpy_4096 is not None:
        result["targets"]["batch_core_4096"] = {
            "unit": "robot-steps/s", "backend": "numpy", "target": TARGET_BATCH,
            "measured": numpy_4096["robot_steps_per_s"], "met": numpy_4096["robot_steps_per_s"] >= TARGET_BATCH,
        }
    if compiled_4096 is not None:
        rate = compiled_4096["robot_steps_per_s"]
        result["targets"]["compiled_core_4096"] = {
            "unit": "robot-steps/s", "backend": "compiled", "target": TARGET_COMPILED, "measured": rate,
            "met": rate >= TARGET_COMPILED, "stretch": STRETCH_COMPILED, "stretch_met": rate >= STRETCH_COMPILED,
        }
        with_trace = row("compiled", record="trace")
        result["compiled_core"]["trace_cost"] = {
            "robot_steps_per_s_none": rate,
            "robot_steps_per_s_trace": with_trace["robot_steps_per_s"],
            "robot_steps_per_s_full": row("compiled", record="full")["robot_steps_per_s"],
            "slowdown_trace": rate / with_trace["robot_steps_per_s"],
        }
        if args.cartpole_batch == FULL_RECORD_BATCH:
            ratio = compiled_4096["env_steps_per_s"] / cartpole["env_steps_per_s"]
            cpu_ratio = compiled_4096["robot_steps_per_cpu_s"] / 3 / cartpole["env_steps_per_cpu_s"]
            result["compiled_vs_cartpole"] = {
                "batch": FULL_RECORD_BATCH, "compiled_env_steps_per_s": compiled_4096["env_steps_per_s"],
                "cartpole_env_steps_per_s": cartpole["env_steps_per_s"], "ratio": ratio, "ratio_cpu_time": cpu_ratio,
            }
            result["targets"]["compiled_vs_cartpole_vector"] = {
                "unit": "x (env-steps/s ratio)", "target": TARGET_CARTPOLE_RATIO, "measured": ratio,
                "met": ratio >= TARGET_CARTPOLE_RATIO,
            }
    result["wall_s"] = time.perf_counter() - started
    write_json_atomic(out / "throughput.json", result)
    if profile is not None:
        write_text_atomic(out / "throughput-profile.txt", profile)
    print(_table(result))
    pinned = f"pinned to core {core}" if core is not None else "not pinned"
    print(f"({pinned}; wrote {out / 'throughput.json'} in {result['wall_s']:.1f} s)")
    return 0

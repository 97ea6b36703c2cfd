"""Measure the simulator's throughput: the single PettingZoo env, the batch core (numpy and
compiled), each beside a Gymnasium yardstick measured in the same run; and where a
``reproduce`` and a ``compare`` run spend their time.

``python -m benchmarks throughput [--out results/throughput] [--repeats 5] [--env-steps 20000]
[--min-time 0.25] [--pairs 7] [--no-pin] [--profile] [--no-run-profile] [--quick]``

Writes ``throughput.json`` and ``throughput.md`` into ``--out`` and prints a short table. The
machine's load (``os.getloadavg``: 1, 5 and 15 minutes) is recorded before and after: the
absolute rates depend on the machine and on what else runs on it, so every target is also
given as a ratio to a Gymnasium env measured in the same run, beside the absolute figure.

* **single env vs CartPole-v1**: env-steps/s of ``ppssa_envs.lifting.lifting.parallel_env()``
  (one ``step`` call, all three agents, is one env-step), stepped with fixed valid actions (every
  robot commands ``--action`` (4.0), a float64 array), reset whenever the episode ends; and of
  Gymnasium's ``gymnasium.make("CartPole-v1")`` (its default wrappers) under random actions
  drawn beforehand, reset whenever its episode ends; resets are inside both timings. The two
  are measured in ``--repeats`` interleaved pairs of ``--env-steps`` steps each (which goes
  first alternates); the ratio is the median of the pairs' ratios.
* **batch core**: robot-steps/s of ``ppssa_envs.lifting.simulator.simulate(..., record="none")`` at
  batch sizes 1, 4, 16, 64, 256, 1024, 4096, for each backend: ``numpy`` (the reference) and
  ``compiled`` (the numba kernel, :mod:`ppssa_envs.lifting.kernel`); at 4096 also with the trace
  (``record="trace"``), the full record (``"full"``) and the hand-designed ordering for every
  episode. Each episode gets an ordering drawn at random from the 120 (fixed seed) and its own
  episode seed, as in the oracle. Robot-steps = the steps each episode actually ran (episodes
  end early when the object slips) × 3 robots, summed; env-steps (an episode's step, all three
  robots) = robot-steps / 3. Each repeat calls ``simulate`` until ``--min-time`` seconds have
  passed (at least once); the reported rate is the median over repeats. Episode sampling,
  validation and the arbitration tables are part of ``simulate`` and therefore of the timing;
  compiling the kernel is not (the first, untimed call loads it; ``compiled_core.load_s`` is how
  long that took, from numba's cache when it is warm).
* **compiled core vs CartPoleVectorEnv**: env-steps/s of the compiled core at batch
  ``--cartpole-batch`` (4096) and of Gymnasium's own
  ``gymnasium.envs.classic_control.cartpole.CartPoleVectorEnv(num_envs=4096)`` stepped with
  random actions drawn beforehand (auto-reset inside, as it comes), in ``--pairs`` interleaved
  pairs of one ``--min-time`` repeat each (which goes first alternates); the ratio is the median
  of the pairs' ratios (a single pair's ratio is noisy on a shared machine).
* **targets**: single env >= 30,000 env-steps/s and >= 0.38x CartPole-v1 (30 k beside the 79 k
  CartPole-v1 ran on the quiet machine); numpy batch core >= 20,000,000 robot-steps/s at batch
  4096; compiled core >= 50,000,000 (stretch 100,000,000) robot-steps/s at batch 4096; compiled
  core >= 2x CartPoleVectorEnv's env-steps/s at the same batch. Each with its measured figure,
  the yardstick's, their ratio and whether it was met.
* **profile** (unless ``--no-run-profile``): a small ``reproduce`` run and a small ``compare``
  run (the commands in :data:`PROFILED_RUNS`, ``--quick``: :data:`QUICK_PROFILED_RUNS`), each in
  a fresh Python process under cProfile (its imports and the kernel's load included, with a
  fresh oracle cache), their time split into :data:`BUCKETS` (simulator, the kernel's load, the
  learners' propose / learn / greedy, SB3, I/O, plots, imports, other) by :func:`bucket_profile`,
  with the functions that cost most in each bucket: where the next bottleneck is, without a
  profiler.

Every rate is by the wall clock (``time.perf_counter``, the figure the targets use) and, as
``*_per_cpu_s``, by this process's CPU time (``time.process_time``): on a shared machine the
wall clock also counts the time other processes held the core, the CPU time does not.

The process is pinned to one CPU core while measuring (``os.sched_setaffinity``, where the OS
has it; ``--no-pin`` to skip). The work is single-threaded: elementwise numpy on small arrays,
and the compiled kernel is one thread (no ``parallel=True``); the report records the pinning
and the thread count. The profiled runs are not pinned (their own processes).

``--quick`` is a smoke run for tests (seconds: one repeat, few steps, two pairs; the tiny profiled
runs without SB3 add about ten seconds of start-up); its figures are not measurements to quote. ``--profile`` adds
``throughput-profile.txt``: a cProfile of one ``simulate`` call at batch 4096 (``record="none"``)
for each backend, sorted by own time.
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
from dataclasses import replace
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError, machine_info, prepare_out_dir, write_json_atomic, write_text_atomic
from benchmarks.options import command_config
from benchmarks.run_profile import profile_runs
from benchmarks.throughput_report import render_markdown, targets_table
from ppssa_envs.core.validation import check_number

HELP = "measure env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator"
DESCRIPTION = ("Measure env steps per second of the PettingZoo env and robot steps per second of the batch "
               "simulator at several batch sizes, each beside a Gymnasium env measured in the same run, and "
               "profile a small reproduce and compare run; writes throughput.json and throughput.md into --out. "
               "Details: README, 'Throughput'.")

BATCH_SIZES = (1, 4, 16, 64, 256, 1024, 4096)
FULL_RECORD_BATCH = 4096
TARGET_SINGLE_ENV = 30_000  # env-steps/s (the first round asked for 10,000)
#: single env over Gymnasium's CartPole-v1 single env, env-steps/s in the same run: 30 k beside
#: the 79 k CartPole-v1 ran on the quiet machine where the 30 k target was set
TARGET_SINGLE_ENV_RATIO = 0.38
TARGET_BATCH = 20_000_000  # robot-steps/s at batch 4096, numpy core
TARGET_COMPILED = 50_000_000  # robot-steps/s at batch 4096, compiled core
STRETCH_COMPILED = 100_000_000
#: the most seconds a repeat may be asked to last (an hour: a measurement, not a soak test)
MAX_MIN_TIME_S = 3600.0
TARGET_CARTPOLE_RATIO = 2.0  # compiled core env-steps/s over CartPoleVectorEnv's, same batch
CARTPOLE_SINGLE_ID = "CartPole-v1"
CARTPOLE_VECTOR = "gymnasium.envs.classic_control.cartpole.CartPoleVectorEnv"

#: the runs profiled by default: a reproduce and a compare run at small settings (a few seconds
#: each unprofiled), SB3's PPO among compare's methods where stable-baselines3 is installed;
#: both in this process (``--executor local``: the profiler sees only its own process)
PROFILED_RUNS: dict[str, tuple[str, ...]] = {
    "reproduce": ("reproduce", "--runs", "50", "--episodes", "50", "--no-sensitivity", "--oracle-episodes", "200",
                  "--eval-episodes", "20", "--no-progress", "--executor", "local"),
    "compare": ("compare", "--methods", "zo,fo,trace,ucb1,cts-zo,ppo", "--budgets", "50", "--runs", "5",
                "--sb3-runs", "1", "--oracle-episodes", "200", "--no-progress", "--executor", "local"),
}
#: ``--quick``: the same commands, tiny, without SB3 (torch's import alone takes seconds)
QUICK_PROFILED_RUNS: dict[str, tuple[str, ...]] = {
    "reproduce": ("reproduce", "--runs", "2", "--episodes", "3", "--no-sensitivity", "--oracle-episodes", "10",
                  "--eval-episodes", "2", "--no-progress", "--executor", "local"),
    "compare": ("compare", "--methods", "zo,ucb1", "--budgets", "4", "--runs", "1", "--oracle-episodes", "10",
                "--no-progress", "--executor", "local"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/throughput", metavar="DIR",
                        help="output folder (default results/throughput)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="repeats per measurement, median reported; the single env and CartPole-v1 are "
                             "measured in this many interleaved pairs (default 5)")
    parser.add_argument("--env-steps", type=int, default=20_000, metavar="N",
                        help="env-steps per repeat of the single-env and CartPole-v1 measurement (default 20000)")
    parser.add_argument("--min-time", type=float, default=0.25, metavar="S",
                        help="least seconds per repeat of a batch measurement (default 0.25)")
    parser.add_argument("--pairs", type=int, default=7, metavar="N",
                        help="interleaved pairs of the compiled core and CartPoleVectorEnv, median ratio "
                             "reported (default 7)")
    parser.add_argument("--action", type=float, default=4.0, metavar="V",
                        help="the fixed velocity every robot commands in the single env (default 4.0)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=list(BATCH_SIZES), metavar="B",
                        help=f"batch sizes of the batch-core measurement (default {' '.join(map(str, BATCH_SIZES))})")
    parser.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU core")
    parser.add_argument("--profile", action="store_true",
                        help="also write throughput-profile.txt (cProfile of simulate at batch 4096)")
    parser.add_argument("--no-run-profile", action="store_true",
                        help="skip the profile of a small reproduce and compare run")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run for tests (seconds; the two tiny profiled runs add about ten more): "
                             "the options left at their defaults "
                             "become 1 repeat, 300 env-steps, --min-time 0.01, 2 pairs, batch sizes 1 64, and "
                             "tiny profiled runs without SB3; not figures to quote")
    parser.add_argument("--cartpole-batch", type=int, default=FULL_RECORD_BATCH, metavar="N",
                        help=f"num_envs of the CartPoleVectorEnv yardstick and the compiled core's batch beside "
                             f"it (default {FULL_RECORD_BATCH})")


#: what ``--quick`` puts in place of the options left at their defaults
QUICK_SETTINGS = {"repeats": 1, "env_steps": 300, "min_time": 0.01, "pairs": 2, "batch_sizes": [1, 64]}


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


def machine_load() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (``os.getloadavg``), or None where the OS has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


# --------------------------------------------------------------------------- single env vs CartPole-v1
def _timed_steps(run: Any, n_steps: int) -> tuple[float, float, int]:
    """``(env-steps/s by the wall clock, by CPU time, episodes)`` of ``run(n_steps)``."""
    started, cpu_started = time.perf_counter(), time.process_time()
    episodes = run(n_steps)
    elapsed, cpu_elapsed = time.perf_counter() - started, time.process_time() - cpu_started
    return n_steps / elapsed, (n_steps / cpu_elapsed if cpu_elapsed > 0 else float("nan")), episodes


def _interleaved_pair(pair: int, name: str, ours: Any, yardstick: Any, count: str) -> dict[str, Any]:
    """Pair ``pair`` of an interleaved measurement: ``ours()`` and ``yardstick()`` (each returns
    ``(rate by the wall clock, rate by CPU time, a count)``), one after the other, ours first in
    the even pairs; the row has both, their ratios and which ran first."""
    order = [(name, ours), ("cartpole", yardstick)]
    if pair % 2:
        order.reverse()
    measured = {label: measure() for label, measure in order}
    (rate, cpu_rate, n), (cp_rate, cp_cpu_rate, cp_n) = measured[name], measured["cartpole"]
    return {name: rate, f"{name}_cpu": cpu_rate, f"{name}_{count}": n,
            "cartpole": cp_rate, "cartpole_cpu": cp_cpu_rate, f"cartpole_{count}": cp_n,
            "ratio": rate / cp_rate, "ratio_cpu_time": cpu_rate / cp_cpu_rate, "first": order[0][0]}


def measure_single_env(n_steps: int, repeats: int, action: float) -> dict[str, Any]:
    """Env-steps/s of the PettingZoo env and of Gymnasium's CartPole-v1 single env, in
    ``repeats`` interleaved pairs of ``n_steps`` each: ``{"single_env", "cartpole_single",
    "pairs", "ratio", "ratio_cpu_time"}`` (ratios: medians over the pairs)."""
    import gymnasium

    from ppssa_envs.lifting import lifting

    env = lifting.parallel_env()
    actions = {agent: np.array([action]) for agent in env.possible_agents}
    cartpole = gymnasium.make(CARTPOLE_SINGLE_ID)
    cartpole_actions = np.random.default_rng(0).integers(0, 2, size=max(n_steps, 64)).tolist()

    def run_lifting(steps: int) -> int:
        n_episodes = 1
        for _ in range(steps):
            env.step(actions)
            if not env.agents:
                env.reset()
                n_episodes += 1
        return n_episodes

    def run_cartpole(steps: int) -> int:
        n_episodes = 1
        for i in range(steps):
            _, _, terminated, truncated, _ = cartpole.step(cartpole_actions[i])
            if terminated or truncated:
                cartpole.reset()
                n_episodes += 1
        return n_episodes

    env.reset(seed=0)
    cartpole.reset(seed=0)
    run_lifting(50)  # warm-up
    run_cartpole(50)
    pairs = []
    for pair in range(repeats):
        env.reset(seed=pair)
        cartpole.reset(seed=pair)
        pairs.append(_interleaved_pair(pair, "single_env", lambda: _timed_steps(run_lifting, n_steps),
                                       lambda: _timed_steps(run_cartpole, n_steps), "episodes"))
    env.close()
    cartpole.close()
    rates = [p["single_env"] for p in pairs]
    cartpole_rates = [p["cartpole"] for p in pairs]
    return {
        "single_env": {
            "env_steps_per_s": statistics.median(rates),
            "env_steps_per_s_all": rates,
            "robot_steps_per_s": 3 * statistics.median(rates),
            "env_steps_per_cpu_s": statistics.median(p["single_env_cpu"] for p in pairs),
            "steps_per_repeat": n_steps,
            "episodes_per_repeat": [p["single_env_episodes"] for p in pairs],
            "action": action,
            "horizon": env.params.horizon,
        },
        "cartpole_single": {
            "env": CARTPOLE_SINGLE_ID, "gymnasium": gymnasium.__version__,
            "env_steps_per_s": statistics.median(cartpole_rates),
            "env_steps_per_s_all": cartpole_rates,
            "env_steps_per_cpu_s": statistics.median(p["cartpole_cpu"] for p in pairs),
            "steps_per_repeat": n_steps,
            "episodes_per_repeat": [p["cartpole_episodes"] for p in pairs],
            "actions": "uniformly random, drawn beforehand",
        },
        "pairs": pairs,
        "ratio": statistics.median(p["ratio"] for p in pairs),
        "ratio_cpu_time": statistics.median(p["ratio_cpu_time"] for p in pairs),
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


def _cartpole_vector_stepper(num_envs: int, seed: int) -> tuple[Any, Any]:
    """Gymnasium's ``CartPoleVectorEnv(num_envs)``, reset and warmed up, and a call that steps it
    once with random actions drawn beforehand (it auto-resets inside, as it comes)."""
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    env = CartPoleVectorEnv(num_envs=num_envs)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 2, size=(256, num_envs))
    position = [0]

    def step() -> None:
        env.step(actions[position[0] % len(actions)])
        position[0] += 1

    for _ in range(20):  # warm-up
        step()
    return env, step


def measure_cartpole_vector(num_envs: int, repeats: int, min_time: float, seed: int = 0) -> dict[str, Any]:
    """Env-steps/s of Gymnasium's ``CartPoleVectorEnv`` under pre-drawn random actions."""
    import gymnasium

    env, call = _cartpole_vector_stepper(num_envs, seed)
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


def measure_compiled_vs_cartpole(batch: int, pairs: int, min_time: float, seed: int = 0) -> dict[str, Any]:
    """Env-steps/s of the compiled core (``record="none"``, random orderings) and of Gymnasium's
    ``CartPoleVectorEnv`` at the same batch, in ``pairs`` interleaved pairs of one
    ``min_time`` repeat each; the ratio is the median of the pairs' ratios."""
    import gymnasium

    from ppssa_envs.lifting import simulator as lifting_task

    orderings, seeds = _batch_inputs(batch)

    def simulate() -> Any:
        return lifting_task.simulate(orderings, seeds, record="none", backend="compiled")

    env_steps = int(simulate().n_steps.sum())  # warm-up; also fixes the work
    env, step_cartpole = _cartpole_vector_stepper(batch, seed)

    def one_repeat(call: Any, work: int) -> tuple[float, float, int]:
        rates, cpu_rates, calls = _repeat_rate(call, work, 1, min_time)
        return rates[0], cpu_rates[0], calls[0]

    rows = []
    for pair in range(pairs):
        rows.append(_interleaved_pair(pair, "compiled", lambda: one_repeat(simulate, env_steps),
                                      lambda: one_repeat(step_cartpole, batch), "calls"))
    env.close()
    return {
        "batch": batch,
        "compiled_env_steps_per_s": statistics.median(r["compiled"] for r in rows),
        "cartpole_env_steps_per_s": statistics.median(r["cartpole"] for r in rows),
        "ratio": statistics.median(r["ratio"] for r in rows),
        "ratio_cpu_time": statistics.median(r["ratio_cpu_time"] for r in rows),
        "ratio_min": min(r["ratio"] for r in rows),
        "ratio_max": max(r["ratio"] for r in rows),
        "env_steps_per_call": env_steps,
        "gymnasium": gymnasium.__version__,
        "pairs": rows,
    }


# --------------------------------------------------------------------------- targets and report
def _target(unit: str, target: float, measured: float, yardstick: str | None, yardstick_measured: float | None,
            ratio: float | None, ratio_target: float | None = None, **extra: Any) -> dict[str, Any]:
    """One target: the absolute figure and, beside it, the ratio to a yardstick of the same run."""
    return {"unit": unit, "target": target, "measured": measured, "met": measured >= target, **extra,
            "yardstick": yardstick, "yardstick_measured": yardstick_measured, "ratio": ratio,
            "ratio_target": ratio_target, "ratio_met": None if ratio_target is None or ratio is None
            else ratio >= ratio_target}


#: the options of ``throughput`` as one frozen value (``main`` reads only it)
ThroughputConfig = command_config("ThroughputConfig", add_arguments, __name__)


def _with_quick_settings(config: Any) -> Any:
    """``--quick``: :data:`QUICK_SETTINGS` for the options left at their defaults."""
    defaults = ThroughputConfig()
    return replace(config, **{name: value for name, value in QUICK_SETTINGS.items()
                              if getattr(config, name) == getattr(defaults, name)})


def _command_line(args: Any) -> str:
    parts = ["python -m benchmarks throughput"]
    defaults = ThroughputConfig()
    for name in ("repeats", "env_steps", "min_time", "pairs", "action", "batch_sizes", "cartpole_batch"):
        value = getattr(args, name)
        if value != getattr(defaults, name):
            parts.append(f"--{name.replace('_', '-')} " + (" ".join(map(str, value)) if isinstance(value, list)
                                                           else str(value)))
    parts += [f"--{flag.replace('_', '-')}" for flag in ("quick", "no_pin", "no_run_profile", "profile")
              if getattr(args, flag)]
    return " ".join(parts)


def check_config(args: Any) -> None:
    """Every option's range, before any work (a :class:`BenchmarkError` naming the option)."""
    from ppssa_envs.lifting.simulator import LiftingParams

    for name in ("repeats", "env_steps", "pairs", "cartpole_batch"):
        value = getattr(args, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise BenchmarkError(f"--{name.replace('_', '-')} must be an integer >= 1, got {value!r}")
    if not args.batch_sizes or any(isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in args.batch_sizes):
        raise BenchmarkError(f"--batch-sizes must be positive integers, got {args.batch_sizes}")
    # nan compares False with every elapsed time, and inf is never reached: the loop would not end
    check_number("--min-time (seconds per repeat)", args.min_time, 0, MAX_MIN_TIME_S)
    limit = LiftingParams().v_command_limit
    check_number(f"--action (a commanded velocity in [0, {limit}])", args.action, 0, limit)


def main(args: argparse.Namespace) -> int:
    args = ThroughputConfig.from_args(args)
    command = _command_line(args)  # as given: --quick stands for its settings
    if args.quick:
        args = _with_quick_settings(args)
    check_config(args)
    out = prepare_out_dir(args.out)
    load_before = machine_load()
    started = time.perf_counter()
    with pinned_to_one_core(not args.no_pin) as core:
        compiled = load_compiled_core()
        backends = ("numpy", "compiled") if compiled["available"] else ("numpy",)
        singles = measure_single_env(args.env_steps, args.repeats, args.action)
        batch_rows = []
        for backend in backends:
            batch_rows += [measure_batch(b, args.repeats, args.min_time, backend=backend) for b in args.batch_sizes]
            records = ("trace", "full") if backend == "compiled" else ("full",)
            batch_rows += [measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time, record=record,
                                         backend=backend) for record in records]
            if FULL_RECORD_BATCH not in args.batch_sizes:  # the targets' batch
                batch_rows.append(measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time, backend=backend))
            batch_rows.append(measure_batch(FULL_RECORD_BATCH, args.repeats, args.min_time,
                                            workload="hand_designed", backend=backend))
        versus = None
        if compiled["available"]:
            versus = measure_compiled_vs_cartpole(args.cartpole_batch, args.pairs, args.min_time)
            cartpole = {"env": CARTPOLE_VECTOR, "gymnasium": versus["gymnasium"], "num_envs": args.cartpole_batch,
                        "env_steps_per_s": versus["cartpole_env_steps_per_s"],
                        "env_steps_per_s_all": [p["cartpole"] for p in versus["pairs"]],
                        "env_steps_per_cpu_s": statistics.median(p["cartpole_cpu"] for p in versus["pairs"]),
                        "calls_per_repeat": [p["cartpole_calls"] for p in versus["pairs"]],
                        "measured": "in the pairs with the compiled core"}
        else:
            cartpole = measure_cartpole_vector(args.cartpole_batch, args.repeats, args.min_time)
        profile = profile_simulate(backends=backends) if args.profile else None
        threads = threading.active_count()
    run_profile = None if args.no_run_profile else profile_runs(QUICK_PROFILED_RUNS if args.quick else PROFILED_RUNS)
    load_after = machine_load()

    def row(backend: str, batch: int = FULL_RECORD_BATCH, record: str = "none") -> dict[str, Any] | None:
        return next((r for r in batch_rows if r["backend"] == backend and r["batch"] == batch
                     and r["record"] == record and r["workload"] == "random"), None)

    single, cartpole_single = singles["single_env"], singles["cartpole_single"]
    vector_yardstick = f"CartPoleVectorEnv({args.cartpole_batch})"
    targets: dict[str, Any] = {
        "single_env": _target("env-steps/s", TARGET_SINGLE_ENV, single["env_steps_per_s"], CARTPOLE_SINGLE_ID,
                              cartpole_single["env_steps_per_s"], singles["ratio"], TARGET_SINGLE_ENV_RATIO),
    }
    numpy_4096, compiled_4096 = row("numpy"), row("compiled")
    targets["batch_core_4096"] = _target(
        "robot-steps/s", TARGET_BATCH, numpy_4096["robot_steps_per_s"], vector_yardstick, cartpole["env_steps_per_s"],
        numpy_4096["env_steps_per_s"] / cartpole["env_steps_per_s"], backend="numpy")
    if compiled_4096 is not None:
        rate = compiled_4096["robot_steps_per_s"]
        targets["compiled_core_4096"] = _target(
            "robot-steps/s", TARGET_COMPILED, rate, vector_yardstick, cartpole["env_steps_per_s"],
            compiled_4096["env_steps_per_s"] / cartpole["env_steps_per_s"], backend="compiled",
            stretch=STRETCH_COMPILED, stretch_met=rate >= STRETCH_COMPILED)
        with_trace = row("compiled", record="trace")
        compiled["trace_cost"] = {
            "robot_steps_per_s_none": rate,
            "robot_steps_per_s_trace": with_trace["robot_steps_per_s"],
            "robot_steps_per_s_full": row("compiled", record="full")["robot_steps_per_s"],
            "slowdown_trace": rate / with_trace["robot_steps_per_s"],
        }
    if versus is not None:
        targets["compiled_vs_cartpole_vector"] = _target(
            "x (env-steps/s ratio, median of interleaved pairs)", TARGET_CARTPOLE_RATIO, versus["ratio"],
            vector_yardstick, versus["cartpole_env_steps_per_s"], versus["ratio"], batch=args.cartpole_batch,
            absolute=versus["compiled_env_steps_per_s"])
        if args.cartpole_batch != FULL_RECORD_BATCH:
            targets["compiled_vs_cartpole_vector"]["met"] = None  # the target is at 4096
    result: dict[str, Any] = {
        "single_env": single,
        "cartpole_single": cartpole_single,
        "single_env_vs_cartpole": {"pairs": singles["pairs"], "ratio": singles["ratio"],
                                   "ratio_cpu_time": singles["ratio_cpu_time"]},
        "batch_core": batch_rows,
        "compiled_core": compiled,
        "cartpole_vector": cartpole,
        "compiled_vs_cartpole": versus,
        "targets": targets,
        "profile": run_profile,
        "load": {"before": load_before, "after": load_after, "what": "os.getloadavg(): 1, 5, 15 minutes"},
        "machine": {
            **machine_info(),
            "numba": compiled["numba"],
            "pinned_core": core,
            "python_threads": threads,
            "thread_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
            "note": "pinned to one core; numpy's elementwise work and the compiled kernel are single-threaded",
        },
        "settings": {"repeats": args.repeats, "env_steps": args.env_steps, "min_time_s": args.min_time,
                     "pairs": args.pairs, "action": args.action, "batch_sizes": list(args.batch_sizes),
                     "cartpole_batch": args.cartpole_batch, "quick": bool(args.quick),
                     "profiled_runs": None if args.no_run_profile else
                     {k: list(v) for k, v in (QUICK_PROFILED_RUNS if args.quick else PROFILED_RUNS).items()},
                     "command": command},
        "finished_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    result["wall_s"] = time.perf_counter() - started
    write_json_atomic(out / "throughput.json", result)
    write_text_atomic(out / "throughput.md", render_markdown(result))
    if profile is not None:
        write_text_atomic(out / "throughput-profile.txt", profile)
    print(targets_table(result))
    pinned = f"pinned to core {core}" if core is not None else "not pinned"
    print(f"({pinned}; wrote {out / 'throughput.json'} and throughput.md in {result['wall_s']:.1f} s)")
    return 0

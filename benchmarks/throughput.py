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
import importlib.util
import io
import os
import pstats
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError, machine_info, prepare_out_dir, write_json_atomic, write_text_atomic
from benchmarks.options import command_config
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
#: each unprofiled), SB3's PPO among compare's methods where stable-baselines3 is installed
PROFILED_RUNS: dict[str, tuple[str, ...]] = {
    "reproduce": ("reproduce", "--runs", "50", "--episodes", "50", "--no-sensitivity", "--oracle-episodes", "200",
                  "--eval-episodes", "20", "--no-progress"),
    "compare": ("compare", "--methods", "zo,fo,trace,ucb1,cts-zo,ppo", "--budgets", "50", "--runs", "5",
                "--sb3-runs", "1", "--oracle-episodes", "200", "--no-progress"),
}
#: ``--quick``: the same commands, tiny, without SB3 (torch's import alone takes seconds)
QUICK_PROFILED_RUNS: dict[str, tuple[str, ...]] = {
    "reproduce": ("reproduce", "--runs", "2", "--episodes", "3", "--no-sensitivity", "--oracle-episodes", "10",
                  "--eval-episodes", "2", "--no-progress"),
    "compare": ("compare", "--methods", "zo,ucb1", "--budgets", "4", "--runs", "1", "--oracle-episodes", "10",
                "--no-progress"),
}
#: the SB3 methods of compare (dropped from a profiled run where stable-baselines3 is missing)
SB3_METHODS = ("ppo", "a2c", "dqn")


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


# --------------------------------------------------------------------------- where runs spend their time
#: the buckets of a profiled run, in report order, and what each holds (the innermost enclosing
#: function that names a bucket gets the time; see :func:`bucket_profile`)
BUCKETS: dict[str, str] = {
    "simulator": "the batch simulator: ppssa_envs.lifting.simulator.simulate and what it calls (the kernel)",
    "kernel_load": "loading the compiled kernel: numba compiling it or reading its cache, and the check "
                   "against the numpy reference at first use (importing numba is 'imports')",
    "learner_propose": "the learners' propose*() (in ppssa_learners), what they call included",
    "learner_learn": "the learners' learn*()",
    "learner_greedy": "the learners' greedy*()",
    "sb3": "Stable-Baselines3 and torch (their own code; an SB3 learner's wrapper counts as its learner's)",
    "io": "files and output: json, csv, pathlib, tempfile, the atomic writes (the file, not the conversions before it) and the output folder's lock, "
          "print and the io/posix/fcntl built-ins (what reads or writes, not what it is called for)",
    "plots": "matplotlib and PIL (the figures)",
    "imports": "importing modules: importlib's machinery and everything the modules' top-level code runs "
               "(numba's, torch's and matplotlib's imports included)",
    "other": "everything else: the learning loop's own code, argument parsing, statistics, reports",
}
_LEARNER_METHOD = re.compile(r"^(propose|learn|greedy)(_|$)")
_IO_FILES = ("/json/__init__.py", "/json/encoder.py", "/json/decoder.py", "/csv.py", "/pathlib.py", "/shutil.py",
             "/tempfile.py")
_IO_COMMON = re.compile(r"^(atomic_write|prepare_out_dir|_take_lock)$")
_IO_BUILTIN = re.compile(r"(\b_?io\.|<method '\w+' of '_io\.|posix\.|fcntl\.|builtins\.print\b|marshal\.dump)")
_IMPORT_BUILTIN = re.compile(r"(_imp\.|marshal\.loads|builtins\.__import__)")
#: a thread waiting for a lock: SB3's worker thread and the main thread take turns, each waiting
#: while the other runs, so a wait is time the other thread's profile already holds
WAITING = "waiting"
_WAIT_BUILTIN = re.compile(r"^<method 'acquire' of '_thread\.(lock|RLock)' objects>$")


def bucket_of(function: tuple[str, int, str]) -> str | None:
    """The bucket a profiled function ``(filename, line, name)`` names (one of :data:`BUCKETS`,
    or :data:`WAITING`), or None (it inherits its callers' buckets)."""
    filename, _, name = function
    path = filename.replace("\\", "/")
    if filename == "~":  # a built-in function: cProfile records its name only
        if _WAIT_BUILTIN.match(name):
            return WAITING
        if _IMPORT_BUILTIN.search(name):
            return "imports"
        return "io" if _IO_BUILTIN.search(name) else None
    if "importlib._bootstrap" in path or "importlib/_bootstrap" in path:
        return "imports"
    if "/stable_baselines3/" in path or "/torch/" in path:
        return "sb3"
    if "/numba/" in path or "/llvmlite/" in path:
        return "kernel_load"
    if "/matplotlib/" in path or "/PIL/" in path:
        return "plots"
    if path.endswith("ppssa_envs/lifting/simulator.py"):
        return {"simulate": "simulator", "_load_compiled_core": "kernel_load"}.get(name)
    if "/ppssa_learners/" in path:
        match = _LEARNER_METHOD.match(name)
        return f"learner_{match.group(1)}" if match else None
    if path.endswith(_IO_FILES) or (path.endswith("/benchmarks/common.py") and _IO_COMMON.match(name)):
        return "io"
    return None


def _function_label(function: tuple[str, int, str]) -> str:
    """``path:line(name)``, the path from the package (or the standard library) on."""
    filename, line, name = function
    if filename == "~":
        return name
    path = filename.replace("\\", "/")
    if "/site-packages/" in path:
        path = path.rsplit("/site-packages/", 1)[1]
    else:
        for package in ("ppssa_envs", "ppssa_learners", "benchmarks"):
            if f"/{package}/" in path:
                path = package + "/" + path.rsplit(f"/{package}/", 1)[1]
                break
        else:
            path = re.sub(r"^.*/lib/python3\.\d+/", "", path)
    return f"{path}:{line}({name})"


def bucket_profile(stats: Mapping[tuple[str, int, str], tuple], top: int = 5) -> dict[str, Any]:
    """Split a cProfile's time (``pstats.Stats(...).stats``) into :data:`BUCKETS`.

    Every function's own time (``tottime``) goes to a bucket: the bucket its own name gives
    (:func:`bucket_of`), else its callers' buckets, shared in proportion to the time it ran
    when called from each (cProfile's caller edges); a function nobody profiled called is
    "other". So a numpy call inside a learner's ``greedy`` counts as greedy, inside
    ``simulate`` as the simulator, and the innermost named function wins (``greedy`` called
    from ``propose`` is greedy), except that everything run while a module is imported stays
    "imports" (a package's top-level code is its import's time, whichever bucket the package
    names). The split is exact one call level deep and an estimate below (cProfile keeps no
    whole stacks). A thread's wait for a lock (:data:`WAITING`: SB3's worker thread and the main
    thread take turns) is left out of the buckets: the other thread's profile holds that time.
    The buckets add up to the profile's total time less the waits.

    Returns ``{"total_s": seconds in the buckets, "waiting_s", "threads_total_s": the two
    together, "buckets": {name: seconds}, "shares": {name: fraction of total_s},
    "top": {name: [[label, seconds], ...]}, "top_functions": [[label, own seconds, bucket], ...]}``.
    """
    functions = list(stats)
    n, names = len(functions), [*BUCKETS, WAITING]
    other, imports = names.index("other"), names.index("imports")
    index = {f: i for i, f in enumerate(functions)}
    own = np.array([stats[f][2] for f in functions], dtype=np.float64)
    named = np.array([-1 if (b := bucket_of(f)) is None else names.index(b) for f in functions], dtype=np.int64)
    src, dst, weight = [], [], []
    for f in functions:
        edges = [(index[c], e[3], e[1]) for c, e in stats[f][4].items() if c in index and c != f]
        total_time = sum(e[1] for e in edges)
        total_calls = sum(e[2] for e in edges)
        for caller, edge_time, edge_calls in edges:
            w = (edge_time / total_time if total_time > 0
                 else edge_calls / total_calls if total_calls > 0 else 1.0 / len(edges))
            src.append(caller)
            dst.append(index[f])
            weight.append(w)
    src_a, dst_a, weight_a = np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), np.array(weight)
    has_callers = np.zeros(n, dtype=bool)
    has_callers[dst_a] = True
    own_bucket = np.zeros((n, len(names)))  # what a function's own name says ("other": nothing)
    own_bucket[named >= 0, named[named >= 0]] = 1.0
    own_bucket[named < 0, other] = 1.0
    free = (named < 0) & has_callers  # inherits its callers' buckets
    # a named function called while a module is imported stays import time (torch's, matplotlib's
    # or numba's top-level code is the import's, not SB3's, the plots' or the kernel's)
    sticky = (named >= 0) & (named != imports) & has_callers
    share = own_bucket.copy()  # the start of the iteration
    for _ in range(10_000):  # converges within the call graph's depth (cycles geometrically)
        inherited = np.stack([np.bincount(dst_a, weights=weight_a * share[src_a, b], minlength=n)
                              for b in range(len(names))], axis=1)
        updated = own_bucket.copy()
        updated[free] = inherited[free]
        importing = inherited[sticky, imports]
        updated[sticky] *= (1.0 - importing)[:, None]
        updated[sticky, imports] += importing
        change = float(np.abs(updated - share).max()) if n else 0.0
        share = updated
        if change < 1e-12:
            break
    attributed = own[:, None] * share  # (functions, buckets) seconds
    seconds = attributed.sum(axis=0)
    total = float(own.sum())
    waiting = float(seconds[names.index(WAITING)])
    busy = total - waiting
    tops = {}
    for b, name in enumerate(names[:-1]):
        order = np.argsort(-attributed[:, b], kind="stable")[:top]
        tops[name] = [[_function_label(functions[i]), float(attributed[i, b])] for i in order
                      if attributed[i, b] > 0]
    order = np.argsort(-own, kind="stable")[: 3 * top]
    top_functions = [[_function_label(functions[i]), float(own[i]), names[int(np.argmax(share[i]))]] for i in order]
    return {
        "total_s": busy,
        "waiting_s": waiting,
        "threads_total_s": total,
        "buckets": {name: float(seconds[b]) for b, name in enumerate(names[:-1])},
        "shares": {name: (float(seconds[b]) / busy if busy > 0 else 0.0) for b, name in enumerate(names[:-1])},
        "top": tops,
        "top_functions": top_functions,
    }


#: runs ``python -m benchmarks ARGV`` under cProfile in a fresh process, the main thread and
#: every Python thread it starts (SB3's learners run the model in a worker thread), writing the
#: merged stats to ``sys.argv[1]``; its exit status is the command's
_PROFILE_DRIVER = """\
import cProfile, pstats, sys, threading
finished = []
thread_run = threading.Thread.run
def profiled_run(self):
    profiler = cProfile.Profile()
    profiler.enable()
    try:
        thread_run(self)
    finally:
        profiler.disable()
        finished.append(profiler)
threading.Thread.run = profiled_run
main_profiler = cProfile.Profile()
main_profiler.enable()
import benchmarks.__main__ as cli
code = cli.main(sys.argv[2:])
main_profiler.disable()
stats = pstats.Stats(main_profiler)
for profiler in list(finished):  # threads still running are left out
    stats.add(profiler)
stats.dump_stats(sys.argv[1])
sys.exit(code)
"""


def _without_sb3(argv: tuple[str, ...]) -> tuple[tuple[str, ...], list[str]]:
    """``argv`` with the SB3 methods left out of ``--methods``; and which were left out."""
    argv = list(argv)
    if "--methods" not in argv:
        return tuple(argv), []
    position = argv.index("--methods") + 1
    methods = argv[position].split(",")
    dropped = [m for m in methods if m in SB3_METHODS]
    argv[position] = ",".join(m for m in methods if m not in SB3_METHODS)
    return tuple(argv), dropped


def profile_command(argv: tuple[str, ...], work_dir: Path, timeout_s: float = 1800.0) -> dict[str, Any]:
    """Run ``python -m benchmarks ARGV --out ... --cache-dir ...`` (in ``work_dir``) under
    cProfile in a fresh process; its :func:`bucket_profile`, wall time and command line."""
    out, cache, stats_path = work_dir / "out", work_dir / "cache", work_dir / "profile.pstats"
    full = (*argv, "--out", str(out), "--cache-dir", str(cache))
    root = str(Path(__file__).resolve().parent.parent)  # the benchmarks package being run here
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _PROFILE_DRIVER, str(stats_path), *full], cwd=work_dir, env=env,
                          capture_output=True, text=True, timeout=timeout_s)
    wall = time.perf_counter() - started
    if done.returncode != 0 or not stats_path.exists():
        tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
        raise BenchmarkError(f"the profiled run 'python -m benchmarks {' '.join(argv)}' failed "
                             f"(exit status {done.returncode}): {' | '.join(tail)}")
    result = bucket_profile(pstats.Stats(str(stats_path)).stats)
    return {"command": "python -m benchmarks " + " ".join(argv) + " --out TMP --cache-dir TMP (fresh)",
            "wall_s": wall, **result}


def profile_runs(runs: Mapping[str, tuple[str, ...]]) -> dict[str, Any]:
    """:func:`profile_command` of each run, in a temporary folder each (removed afterwards)."""
    sb3_installed = importlib.util.find_spec("stable_baselines3") is not None
    profiles = {}
    for name, argv in runs.items():
        dropped: list[str] = []
        if not sb3_installed:
            argv, dropped = _without_sb3(argv)
        with tempfile.TemporaryDirectory(prefix=f"throughput-{name}-") as work:
            profiles[name] = profile_command(argv, Path(work))
        if dropped:
            profiles[name]["note"] = f"stable-baselines3 is not installed: {', '.join(dropped)} left out"
    return profiles


# --------------------------------------------------------------------------- targets and report
def _target(unit: str, target: float, measured: float, yardstick: str | None, yardstick_measured: float | None,
            ratio: float | None, ratio_target: float | None = None, **extra: Any) -> dict[str, Any]:
    """One target: the absolute figure and, beside it, the ratio to a yardstick of the same run."""
    return {"unit": unit, "target": target, "measured": measured, "met": measured >= target, **extra,
            "yardstick": yardstick, "yardstick_measured": yardstick_measured, "ratio": ratio,
            "ratio_target": ratio_target, "ratio_met": None if ratio_target is None or ratio is None
            else ratio >= ratio_target}


def _fmt_rate(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:,.2f}" if abs(value) < 100 else f"{value:,.0f}"


def _fmt_ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g}×"


def _met(value: bool | None) -> str:
    return "–" if value is None else ("met" if value else "NOT met")


def _table(result: dict[str, Any]) -> str:
    lines = [f"{'measurement':<48} {'rate':>12}  {'per CPU s':>12}  unit", "-" * 88]
    single, cartpole_single = result["single_env"], result["cartpole_single"]
    lines.append(f"{'single env (PettingZoo)':<48} {single['env_steps_per_s']:>12,.0f}  "
                 f"{single['env_steps_per_cpu_s']:>12,.0f}  env-steps/s")
    lines.append(f"{'CartPole-v1 single env (interleaved)':<48} {cartpole_single['env_steps_per_s']:>12,.0f}  "
                 f"{cartpole_single['env_steps_per_cpu_s']:>12,.0f}  env-steps/s")
    lines.append(f"{'single env / CartPole-v1 (median of pairs)':<48} {result['single_env_vs_cartpole']['ratio']:>12.3f}  "
                 f"{result['single_env_vs_cartpole']['ratio_cpu_time']:>12.3f}  x")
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
        lines.append(f"{'compiled core / CartPoleVectorEnv (median of pairs)':<48} "
                     f"{versus['ratio']:>12.2f}  {versus['ratio_cpu_time']:>12.2f}  x")
    lines.append("-" * 88)
    for name, target in result["targets"].items():
        stretch = ""
        if "stretch" in target:
            stretch = f" (stretch {target['stretch']:,}: {'met' if target['stretch_met'] else 'not met'})"
        beside = ""
        if target["yardstick"] is not None and name != "compiled_vs_cartpole_vector":
            beside = f"; {_fmt_ratio(target['ratio'])} {target['yardstick']}"
            if target["ratio_target"] is not None:
                beside += f" vs >= {target['ratio_target']}x: {_met(target['ratio_met'])}"
        lines.append(f"target {name}: {_fmt_rate(target['measured'])} vs >= {target['target']:,} {target['unit']}: "
                     f"{_met(target['met'])}{stretch}{beside}")
    load = result["load"]
    lines.append(f"load (1/5/15 min) before {load['before']}, after {load['after']}")
    for name, profile in (result.get("profile") or {}).items():
        shares = ", ".join(f"{b} {s:.0%}" for b, s in profile["shares"].items() if s >= 0.005)
        lines.append(f"profile {name} ({profile['wall_s']:.1f} s wall, {profile['total_s']:.1f} s profiled): {shares}")
    return "\n".join(lines)


_TARGET_NAMES = {
    "single_env": "single PettingZoo env",
    "batch_core_4096": "numpy batch core, batch 4096",
    "compiled_core_4096": "compiled core, batch 4096",
    "compiled_vs_cartpole_vector": "compiled core ÷ CartPoleVectorEnv, batch 4096 (env-steps)",
}


def render_markdown(result: dict[str, Any]) -> str:
    """``throughput.md``: the targets (absolute and beside the yardstick), the measurements, the
    pairs, the load, and the profile of the runs."""
    settings, machine, load = result["settings"], result["machine"], result["load"]
    lines = [
        "# Throughput",
        "",
        f"`{settings['command']}`, finished {result['finished_utc']} in {result['wall_s']:.0f} s"
        + (" (**--quick: a smoke run, not figures to quote**)" if settings["quick"] else "") + ".",
        f"Machine: {machine['platform']}, {machine['cpu_count']} CPUs, Python {machine['python']}, numpy "
        f"{machine['numpy']}, numba {machine['numba']}; measured pinned to core {machine['pinned_core']}. "
        f"**Load** (1/5/15 min averages, `os.getloadavg`): before {load['before']}, after {load['after']}.",
        "",
        "## Targets",
        "",
        "Each absolute figure beside a Gymnasium yardstick measured in the same run (machines and their load "
        "differ by more than 2× between runs; the ratios travel better).",
        "",
        "| target | measured | target | yardstick, same run | ratio to it | ratio target | met (absolute / ratio) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, t in result["targets"].items():
        if name == "compiled_vs_cartpole_vector":
            measured, target = f"**{_fmt_ratio(t['measured'])}**", f"≥ {t['target']}×"
            yardstick = f"{t['yardstick']}: {_fmt_rate(t['yardstick_measured'])} env-steps/s"
            lines.append(f"| {_TARGET_NAMES.get(name, name)} | {measured} (compiled "
                         f"{_fmt_rate(t['absolute'])} env-steps/s) | {target} | {yardstick} | – | – | {_met(t['met'])} |")
            continue
        stretch = f", stretch {t['stretch']:,}: {_met(t['stretch_met'])}" if "stretch" in t else ""
        yardstick = "–" if t["yardstick"] is None else f"{t['yardstick']}: {_fmt_rate(t['yardstick_measured'])} env-steps/s"
        ratio_target = "–" if t["ratio_target"] is None else f"≥ {t['ratio_target']}×"
        lines.append(f"| {_TARGET_NAMES.get(name, name)} | **{_fmt_rate(t['measured'])}** {t['unit']} | "
                     f"≥ {t['target']:,}{stretch} | {yardstick} | {_fmt_ratio(t['ratio'])} | {ratio_target} | "
                     f"{_met(t['met'])} / {_met(t['ratio_met'])} |")
    versus_single = result["single_env_vs_cartpole"]
    lines += [
        "",
        "Single env ÷ CartPole-v1, per pair: " + ", ".join(f"{p['ratio']:.3f}" for p in versus_single["pairs"])
        + f" (median {versus_single['ratio']:.3f}; by CPU time {versus_single['ratio_cpu_time']:.3f}).",
    ]
    if result.get("compiled_vs_cartpole") is not None:
        versus = result["compiled_vs_cartpole"]
        lines.append(f"Compiled core ÷ CartPoleVectorEnv at {versus['batch']}, per pair: "
                     + ", ".join(f"{p['ratio']:.2f}" for p in versus["pairs"]) + f" (median {versus['ratio']:.2f}, "
                     f"range {versus['ratio_min']:.2f}–{versus['ratio_max']:.2f}; by CPU time "
                     f"{versus['ratio_cpu_time']:.2f}).")
    lines += ["", "## Measurements", "", "| measurement | rate | per CPU second | unit |", "|---|---|---|---|"]
    single, cartpole_single, cartpole = result["single_env"], result["cartpole_single"], result["cartpole_vector"]
    lines.append(f"| single PettingZoo env (action {single['action']}) | {_fmt_rate(single['env_steps_per_s'])} | "
                 f"{_fmt_rate(single['env_steps_per_cpu_s'])} | env-steps/s |")
    lines.append(f"| Gymnasium CartPole-v1, single env, random actions | {_fmt_rate(cartpole_single['env_steps_per_s'])} | "
                 f"{_fmt_rate(cartpole_single['env_steps_per_cpu_s'])} | env-steps/s |")
    for row in result["batch_core"]:
        workload = "" if row["workload"] == "random" else f", {row['workload'].replace('_', '-')} ordering"
        lines.append(f"| {row['backend']} batch core, batch {row['batch']}, record={row['record']}{workload} | "
                     f"{_fmt_rate(row['robot_steps_per_s'])} | {_fmt_rate(row['robot_steps_per_cpu_s'])} | "
                     "robot-steps/s |")
    lines.append(f"| Gymnasium CartPoleVectorEnv, {cartpole['num_envs']} envs | {_fmt_rate(cartpole['env_steps_per_s'])} | "
                 f"{_fmt_rate(cartpole['env_steps_per_cpu_s'])} | env-steps/s |")
    compiled = result["compiled_core"]
    if compiled.get("available"):
        lines += ["", f"The compiled kernel loaded in {compiled['load_s']:.2f} s (numba {compiled['numba']})."]
    profiles = result.get("profile")
    lines += ["", "## Where a reproduce and a compare run spend their time", ""]
    if not profiles:
        lines.append("Not profiled in this run (`--no-run-profile`).")
    else:
        lines += [
            "Each run in a fresh Python process under cProfile (imports, the kernel's load and a fresh oracle cache "
            "included), its time split by `benchmarks.throughput.bucket_profile`: a function's own time goes to the "
            "innermost enclosing function that names a bucket, except that what runs while a module is imported "
            "stays `imports` (exact one call level deep, estimated below it). Python threads are profiled too "
            "(SB3's model runs in a worker thread that takes turns with the main thread; their waits for each other "
            "are left out). "
            "cProfile slows Python-heavy code more than numpy or the compiled kernel, so the shares lean towards "
            "the Python parts.",
            "",
        ]
        for name, profile in profiles.items():
            lines += [f"### {name}", "", f"`{profile['command']}`: {profile['wall_s']:.1f} s wall (profiled), "
                      f"{profile['total_s']:.2f} s in the profile's buckets"
                      + (f" (and {profile['waiting_s']:.2f} s of threads waiting for each other, left out)"
                         if profile["waiting_s"] >= 0.005 else "")
                      + (f"; {profile['note']}" if "note" in profile else "")
                      + ".", "", "| bucket | seconds | share | costliest functions (own time in the bucket) |",
                      "|---|---|---|---|"]
            for bucket, seconds in profile["buckets"].items():
                top = "; ".join(f"`{label}` {s:.2f} s" for label, s in profile["top"][bucket][:3])
                lines.append(f"| {bucket} | {seconds:.2f} | {profile['shares'][bucket]:.1%} | {top} |")
            lines.append("")
        lines += ["Buckets:", ""] + [f"* `{b}`: {text}" for b, text in BUCKETS.items()]
    return "\n".join(lines) + "\n"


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
    print(_table(result))
    pinned = f"pinned to core {core}" if core is not None else "not pinned"
    print(f"({pinned}; wrote {out / 'throughput.json'} and throughput.md in {result['wall_s']:.1f} s)")
    return 0

"""Where a benchmark run spends its time: ``python -m benchmarks ARGV`` under cProfile in a fresh
process, its functions' own time split into :data:`BUCKETS` (simulator, the kernel's load, the
learners' propose / learn / greedy, SB3, I/O, plots, imports, other) by :func:`bucket_profile`.

The throughput report (:mod:`benchmarks.throughput`) profiles a small ``reproduce`` and ``compare``
run with it, so that the next bottleneck is visible without a profiler.
"""

from __future__ import annotations

import importlib.util
import os
import pstats
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError

#: the SB3 methods of compare (dropped from a profiled run where stable-baselines3 is missing)
SB3_METHODS = ("ppo", "a2c", "dqn")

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

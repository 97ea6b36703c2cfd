"""Time spent in garbage collections during one ``python -m benchmarks reproduce --no-sensitivity``
run (gc.callbacks), by generation, and the time from the command's return to the process's end:
the figures behind the CLI's garbage-collection change (README, "Two changes after 6d996f3").
Scratch, not part of the package. From the repository's root, at the commit to measure:

    python docs/results/reproduce_timing/gc_time.py /tmp/gc_out
"""

import atexit
import gc
import runpy
import sys
import time

started = time.perf_counter()
times = {0: [], 1: [], 2: []}
began = {}


def callback(phase, info):
    if phase == "start":
        began["t"] = time.perf_counter()
    else:
        times[info["generation"]].append(time.perf_counter() - began["t"])


gc.callbacks.append(callback)


def report():
    total = sum(sum(v) for v in times.values())
    print(f"collections: {total:.3f} s in all; young {len(times[0])} ({sum(times[0]):.3f} s), "
          f"middle {len(times[1])} ({sum(times[1]):.3f} s), full {len(times[2])} "
          f"({', '.join(f'{1000 * t:.0f} ms' for t in times[2])}); the command returned at "
          f"{time.perf_counter() - started:.3f} s (compare the process's wall clock)", file=sys.stderr)


atexit.register(report)
sys.argv = ["benchmarks", "reproduce", "--no-sensitivity", "--no-progress", "--force", "--out", sys.argv[1]]
runpy.run_module("benchmarks", run_name="__main__")

"""One variant of trace-eb on the 13 main worlds of the suite, 20 runs, budgets 50 and 200.

Scratch experiment, not part of the package: apply ``variants.patch`` to
``ppssa_learners/trace/empirical_bayes.py`` of commit 9c7f185 (it adds the switches, all off by
default), or ``variants_2.patch`` to that of a3b2e27 (TABLE_VARIANCE, TAU_DRAW; REC_Z for ../recommend),
then, from the repository's root:

    python docs/results/trace_eb/cumulative/run_variant.py NAME "eb.TAU_LCB = 2.0"

runs ``python -m benchmarks suite`` in this process with the module's switches set by the
statement, into /tmp/exp_NAME. ``score.py`` reads the outputs against docs/results/suite/main20.
The budgets are ``$BUDGETS`` where set (``../recommend`` ran ``BUDGETS=50,200,1000``).
"""

import os
import runpy
import sys

import ppssa_learners.trace.empirical_bayes as eb  # noqa: F401  (the statement sets its switches)

WORLDS = ("lifting-dz0.2,synthetic-zo-n5-noise0.5,synthetic-zo-n5-noise2,synthetic-fo-n5-noise0.5,"
          "synthetic-fo-n5-noise2,higher-order-n5,higher-order-n6,state-feedback-n5,state-feedback-n6,"
          "synthetic-zo-n5-noise0.5+shift2,synthetic-fo-n5-noise0.5+shift2,higher-order-n5+shift2,"
          "state-feedback-n5+shift2")

name, setup = sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else ""
exec(setup)
sys.argv = ["benchmarks", "suite", "--worlds", WORLDS, "--methods", "trace-eb", "--runs", "20",
            "--budgets", os.environ.get("BUDGETS", "50,200"), "--out", f"/tmp/exp_{name}", "--no-progress", "--force",
            "--bootstrap-reps", "50"]
runpy.run_module("benchmarks", run_name="__main__")

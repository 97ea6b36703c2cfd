"""One variant of trace-eb on the 13 main worlds of the suite, 20 runs, budgets 50, 200 and 1000.

Scratch experiment, not part of the package: apply ``../cumulative/variants_2.patch`` to
``ppssa_learners/trace/empirical_bayes.py`` of commit a3b2e27 (its switches are all off by
default), then, from the repository's root:

    python docs/results/trace_eb/recommend/run_variant_1000.py NAME "eb.REC_Z = 1.0"

runs ``python -m benchmarks suite`` in this process with the module's switches set by the
statement, into /tmp/exp_NAME (about 2 minutes here). ``score.py`` reads the outputs.
"""

import runpy
import sys

import ppssa_learners.trace.empirical_bayes as eb  # noqa: F401  (the statement sets its switches)

WORLDS = ("lifting-dz0.2,synthetic-zo-n5-noise0.5,synthetic-zo-n5-noise2,synthetic-fo-n5-noise0.5,"
          "synthetic-fo-n5-noise2,higher-order-n5,higher-order-n6,state-feedback-n5,state-feedback-n6,"
          "synthetic-zo-n5-noise0.5+shift2,synthetic-fo-n5-noise0.5+shift2,higher-order-n5+shift2,"
          "state-feedback-n5+shift2")

name, setup = sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else ""
exec(setup)
sys.argv = ["benchmarks", "suite", "--worlds", WORLDS, "--methods", "trace-eb", "--runs", "20", "--budgets",
            "50,200,1000", "--out", f"/tmp/exp_{name}", "--no-progress", "--force", "--bootstrap-reps", "50"]
runpy.run_module("benchmarks", run_name="__main__")

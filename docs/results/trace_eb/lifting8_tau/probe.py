"""trace-eb with uniform probes, against trace-eb, on suite worlds (the figures of
docs/trace_learner.md, "Uniform probes do not fix this").

Scratch experiment, not part of the package. From the repository's root:

    python docs/results/trace_eb/lifting8_tau/probe.py 0.5 /tmp/p05_l8 --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/lifting8_tau/probe.py 0.5 /tmp/p05_main --runs 10 --budgets 50,200 \
        --worlds lifting-dz0.2,synthetic-fo-n5-noise2,higher-order-n5,state-feedback-n5,synthetic-zo-n5-noise0.5

registers ``trace-eb-probe`` (a uniformly random ordering with probability C/sqrt(1 + t), else
trace-eb's proposal; its own generator) in this process and runs ``python -m benchmarks suite``
with the methods ``trace-eb,trace-eb-probe`` into OUT (``--executor local``: the registration
lives in this process). ``docs/results/suite/per_world.py OUT/runs.csv --means`` prints the means.
"""

import math
import sys

import numpy as np

from ppssa_learners.common.registry import register
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace


class Probe(EmpiricalBayesTrace):
    """trace-eb, and a uniformly random ordering with probability ``PROBE_RATE / sqrt(1 + t)``."""

    name = "trace-eb-probe"
    rate = 0.5

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.probe_rng = np.random.default_rng(None if self.seed is None else self.seed + 7919)

    def propose(self):
        if self.probe_rng.random() < self.rate / math.sqrt(1.0 + self.episodes):
            return tuple(int(x) for x in self.probe_rng.permutation(self.n_behaviors)[: self.n_layers])
        return super().propose()


def main(argv: list[str]) -> int:
    from benchmarks.__main__ import main as cli

    Probe.rate, out, rest = float(argv[0]), argv[1], argv[2:]
    register("trace-eb-probe", group="trace", description="trace-eb with uniform probes")(Probe)
    return cli(["suite", "--methods", "trace-eb,trace-eb-probe", "--out", out, "--no-progress",
                "--executor", "local", "--force", *rest])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

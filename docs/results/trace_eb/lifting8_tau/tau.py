"""trace-eb's tau at the end of 200 episodes on lifting8-dz0.2 (the figures of
docs/trace_learner.md: "tau ended at 0.005-0.007 per step", and 0.007-0.008 with the probes).

Scratch experiment, not part of the package. From the repository's root:

    python docs/results/trace_eb/lifting8_tau/tau.py          # trace-eb
    python docs/results/trace_eb/lifting8_tau/tau.py 0.5      # with uniform probes at 0.5/sqrt(1+t)

Three runs in lockstep, learner seeds 0-2, the episodes of ``episode_seed_table(5, 3, 200)``;
per run: sqrt(tau^2) and sigma of the final fit, the slopes, the distinct orderings played and
the mean absolute prequential error.
"""

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarks import suite  # noqa: E402
from ppssa_learners.common.loop import episode_seed_table, run_learning  # noqa: E402
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace  # noqa: E402
from probe import Probe  # noqa: E402


def main(argv: list[str]) -> None:
    task = suite._build(suite.world("lifting8-dz0.2"))
    if argv:
        Probe.rate = float(argv[0])
    cls = Probe if argv else EmpiricalBayesTrace
    learners = [cls(task.n_behaviors, seed=s) for s in range(3)]
    run_learning(task, learners, episode_seed_table(5, 3, 200))
    for learner in learners:
        beta, tau2, sigma2 = learner.fit()
        print(f"tau {math.sqrt(tau2):.4f}  sigma {math.sqrt(sigma2):.4f}  beta {np.round(beta, 3)}  "
              f"played {learner.counts.size}  mean|error| {float(np.mean(np.abs(learner.errors))):.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])

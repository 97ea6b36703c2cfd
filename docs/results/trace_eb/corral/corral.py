"""A corral of trace learners: CTS over the ZO table, CTS over the FO table and trace-eb, all fed
every episode, one of them chosen to propose each episode by Thompson sampling on the returns of
the episodes it proposed.

Scratch experiment, not part of the package (docs/results/trace_eb/corral/README.md). From the
repository's root:

    python docs/results/trace_eb/corral/corral.py /tmp/exp_corral 0.98 --worlds WORLDS --runs 20 --budgets 50,200

registers ``corral-GAMMA`` for each comma-separated discount GAMMA (or ``corral-GAMMA-FLOOR-JUDGE``
for ``GAMMA:FLOOR:JUDGE``: trace-eb proposes with probability at least FLOOR/sqrt(1 + t/50), and
JUDGE ``eb`` makes ``greedy()`` the bases' greedy ordering with the highest trace-eb posterior
mean) and runs the suite on them.

Each base learner learns from every episode, whichever proposed it (the tables and trace-eb read
the trace of any ordering). The master keeps, per base, the discounted count and sum of the
returns of the episodes that base proposed (discount GAMMA per episode), with one pseudo-episode at
the mean of all returns; a base's value is drawn from N(mean, σ² / (count + 1)), σ² the variance of
all returns; the highest draw proposes. ``greedy()`` is the greedy ordering of the base with the
highest posterior mean. Shift- and scale-invariant as its parts are (every statistic moves with
the reward).
"""

import math
import sys

import numpy as np

from ppssa_learners.common.base import Learner
from ppssa_learners.common.registry import register
from ppssa_learners.decomposition.semi_bandits import CTSFirstOrder, CTSZeroOrder
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace


class Corral(Learner):
    name = "corral"
    uses_trace = True
    gamma = 0.98
    #: trace-eb proposes with at least this probability ÷ sqrt(1 + t/50) (0: the master alone decides)
    floor = 0.0
    #: greedy(): "returns" (the base whose proposals earned most) or "trace-eb" (the bases' greedy
    #: orderings judged by trace-eb's posterior means)
    judge = "returns"

    def __init__(self, n_behaviors, n_layers=None, seed=None):
        super().__init__(n_behaviors, n_layers, seed)
        seeds = self.rng.integers(2**63, size=3)
        self.bases = [CTSZeroOrder(n_behaviors, n_layers, seed=int(seeds[0])),
                      CTSFirstOrder(n_behaviors, n_layers, seed=int(seeds[1])),
                      EmpiricalBayesTrace(n_behaviors, n_layers, seed=int(seeds[2]))]
        k = len(self.bases)
        self.count, self.total = np.zeros(k), np.zeros(k)
        self.all_n, self.all_sum, self.all_sq = 0, 0.0, 0.0
        self.last = None

    def _posterior(self):
        mean_all = self.all_sum / self.all_n if self.all_n else 0.0
        var_all = max(self.all_sq / self.all_n - mean_all ** 2, 0.0) if self.all_n > 1 else 1.0
        mean = (mean_all + self.total) / (self.count + 1.0)
        return mean, var_all / (self.count + 1.0)

    def propose(self):
        proposals = [b.propose() for b in self.bases]  # every base draws, as if it proposed
        mean, var = self._posterior()
        draws = mean + np.sqrt(var) * self.rng.standard_normal(mean.size)
        self.last = int(np.argmax(draws))
        if self.floor and self.rng.random() < self.floor / math.sqrt(1.0 + self.episodes / 50.0):
            self.last = len(self.bases) - 1  # trace-eb
        return proposals[self.last]

    def greedy(self):
        if self.judge == "trace-eb" and self.episodes:
            eb = self.bases[-1]
            beta, tau2, sigma2 = eb.fit()
            prior = beta[0] + beta[1:] @ eb._full_means()
            post = eb._posterior(prior, eb._slots_all(), tau2, sigma2, None, evidence=eb._all_evidence(tau2, sigma2))
            candidates = [b.greedy() for b in self.bases]
            return max(candidates, key=lambda o: post[eb._index_of(o)])
        mean, _ = self._posterior()
        return self.bases[int(np.argmax(mean))].greedy()

    def learn(self, ordering, reward, info):
        ordering = self.check_episode(ordering, reward, info)
        for b in self.bases:
            b.learn(ordering, reward, info)
        self.count *= self.gamma
        self.total *= self.gamma
        if self.last is not None:
            self.count[self.last] += 1.0
            self.total[self.last] += float(reward)
        self.last = None
        self.all_n += 1
        self.all_sum += float(reward)
        self.all_sq += float(reward) ** 2
        self.episodes += 1


def main(argv):
    from benchmarks.__main__ import main as cli
    out, variants, rest = argv[0], argv[1].split(","), argv[2:]
    names = []
    for v in variants:  # GAMMA or GAMMA:FLOOR:JUDGE (JUDGE "r" returns, "eb" trace-eb)
        gamma, floor, judge = (v.split(":") + ["0", "r"])[:3] if ":" in v else (v, "0", "r")
        name = f"corral-{gamma}" if ":" not in v else f"corral-{gamma}-{floor}-{judge}"
        attributes = {"name": name, "gamma": float(gamma), "floor": float(floor),
                      "judge": "trace-eb" if judge == "eb" else "returns"}
        register(name, group="trace", description=name)(type(name, (Corral,), attributes))
        names.append(name)
    return cli(["suite", "--methods", ",".join(names), "--out", out, "--no-progress", "--force", *rest])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

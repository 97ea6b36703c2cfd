"""trace-eb with a break-away prior and local probes, against trace-eb, on suite worlds (the figures
of docs/trace_learner.md, "A break-away prior and local probes").

Scratch experiment, not part of the package. From the repository's root:

    python docs/results/trace_eb/breakaway/breakaway.py OUT VARIANTS --worlds W,W --runs 10 --budgets 50,200

VARIANTS is a comma-separated list of ``PI:RATE`` (a registered method ``mix-PI-RATE`` each), and
``+eb`` adds trace-eb itself. The runs behind the figures:

    python docs/results/trace_eb/breakaway/breakaway.py /tmp/l05 0:0.5,+eb --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/breakaway/breakaway.py /tmp/m1 0.1:0,0.1:0.5 --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/breakaway/breakaway.py /tmp/m3 0.02:0.5,0.02:0 --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/breakaway/breakaway.py /tmp/m2 0.1:0.5,0.02:0.5,0.1:0,+eb --runs 10 --budgets 50,200 \
        --worlds lifting-dz0.2,synthetic-zo-n5-noise0.5,synthetic-fo-n5-noise2,higher-order-n5,state-feedback-n5,synthetic-zo-n5-noise0.5+shift2

``docs/results/suite/per_world.py OUT/runs.csv --means`` prints the means.

*Break-away prior* (``PI > 0``): every ordering's value has the prior ``(1 − PI) N(m(o), τ²) + PI
N(m(o), s²)`` instead of trace-eb's ``N(m(o), τ²)`` (``s²``: the variance of every episode reward
seen). An ordering never played keeps the narrow prior's draws; for a played one (or its class,
where pooling applies) the posterior is the two components' mixture, weighted by how well each
predicts its mean return, so an ordering whose own returns contradict the models follows its
returns after a few episodes instead of after ``σ²/τ²``. *Local probes* (``RATE > 0``): with
probability ``RATE/sqrt(1 + t)``, a random insertion move (one behaviour moved to another layer) of
``greedy()`` instead of trace-eb's proposal. Both draw from their own generator (seed + 7919).
"""

import math
import sys

import numpy as np

from ppssa_learners.common.registry import register
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace


class BreakAway(EmpiricalBayesTrace):
    """trace-eb with the break-away prior (``pi``) and local probes (``rate``)."""

    name = "trace-eb-breakaway"
    pi = 0.1
    rate = 0.0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.probe_rng = np.random.default_rng(None if self.seed is None else self.seed + 7919)

    def _posterior(self, prior_mean, slots, tau2, sigma2, draws, classes=None, evidence=None):
        if self.pi == 0:
            return super()._posterior(prior_mean, slots, tau2, sigma2, draws, classes, evidence)
        mask, precision, term, root = self._evidence(slots, tau2, sigma2, classes) if evidence is None else evidence
        mean = prior_mean.copy()
        if mask is None:
            return mean if draws is None else mean + draws / root
        m = prior_mean[mask]
        data_precision = precision[mask] - 1.0 / tau2  # n / σ_o²
        ybar, se2 = term / data_precision, 1.0 / data_precision
        wide2 = max(self._spread2(), tau2)
        mean_narrow = (m / tau2 + term) / precision[mask]
        precision_wide = 1.0 / wide2 + data_precision
        mean_wide = (m / wide2 + term) / precision_wide
        d2 = (ybar - m) ** 2
        log_narrow = math.log(1 - self.pi) - 0.5 * np.log(tau2 + se2) - 0.5 * d2 / (tau2 + se2)
        log_wide = math.log(self.pi) - 0.5 * np.log(wide2 + se2) - 0.5 * d2 / (wide2 + se2)
        w = 1.0 / (1.0 + np.exp(log_narrow - log_wide))  # posterior weight of the wide component
        out = mean if draws is None else mean + draws / root
        if draws is None:
            out[mask] = w * mean_wide + (1 - w) * mean_narrow
        else:
            wide = self.probe_rng.random(m.size) < w
            z = draws[mask]
            out[mask] = np.where(wide, mean_wide + z / np.sqrt(precision_wide), mean_narrow + z / root[mask])
        return out

    def propose(self):
        if self.rate and self.episodes and self.probe_rng.random() < self.rate / math.sqrt(1.0 + self.episodes):
            g = list(self.greedy())
            while True:
                i, j = (int(x) for x in self.probe_rng.integers(0, len(g), size=2))
                if i != j:
                    break
            g.insert(j, g.pop(i))
            return tuple(g)
        return super().propose()


def main(argv: list[str]) -> int:
    from benchmarks.__main__ import main as cli

    out, variants, rest = argv[0], argv[1].split(","), argv[2:]
    names = ["trace-eb"] if "+eb" in variants else []
    for variant in (v for v in variants if v != "+eb"):
        pi, rate = (float(x) for x in variant.split(":"))
        name = f"mix-{pi:g}-{rate:g}"
        register(name, group="trace", description=f"trace-eb, break-away prior {pi:g}, local probes {rate:g}")(
            type(name, (BreakAway,), {"name": name, "pi": pi, "rate": rate}))
        names.append(name)
    return cli(["suite", "--methods", ",".join(names), "--out", out, "--no-progress",
                "--executor", "local", "--force", *rest])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

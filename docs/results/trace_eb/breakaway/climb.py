"""trace-eb with a hill-climb on the returns on top, against trace-eb, on lifting8-dz0.2 (the figures
of docs/trace_learner.md, "A break-away prior and local probes").

Scratch experiment, not part of the package. From the repository's root:

    python docs/results/trace_eb/breakaway/climb.py /tmp/c1 0.5:3:0,0.5:3:1 --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/breakaway/climb.py /tmp/c2 0.5:6:1,1:6:1,1:4:2 --worlds lifting8-dz0.2 --runs 10 --budgets 50,200

Each ``RATE:K:MARGIN`` registers a method ``climb-RATE-K-MARGIN``: with probability
``RATE/sqrt(1 + t/50)`` a challenge starts from the *base* (the anchor, or trace-eb's ``greedy()``
before any anchor or when that has at least K own episodes and a higher own mean). The base is
played first until it has 2K episodes of its own; then a one-move neighbour of it (one behaviour
moved to another layer; one not played yet where there is one) is played K times, and becomes the
anchor when its own mean return beats the base's by more than MARGIN standard errors of the
difference (unpaired: the two saw different episodes). ``greedy()`` is the base. Otherwise
trace-eb proposes. Its own generator (seed + 7919). ``docs/results/suite/per_world.py
OUT/runs.csv --means`` prints the means.
"""

import math, sys
import numpy as np
from ppssa_learners.common.registry import register
from ppssa_learners.trace.empirical_bayes import EmpiricalBayesTrace


class Climb(EmpiricalBayesTrace):
    name = "climb"
    rate = 0.5     # probability c / sqrt(1 + t / 50) of starting a challenge
    K = 3          # episodes of a challenger
    margin = 0.0   # in standard errors

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.probe_rng = np.random.default_rng(None if self.seed is None else self.seed + 7919)
        self.anchor = None
        self.challenger = None

    def _own(self, ordering):
        slot = self.played.get(ordering)
        if slot is None:
            return 0, 0.0, 0.0
        n = int(self.counts[slot]); s = float(self.sums[slot]); q = float(self.squares[slot])
        mean = s / n
        var = max(q / n - mean ** 2, 0.0) * n / max(n - 1, 1)
        return n, mean, var

    def _base(self):
        model = super().greedy()
        if self.anchor is None:
            return model
        na, ma, _ = self._own(self.anchor)
        nm, mm, _ = self._own(model)
        if nm >= self.K and mm > ma:
            return model
        return self.anchor

    def greedy(self):
        if self.episodes == 0:
            return super().greedy()
        return self._base()

    def propose(self):
        if self.challenger is not None:
            n, m, _ = self._own(self.challenger)
            if n < self.K:
                return self.challenger
        if self.episodes and self.probe_rng.random() < self.rate / math.sqrt(1.0 + self.episodes / 50.0):
            base = list(self._base())
            nb, mb, _ = self._own(tuple(base))
            if nb < 2 * self.K:
                return tuple(base)  # the base needs its own returns first
            moves = [(i, j) for i in range(len(base)) for j in range(len(base)) if i != j]
            order = self.probe_rng.permutation(len(moves))
            pick = None
            for k in order:
                i, j = moves[k]
                g = list(base); g.insert(j, g.pop(i)); g = tuple(g)
                if self._own(g)[0] == 0:
                    pick = g; break
            if pick is None:
                i, j = moves[order[0]]
                g = list(base); g.insert(j, g.pop(i)); pick = tuple(g)
            self.challenger = pick
            self.challenge_base = tuple(base)
            return pick
        return super().propose()

    def learn(self, ordering, reward, info):
        super().learn(ordering, reward, info)
        if self.challenger is not None and tuple(ordering) == self.challenger:
            n, m, v = self._own(self.challenger)
            nb, mb, vb = self._own(self.challenge_base)
            if n >= self.K:
                se = math.sqrt(v / n + vb / nb) if nb else 0.0
                if m > mb + self.margin * se:
                    self.anchor = self.challenger
                self.challenger = None


def main(argv):
    from benchmarks.__main__ import main as cli
    out, variants, rest = argv[0], argv[1].split(","), argv[2:]
    names = ["trace-eb"] if "+eb" in variants else []
    for v in (x for x in variants if x != "+eb"):
        rate, K, margin = v.split(":")
        name = f"climb-{rate}-{K}-{margin}"
        register(name, group="trace", description=name)(type(name, (Climb,), {"name": name, "rate": float(rate), "K": int(K), "margin": float(margin)}))
        names.append(name)
    return cli(["suite", "--methods", ",".join(names), "--out", out, "--no-progress",
                "--executor", "local", "--force", *rest])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

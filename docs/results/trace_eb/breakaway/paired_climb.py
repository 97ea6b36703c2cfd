"""climb.py's hill-climb with the challenger judged by a comparison *stratified by the trace*, on
lifting8-dz0.2 (docs/trace_learner.md, "A hill-climb on the returns, paired by the trace").

Scratch experiment, not part of the package. From the repository's root:

    python docs/results/trace_eb/breakaway/paired_climb.py /tmp/p1 1:6:1,1:6:1p,1:6:0p,1:3:1p,0.5:6:1p --worlds lifting8-dz0.2 --runs 10 --budgets 50,200
    python docs/results/trace_eb/breakaway/paired_climb.py --shares

``RATE:K:MARGIN`` is climb.py's method ``climb-RATE-K-MARGIN``; with a trailing ``p``,
``pclimb-RATE-K-MARGIN`` decides by the stratified difference instead; with a trailing ``s``
(``climbs-...``, ``pclimbs-...``) only neighbours that some activation pattern seen so far tells
from the base are challenged (on the plateau more than half of the 56 are never told apart). Where the reward is a
function of the controlling-behaviour sequence (lifting), an episode in which no activation
pattern hands control to another behaviour under the challenger ``g`` than under the base ``b``
("does not tell them apart") is exactly what either would have earned on it; and whether an
episode tells them apart is decided by the steps up to the first telling pattern, which the two
share, so it has the same probability ``p`` under both. So

    V_g - V_b = p (E[R_g | tells] - E[R_b | tells]),

estimated from every episode of the two (``p``: the share that tell them apart) and the telling
episodes of each (their means and variances, with one pseudo-episode at the pooled variance of all
telling episodes). The challenger becomes the anchor when the estimate beats 0 by more than MARGIN
of its standard error; before each has a telling episode it is undecided (the challenger gets
another K episodes, up to 4K). Everything else is climb.py's.
"""

import math
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from climb import Climb  # noqa: E402

from ppssa_learners.common.activation_stats import episode_counts  # noqa: E402
from ppssa_learners.common.registry import register  # noqa: E402
from ppssa_learners.trace.empirical_bayes import _controllers  # noqa: E402


class PairedClimb(Climb):
    name = "pclimb"
    paired = True  # decide by the stratified difference (else by climb.py's unpaired means)
    skip = False  # challenge only neighbours that some pattern seen so far tells from the base

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.episode_log = {}  # ordering -> list of (reward, pattern keys of the episode)
        self.extra = 0

    def propose(self):
        if self.challenger is not None and self._own(self.challenger)[0] < self.K + self.extra:
            return self.challenger
        if not self.skip:
            return super().propose()
        # climb.py's propose(), with the neighbours that no pattern seen tells from the base left out
        if self.episodes and self.probe_rng.random() < self.rate / math.sqrt(1.0 + self.episodes / 50.0):
            base = tuple(self._base())
            if self._own(base)[0] < 2 * self.K:
                return base
            moves = [(i, j) for i in range(len(base)) for j in range(len(base)) if i != j]
            neighbours = []
            for k in self.probe_rng.permutation(len(moves)):
                g = list(base)
                i, j = moves[k]
                g.insert(j, g.pop(i))
                neighbours.append(tuple(g))
            top = _controllers(np.array([base, *neighbours], dtype=np.int64), self.pattern_keys, self.n_behaviors)[2]
            differ = [g for g, row in zip(neighbours, top[1:]) if np.any(row != top[0])]
            fresh = [g for g in differ if self._own(g)[0] == 0]
            if fresh or differ:
                self.challenger, self.challenge_base = (fresh or differ)[0], base
                return self.challenger
        return super(Climb, self).propose()

    def learn(self, ordering, reward, info):
        trace = self.episode_trace(tuple(int(x) for x in ordering), info)
        keys = episode_counts(trace, self.n_layers)[1]
        self.episode_log.setdefault(tuple(int(x) for x in ordering), []).append((float(reward), np.asarray(keys)))
        challenger = self.challenger
        # climb.py's learn() would decide by the unpaired means: keep its statistics, decide here
        super(Climb, self).learn(ordering, reward, info)
        if challenger is not None and tuple(ordering) == challenger:
            n = len(self.episode_log.get(challenger, []))
            if n >= self.K + self.extra:
                decision = self._paired(self.challenge_base, challenger) if self.paired else self._unpaired(challenger)
                if decision is None and self.extra < 3 * self.K:
                    self.extra += self.K  # undecided: more episodes of the challenger
                    return
                if decision:
                    self.anchor = challenger
                self.challenger, self.extra = None, 0

    def _unpaired(self, challenger):
        """climb.py's rule: the challenger's own mean beats the base's by MARGIN standard errors."""
        n, m, v = self._own(challenger)
        nb, mb, vb = self._own(self.challenge_base)
        se = math.sqrt(v / n + vb / nb) if nb else 0.0
        return m > mb + self.margin * se

    def _paired(self, base, challenger):
        """True / False: the challenger beats the base by MARGIN standard errors or not; None:
        not both have an episode that tells them apart."""
        episodes = {o: self.episode_log.get(o, []) for o in (base, challenger)}
        keys = np.unique(np.concatenate([k for o in episodes for _, k in episodes[o]]))
        top = _controllers(np.array([base, challenger], dtype=np.int64), keys, self.n_behaviors)[2]
        telling_keys = set(keys[top[0] != top[1]].tolist())
        tells = {o: [r for r, k in episodes[o] if telling_keys.intersection(k.tolist())] for o in episodes}
        total = sum(len(v) for v in episodes.values())
        share = sum(len(v) for v in tells.values()) / total
        if share == 0.0:
            return False  # never told apart: identical on every episode so far
        if not tells[base] or not tells[challenger]:
            return None
        pooled = np.var(np.concatenate([tells[base], tells[challenger]]))
        stats = []
        for o in (base, challenger):
            r = np.asarray(tells[o])
            var = (np.sum((r - r.mean()) ** 2) + pooled) / r.size  # one pseudo-episode at the pooled variance
            stats.append((r.mean(), var / r.size))
        difference = share * (stats[1][0] - stats[0][0])
        se = share * math.sqrt(stats[0][1] + stats[1][1])
        return difference > self.margin * se


def telling_shares(episodes: int = 200) -> None:
    """For the distinct greedy orderings of trace-eb at 200 episodes on lifting8-dz0.2 (the plateau,
    docs/results/suite/lifting8_20) and each of their 56 one-move neighbours, the share of the
    ordering's own episodes that tell the two apart (``--shares``)."""
    from pathlib import Path

    import pandas as pd

    from benchmarks import suite

    task = suite.build_task(suite.world("lifting8-dz0.2"))
    n = task.n_behaviors
    runs = pd.read_csv(Path(__file__).parents[2] / "suite" / "lifting8_20" / "runs.csv")
    runs = runs[(runs.world == "lifting8-dz0.2") & (runs.method == "trace-eb") & (runs.budget == 200)]
    index = {name: i for i, name in enumerate(task.behavior_names)}
    for trial, greedy in enumerate(dict.fromkeys(runs.greedy)):
        base = tuple(index[name] for name in greedy.split(">"))
        batch = task.run(np.array([base] * episodes), np.arange(episodes) + 1000 * trial, record="trace")
        active, steps = np.asarray(batch.active), np.asarray(batch.n_steps)
        keys = [np.unique(active[e, :steps[e] + 1].reshape(-1, n) @ (1 << np.arange(n))) for e in range(episodes)]
        seen = np.unique(np.concatenate(keys))
        shares = []
        for i in range(n):
            for j in range(n):
                if i != j:
                    g = list(base)
                    g.insert(j, g.pop(i))
                    top = _controllers(np.array([base, g], dtype=np.int64), seen, n)[2]
                    telling = set(seen[top[0] != top[1]].tolist())
                    shares.append(np.mean([bool(telling.intersection(k.tolist())) for k in keys]))
        shares = np.array(shares)
        bins = np.histogram(shares, [0.0, 1e-12, 0.1, 0.5, 0.9, 1.0 + 1e-12])[0]
        print(f"{base}: of {shares.size} neighbours, told apart in no episode {bins[0]}, in up to 10% {bins[1]}, "
              f"10-50% {bins[2]}, 50-90% {bins[3]}, 90% or more {bins[4]}")


def main(argv):
    from benchmarks.__main__ import main as cli
    out, variants, rest = argv[0], argv[1].split(","), argv[2:]
    names = ["trace-eb"] if "+eb" in variants else []
    for v in (x for x in variants if x != "+eb"):
        rate, K, tail = v.split(":")
        margin = tail.rstrip("ps")
        paired, skip = "p" in tail[len(margin):], "s" in tail[len(margin):]
        attributes = {"rate": float(rate), "K": int(K), "margin": float(margin)}
        if paired or skip:
            name = f"{'p' if paired else ''}climb{'s' if skip else ''}-{rate}-{K}-{margin}"
            base, attributes = PairedClimb, {**attributes, "paired": paired, "skip": skip}
        else:
            name, base = f"climb-{rate}-{K}-{margin}", Climb
        register(name, group="trace", description=name)(type(name, (base,), {"name": name, **attributes}))
        names.append(name)
    return cli(["suite", "--methods", ",".join(names), "--out", out, "--no-progress",
                "--executor", "local", "--force", *rest])


if __name__ == "__main__":
    if sys.argv[1:] == ["--shares"]:
        telling_shares()
    else:
        sys.exit(main(sys.argv[1:]))

"""The old trace learner's two docstring ablations on compare's protocol: lifting dz=0.2, compare's
episode seeds (episode_seed_table(0, 1, 1000, first_run=s)) and learner seeds
(learner_seed(0, "trace", s)), 20 runs, compare's oracle (exhaustive_ranking, 500 episodes, seed 0)."""
import sys, numpy as np, ppssa_learners
from benchmarks.oracle import exhaustive_ranking
from benchmarks.options import learner_seed
from benchmarks.metrics import episodes_to_reach
from ppssa_envs.lifting.task import LiftingTask
from ppssa_envs.core.orderings import encode
from ppssa_learners.common.loop import episode_seed_table, run_learning
runs, episodes = 20, int(sys.argv[1])
task = LiftingTask(delta_z=0.2)
oracle = exhaustive_ranking(n_episodes=500, seed=0, cache_dir="results/cache", progress=False, task=task)
seeds = np.concatenate([episode_seed_table(0, 1, 1000, first_run=s) for s in range(runs)])[:, :episodes]
for label, options in [("default", {}), ("uniform0=0", {"uniform0": 0.0}), ("thompson_scale=0", {"thompson_scale": 0.0})]:
    learners = [ppssa_learners.make("trace", n_behaviors=5, seed=learner_seed(0, "trace", s), **options) for s in range(runs)]
    res = run_learning(task, learners, seeds)
    idx = np.array([[encode(tuple(o), 5) for o in run] for run in res.greedy])
    top = oracle.top_class[idx]
    values = oracle.mean[idx]
    budgets = [b for b in (50, 200, 1000) if b <= episodes]
    stay = {b: np.median([episodes_to_reach(v[:b], oracle, stay=True) for v in values]) for b in budgets}
    print(label, " ".join(f"top@{b}:{top[:, b - 1].mean():.0%}" for b in budgets),
          "median to 95% and stay:", " ".join(f"@{b}:{stay[b]}" for b in budgets), flush=True)

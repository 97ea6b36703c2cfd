"""Scratch evaluation of trace-eb variants (docs/trace_learner.md), run from the repository root as
``PYTHONPATH=$PWD python docs/results/trace_eb/scripts/variant.py TAU_READING=mean docs/results/trace_eb/scripts/evalv.py lifting trace-eb 20 200``
(worlds: lifting, zo:5, fo:5, synthetic-higher-order:5, synthetic-state-feedback:5, ...). Compare variants: normalised simple regret at 10/50/200 and median episodes to stay in the top class."""
import sys, numpy as np, ppssa_learners
from ppssa_envs.core.task import make_task
from ppssa_envs.lifting.task import LiftingTask
from ppssa_envs.core.orderings import all_orderings, encode
from ppssa_learners.common.loop import episode_seed_table, run_learning
world, method, seeds, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
if world == "lifting":
    task = LiftingTask(delta_z=0.2); tol = 0.003
    common = episode_seed_table(99, 1, 100)[0]  # every ordering's value: its mean over 100 common episodes
    orderings = all_orderings(5)
    vals = task.run(np.repeat(orderings, common.size, axis=0), np.tile(common, len(orderings)),
                    record="none").episode_reward.reshape(len(orderings), -1).mean(axis=1)
else:
    name, n = world.split(":"); kw = {}
    if name in ("zo", "fo"): kw["shape"] = name; name = "synthetic"
    task = make_task(name, n_behaviors=int(n), instance_seed=0, noise=0.5, horizon=20, **kw)
    vals = np.asarray(task.value(all_orderings(int(n)))); tol = 1e-9
n = task.n_behaviors
L = [ppssa_learners.make(method, n_behaviors=n, seed=1000 + s) for s in range(seeds)]
res = run_learning(task, L, episode_seed_table(7, seeds, episodes))
best, rand = vals.max(), vals.mean()
g = np.array([[vals[encode(tuple(o), n)] for o in run] for run in res.greedy])
c = np.array([[vals[encode(tuple(o), n)] for o in run] for run in res.chosen])
reg = (best - g) / (best - rand)
top = g >= best - tol
stay = [episodes - np.argmax(~t[::-1]) if not t.all() else 0 for t in top]  # first index from which all top
stay = [s if top[i, -1] else episodes * 10 for i, s in enumerate(stay)]
cum = ((best - c) / (best - rand))
print(f"{world:14s} {method:9s} " + " ".join(f"@{b}:{reg[:, b-1].mean():.3f}" for b in (10, 50, 200, 1000, 3000) if b <= episodes)
      + f" cum50:{cum[:, :50].sum(1).mean():.1f} cum200:{cum[:, :200].sum(1).mean():.1f} stay_med:{np.median(stay) + 1:.0f} w5:{(reg[:, -1] <= .05).mean():.2f}", flush=True)

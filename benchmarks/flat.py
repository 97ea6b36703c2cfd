"""Flat baselines: is a fixed priority order enough? (``docs/flat.md``)

``python -m benchmarks flat [--budget 300000] [--runs 3] [--seed 0] [--oracle-episodes 500]
[--out results/flat] [--methods flat,arbiter,arbiter_push_more] [--checkpoints 10]
[--arbiter-fallback ORDERING]
[--cache-dir DIR | --no-cache] [--no-progress] [task parameter options]``

Policies learned end to end with Stable-Baselines3 PPO, each robot one row of a vector env
with one policy shared by the three robots (parameter sharing), compared with the PPSSA's fixed
orderings on the same episodes:

* **flat** (:func:`ppssa_envs.lifting.sb3.sb3_vec_env`): the policy outputs the robot's
  commanded velocity from its observation. Action scale: the policy acts in ``[-1, 1]``, mapped
  affinely onto ``[0, v_unloaded]`` (8 by default) — no robot moves faster than ``v_unloaded``
  whatever it commands, and every command above ``v_max`` (5) draws the same penalty (35), so the
  commands this leaves out change nothing but the observed ``v``; SB3 clips the Gaussian's samples
  to ``[-1, 1]`` before the mapping.
* **arbiter** (:func:`ppssa_envs.lifting.sb3.sb3_arbiter_vec_env`): the policy picks, every
  step, which behaviour controls (``Discrete(5)``), seeing its observation and the 5
  activations; a choice of an inactive behaviour is masked to the ``--arbiter-fallback``
  ordering's highest active behaviour (default the hand-designed one), not penalised, and
  counted (``inactive_choice_rate``; ``agrees_with_hand_designed`` is the share of robot-steps
  whose controlling behaviour is the one the hand-designed PPSSA would have let control).
* **arbiter_push_more**: the same with the fallback ``push_more`` first, so an inactive choice
  hands control to the always-active base behaviour: the arbiter gets no hand-designed
  knowledge through its fallback and must learn every switch itself.

Every policy sees its observation with ``z``, ``v`` and ``τ`` divided by ``z_goal``, ``v_max`` and
``τ0`` (a fixed scaling, the same for all; the flags and activations are 0/1 already). PPO's
settings are :data:`PPO_SETTINGS` (SB3 defaults except the rollout size, minibatch and epochs;
``device="cpu"``, ``torch.set_num_threads(1)``); the training rewards are scaled by SB3's
``VecNormalize`` (returns' running spread; no observation normalisation), which the slip step's
large lost-horizon penalty makes necessary (a tuning pass of a few single-seed runs chose these
settings; they are not tuned per method). Run ``s`` of method ``m`` is seeded with
:func:`benchmarks.compare.learner_seed` ``(seed, m, s)`` (``PPO(..., seed=...)`` also seeds the
vector env's episode streams).

**Budget**: ``--budget`` environment steps per run, counted as SB3 counts them, one robot row
for one step (a lifting episode is 200 steps × 3 robots = 600 of them when it does not fail;
episodes that fail early use fewer). PPO stops after the first whole rollout at or past the
budget (a rollout is ``3 · --num-copies · --n-steps`` = 6144 steps by default), so the steps actually used are
reported. The trace learners ``zo`` and ``fo`` (``ppssa_learners.common.loop.run_learning``, the seeds of
``python -m benchmarks compare``) get ``budget // 600`` lifting episodes: the same number of
lifting episodes a flat run could have had with no failures.

**Evaluation**: deterministically (the policy's mean / most likely action) on the oracle's
episodes (:func:`benchmarks.oracle.episode_seeds` ``(--seed, --oracle-episodes)``, the episodes of
``python -m benchmarks rank``), every episode over the full horizon. Per-step reward is the
meta-environment's episode reward: the team's mean per-step reward over the fixed horizon, lost
steps included (the sum of the three robots' rewards over the episode, the lost rest of the
horizon counted on the slip step, divided by ``3 · horizon``), exactly the oracle's value; the
command checks this by playing the hand-designed ordering through the same evaluation loop
(``evaluation_check`` in ``summary.json``). Success and failure rates as in the oracle (failure:
the object slipped; success: no slip, every contact within 0.5 of the goal and ``τ < τ0`` at the
end). A learning curve: the same evaluation at ``--checkpoints`` points of every run. The trace
learners' figures are their final greedy ordering's oracle value, success and failure rate.

Writes into ``--out``: ``summary.json`` (configuration, machine, every run, aggregates over seeds
with 95% Student-t half-widths, the oracle rows, the trace learners, the learning curves),
``table.md`` and ``learning_curves.png``. Wall times are seconds per run on this machine:
training only (the checkpoint evaluations are timed apart); a fixed ordering's "cost" is the
exhaustive ranking's 120 · ``--oracle-episodes`` lifting episodes (the best ordering) or nothing (the
hand-designed one).
"""

from __future__ import annotations

import argparse
import io
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (BenchmarkError, add_params_arguments, as_ordering, machine_info, ordering_to_str,
                               params_from_args, params_to_dict, positive_int, nonnegative_int, prepare_out_dir,
                               write_bytes_atomic, write_json_atomic, write_text_atomic)
from benchmarks.executor import add_executor_arguments, executor_from_args, raise_for_failures
from benchmarks.options import add_deprecated_alias, command_config
from benchmarks.oracle import (Ranking, add_cache_arguments, cache_dir_from_args, episode_seeds, exhaustive_ranking,
                              mean_and_ci, paired_difference)
from ppssa_envs import HAND_DESIGNED, LiftingParams, encode
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.training import evaluate as _evaluate
from ppssa_envs.lifting.training import (flat_command, model_chooser, observation_scale, ordering_chooser,  # noqa: F401
                                         sb3_training_env)
from ppssa_envs.lifting.vector import N_ROBOTS
from ppssa_learners.baselines.sb3_baselines import without_log_folder

HELP = "flat baselines (PPO end to end, PPO learned arbiters) against the fixed orderings and ZO/FO"
DESCRIPTION = ("Train PPO end to end on the lifting task (a flat policy, and arbiters that pick the "
               "controlling behaviour) for --runs runs of --budget env steps, evaluate them on the oracle's "
               "episodes beside the hand-designed and best orderings and ZO/FO; writes summary.json, table.md "
               "and learning_curves.png into --out. Needs the sb3 extra. Details: docs/flat.md.")

METHODS = ("flat", "arbiter", "arbiter_push_more")
#: fallback of ``arbiter_push_more``: push_more first, so an inactive choice gives control to the
#: always-active base behaviour (the rest of the order never matters); no hand-designed knowledge
PUSH_MORE_FALLBACK = (lifting_task.PUSH_MORE,) + tuple(b for b in HAND_DESIGNED if b != lifting_task.PUSH_MORE)
TRACE_LEARNERS = ("zo", "fo")
STEPS_PER_EPISODE = 200 * N_ROBOTS  # the default horizon × robots; the run uses params.horizon
#: PPO's settings for every baseline (the rest are SB3's defaults: lr 3e-4, γ 0.99, GAE λ 0.95,
#: clip 0.2, entropy 0, two 64-unit tanh layers for actor and critic); the training rewards are
#: scaled by SB3's ``VecNormalize`` (see :func:`make_training_env`)
PPO_SETTINGS: dict[str, Any] = {"n_steps": 128, "batch_size": 1024, "n_epochs": 10}
NUM_COPIES = 16  # lifting episodes stepped together: 48 robot rows
SB3_INSTALL = ("pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu"
               " (the CPU build) then pip install -e .[sb3]")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--budget", type=positive_int, default=300_000, metavar="STEPS",
                        help="environment steps (robot rows × steps) per training run (default 300000, "
                             "500 lifting episodes)")
    parser.add_argument("--runs", type=positive_int, default=3, help="training runs per method (default 3)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--seed", type=nonnegative_int, default=0,
                        help="seed of the runs and of the oracle's episodes (default 0)")
    parser.add_argument("--oracle-episodes", type=int, default=500, metavar="N",
                        help="evaluation episodes, the oracle's (default 500, as `rank`)")
    add_deprecated_alias(parser, "--episodes", "--oracle-episodes", "oracle_episodes", type=int)
    parser.add_argument("--methods", default=",".join(METHODS), metavar="LIST",
                        help=f"comma-separated subset of {','.join(METHODS)} (default all)")
    parser.add_argument("--num-copies", type=positive_int, default=NUM_COPIES, metavar="N",
                        help=f"lifting episodes PPO steps together, 3 robot rows each (default {NUM_COPIES})")
    parser.add_argument("--n-steps", type=positive_int, default=PPO_SETTINGS["n_steps"], metavar="T",
                        help=f"PPO's steps per row and rollout (default {PPO_SETTINGS['n_steps']}; a rollout is "
                             "3 · N · T environment steps)")
    parser.add_argument("--checkpoints", type=positive_int, default=10, metavar="K",
                        help="evaluations along each run for the learning curve (default 10)")
    parser.add_argument("--arbiter-fallback", default=ordering_to_str(HAND_DESIGNED), metavar="ORDERING",
                        help="ordering that decides when `arbiter` picks an inactive behaviour "
                             "(default the hand-designed one; `arbiter_push_more` always falls back to push_more)")
    parser.add_argument("--out", default="results/flat", metavar="DIR", help="output folder (default results/flat)")
    add_cache_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_executor_arguments(parser)
    add_params_arguments(parser)


def parse_methods(text: str) -> tuple[str, ...]:
    names = [name.strip() for name in str(text).split(",") if name.strip()]
    unknown = [name for name in names if name not in METHODS]
    if not names or unknown:
        raise BenchmarkError(f"--methods must be a comma-separated subset of {','.join(METHODS)}, got {text!r}")
    return tuple(dict.fromkeys(names))


def ppo_settings(config: dict[str, Any]) -> dict[str, Any]:
    """:data:`PPO_SETTINGS` with the run's ``n_steps``; the minibatch at most one rollout."""
    rollout = N_ROBOTS * config["num_copies"] * config["n_steps"]
    return {**PPO_SETTINGS, "n_steps": config["n_steps"], "batch_size": min(PPO_SETTINGS["batch_size"], rollout)}


def method_fallback(method: str, config: dict[str, Any]) -> tuple[int, ...]:
    """The arbiter fallback ordering of ``method`` (the hand-designed one for ``flat``: unused)."""
    if method == "arbiter":
        return tuple(config["arbiter_fallback"])
    return PUSH_MORE_FALLBACK if method == "arbiter_push_more" else HAND_DESIGNED


def _require_sb3():
    try:
        import stable_baselines3
        import torch
    except ImportError as error:
        raise BenchmarkError(f"`flat` needs the 'sb3' extra ({SB3_INSTALL}): {error}") from None
    torch.set_num_threads(1)  # the work is small matrices: threads only contend on a shared machine
    return stable_baselines3


# --------------------------------------------------------------------------- what the policy sees
def make_training_env(method: str, params: LiftingParams, fallback: Sequence[int], num_copies: int = NUM_COPIES):
    """The SB3 vector env a method trains on: :func:`ppssa_envs.lifting.training.sb3_training_env`
    (the fixed observation scaling, for ``flat`` the action mapping of :func:`flat_command`, the
    rewards scaled for PPO by ``VecNormalize``)."""
    _require_sb3()
    return sb3_training_env("flat" if method == "flat" else "arbiter", num_copies, params, fallback)


# --------------------------------------------------------------------------- evaluation
def evaluate(method: str, choose: Callable[[np.ndarray], np.ndarray], seeds: np.ndarray, params: LiftingParams,
             fallback: Sequence[int] = HAND_DESIGNED) -> dict[str, np.ndarray]:
    """:func:`ppssa_envs.lifting.training.evaluate` of ``method``'s policy kind."""
    return _evaluate("flat" if method == "flat" else "arbiter", choose, seeds, params, fallback)


def _scores(evaluation: dict[str, np.ndarray]) -> dict[str, Any]:
    scores = {"reward": float(evaluation["reward"].mean()), "success_rate": float(evaluation["success"].mean()),
              "failure_rate": float(evaluation["failed"].mean())}
    if evaluation["steps"]:
        scores["inactive_choice_rate"] = evaluation["inactive"] / evaluation["steps"]
        scores["agrees_with_hand_designed"] = evaluation["agree"] / evaluation["steps"]
    return scores


# --------------------------------------------------------------------------- training
def train_run(method: str, run: int, config: dict[str, Any], params: LiftingParams, seeds: np.ndarray,
              hand_rewards: np.ndarray, bar: Any) -> dict[str, Any]:
    """Train one PPO run of ``method`` and evaluate it along the way and at the end."""
    sb3 = _require_sb3()
    from stable_baselines3.common.callbacks import BaseCallback

    from benchmarks.compare import learner_seed

    seed = learner_seed(config["seed"], method, run)
    fallback = method_fallback(method, config)
    venv = make_training_env(method, params, fallback, config["num_copies"])
    model = without_log_folder(sb3.PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **ppo_settings(config)))
    budget = config["budget"]
    marks = sorted({int(round(budget * (k + 1) / config["checkpoints"])) for k in range(config["checkpoints"])})
    curve: list[dict[str, Any]] = []
    eval_seconds = [0.0]
    last: dict[str, Any] = {}

    def checkpoint(steps: int, episodes: int) -> None:
        started = time.perf_counter()
        last["evaluation"] = evaluate(method, model_chooser(model), seeds, params, fallback)
        curve.append({"env_steps": steps, "training_episodes": episodes, **_scores(last["evaluation"])})
        eval_seconds[0] += time.perf_counter() - started

    class Progress(BaseCallback):
        """Counts finished training episodes, shows progress, and evaluates the policy at the
        checkpoints: at the start of a rollout, i.e. after the previous rollout's update."""

        def __init__(self) -> None:
            super().__init__()
            self.episodes, self.next_mark, self.reported = 0, 0, 0

        def _on_training_start(self) -> None:
            checkpoint(0, 0)  # the untrained policy

        def _on_rollout_start(self) -> None:
            if self.next_mark < len(marks) and self.num_timesteps >= marks[self.next_mark]:
                while self.next_mark < len(marks) and self.num_timesteps >= marks[self.next_mark]:
                    self.next_mark += 1
                checkpoint(self.num_timesteps, self.episodes)

        def _on_step(self) -> bool:
            self.episodes += int(np.asarray(self.locals["dones"]).sum()) // N_ROBOTS
            done = min(self.num_timesteps, budget)
            bar.update((done - self.reported) / (N_ROBOTS * params.horizon))  # in lifting episodes
            self.reported = done
            return True

    callback = Progress()
    started = time.perf_counter()
    model.learn(total_timesteps=budget, callback=callback)
    wall = time.perf_counter() - started - eval_seconds[0]  # training only: the checkpoints are timed apart
    checkpoint(model.num_timesteps, callback.episodes)  # the final policy, after the last update
    final, evaluation = curve[-1], last["evaluation"]
    diff, diff_ci = paired_difference(evaluation["reward"], hand_rewards)
    return {
        "method": method, "run": run, "seed": seed, "env_steps": int(model.num_timesteps),
        "lifting_episode_equivalents": model.num_timesteps / (N_ROBOTS * params.horizon),
        "training_episodes": callback.episodes, "train_wall_s": wall,
        "eval_wall_s": eval_seconds[0],
        **{k: v for k, v in final.items() if k not in ("env_steps", "training_episodes")},
        "diff_to_hand_designed": diff, "diff_to_hand_designed_ci95": diff_ci,
        "curve": curve,
    }


def trace_learner_runs(name: str, n_episodes: int, config: dict[str, Any], params: LiftingParams,
                       ranking: Ranking, bar: Any) -> list[dict[str, Any]]:
    """``config["runs"]`` runs of the trace learner ``name`` for ``n_episodes`` lifting episodes
    (the seeds of ``compare``), scored by the oracle."""
    import ppssa_learners
    from benchmarks.compare import learner_seed
    from ppssa_envs.lifting.task import LiftingTask
    from ppssa_learners.common.loop import episode_seed_table, run_learning

    n_runs = config["runs"]
    learners = [ppssa_learners.make(name, n_behaviors=lifting_task.N_BEHAVIORS,
                                    seed=learner_seed(config["seed"], name, r)) for r in range(n_runs)]
    table = episode_seed_table(config["seed"], n_runs, n_episodes)
    started = time.perf_counter()
    result = run_learning(LiftingTask(params=params), learners, table, on_episode=lambda e: bar.update(n_runs))
    wall = time.perf_counter() - started
    runs = []
    for r in range(n_runs):
        greedy = tuple(int(b) for b in result.greedy[r, -1])
        index = encode(greedy, lifting_task.N_BEHAVIORS)
        curve = ranking.mean[ranking.indices_of(result.greedy[r])].tolist()
        runs.append({
            "method": name, "run": r, "lifting_episodes": n_episodes,
            "env_steps": n_episodes * N_ROBOTS * params.horizon, "train_wall_s": wall / n_runs,
            "greedy": ordering_to_str(greedy), "reward": float(ranking.mean[index]),
            "success_rate": float(ranking.outcomes["success_rate"][index]),
            "failure_rate": float(ranking.outcomes["failure_rate"][index]),
            "in_top_class": bool(ranking.top_class[index]), "greedy_value_curve": curve,
        })
    return runs


# --------------------------------------------------------------------------- aggregation and outputs
def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    keys = ["reward", "success_rate", "failure_rate", "env_steps", "train_wall_s"]
    keys += [k for k in ("training_episodes", "inactive_choice_rate", "agrees_with_hand_designed",
                         "diff_to_hand_designed") if k in runs[0]]
    return {"n_runs": len(runs), **{k: mean_and_ci([run[k] for run in runs]) for k in keys}}


def _fixed_row(ranking: Ranking, ordering: Sequence[int]) -> dict[str, Any]:
    index = ranking.index_of(tuple(ordering))
    return {"ordering": ordering_to_str(ordering), "reward": float(ranking.mean[index]),
            "reward_ci95": float(ranking.ci95[index]), "success_rate": float(ranking.outcomes["success_rate"][index]),
            "failure_rate": float(ranking.outcomes["failure_rate"][index]), "rank": ranking.rank_of(index),
            "in_top_class": bool(ranking.top_class[index])}


def _pm(stat: dict[str, float], digits: int = 3) -> str:
    if stat["ci95"] != stat["ci95"]:  # NaN: one run
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


def write_table(summary: dict[str, Any], path: Path) -> None:
    c = summary["config"]
    lines = [
        "# Flat baselines against the fixed orderings",
        "",
        f"`python -m benchmarks flat` — budget {c['budget']} environment steps per run (robot rows × steps; "
        f"{c['budget'] // c['steps_per_lifting_episode']} lifting episodes), {c['runs']} runs per method, evaluated "
        f"deterministically on the oracle's {c['oracle_episodes']} episodes (seed {c['seed']}). Per-step reward: the team's "
        "mean per-step reward over the horizon, lost steps included (the `rank` values). Learned methods: mean over "
        "runs ± 95% Student-t half-width. Wall time: seconds of training per run on this machine.",
        "",
        "| method | per-step reward | success | failure | env steps / run | lifting episodes / run | wall s / run | notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    oracle = summary["oracle"]
    hand, best = oracle["hand_designed"], oracle["best"]
    lines.append(f"| hand-designed ordering | {hand['reward']:.3f} ± {hand['reward_ci95']:.3f} (episodes) | "
                 f"{hand['success_rate']:.3f} | {hand['failure_rate']:.3f} | 0 | 0 | 0 | `{hand['ordering']}`, rank "
                 f"{hand['rank']} of 120 |")
    lines.append(f"| best ordering (exhaustive) | {best['reward']:.3f} ± {best['reward_ci95']:.3f} (episodes) | "
                 f"{best['success_rate']:.3f} | {best['failure_rate']:.3f} | "
                 f"{oracle['cost_env_steps']} | {oracle['cost_lifting_episodes']} | {oracle['elapsed_s']:.1f} "
                 f"(all 120) | `{best['ordering']}`; top class {oracle['top_class_size']} orderings |")
    for name, entry in summary["trace_learners"].items():
        a = entry["aggregate"]
        top = np.mean([run["in_top_class"] for run in entry["runs"]])
        lines.append(f"| {name} (final greedy ordering) | {_pm(a['reward'])} | {_pm(a['success_rate'])} | "
                     f"{_pm(a['failure_rate'])} | {int(a['env_steps']['mean'])} | {entry['lifting_episodes']} | "
                     f"{_pm(a['train_wall_s'], 1)} | {top:.0%} of runs in the top class |")
    for name, entry in summary["methods"].items():
        a = entry["aggregate"]
        notes = f"{_pm(a['training_episodes'], 0)} training episodes; vs hand-designed {_pm(a['diff_to_hand_designed'])}"
        if "inactive_choice_rate" in a:
            notes += (f"; inactive choices {_pm(a['inactive_choice_rate'])}, agrees with the hand-designed PPSSA "
                      f"{_pm(a['agrees_with_hand_designed'])}")
        episodes = a["env_steps"]["mean"] / c["steps_per_lifting_episode"]
        lines.append(f"| {name} (PPO) | {_pm(a['reward'])} | {_pm(a['success_rate'])} | {_pm(a['failure_rate'])} | "
                     f"{int(a['env_steps']['mean'])} | {episodes:.0f} | {_pm(a['train_wall_s'], 1)} | {notes} |")
    check = summary["evaluation_check"]
    lines += ["", f"Evaluation check: the hand-designed ordering played through this command's evaluation loop "
                  f"scores {check['reward']:.6f} against the oracle's {check['oracle_reward']:.6f} (largest per-episode "
                  f"difference {check['max_abs_episode_difference']:.2e}).",
              "", f"Total wall time {summary['wall_s']:.0f} s. Learning curves: `learning_curves.png`."]
    write_text_atomic(path, "\n".join(lines) + "\n")


def plot(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps_per_episode = summary["config"]["steps_per_lifting_episode"]
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    colors = {"flat": "tab:red", "arbiter": "tab:purple", "arbiter_push_more": "tab:orange", "zo": "tab:blue",
              "fo": "tab:green"}
    for name, entry in summary["methods"].items():
        curves = [run["curve"] for run in entry["runs"]]
        n = min(len(curve) for curve in curves)
        x = np.array([curves[0][k]["env_steps"] for k in range(n)]) / steps_per_episode
        y = np.array([[curve[k]["reward"] for k in range(n)] for curve in curves])
        ax.plot(x, y.mean(axis=0), marker="o", color=colors[name], label=f"{name} (PPO, mean of {len(curves)})")
        for row in y:
            ax.plot(x, row, color=colors[name], alpha=0.25, lw=0.8)
    for name, entry in summary["trace_learners"].items():
        y = np.array([run["greedy_value_curve"] for run in entry["runs"]])
        x = np.arange(1, y.shape[1] + 1)
        ax.plot(x, y.mean(axis=0), color=colors.get(name, "gray"), label=f"{name} greedy ordering (mean of {len(y)})")
    oracle = summary["oracle"]
    ax.axhline(oracle["hand_designed"]["reward"], color="black", ls="--", label="hand-designed ordering")
    ax.axhline(oracle["best"]["reward"], color="gray", ls=":", label="best ordering")
    ax.set_xlabel(f"lifting episodes of training (env steps / {steps_per_episode})")
    ax.set_ylabel("per-step reward on the oracle's episodes")
    ax.set_title("Flat PPO and learned arbiters vs fixed orderings")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


class _NoBar:
    """Progress is the executor's, per finished unit."""

    def update(self, *_: Any) -> None:
        pass

    def set_postfix_str(self, *_: Any) -> None:
        pass


def flat_unit(unit: tuple[str, Any], config: dict[str, Any], params: LiftingParams, seeds: np.ndarray,
              ranking: Ranking, hand_index: int, n_trace_episodes: int) -> Any:
    """One unit of the benchmark: a trace learner's runs (``("trace", name)``) or one PPO training
    run (``(method, run)``). A function of its arguments only (seeded by the run index), so it gives
    the same result here or on a Ray worker."""
    if unit[0] == "trace":
        return trace_learner_runs(unit[1], n_trace_episodes, config, params, ranking, _NoBar())
    method, run = unit
    return train_run(method, run, config, params, seeds, ranking.rewards[hand_index], _NoBar())


#: the options of ``flat`` as one frozen value (``main`` reads only it)
FlatConfig = command_config("FlatConfig", add_arguments, __name__)


def main(args: argparse.Namespace) -> int:
    args = FlatConfig.from_args(args)
    started = time.perf_counter()
    params = params_from_args(args)
    methods = parse_methods(args.methods)
    if args.oracle_episodes < 2:
        raise BenchmarkError(f"--oracle-episodes must be at least 2 (a confidence interval needs two), "
                             f"got {args.oracle_episodes}")
    try:
        fallback = as_ordering(args.arbiter_fallback)
    except ValueError as error:
        raise BenchmarkError(f"--arbiter-fallback: {error}") from None
    if len(fallback) != lifting_task.N_BEHAVIORS:
        raise BenchmarkError(f"--arbiter-fallback must order all {lifting_task.N_BEHAVIORS} behaviours, "
                             f"got {args.arbiter_fallback!r}")
    _require_sb3()
    out = prepare_out_dir(args.out)
    cache_dir = cache_dir_from_args(args)
    if cache_dir is not None:
        prepare_out_dir(cache_dir)
    steps_per_episode = N_ROBOTS * params.horizon
    n_trace_episodes = args.budget // steps_per_episode
    config = {"methods": list(methods), "budget": args.budget, "runs": args.runs, "seed": args.seed,
              "oracle_episodes": args.oracle_episodes, "checkpoints": args.checkpoints, "arbiter_fallback": fallback,
              "arbiter_fallback_names": ordering_to_str(fallback),
              "num_copies": args.num_copies, "n_steps": args.n_steps, "steps_per_lifting_episode": steps_per_episode,
              "trace_learner_episodes": n_trace_episodes, "params": params_to_dict(params)}

    ranking = exhaustive_ranking(params, n_episodes=args.oracle_episodes, seed=args.seed, cache_dir=cache_dir,
                                 progress=not args.no_progress)
    seeds = episode_seeds(args.seed, args.oracle_episodes)
    hand_index = ranking.index_of(HAND_DESIGNED)
    check = evaluate("arbiter", ordering_chooser(HAND_DESIGNED), seeds, params)
    evaluation_check = {"reward": float(check["reward"].mean()), "oracle_reward": float(ranking.mean[hand_index]),
                        "max_abs_episode_difference": float(np.abs(check["reward"] - ranking.rewards[hand_index]).max())}
    if evaluation_check["max_abs_episode_difference"] > 1e-9:
        raise BenchmarkError(f"the evaluation loop disagrees with the oracle on the hand-designed ordering: {evaluation_check}")

    # progress in lifting episodes: PPO's environment steps / (3 · horizon), the trace learners' episodes
    config["ppo"] = ppo_settings(config)
    summary: dict[str, Any] = {"config": config, "machine": machine_info()}
    summary["oracle"] = {
        "hand_designed": _fixed_row(ranking, HAND_DESIGNED), "best": _fixed_row(ranking, ranking.best),
        "top_class_size": ranking.top_class_size, "elapsed_s": ranking.elapsed_s or 0.0,
        "from_cache": ranking.from_cache,
        "cost_lifting_episodes": len(ranking.orderings) * ranking.n_episodes,
        "cost_env_steps": len(ranking.orderings) * ranking.n_episodes * steps_per_episode,
    }
    summary["evaluation_check"] = evaluation_check
    summary["methods"], summary["trace_learners"] = {}, {}
    units = ([("trace", name) for name in TRACE_LEARNERS] if n_trace_episodes >= 1 else []) + \
        [(method, run) for method in methods for run in range(args.runs)]
    done: dict[tuple[str, Any], Any] = {}
    finished = []
    with executor_from_args(args, progress=not args.no_progress) as executor:
        common = (config, params, seeds, ranking, hand_index, n_trace_episodes)
        for result in executor.run(flat_unit, units, common=common, desc="flat (lifting episodes)", bar_unit="ep",
                                   weight=lambda u: n_trace_episodes * args.runs if u[0] == "trace"
                                   else max(1, args.budget // steps_per_episode)):
            finished.append(result)
            if result.ok:
                done[result.unit] = result.value
        summary["execution"] = executor.report()
    raise_for_failures(finished, "training runs")
    for unit in units:  # in the planned order, whichever executor ran them
        if unit[0] == "trace":
            runs = done[unit]
            summary["trace_learners"][unit[1]] = {"lifting_episodes": n_trace_episodes, "runs": runs,
                                                  "aggregate": aggregate(runs)}
    for method in methods:
        runs = [done[(method, run)] for run in range(args.runs)]
        summary["methods"][method] = {"runs": runs, "aggregate": aggregate(runs)}
    summary["wall_s"] = time.perf_counter() - started
    write_json_atomic(out / "summary.json", summary)
    write_table(summary, out / "table.md")
    plot(summary, out / "learning_curves.png")
    print(f"wrote {out / 'summary.json'}, table.md, learning_curves.png in {summary['wall_s']:.0f} s")
    return 0

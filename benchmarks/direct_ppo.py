"""PPO on LunarLander's own actions: the point of reference for the architecture learners.

``python -m benchmarks direct_ppo [--steps 55000] [--runs 3] [--eval-episodes 100] [--out DIR]``
(needs the extras ``sb3`` and ``box2d``) trains Stable-Baselines3 PPO directly on
``LunarLander-v3``'s four discrete actions for ``--steps`` environment steps, the budget of the
meta-env counted in the same currency: every meta-episode of ``task="lunar_lander"`` runs one
LunarLander episode, so ``N`` meta-episodes cost ``N`` times the mean episode length in env
steps (``docs/lunar_lander.md`` says which ``N`` the default stands for). It then evaluates the
deterministic policy on the oracle's episodes (``benchmarks.oracle.episode_seeds(0, E)``, the same
starts the ranking used, and the task's horizon) and reports, per training seed and over seeds:
the mean return, the value on the meta-env's scale (return / horizon, comparable with the
ranking's values), the success rate (came to rest on the pad, both legs down, as the task
defines it) and the crash rate. Writes ``direct_ppo.json`` to ``--out``.

Hyper-parameters: RL Zoo's for LunarLander (``gamma=0.999``, ``gae_lambda=0.98``,
``ent_coef=0.01``, ``n_epochs=4``, ``batch_size=64``) except ``n_envs=4`` and ``n_steps=512``
(2048 steps per update instead of 16384, so that a budget of tens of thousands of steps gets
tens of updates rather than three); training episodes end at the task's horizon as well.
``device="cpu"``, one torch thread. :func:`train_and_evaluate` is the function ``compare`` can call.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError, at_least_two, positive_int, prepare_out_dir, write_json_atomic
from benchmarks.options import add_deprecated_alias
from benchmarks.oracle import episode_seeds
from benchmarks.stats import mean_and_ci

DEFAULT_STEPS = 55_000
ENV_ID = "LunarLander-v3"


def _ppo_kwargs() -> dict[str, Any]:
    return {"n_steps": 512, "batch_size": 64, "n_epochs": 4, "gamma": 0.999, "gae_lambda": 0.98,
            "ent_coef": 0.01}


def evaluate_policy_on_seeds(predict, seeds: np.ndarray, horizon: int, pad_half_width: float) -> dict[str, np.ndarray]:
    """Run ``predict(obs) -> action`` on one LunarLander episode per seed (``reset(seed=s)``), each
    at most ``horizon`` steps; per-episode ``return``, ``success``, ``failed``, ``n_steps``."""
    import gymnasium as gym

    from ppssa_envs.worlds.lunar_lander import landing_outcome

    env = gym.make(ENV_ID)
    returns, success, failed, steps = [], [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        total, reward, terminated = 0.0, 0.0, False
        for t in range(horizon):
            obs, reward, terminated, truncated, _ = env.step(int(predict(obs)))
            total += float(reward)
            if terminated or truncated:
                break
        outcome = landing_outcome(np.asarray(obs)[None], np.array([reward]), np.array([terminated]), pad_half_width)
        returns.append(total)
        success.append(bool(outcome["success"][0]))
        failed.append(bool(outcome["failed"][0]))
        steps.append(t + 1)
    env.close()
    return {"return": np.array(returns), "success": np.array(success), "failed": np.array(failed),
            "n_steps": np.array(steps)}


def train_and_evaluate(steps: int = DEFAULT_STEPS, seed: int = 0, eval_episodes: int = 100,
                       eval_seed: int = 0) -> dict[str, Any]:
    """Train PPO for ``steps`` env steps (seed ``seed``) and evaluate it (see the module docstring)."""
    try:
        import stable_baselines3 as sb3
        import torch
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError as error:
        raise ImportError("direct PPO needs Stable-Baselines3: pip install 'ppssa[sb3]'") from error
    from ppssa_envs.worlds.lunar_lander import LunarLanderParams, require_box2d

    require_box2d()
    params = LunarLanderParams()
    torch.set_num_threads(1)
    started = time.perf_counter()
    env = make_vec_env(ENV_ID, n_envs=4, seed=seed, env_kwargs={"max_episode_steps": params.horizon})
    model = sb3.PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **_ppo_kwargs())
    model.learn(total_timesteps=int(steps))
    train_s = time.perf_counter() - started
    trained_steps = int(model.num_timesteps)
    env.close()
    result = evaluate_policy_on_seeds(lambda obs: model.predict(obs, deterministic=True)[0],
                                      episode_seeds(eval_seed, eval_episodes), params.horizon, params.pad_half_width)
    return {
        "seed": seed,
        "env_steps": trained_steps,
        "train_s": train_s,
        "mean_return": float(result["return"].mean()),
        "value": float((result["return"] / params.horizon).mean()),
        "success_rate": float(result["success"].mean()),
        "failed_rate": float(result["failed"].mean()),
        "mean_steps": float(result["n_steps"].mean()),
    }


HELP = "train PPO directly on LunarLander's actions (the reference for the architecture learners)"
DESCRIPTION = ("Train Stable-Baselines3 PPO on LunarLander-v3's four actions for --steps env steps per run "
               "and evaluate the deterministic policy on the oracle's episode seeds; writes direct_ppo.json "
               "into --out. Needs the sb3 and box2d extras. Details: docs/lunar_lander.md.")


@dataclass(frozen=True)
class DirectPPOConfig:
    """Everything ``direct_ppo`` depends on: run ``r`` trains with seed ``r``."""

    steps: int = DEFAULT_STEPS
    runs: int = 3
    eval_episodes: int = 100
    out: str = "results/direct_ppo"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "DirectPPOConfig":
        return cls(args.steps, args.runs, args.eval_episodes, args.out)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=positive_int, default=DEFAULT_STEPS,
                        help=f"env steps per training run (default {DEFAULT_STEPS})")
    parser.add_argument("--runs", type=positive_int, default=3, help="training runs, seeds 0..R-1 (default 3)")
    add_deprecated_alias(parser, "--seeds", "--runs", "runs", type=positive_int)
    parser.add_argument("--eval-episodes", type=at_least_two, default=100,
                        help="evaluation episodes, the oracle's episode seeds (default 100)")
    parser.add_argument("--out", default="results/direct_ppo", help="output folder (default results/direct_ppo)")


def main(args: argparse.Namespace) -> int:
    config = DirectPPOConfig.from_args(args)
    out = prepare_out_dir(config.out)
    started = time.perf_counter()
    runs = []
    for seed in range(config.runs):
        try:
            runs.append(train_and_evaluate(config.steps, seed, config.eval_episodes))
        except ImportError as error:  # a missing extra: one line that names its pip install
            raise BenchmarkError(str(error)) from error
        print(json.dumps(runs[-1]))
    summary = {
        "env": ENV_ID,
        "steps": config.steps,
        "eval_episodes": config.eval_episodes,
        "ppo_kwargs": {**_ppo_kwargs(), "n_envs": 4},
        "runs": runs,
        **{key: mean_and_ci(np.array([run[key] for run in runs]))
           for key in ("mean_return", "value", "success_rate", "failed_rate")},
        "wall_s": time.perf_counter() - started,
    }
    write_json_atomic(out / "direct_ppo.json", summary)
    print(f"PPO, {config.steps} env steps, {config.runs} runs: return {summary['mean_return']['mean']:.1f}, "
          f"success {summary['success_rate']['mean']:.1%}, crashed {summary['failed_rate']['mean']:.1%}; "
          f"wrote {out / 'direct_ppo.json'} in {summary['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":  # the command through the CLI: its output lock and one-line errors
    from benchmarks.__main__ import main as cli

    sys.exit(cli(["direct_ppo", *sys.argv[1:]]))

"""The learning loop: learners against a task, many runs in lockstep with the batch core.

``run_learning`` drives ``R`` independent learning runs for ``E`` episodes: at episode ``e`` every
run's learner proposes an ordering, all ``R`` episodes run in one
:meth:`~ppssa_envs.core.task.Task.run` call, and each learner learns from its own episode with the
``info`` the meta-environment gives (:meth:`~ppssa_envs.core.task.EpisodeBatch.info`), less the
episode seed: no learner sees which episode it was given. Runs of
different methods use the same episode seeds (``episode_seed_table``), so their curves are
compared on the same random episodes. This is what the benchmarks run; users call it directly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ppssa_envs.core.task import Task
from ppssa_envs.core.validation import check_int, check_seed
from ppssa_learners.common.base import Learner
from ppssa_learners.common.batch import batch_groups

__all__ = ["LearningResult", "episode_seed_table", "run_learning", "evaluate_orderings"]


@dataclass
class LearningResult:
    """``rewards`` (R, E): reward of each episode; ``chosen`` / ``greedy`` (R, E, m): the
    proposed ordering and the greedy ordering after learning from that episode."""

    rewards: np.ndarray
    chosen: np.ndarray
    greedy: np.ndarray
    learners: list[Learner]


def episode_seed_table(seed: int, n_runs: int, n_episodes: int, first_run: int = 0) -> np.ndarray:
    """Episode seed of run ``r``, episode ``e``: a function of ``(seed, r)`` only, so a run's
    episodes do not depend on how many runs there are or on which chunk they were run in."""
    check_seed("seed", seed, allow_none=False)
    check_int("n_runs", n_runs, 0)
    check_int("n_episodes", n_episodes, 0)
    rows = [np.random.default_rng([seed, first_run + r]).integers(0, 2**62, size=n_episodes)
            for r in range(n_runs)]
    return np.array(rows, dtype=np.int64).reshape(n_runs, n_episodes)


def run_learning(task: Task, learners: Sequence[Learner], seeds: np.ndarray,
                 on_episode: Callable[[int], None] | None = None, *, batched: bool = True) -> LearningResult:
    """Run ``learners[r]`` on the episodes ``seeds[r]`` (R, E), all runs batched per episode.

    ``batched`` (default True): learners whose class has a batched form
    (:meth:`~ppssa_learners.common.base.Learner.batch_key`, :mod:`ppssa_learners.common.batch`) act
    together, as ``(runs, ...)`` arrays, with results bit for bit those of ``batched=False``,
    which runs every learner's own ``propose / learn / greedy`` (the reference). Either way
    ``LearningResult.learners`` are the given objects, in the state their runs left them."""
    seeds = np.asarray(seeds)
    if seeds.ndim != 2:
        raise ValueError(f"seeds must be a (runs, episodes) array of episode seeds, got shape {seeds.shape}")
    n_runs, n_episodes = seeds.shape
    if len(learners) != n_runs:
        raise ValueError(f"{len(learners)} learners for {n_runs} rows of episode seeds")
    m = learners[0].n_layers
    record = "trace" if any(learner.uses_trace for learner in learners) else "none"
    # the task's declaration, handed on in info as the meta-environment hands it on
    declared = bool(getattr(task, "controlling_sequence_reward", False))
    rewards = np.zeros((n_runs, n_episodes))
    chosen = np.zeros((n_runs, n_episodes, m), dtype=np.int64)
    greedy = np.zeros((n_runs, n_episodes, m), dtype=np.int64)
    groups, singles = batch_groups(learners) if batched and n_episodes else ([], list(range(n_runs)))
    try:
        for e in range(n_episodes):
            proposals = np.zeros((n_runs, m), dtype=np.int64)
            for rows, group in groups:
                proposals[rows] = group.propose()
            for r in singles:
                proposals[r] = learners[r].propose()
            batch = task.run(proposals, seeds[:, e], record=record)
            for rows, group in groups:
                group.learn(proposals[rows], batch.episode_reward[rows], batch, rows)
                greedy[rows, e] = group.greedy()
            for r in singles:
                learners[r].learn(tuple(int(x) for x in proposals[r]), float(batch.episode_reward[r]),
                                  batch.info(r, controlling_sequence_reward=declared))
                greedy[r, e] = learners[r].greedy()
            rewards[:, e] = batch.episode_reward
            chosen[:, e] = proposals
            if on_episode is not None:
                on_episode(e)
    finally:
        for _, group in groups:  # every learner holds its run's state, also after an error
            group.finish()
    return LearningResult(rewards=rewards, chosen=chosen, greedy=greedy, learners=list(learners))


def evaluate_orderings(task: Task, orderings: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Reward of ``orderings[r]`` on each episode ``seeds[r, :]``: (R, K) for (R, m) orderings."""
    n_runs, k = seeds.shape
    repeated = np.repeat(np.asarray(orderings), k, axis=0)
    return task.run(repeated, seeds.reshape(-1), record="none").episode_reward.reshape(n_runs, k)

"""Stable-Baselines3 PPO, A2C and DQN on the architecture-selection meta-environment (``docs/baselines.md``).

The meta-environment (``ppssa/ArchitectureSelection-v1``) is a bandit: one step is one whole
lifting episode, the observation is the constant ``[0.]`` and every episode ends after that one
step. An SB3 algorithm sees only the episode reward, never the trace ZO and FO use.

Two ways to run one, with identical results for the same seed and episodes:

* :func:`run_on_meta_env` — the plain way: ``model.learn(total_timesteps=budget)`` on
  ``gymnasium.make("ppssa/ArchitectureSelection-v1", record_trace=False, ...)``, wrapped so
  that episode ``k`` is the episode seed ``episode_seeds[k]`` and each step's action, reward and
  the deterministic action after the preceding update are recorded. It returns the same arrays
  as :func:`ppssa_learners.common.loop.run_learning`.
* :class:`SB3Learner` — the same ``model.learn`` call behind the :class:`~ppssa_learners.common.base.Learner`
  interface, so that :func:`ppssa_learners.common.loop.run_learning` can run many SB3 runs (and other
  learners) in lockstep, one batch-core call per episode index. ``model.learn`` runs in a worker
  thread whose environment hands each action to ``propose()`` and waits for ``learn()`` to hand
  back the reward; the two threads strictly alternate (never run at once), and the process-wide
  generators SB3 uses (``random``, ``numpy.random``, ``torch``) are swapped in and out at every
  hand-over, so each run draws exactly the numbers it would draw alone. A test checks that
  both ways give the same rows.

``greedy()`` is the deterministic action (``model.predict(obs, deterministic=True)``: the most
probable action of PPO/A2C's policy, DQN's argmax-Q action) after the updates that follow the
episode, i.e. just before the next action is chosen, and after ``learn`` returns for the last one.

**Budget**: ``learn(total_timesteps=budget)``. SB3's on-policy algorithms collect whole rollouts
of ``n_steps``; when ``budget`` is not a multiple of ``n_steps`` the run stops after exactly
``budget`` episodes and the unfinished last rollout is not trained on (never more episodes than
the budget). PPO and A2C use constant schedules, so their first ``b`` episodes do not depend on
the budget (:data:`BUDGET_DEPENDENT`); DQN's ε schedule spans ``exploration_fraction`` of the
budget, so a DQN run with budget 50 differs from the first 50 episodes of one with budget 1000.

**Hyper-parameters** (:data:`HYPERPARAMETERS`), chosen for one-step episodes with a constant
observation and budgets of 50-1000 episodes (docs/baselines.md says why each):

* all: ``device="cpu"``, ``torch.set_num_threads(1)`` (process-wide, set when a model is made),
  one hidden layer of 32 units (the observation carries no information; the network only
  parameterises 120 action preferences), ``gamma`` irrelevant (every episode is one step, the
  return is the reward; left at SB3's default).
* PPO: ``n_steps=10`` (an update every 10 episodes; divides 50, 200 and 1000),
  ``batch_size=10``, ``n_epochs=10``, ``learning_rate=3e-3``, ``ent_coef=0.01``,
  ``gae_lambda=1`` (the advantage is reward minus the value baseline), ``clip_range=0.2``.
* A2C: ``n_steps=5``, ``learning_rate=3e-3``, ``ent_coef=0.01``, ``gae_lambda=1``,
  ``normalize_advantage=True``.
* DQN: ``learning_rate=3e-3``, ``buffer_size=1000`` (holds every episode of the largest budget),
  ``learning_starts=20``, ``batch_size=32``, ``train_freq=1``, ``gradient_steps=1``,
  ``target_update_interval=1`` (the target network is irrelevant: every transition is terminal,
  so the target is the reward), ``exploration_fraction=0.3``, ε from 1.0 to 0.05.

SB3 is imported lazily: without it, :func:`require_sb3` raises an ``ImportError`` naming the
installation (``pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu`` —
the CPU build — then ``pip install -e .[sb3]``).
"""

from __future__ import annotations

import copy
import random
import threading
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.validation import check_int
from ppssa_learners.common.base import Learner
from ppssa_learners.common.registry import register

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMETERS",
    "BUDGET_DEPENDENT",
    "INSTALL_HINT",
    "require_sb3",
    "make_model",
    "SB3Learner",
    "run_on_meta_env",
    "without_log_folder",
]

ALGORITHMS = ("ppo", "a2c", "dqn")
INSTALL_HINT = ("install the CPU build of PyTorch first, "
                "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu "
                "(from PyPI, pip install torch pulls a multi-GB CUDA build), then pip install -e .[sb3]")

_NET = {"net_arch": [32]}
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 10, "batch_size": 10, "n_epochs": 10, "learning_rate": 3e-3, "ent_coef": 0.01,
            "gae_lambda": 1.0, "clip_range": 0.2, "policy_kwargs": _NET},
    "a2c": {"n_steps": 5, "learning_rate": 3e-3, "ent_coef": 0.01, "gae_lambda": 1.0,
            "normalize_advantage": True, "policy_kwargs": _NET},
    "dqn": {"learning_rate": 3e-3, "buffer_size": 1000, "learning_starts": 20, "batch_size": 32,
            "train_freq": 1, "gradient_steps": 1, "target_update_interval": 1,
            "exploration_fraction": 0.3, "exploration_initial_eps": 1.0, "exploration_final_eps": 0.05,
            "policy_kwargs": _NET},
}
#: whether the first b episodes of a run depend on its budget (total_timesteps)
BUDGET_DEPENDENT = {"ppo": False, "a2c": False, "dqn": True}

_OBS = np.zeros(1, dtype=np.float32)


def require_sb3():
    """The ``stable_baselines3`` module (with torch), or an ``ImportError`` saying how to install it."""
    try:
        import stable_baselines3
        import torch  # noqa: F401
    except ImportError as error:
        raise ImportError(f"the SB3 baselines need Stable-Baselines3 and PyTorch: {INSTALL_HINT} "
                          f"(import failed: {error})") from error
    return stable_baselines3


def _check_algorithm(algorithm: str) -> str:
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown SB3 algorithm {algorithm!r}; known: {', '.join(ALGORITHMS)}")
    return algorithm


def _check_budget(budget: Any) -> int:
    return check_int("budget (episodes)", budget, 1)


def _sb3_seed(seed: int | None) -> int | None:
    """SB3 seeds numpy's legacy generator, which needs 0 <= seed < 2**32."""
    if seed is None or 0 <= seed < 2**32:
        return seed
    return int(np.random.SeedSequence(seed).generate_state(1)[0])


def make_model(algorithm: str, env: Any, seed: int | None, hyperparameters: dict[str, Any] | None = None):
    """An SB3 model of ``algorithm`` on ``env`` with :data:`HYPERPARAMETERS` (``hyperparameters``
    overrides them), ``device="cpu"``, ``verbose=0`` (unless overridden), and no log folder unless
    ``verbose`` or ``tensorboard_log`` asks for output."""
    sb3 = require_sb3()
    import torch

    torch.set_num_threads(1)
    _check_algorithm(algorithm)
    kwargs = copy.deepcopy(HYPERPARAMETERS[algorithm])
    kwargs.update(hyperparameters or {})
    cls = {"ppo": sb3.PPO, "a2c": sb3.A2C, "dqn": sb3.DQN}[algorithm]
    kwargs.setdefault("verbose", 0)
    model = cls("MlpPolicy", env, seed=_sb3_seed(seed), device="cpu", **kwargs)
    return without_log_folder(model)


def without_log_folder(model):
    """``model`` with a logger that writes nothing, when it has no log output to write
    (``verbose=0``, no ``tensorboard_log``); returns ``model``.

    SB3's quiet logger still makes an empty folder in the temporary directory per ``learn()``
    (``configure(None, [""])`` makes ``SB3-<timestamp>``): one per run, thousands in a suite.
    A logger with no outputs records the same values and makes nothing; learning is unchanged.
    """
    if model.verbose or model.tensorboard_log is not None:
        return model
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _budget_callback(budget: int):
    """A callback that ends an on-policy run after exactly ``budget`` steps when the budget ends
    inside a rollout (SB3 would otherwise finish the rollout: more episodes than the budget)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    class BudgetCallback(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps < budget or not isinstance(self.model, OnPolicyAlgorithm):
                return True
            rollout_complete = self.locals["n_steps"] + 1 >= self.locals["n_rollout_steps"]
            return bool(rollout_complete)

    return BudgetCallback()


def _deterministic_action(model) -> int:
    action, _ = model.predict(_OBS, deterministic=True)
    return int(np.asarray(action).reshape(()))


# --------------------------------------------------------------------------- the plain runner
def run_on_meta_env(algorithm: str, seed: int | None, budget: int, episode_seeds: Any,
                    task: str = "lifting", hyperparameters: dict[str, Any] | None = None,
                    **task_kwargs: Any):
    """``model.learn(total_timesteps=budget)`` on the meta-environment, episode ``k`` drawn from
    ``episode_seeds[k]``.

    Returns ``(result, model)``: ``result`` a :class:`ppssa_learners.common.loop.LearningResult`
    object with ``rewards`` (1, budget), ``chosen`` and ``greedy`` (1, budget, m) (``learners``
    empty), ``model`` the trained SB3 model.
    """
    import gymnasium as gym

    import ppssa_envs  # noqa: F401  (registers the environment)
    from ppssa_learners.common.loop import LearningResult

    require_sb3()
    _check_algorithm(algorithm)
    budget = _check_budget(budget)
    episode_seeds = np.asarray(episode_seeds, dtype=np.int64).reshape(-1)
    if len(episode_seeds) < budget:
        raise ValueError(f"{len(episode_seeds)} episode seeds for a budget of {budget} episodes")
    env = gym.make("ppssa/ArchitectureSelection-v1", task=task, record_trace=False, **task_kwargs)
    m = env.unwrapped.n_layers
    rewards = np.zeros((1, budget))
    chosen = np.zeros((1, budget, m), dtype=np.int64)
    greedy = np.zeros((1, budget, m), dtype=np.int64)
    orderings = all_orderings(env.unwrapped.n_behaviors, m)
    holder: dict[str, Any] = {}

    class Scheduled(gym.Wrapper):
        """Fixes the episode of every step and records it (and the greedy action before it)."""

        steps = 0

        def step(self, action):
            k = self.steps
            if k >= budget:
                raise RuntimeError(f"{algorithm} asked for more than its budget of {budget} episodes")
            if k > 0:
                greedy[0, k - 1] = orderings[_deterministic_action(holder["model"])]
            self.env.reset(options={"episode_seed": int(episode_seeds[k])})
            obs, reward, terminated, truncated, info = self.env.step(action)
            rewards[0, k] = reward
            chosen[0, k] = info["architecture"]
            self.steps += 1
            return obs, reward, terminated, truncated, info

    wrapped = Scheduled(env)
    model = make_model(algorithm, wrapped, seed, hyperparameters)
    holder["model"] = model
    model.learn(total_timesteps=budget, callback=_budget_callback(budget))
    if wrapped.steps != budget:
        raise RuntimeError(f"{algorithm} ran {wrapped.steps} episodes, expected {budget}")
    greedy[0, budget - 1] = orderings[_deterministic_action(model)]
    return LearningResult(rewards=rewards, chosen=chosen, greedy=greedy, learners=[]), model


# --------------------------------------------------------------------------- the lockstep learner
def _capture_rng() -> tuple:
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _restore_rng(state: tuple) -> None:
    import torch

    random.setstate(state[0])
    np.random.set_state(state[1])
    torch.set_rng_state(state[2])


class _Abort(Exception):
    """Raised in the worker thread when its learner is closed before the run ends."""


class SB3Learner(Learner):
    """An SB3 algorithm's ``model.learn(total_timesteps=budget)`` driven as a :class:`Learner`.

    Args:
        n_behaviors, n_layers, seed: as for every learner (``seed`` seeds SB3: ``set_random_seed``).
        algorithm: ``"ppo"``, ``"a2c"`` or ``"dqn"``.
        budget: the episodes the run is given (``total_timesteps``); ``propose()`` after the last
            one raises.
        hyperparameters: overrides of :data:`HYPERPARAMETERS`.

    ``learn()`` accepts only the ordering ``propose()`` gave (SB3 learns from its own actions).
    ``state_dict()`` is not supported (a run cannot be saved halfway through ``model.learn``).
    Call :meth:`close` when a run is abandoned before its budget (the worker thread then ends;
    it is a daemon thread and never blocks the interpreter from exiting).
    """

    uses_trace = False

    def __init__(self, n_behaviors: int, n_layers: int | None = None, seed: int | None = None, *,
                 algorithm: str, budget: int, hyperparameters: dict[str, Any] | None = None) -> None:
        super().__init__(n_behaviors, n_layers, seed)
        require_sb3()
        self.algorithm = _check_algorithm(algorithm)
        self.name = algorithm
        self.budget = _check_budget(budget)
        self.hyperparameters = dict(hyperparameters or {})
        self.orderings = all_orderings(self.n_behaviors, self.n_layers)
        self.model = None
        self._go = threading.Semaphore(0)  # main -> worker
        self._back = threading.Semaphore(0)  # worker -> main
        self._thread: threading.Thread | None = None
        self._action: int | None = None  # the action the worker is waiting on
        self._reward = 0.0
        self._done = False
        self._abort = False
        self._error: BaseException | None = None
        self._greedy: tuple[int, ...] | None = None
        main = _capture_rng()
        random.seed(_sb3_seed(seed))
        np.random.seed(_sb3_seed(seed))
        import torch

        if seed is None:
            torch.seed()
        else:
            torch.manual_seed(_sb3_seed(seed))
        self._rng_state = _capture_rng()
        _restore_rng(main)

    # ------------------------------------------------------------------ hand-over
    def _resume(self) -> None:
        """Let the worker run until it waits for a reward again (or ends); main waits meanwhile."""
        main = _capture_rng()
        _restore_rng(self._rng_state)
        try:
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name=f"sb3-{self.algorithm}-{self.seed}",
                                                daemon=True)
                self._thread.start()
            self._go.release()
            self._back.acquire()
        finally:
            self._rng_state = _capture_rng()
            _restore_rng(main)
        self._greedy = None
        if self._error is not None:
            raise RuntimeError(f"{self.algorithm} (seed {self.seed}) failed: {self._error!r}") from self._error

    def _work(self) -> None:  # the worker thread
        import gymnasium as gym
        from gymnasium import spaces

        learner = self

        class HandOff(gym.Env):
            """The meta-environment's spaces; each step hands its action over and waits for the reward."""

            observation_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
            action_space = spaces.Discrete(learner.n_orderings)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return _OBS.copy(), {}

            def step(self, action):
                learner._action = int(np.asarray(action).reshape(()))
                learner._back.release()
                learner._go.acquire()
                if learner._abort:
                    raise _Abort
                return _OBS.copy(), learner._reward, True, False, {}

        self._go.acquire()
        try:
            if self._abort:
                raise _Abort
            self.model = make_model(self.algorithm, HandOff(), self.seed, self.hyperparameters)
            self.model.learn(total_timesteps=self.budget, callback=_budget_callback(self.budget))
        except _Abort:
            pass
        except BaseException as error:  # reported by the main thread
            self._error = error
        finally:
            self._done = True
            self._action = None
            self._back.release()

    # ------------------------------------------------------------------ Learner
    def propose(self) -> tuple[int, ...]:
        if self._thread is None:
            self._resume()
        if self._action is None:
            raise RuntimeError(f"{self.algorithm} has used its budget of {self.budget} episodes")
        return tuple(int(b) for b in self.orderings[self._action])

    def learn(self, ordering: tuple[int, ...], reward: float, info: dict[str, Any] | None = None) -> None:
        ordering = self.check_episode(ordering, reward, info)
        proposed = self.propose()
        if ordering != proposed:
            raise ValueError(f"{self.algorithm} learns only from its own action: it proposed {proposed}, "
                             f"got {ordering}")
        self._reward = float(reward)
        self.episodes += 1
        self._resume()

    def greedy(self) -> tuple[int, ...]:
        if self._thread is None:
            self._resume()
        if self._greedy is None:
            main = _capture_rng()
            _restore_rng(self._rng_state)
            try:
                action = _deterministic_action(self.model)
            finally:
                self._rng_state = _capture_rng()
                _restore_rng(main)
            self._greedy = tuple(int(b) for b in self.orderings[action])
        return self._greedy

    def close(self) -> None:
        """End the worker thread if the run has not used its budget."""
        if self._thread is not None and not self._done:
            self._abort = True
            self._go.release()
            self._thread.join(timeout=10)

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError(
            f"an SB3 run cannot be saved halfway through model.learn(); save the model after the run "
            f"(learner.model.save(path)) or rerun it (it is seeded)")

    def load_state_dict(self, state: dict[str, Any]) -> None:
        raise NotImplementedError("SB3 learners cannot load a state; see state_dict()")


def _factory(algorithm: str):
    def make(**options: Any) -> SB3Learner:
        return SB3Learner(algorithm=algorithm, **options)

    make.__qualname__ = f"SB3Learner[{algorithm}]"
    return make


for _algorithm, _description in (("ppo", "Stable-Baselines3 PPO on the meta-env"),
                                  ("a2c", "Stable-Baselines3 A2C on the meta-env"),
                                  ("dqn", "Stable-Baselines3 DQN on the meta-env (one run per budget)")):
    register(_algorithm, _factory(_algorithm), group="sb3", uses_trace=False, description=_description,
             needs_budget=True, budget_dependent=BUDGET_DEPENDENT[_algorithm], extra="sb3")

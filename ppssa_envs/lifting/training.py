"""Training and evaluating robot policies on the lifting task: the policy's view of the SB3
vector envs, and a deterministic evaluation on the oracle's scale.

PPO does not learn on the raw env (``docs/flat.md``): the commanded velocity spans
``[0, v_command_limit]`` (100) although no robot moves faster than ``v_unloaded`` (8), the
observation columns differ by two orders of magnitude, and the slip step carries the whole lost
rest of the horizon (down to about −230 per robot) as one reward. :func:`sb3_training_env` is the
env PPO trains on in ``python -m benchmarks flat``:

* actions (``kind="flat"``): the policy acts in ``[-1, 1]``, mapped affinely onto
  ``[0, v_unloaded]`` (:func:`flat_command`); every command above ``v_max`` draws the same
  penalty (35) and none moves a robot faster than ``v_unloaded``, so the commands left out change
  nothing but the observed ``v``;
* observations: ``z``, ``v``, ``τ`` divided by ``z_goal``, ``v_max``, ``τ0``
  (:func:`observation_scale`; the flags and activations are 0/1 already);
* rewards: scaled by SB3's ``VecNormalize(norm_obs=False, norm_reward=True)`` (a running estimate
  of the return's spread), training only.

:func:`evaluate` plays one whole episode per seed with a policy on the same view and returns the
environment's own per-episode reward: the team's mean per-step reward over the horizon, lost
steps included — the oracle's value (``python -m benchmarks rank``), so a policy and a fixed
ordering are on one scale (:func:`evaluate_policy`, :func:`evaluate_ordering`)::

    from stable_baselines3 import PPO
    from ppssa_envs import HAND_DESIGNED
    from ppssa_envs.lifting.training import evaluate_ordering, evaluate_policy, sb3_training_env

    model = PPO("MlpPolicy", sb3_training_env(num_copies=16), seed=0, device="cpu").learn(30_000)
    print(evaluate_policy(model, range(100))["reward"], evaluate_ordering(HAND_DESIGNED, range(100))["reward"])

The evaluation needs no SB3 (any ``choose(observations) -> actions``); :func:`sb3_training_env`
and :func:`evaluate_policy` with an SB3 model need the ``sb3`` extra.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.ppssa import controlling_behavior
from ppssa_envs.lifting import simulator as lifting_task
from ppssa_envs.lifting.arbiter import N_ARBITER_OBS, ArbiterBatch
from ppssa_envs.lifting.spec import N_OBS
from ppssa_envs.lifting.simulator import HAND_DESIGNED, LiftingParams
from ppssa_envs.lifting.vector import N_ROBOTS, LiftingBatch

__all__ = ["KINDS", "evaluate", "evaluate_ordering", "evaluate_policy", "flat_command", "model_chooser",
           "observation_scale", "ordering_chooser", "sb3_training_env"]

#: what the policy outputs: ``"flat"`` a commanded velocity, ``"arbiter"`` the controlling behaviour
KINDS = ("flat", "arbiter")
SB3_INSTALL = ("pip install torch --index-url https://download.pytorch.org/whl/cpu, then "
               'pip install "ppssa[sb3]" (README, "Install")')


def _check_kind(kind: Any) -> str:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return kind


def observation_scale(params: LiftingParams, n_obs: int) -> np.ndarray:
    """Divisors of the policy's observation columns: ``z / z_goal``, ``v / v_max``, ``τ / τ0``, the rest 1."""
    scale = np.ones(n_obs, dtype=np.float32)
    scale[:3] = (params.z_goal, params.v_max, params.tau0)
    return scale


def flat_command(action: np.ndarray, params: LiftingParams) -> np.ndarray:
    """The flat policy's action in ``[-1, 1]`` (clipped) as a commanded velocity in ``[0, v_unloaded]``."""
    return (np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) + 1.0) * (0.5 * params.v_unloaded)


def sb3_training_env(kind: str = "flat", num_copies: int = 16, params: LiftingParams | None = None,
                     fallback: Sequence[int] = HAND_DESIGNED):
    """The SB3 ``VecEnv`` a policy of ``kind`` trains on: ``num_copies`` lifting episodes, one row
    per robot (:func:`ppssa_envs.lifting.sb3.sb3_vec_env`, or for ``"arbiter"``
    :func:`ppssa_envs.lifting.sb3.sb3_arbiter_vec_env` with ``fallback`` for inactive
    choices), behind the fixed observation scaling and (``"flat"``) the action mapping of
    :func:`flat_command`, its rewards scaled by ``VecNormalize(norm_obs=False, norm_reward=True)``."""
    _check_kind(kind)
    params = LiftingParams() if params is None else params
    try:
        from gymnasium import spaces
        from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize
    except ImportError as error:
        raise ImportError(f"sb3_training_env needs Stable-Baselines3 ({SB3_INSTALL}): {error}") from error

    if kind == "flat":
        from ppssa_envs.lifting.sb3 import sb3_vec_env

        venv = sb3_vec_env(num_copies, params)
        action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    else:
        from ppssa_envs.lifting.sb3 import sb3_arbiter_vec_env

        venv = sb3_arbiter_vec_env(num_copies, params, fallback)
        action_space = venv.action_space
    n_obs = venv.observation_space.shape[0]
    scale = observation_scale(params, n_obs)
    low, high = venv.observation_space.low / scale, venv.observation_space.high / scale

    class PolicyView(VecEnvWrapper):
        """Scaled observations; for ``flat``, actions in ``[-1, 1]`` mapped onto ``[0, v_unloaded]``."""

        def __init__(self) -> None:
            super().__init__(venv, observation_space=spaces.Box(low, high, dtype=np.float32),
                             action_space=action_space)

        def reset(self) -> np.ndarray:
            return self.venv.reset() / scale

        def step_async(self, actions: np.ndarray) -> None:
            if kind == "flat":
                actions = flat_command(actions, params).reshape(-1, 1)
            self.venv.step_async(actions)

        def step_wait(self):
            observations, rewards, dones, infos = self.venv.step_wait()
            for info in infos:
                if "terminal_observation" in info:
                    info["terminal_observation"] = info["terminal_observation"] / scale
            return observations / scale, rewards, dones, infos

    # The slip step carries the whole lost rest of the horizon (down to about -230 per robot):
    # without scaling the rewards by a running estimate of the return's spread, PPO's critic chases
    # those spikes (docs/flat.md). Training only; evaluate() reads the environment's own rewards.
    return VecNormalize(PolicyView(), norm_obs=False, norm_reward=True, gamma=0.99)


def evaluate(kind: str, choose: Callable[[np.ndarray], np.ndarray], seeds: Iterable[int],
             params: LiftingParams | None = None, fallback: Sequence[int] = HAND_DESIGNED) -> dict[str, Any]:
    """Play one episode per seed with ``choose`` (scaled observations ``(3N, d)`` -> actions, as
    :func:`sb3_training_env` shows them) and return per-episode ``reward`` (team mean per-step
    reward over the horizon, lost steps included: the oracle's value), ``success``, ``failed``;
    for ``"arbiter"`` also per-robot-step counts ``steps``, ``inactive`` (inactive choices) and
    ``agree`` (choices of the behaviour the hand-designed PPSSA would have let control)."""
    _check_kind(kind)
    params = LiftingParams() if params is None else params
    seeds = np.asarray(list(seeds), dtype=np.uint64)
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds must hold at least one episode seed")
    core = LiftingBatch(n, params) if kind == "flat" else ArbiterBatch(n, params, fallback)
    core.start(np.arange(n), seeds)
    scale = observation_scale(params, N_OBS if kind == "flat" else N_ARBITER_OBS)
    total = np.zeros(n)
    success, failed = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    counts = {"steps": 0, "inactive": 0, "agree": 0}
    for _ in range(params.horizon):
        observations = core.observations().reshape(N_ROBOTS * n, -1)
        actions = choose(observations / scale)
        if kind == "flat":
            command = flat_command(actions, params).reshape(n, N_ROBOTS)
        else:
            running = (~core.state.failed & (core.state.step < params.horizon))[:, None]
            hand = controlling_behavior(observations[:, N_OBS:].reshape(n, N_ROBOTS, -1) > 0.5, HAND_DESIGNED,
                                        default=HAND_DESIGNED[-1])
            command = core.commands_from(actions)
            counts["steps"] += int(running.sum()) * N_ROBOTS
            counts["inactive"] += int((core.inactive & running).sum())
            counts["agree"] += int(((core.controlling == hand) & running).sum())
        result = core.step(command)
        total += np.where(result["running"], result["reward"].sum(axis=1), 0.0)
        success |= result["success"]
        failed |= result["failed"]
        if not (~core.state.failed & (core.state.step < params.horizon)).any():
            break
    return {"reward": total / (N_ROBOTS * params.horizon), "success": success, "failed": failed, **counts}


def ordering_chooser(ordering: Sequence[int]) -> Callable[[np.ndarray], np.ndarray]:
    """An arbiter policy that picks what the PPSSA ``ordering`` would (reads the activation columns)."""
    return lambda observations: controlling_behavior(observations[:, N_OBS:] > 0.5, ordering, default=ordering[-1])


def model_chooser(model) -> Callable[[np.ndarray], np.ndarray]:
    """A policy from an SB3 model: its deterministic action (the Gaussian's mean, the likeliest choice)."""
    return lambda observations: model.predict(observations, deterministic=True)[0]


def _summary(evaluation: dict[str, Any]) -> dict[str, Any]:
    return {"reward": float(evaluation["reward"].mean()), "success_rate": float(evaluation["success"].mean()),
            "failure_rate": float(evaluation["failed"].mean()), "episodes": evaluation}


def evaluate_policy(model, seeds: Iterable[int], params: LiftingParams | None = None, kind: str = "flat",
                    fallback: Sequence[int] = HAND_DESIGNED) -> dict[str, Any]:
    """An SB3 ``model`` trained on :func:`sb3_training_env` ``(kind, ...)``, played
    deterministically on one episode per seed: mean ``reward`` (the oracle's scale),
    ``success_rate``, ``failure_rate`` and the per-episode arrays (``episodes``)."""
    return _summary(evaluate(kind, model_chooser(model), seeds, params, fallback))


def evaluate_ordering(ordering: Sequence[int], seeds: Iterable[int], params: LiftingParams | None = None
                      ) -> dict[str, Any]:
    """The fixed PPSSA ``ordering`` played through the same loop as :func:`evaluate_policy` (its
    rewards are exactly :func:`ppssa_envs.lifting.simulator.simulate`'s)."""
    ordering = validate_ordering(ordering, len(lifting_task.BEHAVIOR_NAMES))
    return _summary(evaluate("arbiter", ordering_chooser(ordering), seeds, params))

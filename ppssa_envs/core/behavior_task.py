"""Bring your own behaviours: a PPSSA task from any Gymnasium env (or PettingZoo parallel env).

A user hands over an environment and a list of behaviours, each a name, an activation condition
and an action, and gets a :class:`~ppssa_envs.core.task.Task`: the architecture-selection meta-env
(``gymnasium.make("ppssa/ArchitectureSelection-v1", task=BehaviorTask(...))``), the oracle
(``python -m benchmarks rank``), the learners and the comparison all run on it unchanged
(``docs/lunar_lander.md``, "Your own behaviours").

Behaviours
----------
A behaviour is a :class:`Behavior` (or any object with the attributes ``name``, ``is_active``,
``act`` and optionally ``vectorized``, or a tuple ``(name, is_active, act)``):

* ``is_active(observation) -> bool`` and ``act(observation) -> action``, called with one agent's
  observation as the env returns it;
* with ``vectorized=True`` they are called with a *batch* of observations instead (a stacked
  array ``(k, *obs_shape)`` when the observation space is a ``Box``/``Discrete``/
  ``MultiDiscrete``/``MultiBinary``, otherwise a list of ``k`` observations) and return ``k``
  booleans / ``k`` actions. That is much faster: every step evaluates every behaviour once for
  all running episodes at once.

As in every PPSSA (paper (1)-(3)), every behaviour's ``is_active`` is evaluated on every step,
whatever the ordering (the trace records all ``n`` activations; the weighted selection rules need
them), the highest active layer of the ordering controls, and ``act`` is called only for the
observations its behaviour controls. When no layer is active, ``default_action`` is sent; without
one that is an error.

Errors a behaviour can cause are raised as :class:`BehaviorError` (a ``ValueError``) naming the
behaviour, the step (0-based, within the episode), the episode seed, the agent and the ordering:
an exception inside ``is_active``/``act`` (chained as the cause), an ``is_active`` result that is
not a boolean (or not ``k`` of them), an action outside the env's action space, and no active
layer with no ``default_action``.

Episodes, seeds and the horizon
-------------------------------
Episode ``b`` calls ``env.reset(seed=seeds[b])``, so the same episode seed gives the same start
(and, for a deterministic env, the same episode) under every ordering: common random numbers for
the oracle and paired comparisons. An episode runs until the env terminates or truncates (its own
``TimeLimit`` included) or until ``horizon`` steps, whichever comes first; ``horizon`` defaults
to the env's ``max_episode_steps``.

**The episode reward** is the mean per-step reward over the *horizon*, the steps after an early
end counting ``lost_step_reward`` each (default 0)::

    episode_reward = (sum of the per-step, per-agent rewards + agents * lost_step_reward * lost steps)
                     / (horizon * agents)

i.e. the env's own return divided by the horizon, with the default. Why over the horizon and not
over the steps that actually ran: a mean over the steps that ran is not comparable across
orderings. In ``CartPole-v1`` every step pays +1, so every ordering would score exactly 1 — the
pole that falls at step 9 and the one balanced for 500 steps alike — and in ``LunarLander`` an
ordering that crashes fast would beat one that lands slowly. Over the fixed horizon the value is
the env's return (what its author optimises) on one scale for every ordering, and it is the
paper's ``V_T`` (4) with the lost steps as steps. The trace's ``lost_reward`` carries those
steps, so the ZO/FO learners credit each lost step as its own record to what controlled last,
exactly as in the lifting task (``docs/design.md``), and their decomposition sums to ``V_T``.

PettingZoo parallel envs
------------------------
``env`` may build a :class:`pettingzoo.ParallelEnv`; every agent of ``possible_agents`` is a robot
(``n_robots``). All agents run the same behaviours on their own observations. ``run`` takes
orderings ``(B, m)`` (the team: every agent runs the same ordering, as in the lifting task) or
``(B, agents, m)`` (one ordering per agent, as :class:`ppssa_learners.common.team.PerRobotLearners`
uses). An agent that leaves the episode early records no activation, no controlling layer
(``-1``) and reward 0 from then on; the episode ends when no agent is left, or at the horizon.
``lost_step_reward`` applies to the steps after the whole episode ended.

Speed
-----
Each episode of a batch has its own env instance (kept between calls, reset by seed; at most
``max_envs``, default 256, larger batches run in slices) and the episodes are stepped in plain
Python loops: Gymnasium's vector envs autoreset, which a batch of
whole episodes of different lengths does not want, and stepping a Box2D world dominates anyway
(``LunarLander-v3``: about 40 µs a step here). What the batch saves is the behaviours' cost:
vectorised behaviours run once per step for all running episodes.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ppssa_envs.core.orderings import validate_ordering
from ppssa_envs.core.ppssa import NO_LAYER, Behavior, arbitrate
from ppssa_envs.core.task import EpisodeBatch, OutcomeField, Task
from ppssa_envs.core.validation import EPISODE_SEED_MAX, check_int, check_number, check_seeds

__all__ = ["Behavior", "BehaviorError", "BehaviorTask", "as_behavior"]

_STACKABLE = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


class BehaviorError(ValueError):
    """A behaviour failed, or produced something unusable, at a step of an episode.

    Attributes: ``behavior`` (its name, or None when no layer was active), ``step`` (0-based,
    within the episode), ``episode_seed``, ``agent``.
    """

    def __init__(self, message: str, behavior: str | None, step: int, episode_seed: int | None,
                 agent: str | None = None) -> None:
        super().__init__(message)
        self.behavior, self.step, self.episode_seed, self.agent = behavior, step, episode_seed, agent


def as_behavior(obj: Any) -> Behavior:
    """``obj`` as a :class:`Behavior`: a Behavior, a ``(name, is_active, act)`` tuple, or an object
    with ``name``, ``is_active`` and ``act`` attributes (``vectorized`` optional)."""
    if isinstance(obj, Behavior):
        behavior = obj
    elif isinstance(obj, tuple) and len(obj) == 3:
        behavior = Behavior(*obj)
    elif all(hasattr(obj, attribute) for attribute in ("name", "is_active", "act")):
        behavior = Behavior(obj.name, obj.is_active, obj.act, bool(getattr(obj, "vectorized", False)),
                            str(getattr(obj, "description", "") or ""))
    else:
        raise TypeError(
            f"a behaviour must be a Behavior, a (name, is_active, act) tuple or an object with name, "
            f"is_active and act attributes, got {obj!r}"
        )
    if not isinstance(behavior.name, str) or not behavior.name:
        raise TypeError(f"a behaviour's name must be a non-empty string, got {behavior.name!r}")
    for attribute in ("is_active", "act"):
        if not callable(getattr(behavior, attribute)):
            raise TypeError(f"behaviour {behavior.name!r}: {attribute} must be callable, got "
                            f"{getattr(behavior, attribute)!r}")
    return behavior


def _is_parallel_env(env: Any) -> bool:
    try:
        from pettingzoo import ParallelEnv
    except ImportError:  # pragma: no cover - pettingzoo is a dependency
        return False
    return isinstance(env, ParallelEnv)


def _describe_env(env: str | Callable[..., Any]) -> str:
    if isinstance(env, str):
        return env
    module = getattr(env, "__module__", None)
    qualname = getattr(env, "__qualname__", None) or type(env).__qualname__
    return f"{module}:{qualname}" if module else str(qualname)


class BehaviorTask(Task):
    """A PPSSA task over an outside env and user behaviours (spec: the module docstring).

    Its reward is a function of the controlling-behaviour sequence
    (``controlling_sequence_reward``): the env sees only the controlling behaviour's actions.

    Args:
        env: a Gymnasium env id (``"CartPole-v1"``), or a callable returning a new
            ``gymnasium.Env`` or ``pettingzoo.ParallelEnv`` (called once per concurrent episode).
        behaviors: the ``n`` behaviours (see :func:`as_behavior`), in index order.
        horizon: steps per episode at most; default the env's ``max_episode_steps``.
        default_action: the action when no layer is active (None: that is a :class:`BehaviorError`).
        lost_step_reward: reward counted for each step after the env ended before the horizon.
        name: the task's name (``config()["task"]``).
        hand_designed: an ordering (indices or names) the docs and ``rank`` compare with.
        env_kwargs: keyword arguments for ``gymnasium.make`` (with an env id) or the callable.
        outcomes: optional ``f(basic) -> dict`` adding per-episode outcome arrays (reported in the
            meta-env's ``info``); ``basic`` holds ``return`` (B,) (mean over agents of the summed
            reward), ``terminated``, ``truncated`` (B,) bool, ``n_steps`` (B,), ``last_reward``
            (B, agents) (the reward of each agent's last step), ``last_observation`` (the first
            agent's last observation, stacked like a vectorised behaviour's batch).
        outcome_fields: the keys ``outcomes`` adds, ``key -> OutcomeField(dtype, shape)``
            (:meth:`outcome_schema`; without it the meta-env learns them from one probe episode).
        config_extra: JSON-ready entries added to :meth:`config` (e.g. behaviour parameters),
            so that a change of them changes the oracle's cache key.
        max_envs: at most this many env instances (episodes stepped together); a larger batch
            runs in consecutive slices (the results do not depend on the slicing).
    """

    def __init__(self, env: str | Callable[..., Any], behaviors: Sequence[Any], *, horizon: int | None = None,
                 default_action: Any = None, lost_step_reward: float = 0.0, name: str = "behaviors",
                 hand_designed: Sequence[int | str] | None = None, env_kwargs: dict[str, Any] | None = None,
                 outcomes: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None,
                 config_extra: dict[str, Any] | None = None, max_envs: int = 256,
                 outcome_fields: dict[str, OutcomeField] | None = None) -> None:
        if not isinstance(env, str) and not callable(env):
            raise TypeError(f"env must be a Gymnasium env id or a callable returning an env, got {env!r}")
        self._env_spec = env
        self._env_kwargs = dict(env_kwargs or {})
        self.behaviors: tuple[Behavior, ...] = tuple(as_behavior(b) for b in behaviors)
        if not self.behaviors:
            raise ValueError("a task needs at least one behaviour")
        names = [b.name for b in self.behaviors]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"behaviour names must be unique, repeated: {repeated}")
        self.behavior_names = tuple(names)
        self.n_behaviors = len(names)
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.lost_step_reward = check_number("lost_step_reward", lost_step_reward)
        if outcomes is not None and not callable(outcomes):
            raise TypeError(f"outcomes must be callable or None, got {outcomes!r}")
        self._outcomes = outcomes
        if outcome_fields is not None and (not isinstance(outcome_fields, dict) or not all(
                isinstance(k, str) and isinstance(v, OutcomeField) for k, v in outcome_fields.items())):
            raise TypeError(f"outcome_fields must be a dict of name -> OutcomeField, got {outcome_fields!r}")
        self._outcome_fields = None if outcome_fields is None else dict(outcome_fields)
        self._config_extra = dict(config_extra or {})
        self.max_envs = check_int("max_envs", max_envs, 1)

        probe = self._new_env()  # also the first instance of the pool
        self._envs: list[Any] = [probe]
        self.parallel = _is_parallel_env(probe)
        if self.parallel:
            self.agents: tuple[str, ...] = tuple(probe.possible_agents)
            if not self.agents:
                raise ValueError("the PettingZoo env has no possible_agents")
            self.observation_space = probe.observation_space(self.agents[0])
            self.action_space = probe.action_space(self.agents[0])
        else:
            if not isinstance(probe, gym.Env):
                raise TypeError(
                    f"env must build a gymnasium.Env or a pettingzoo.ParallelEnv, got {type(probe).__name__}"
                )
            self.agents = ("agent_0",)
            self.observation_space = probe.observation_space
            self.action_space = probe.action_space
        self.n_robots = len(self.agents)
        self._stack = isinstance(self.observation_space, _STACKABLE)

        limit = self._env_limit(probe)
        if horizon is None:
            if limit is None:
                raise ValueError(f"env {self.env_name!r} has no max_episode_steps; pass horizon=")
            horizon = limit
        self.horizon = check_int("horizon", horizon, 1)

        if default_action is not None and not self.action_space.contains(self._as_action(default_action)):
            raise ValueError(f"default_action {default_action!r} is not in the env's action space {self.action_space}")
        self.default_action = None if default_action is None else self._as_action(default_action)
        self.hand_designed = (None if hand_designed is None
                              else validate_ordering(hand_designed, self.n_behaviors, names=self.behavior_names))

    # ------------------------------------------------------------------ environment pool
    @property
    def env_name(self) -> str:
        return _describe_env(self._env_spec)

    def _new_env(self) -> Any:
        if isinstance(self._env_spec, str):
            return gym.make(self._env_spec, **self._env_kwargs)
        return self._env_spec(**self._env_kwargs)

    def _pool(self, size: int) -> list[Any]:
        while len(self._envs) < size:
            self._envs.append(self._new_env())
        return self._envs[:size]

    @staticmethod
    def _env_limit(env: Any) -> int | None:
        spec = getattr(env, "spec", None)
        steps = getattr(spec, "max_episode_steps", None) if spec is not None else None
        return int(steps) if steps else None

    def close(self) -> None:
        """Close every env instance of the pool."""
        for env in self._envs:
            env.close()
        self._envs = []

    # ------------------------------------------------------------------ actions
    def _as_action(self, action: Any) -> Any:
        if isinstance(self.action_space, spaces.Discrete):
            value = np.asarray(action)
            if value.shape == () and np.issubdtype(value.dtype, np.integer):
                return np.int64(value)
            return action
        if isinstance(self.action_space, spaces.Box):
            return np.asarray(action, dtype=self.action_space.dtype)
        return action

    def _check_actions(self, actions: list[Any], behavior: str, context: Callable[[int], tuple[int, int, str]]) -> list[Any]:
        checked = []
        for q, raw in enumerate(actions):
            action = self._as_action(raw)
            if not self.action_space.contains(action):
                step, seed, where = context(q)
                raise BehaviorError(
                    f"behaviour {behavior!r} returned action {raw!r} at step {step} ({where}), which is not in "
                    f"the env's action space {self.action_space}", behavior, step, seed)
            checked.append(action)
        return checked

    # ------------------------------------------------------------------ the episode batch
    def run(self, orderings: np.ndarray, seeds: np.ndarray, record: str = "trace") -> EpisodeBatch:
        """Run episode ``b`` under ``orderings[b]`` from ``env.reset(seed=seeds[b])``.

        ``orderings``: ``(B, m)`` (every agent the same) or ``(B, agents, m)``. ``record``:
        ``"trace"``/``"full"`` (the trace) or ``"none"`` (rewards and outcomes only).
        """
        if record not in ("trace", "full", "none"):
            raise ValueError(f"record must be 'trace', 'full' or 'none', got {record!r}")
        given = np.asarray(orderings)
        if given.size and not np.issubdtype(given.dtype, np.integer):  # 0.7 would become behaviour 0
            raise ValueError(f"orderings must hold behaviour indices (integers), got an array of {given.dtype}")
        orderings = given.astype(np.int64)
        # the range of episode seeds everywhere (the meta-env's), checked before any conversion:
        # a seed >= 2**63 stays itself, never a negative int64
        seeds = check_seeds("episode seeds", np.asarray(seeds).reshape(-1), EPISODE_SEED_MAX)
        if orderings.ndim == 2:
            orderings = np.repeat(orderings[:, None, :], self.n_robots, axis=1)
        if orderings.ndim != 3 or orderings.shape[:2] != (seeds.size, self.n_robots):
            raise ValueError(f"orderings must be (B={seeds.size}, m) or (B, {self.n_robots}, m), got {orderings.shape}")
        m = orderings.shape[2]
        if not 1 <= m <= self.n_behaviors or (orderings < 0).any() or (orderings >= self.n_behaviors).any():
            raise ValueError(f"orderings must hold 1..{self.n_behaviors} behaviour indices in [0, {self.n_behaviors})")
        ranked = np.sort(orderings, axis=2)
        repeats = (ranked[..., 1:] == ranked[..., :-1]).any(axis=2)
        if repeats.any():
            b, r = (int(i) for i in np.argwhere(repeats)[0])
            repeated = tuple(int(x) for x in orderings[b, r])
            raise ValueError(f"an ordering names each behaviour at most once, got {repeated} (episode {b})")
        if seeds.size > self.max_envs:
            parts = [self._run(orderings[i:i + self.max_envs], seeds[i:i + self.max_envs], record)
                     for i in range(0, seeds.size, self.max_envs)]
            return _concatenate(parts)
        return self._run(orderings, seeds, record)

    def _run(self, orderings: np.ndarray, seeds: np.ndarray, record: str) -> EpisodeBatch:
        B, R, H, n = seeds.size, self.n_robots, self.horizon, self.n_behaviors
        envs = self._pool(B)

        keep = record != "none"
        active = np.zeros((B, H, R, n), dtype=bool) if keep else None
        controlling = np.full((B, H, R), NO_LAYER, dtype=np.int64) if keep else None
        next_active = np.full((B, H, R), NO_LAYER, dtype=np.int64) if keep else None
        reward = np.zeros((B, H, R), dtype=np.float64)
        n_steps = np.zeros(B, dtype=np.int64)
        terminated = np.zeros(B, dtype=bool)
        truncated = np.zeros(B, dtype=bool)
        last_reward = np.zeros((B, R), dtype=np.float64)

        # alive[b, r]: agent r of episode b still acts; obs[b][r] its current observation
        obs: list[list[Any]] = [[None] * R for _ in range(B)]
        alive = np.zeros((B, R), dtype=bool)
        for b in range(B):
            if self.parallel:
                first, _ = envs[b].reset(seed=int(seeds[b]))
                for r, agent in enumerate(self.agents):
                    if agent in first:
                        obs[b][r], alive[b, r] = first[agent], True
            else:
                obs[b][0], _ = envs[b].reset(seed=int(seeds[b]))
                alive[b, 0] = True

        for t in range(H):
            rows_b, rows_r = np.nonzero(alive)
            if rows_b.size == 0:
                break
            batch_obs = [obs[b][r] for b, r in zip(rows_b, rows_r)]
            row_orderings = orderings[rows_b, rows_r]

            def context(q: int, t: int = t) -> tuple[int, int, str]:
                b, r = int(rows_b[q]), int(rows_r[q])
                agent = f"agent {self.agents[r]!r}, " if self.parallel else ""
                order = ">".join(self.behavior_names[j] for j in orderings[b, r])
                return t, int(seeds[b]), f"{agent}episode seed {int(seeds[b])}, ordering {order}"

            act_mask = self._activations(batch_obs, context)  # (k, n): every behaviour, every step
            ctrl, nxt = arbitrate(act_mask, row_orderings)
            actions = self._actions(batch_obs, row_orderings, ctrl, context)
            if keep:
                active[rows_b, t, rows_r] = act_mask
                controlling[rows_b, t, rows_r] = ctrl
                next_active[rows_b, t, rows_r] = nxt
            self._step(envs, rows_b, rows_r, actions, obs, alive, reward[:, t], last_reward, terminated,
                       truncated)
            bad = np.flatnonzero(~np.isfinite(reward[rows_b, t, rows_r]))
            if bad.size:  # the user's env: a NaN would pass silently into every mean and every learner
                step, seed, where = context(int(bad[0]))
                value = reward[rows_b[bad[0]], t, rows_r[bad[0]]]
                raise BehaviorError(f"the env returned a reward of {value} at step {step} ({where}); rewards must "
                                    "be finite numbers", None, step, seed)
            n_steps[np.unique(rows_b)] = t + 1

        lost_steps = H - n_steps
        lost_reward = np.zeros((B, H), dtype=np.float64)
        if self.lost_step_reward:
            lost_reward[np.arange(H)[None, :] >= n_steps[:, None]] = self.lost_step_reward
        episode_reward = (reward.sum(axis=(1, 2)) + R * self.lost_step_reward * lost_steps) / (H * R)
        basic = {
            "return": reward.sum(axis=(1, 2)) / R,
            "terminated": terminated,
            "truncated": truncated,
            "n_steps": n_steps.copy(),
            "last_reward": last_reward,
            "last_observation": self._batch([obs[b][0] for b in range(B)]),
        }
        outcome = {"return": basic["return"], "terminated": terminated, "truncated": truncated}
        if self._outcomes is not None:
            extra = self._outcomes(basic)
            outcome.update({key: np.asarray(value) for key, value in extra.items()})
        return EpisodeBatch(
            orderings=orderings,
            episode_reward=episode_reward,
            n_steps=n_steps,
            active=active,
            controlling=controlling,
            next_active=next_active,
            reward=reward,
            outcome=outcome,
            lost_reward=lost_reward if keep else None,
        )

    def _batch(self, observations: list[Any]) -> Any:
        return np.stack([np.asarray(o) for o in observations]) if self._stack else observations

    def _activations(self, observations: list[Any], context: Callable[[int], tuple[int, int, str]]) -> np.ndarray:
        k = len(observations)
        mask = np.zeros((k, self.n_behaviors), dtype=bool)
        batch = self._batch(observations) if any(b.vectorized for b in self.behaviors) else None
        for j, behavior in enumerate(self.behaviors):
            if behavior.vectorized:
                try:
                    result = np.asarray(behavior.is_active(batch))
                except Exception as error:
                    step, seed, where = context(0)
                    raise BehaviorError(f"behaviour {behavior.name!r} raised {type(error).__name__} in is_active "
                                        f"at step {step} (a batch of {k}; first: {where}): {error}",
                                        behavior.name, step, seed) from error
                if result.shape != (k,) or not _boolean(result):
                    step, seed, where = context(0)
                    raise BehaviorError(f"behaviour {behavior.name!r}: vectorized is_active must return {k} booleans, "
                                        f"got {result.dtype} of shape {result.shape} at step {step} ({where})",
                                        behavior.name, step, seed)
                mask[:, j] = result.astype(bool)
                continue
            for q, observation in enumerate(observations):
                try:
                    value = behavior.is_active(observation)
                except Exception as error:
                    step, seed, where = context(q)
                    raise BehaviorError(f"behaviour {behavior.name!r} raised {type(error).__name__} in is_active "
                                        f"at step {step} ({where}): {error}", behavior.name, step, seed) from error
                if not isinstance(value, (bool, np.bool_)):
                    array = np.asarray(value)
                    if array.shape != () or not _boolean(array):
                        step, seed, where = context(q)
                        raise BehaviorError(f"behaviour {behavior.name!r}: is_active must return a bool, got {value!r} "
                                            f"at step {step} ({where})", behavior.name, step, seed)
                mask[q, j] = bool(value)
        return mask

    def _actions(self, observations: list[Any], row_orderings: np.ndarray, ctrl: np.ndarray,
                 context: Callable[[int], tuple[int, int, str]]) -> list[Any]:
        k = len(observations)
        actions: list[Any] = [None] * k
        idle = np.flatnonzero(ctrl == NO_LAYER)
        if idle.size:
            if self.default_action is None:
                step, seed, where = context(int(idle[0]))
                raise BehaviorError(f"no behaviour is active at step {step} ({where}) and the task has no "
                                    "default_action", None, step, seed)
            for q in idle:
                actions[q] = self.default_action
        behavior_of_row = np.where(ctrl >= 0, np.take_along_axis(row_orderings, np.maximum(ctrl, 0)[:, None],
                                                                 axis=1)[:, 0], -1)
        for j in np.unique(behavior_of_row[behavior_of_row >= 0]):
            behavior = self.behaviors[j]
            rows = np.flatnonzero(behavior_of_row == j)
            if behavior.vectorized:
                try:
                    chosen = behavior.act(self._batch([observations[q] for q in rows]))
                except Exception as error:
                    step, seed, where = context(int(rows[0]))
                    raise BehaviorError(f"behaviour {behavior.name!r} raised {type(error).__name__} in act at step "
                                        f"{step} (a batch of {rows.size}; first: {where}): {error}",
                                        behavior.name, step, seed) from error
                try:
                    chosen = list(chosen)
                except TypeError:
                    chosen = []
                if len(chosen) != rows.size:
                    step, seed, where = context(int(rows[0]))
                    raise BehaviorError(f"behaviour {behavior.name!r}: vectorized act must return {rows.size} actions "
                                        f"at step {step} ({where})", behavior.name, step, seed)
            else:
                chosen = []
                for q in rows:
                    try:
                        chosen.append(behavior.act(observations[q]))
                    except Exception as error:
                        step, seed, where = context(int(q))
                        raise BehaviorError(f"behaviour {behavior.name!r} raised {type(error).__name__} in act at "
                                            f"step {step} ({where}): {error}", behavior.name, step, seed) from error
            checked = self._check_actions(chosen, behavior.name, lambda p: context(int(rows[p])))
            for q, action in zip(rows, checked):
                actions[q] = action
        return actions

    def _step(self, envs: list[Any], rows_b: np.ndarray, rows_r: np.ndarray, actions: list[Any],
              obs: list[list[Any]], alive: np.ndarray, step_reward: np.ndarray, last_reward: np.ndarray,
              terminated: np.ndarray, truncated: np.ndarray) -> None:
        if not self.parallel:
            for q, b in enumerate(rows_b):
                observation, r, term, trunc, _ = envs[b].step(actions[q])
                step_reward[b, 0] = r
                last_reward[b, 0] = r
                obs[b][0] = observation
                if term or trunc:
                    alive[b, 0] = False
                    terminated[b], truncated[b] = bool(term), bool(trunc) and not term
            return
        for b in np.unique(rows_b):
            mine = np.flatnonzero(rows_b == b)
            joint = {self.agents[rows_r[q]]: actions[q] for q in mine}
            observations, rewards, terms, truncs, _ = envs[b].step(joint)
            for r, agent in enumerate(self.agents):
                if not alive[b, r]:
                    continue
                value = float(rewards.get(agent, 0.0))
                step_reward[b, r] = value
                last_reward[b, r] = value
                if agent in observations:
                    obs[b][r] = observations[agent]
                if terms.get(agent, False) or truncs.get(agent, False) or agent not in envs[b].agents:
                    alive[b, r] = False
            if not alive[b].any():
                terminated[b] = any(bool(terms.get(a, False)) for a in joint)
                truncated[b] = not terminated[b]

    # ------------------------------------------------------------------ Task interface
    controlling_sequence_reward = True

    def outcome_schema(self) -> dict[str, OutcomeField]:
        """``return`` (the mean over agents of the summed reward), ``terminated`` and ``truncated``,
        then the keys ``outcomes`` adds (``outcome_fields``; undeclared: one probe episode)."""
        if self._outcomes is not None and self._outcome_fields is None:
            return super().outcome_schema()
        return {"return": OutcomeField(np.float64, (), "the mean over agents of the summed reward"),
                "terminated": OutcomeField(bool, (), "the env ended the episode (terminated)"),
                "truncated": OutcomeField(bool, (), "the env truncated the episode"),
                **(self._outcome_fields or {})}

    def config(self) -> dict[str, Any]:
        """What determines the task's episodes (JSON-ready; part of the oracle's cache key)."""
        return {
            "task": self.name,
            "env": self.env_name,
            "env_kwargs": {k: _jsonable(v) for k, v in sorted(self._env_kwargs.items())},
            "behaviors": list(self.behavior_names),
            "vectorized": [b.vectorized for b in self.behaviors],
            "horizon": self.horizon,
            "default_action": _jsonable(self.default_action),
            "lost_step_reward": self.lost_step_reward,
            **self._config_extra,
        }

    def source_modules(self) -> tuple[str, ...]:
        """Modules whose source determines the episodes (for the oracle's simulator fingerprint):
        this one and the modules that define the behaviours."""
        modules = {__name__}
        for behavior in self.behaviors:
            for function in (behavior.is_active, behavior.act):
                module = inspect.getmodule(function)
                if module is not None and getattr(module, "__file__", None):
                    modules.add(module.__name__)
        return tuple(sorted(modules))

    def __repr__(self) -> str:
        return (f"BehaviorTask(env={self.env_name!r}, behaviors={list(self.behavior_names)}, "
                f"horizon={self.horizon}, agents={self.n_robots})")


def _concatenate(parts: list[EpisodeBatch]) -> EpisodeBatch:
    def join(name: str) -> Any:
        values = [getattr(part, name) for part in parts]
        return None if values[0] is None else np.concatenate(values)

    return EpisodeBatch(
        orderings=join("orderings"), episode_reward=join("episode_reward"), n_steps=join("n_steps"),
        active=join("active"), controlling=join("controlling"), next_active=join("next_active"),
        reward=join("reward"), lost_reward=join("lost_reward"),
        outcome={key: np.concatenate([part.outcome[key] for part in parts]) for key in parts[0].outcome},
    )


def _boolean(array: np.ndarray) -> bool:
    if array.dtype == bool:
        return True
    return np.issubdtype(array.dtype, np.integer) and bool(np.isin(array, (0, 1)).all())


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return repr(value)

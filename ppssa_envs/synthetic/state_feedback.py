"""A synthetic shape with state feedback: ``task="synthetic-state-feedback"``.

In the lifting task what a robot did changes what it sees next: after ``lift`` controlled, the
object is higher and tilted, so other behaviours become active. Here a behaviour's activation
probability depends on **which behaviour controlled the previous step** (``docs/worlds.md``).
Each step ``t``, with ``s_{t-1}`` the behaviour that controlled the previous step (``n`` =
"nobody", also before the first step), every behaviour ``j`` is active independently with
probability ``P[s_{t-1}, j]``; the PPSSA arbitrates as always
(:func:`ppssa_envs.core.ppssa.arbitrate`); the reward is ``mu[c] + N(0, noise²)`` for the
controlling behaviour ``c`` and ``idle_reward`` when no layer of ``T`` is active. ``P`` is
``(n + 1, n)`` with entries drawn i.i.d. ``U(p_low, p_high)`` (every previous controller its own
activation law); ``mu`` is ``(n,)``, drawn i.i.d. ``N(0, reward_scale²)``. The episode reward is
the mean over the ``horizon`` steps and the robots (independent copies); episode randomness is a
function of the episode seed only (common random numbers: step ``t``'s activation uniforms are the
same under every ordering, the activations themselves follow the ordering's history).

The step reward is a function of the controlling behaviour alone, so the reward is a function of
the controlling-behaviour sequence (:attr:`StateFeedbackTask.controlling_sequence_reward` is
True), as in lifting and every :class:`~ppssa_envs.core.behavior_task.BehaviorTask`; what no
decomposition of the paper fits is the activation law, which depends on the ordering through the
previous step (the activation patterns a learner observes are not draws of one law).

**Exact values.** Under ``T`` the controlling behaviour is a Markov chain on ``n + 1`` states:
from state ``s``, layer ``i`` controls with probability
``P[s, T(i)] Π_{l<i} (1 - P[s, T(l)])`` and nobody with ``Π_l (1 - P[s, T(l)])``.
:meth:`StateFeedbackTask.value` propagates the state distribution from "nobody" over the
``horizon`` steps and averages the expected step rewards, ``O(horizon · n²)`` per ordering, exact
for any ``n``. The best ordering and the values of all orderings are exact by enumeration up to 9!
orderings (:class:`~ppssa_envs.synthetic.exact.EnumeratedSyntheticTask`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import NO_LAYER, arbitrate
from ppssa_envs.core.task import EpisodeBatch
from ppssa_envs.synthetic.exact import EnumeratedSyntheticTask

__all__ = ["StateFeedbackTask"]


class StateFeedbackTask(EnumeratedSyntheticTask):
    """The state-feedback synthetic shape (module docstring); arguments: see
    :class:`~ppssa_envs.synthetic.exact.EnumeratedSyntheticTask`.

    Attributes after construction: ``activation_table`` ``P`` ((n + 1, n): row = the previous
    controlling behaviour, row ``n`` = nobody) and ``means`` ``mu`` ((n,)), read-only.
    """

    name = "synthetic-state-feedback"
    controlling_sequence_reward = True

    def _draw_instance(self, rng: np.random.Generator) -> None:
        n = self.n_behaviors
        self.activation_table = rng.uniform(self.p_low, self.p_high, size=(n + 1, n))
        self.means = self.reward_scale * rng.standard_normal(n)
        for array in (self.activation_table, self.means):
            array.setflags(write=False)

    # ------------------------------------------------------------------ episodes
    def run(self, orderings: Any, seeds: Any, record: str = "trace") -> EpisodeBatch:
        """Run episode ``b`` under ``orderings[b]`` from ``seeds[b]`` (all at once, step by step)."""
        order, seeds = self._start(orderings, seeds, record)
        batch, horizon, robots, n = seeds.size, self.horizon, self.n_robots, self.n_behaviors
        uniforms, noise = self._uniforms(seeds)  # (B, H, R, n), (B, H, R)
        flat_order = order.reshape(batch * robots, -1)
        rows = batch * robots
        state = np.full(rows, n)  # the previous controlling behaviour, n = nobody
        active = np.zeros((batch, horizon, robots, n), dtype=bool)
        ctrl = np.zeros((batch, horizon, robots), dtype=np.int64)
        nxt = np.zeros((batch, horizon, robots), dtype=np.int64)
        mean = np.zeros((batch, horizon, robots))
        for t in range(horizon):
            step_active = uniforms[:, t].reshape(rows, n) < self.activation_table[state]
            layer, below = arbitrate(step_active[:, None, :], flat_order)
            layer, below = layer[:, 0], below[:, 0]
            controller = np.where(layer == NO_LAYER, n, flat_order[np.arange(rows), np.maximum(layer, 0)])
            mean[:, t] = np.where(layer == NO_LAYER, self.idle_reward, self.means[np.minimum(controller, n - 1)]
                                  ).reshape(batch, robots)
            active[:, t] = step_active.reshape(batch, robots, n)
            ctrl[:, t], nxt[:, t] = layer.reshape(batch, robots), below.reshape(batch, robots)
            state = controller
        reward = mean + self.noise * noise
        keep = record != "none"
        expected = self.value(flat_order).reshape(batch, robots).mean(axis=1)
        return EpisodeBatch(
            orderings=order, episode_reward=reward.mean(axis=(1, 2)), n_steps=np.full(batch, horizon, dtype=np.int64),
            active=active if keep else None, controlling=ctrl if keep else None,
            next_active=nxt if keep else None, reward=reward, outcome={"expected_reward": expected})

    # ------------------------------------------------------------------ exact values
    def transitions(self, orderings: Any) -> tuple[np.ndarray, np.ndarray]:
        """Under each ordering ``(K, m)``: the chain's transition matrix ``(K, n+1, n+1)`` (from the
        previous controller to the next; column ``n`` = nobody) and the expected step reward from
        each state ``(K, n+1)``."""
        order = self._as_orderings(orderings)
        count, m = order.shape
        n = self.n_behaviors
        p = self.activation_table[:, order].transpose(1, 0, 2)  # (K, n+1 states, m layers)
        survive = np.ones((count, n + 1))
        matrix = np.zeros((count, n + 1, n + 1))
        expected = np.zeros((count, n + 1))
        rows = np.arange(count)
        for layer in range(m):
            controls = survive * p[:, :, layer]  # (K, states)
            matrix[rows, :, order[:, layer]] = controls
            expected += controls * self.means[order[:, layer]][:, None]
            survive = survive * (1.0 - p[:, :, layer])
        matrix[:, :, n] = survive
        expected += survive * self.idle_reward
        return matrix, expected

    def value(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T`` (4) of each ordering ``(K, m)`` (or one ``(m,)``): the mean over the
        horizon of the expected step reward, the state distribution propagated from "nobody"."""
        matrix, expected = self.transitions(orderings)
        count, states = expected.shape
        distribution = np.zeros((count, states))
        distribution[:, -1] = 1.0
        total = np.zeros(count)
        for _ in range(self.horizon):
            total += (distribution * expected).sum(axis=1)
            distribution = np.einsum("ks,kst->kt", distribution, matrix)
        return total / self.horizon

    def config(self) -> dict[str, Any]:
        return {**super().config(), "shape": "state-feedback"}

"""A synthetic shape no decomposition of the paper fits: ``task="synthetic-higher-order"``.

The paper's ZO learner models a step's reward as a function of the controlling behaviour and its
layer, FO as a function of the controlling and the next active behaviour. Here it depends on the
**three highest active layers of T and their behaviours** (``docs/worlds.md``). Each step, every
behaviour ``j`` is active independently with probability ``p_j`` (drawn ``U(p_low, p_high)``), the
PPSSA arbitrates as always (:func:`ppssa_envs.core.ppssa.arbitrate`), and with ``i1 < i2 < i3``
the highest active layers (fewer when fewer are active) and ``b_k = T(i_k)`` their behaviours the
reward is

    r = A[i1, b1] + B[i2, b2] + C[i3, b3] + H[b1, b2, b3] + N(0, noise²)

where a term whose layer does not exist is 0 and ``H``'s missing behaviours are index ``n``
("nobody"); ``idle_reward`` when no layer of ``T`` is active. ``A, B, C`` are ``(n, n)`` (layer,
behaviour) and ``H`` is ``(n + 1, n + 1, n + 1)``, drawn i.i.d. ``N(0, (reward_scale / 2)²)`` (so
a step's mean has a spread of about ``reward_scale``). The episode reward is the mean over the
``horizon`` steps and the robots (independent copies), so its expectation is ``V_T`` (4). Episode
randomness is a function of the episode seed only (common random numbers, as every task here).

The step reward depends on the layers of the active behaviours and on which behaviours below the
controlling one are active, so it is not a function of the controlling-behaviour sequence
(:attr:`HigherOrderTask.controlling_sequence_reward` is False).

**Exact values.** With ``q_l = p_{T(l)}``, the three highest active layers are ``(i1, i2, i3)``
with probability ``Π_{l<i1}(1-q_l) q_{i1} Π_{i1<l<i2}(1-q_l) q_{i2} Π_{i2<l<i3}(1-q_l) q_{i3}``
(the layers below ``i3`` are free); exactly two active, ``(i1, i2)``, adds ``Π_{l>i2}(1-q_l)``,
and so on. :meth:`HigherOrderTask.value` sums the ``O(m³)`` events of every ordering (exact for
any ``n``); :meth:`HigherOrderTask.value_by_patterns` is the same as an exact sum over all ``2^n``
activation patterns (``n <= 16``, a cross-check). The best ordering and the values of all
orderings are exact by enumeration up to 9! orderings
(:class:`~ppssa_envs.synthetic.exact.EnumeratedSyntheticTask`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ppssa_envs.core.ppssa import arbitrate
from ppssa_envs.core.task import EpisodeBatch
from ppssa_envs.synthetic.exact import EnumeratedSyntheticTask

__all__ = ["HigherOrderTask"]

#: the largest n value_by_patterns enumerates 2^n activation patterns for
MAX_PATTERN_BEHAVIORS = 16


class HigherOrderTask(EnumeratedSyntheticTask):
    """The higher-order synthetic shape (module docstring); arguments: see
    :class:`~ppssa_envs.synthetic.exact.EnumeratedSyntheticTask`.

    Attributes after construction: ``activation_probs`` (n,), ``top_means`` ``A``,
    ``second_means`` ``B``, ``third_means`` ``C`` (each (n, n): layer, behaviour) and
    ``interaction`` ``H`` ((n + 1,) * 3), all read-only.
    """

    name = "synthetic-higher-order"
    controlling_sequence_reward = False

    def _draw_instance(self, rng: np.random.Generator) -> None:
        n, scale = self.n_behaviors, self.reward_scale / 2.0
        self.activation_probs = rng.uniform(self.p_low, self.p_high, size=n)
        self.top_means, self.second_means, self.third_means = (scale * rng.standard_normal((n, n)) for _ in range(3))
        self.interaction = scale * rng.standard_normal((n + 1, n + 1, n + 1))
        for array in (self.activation_probs, self.top_means, self.second_means, self.third_means, self.interaction):
            array.setflags(write=False)

    # ------------------------------------------------------------------ episodes
    def run(self, orderings: Any, seeds: Any, record: str = "trace") -> EpisodeBatch:
        """Run episode ``b`` under ``orderings[b]`` from ``seeds[b]`` (all at once)."""
        order, seeds = self._start(orderings, seeds, record)
        batch, horizon, robots, n = seeds.size, self.horizon, self.n_robots, self.n_behaviors
        uniforms, noise = self._uniforms(seeds)
        active = uniforms < self.activation_probs  # (B, H, R, n)
        act = active.transpose(0, 2, 1, 3).reshape(batch * robots, horizon, n)
        flat_order = order.reshape(batch * robots, -1)
        ctrl, nxt = arbitrate(act, flat_order)
        mean = self._step_means(flat_order[:, None, :], act)  # (B*R, H)
        reward = (mean.reshape(batch, robots, horizon).transpose(0, 2, 1) + self.noise * noise)
        ctrl = ctrl.reshape(batch, robots, horizon).transpose(0, 2, 1)
        nxt = nxt.reshape(batch, robots, horizon).transpose(0, 2, 1)
        keep = record != "none"
        expected = self.value(flat_order).reshape(batch, robots).mean(axis=1)
        return EpisodeBatch(
            orderings=order, episode_reward=reward.mean(axis=(1, 2)), n_steps=np.full(batch, horizon, dtype=np.int64),
            active=active if keep else None, controlling=ctrl if keep else None,
            next_active=nxt if keep else None, reward=reward, outcome={"expected_reward": expected})

    def _step_means(self, order: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Mean reward of each step: ``order`` (K, 1, m) or (K, P, m) against ``active`` (K, P, n)."""
        n = self.n_behaviors
        layer_active = np.take_along_axis(active, np.broadcast_to(order, active.shape[:-1] + order.shape[-1:]),
                                          axis=-1)  # (K, P, m)
        rank = np.cumsum(layer_active, axis=-1)
        total = np.zeros(layer_active.shape[:-1])
        behaviors = []
        for k, table in enumerate((self.top_means, self.second_means, self.third_means), start=1):
            is_kth = layer_active & (rank == k)
            exists = is_kth.any(axis=-1)
            layer = np.argmax(is_kth, axis=-1)
            behavior = np.take_along_axis(np.broadcast_to(order, layer_active.shape), layer[..., None], axis=-1)[..., 0]
            total += np.where(exists, table[layer, behavior], 0.0)
            behaviors.append(np.where(exists, behavior, n))
        total += self.interaction[behaviors[0], behaviors[1], behaviors[2]]
        return np.where(behaviors[0] == n, self.idle_reward, total)

    # ------------------------------------------------------------------ exact values
    def value(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T = E[r_t]`` (4) of each ordering ``(K, m)`` (or one ``(m,)``): the sum over
        the events "these are the highest active layers" (module docstring)."""
        order = self._as_orderings(orderings)
        count, m = order.shape
        n = self.n_behaviors
        q = self.activation_probs[order]  # (K, m)
        miss = 1.0 - q
        above = np.concatenate([np.ones((count, 1)), np.cumprod(miss, axis=1)], axis=1)  # Π_{l<i}, (K, m+1)
        below = np.concatenate([np.cumprod(miss[:, ::-1], axis=1)[:, ::-1], np.ones((count, 1))], axis=1)  # Π_{l>=i}
        A, B, C, H = self.top_means, self.second_means, self.third_means, self.interaction
        nobody = np.full(count, n)
        total = self.idle_reward * above[:, m]
        for i1 in range(m):
            b1 = order[:, i1]
            p1 = above[:, i1] * q[:, i1]
            total += p1 * below[:, i1 + 1] * (A[i1, b1] + H[b1, nobody, nobody])
            gap2 = np.ones(count)  # Π_{i1<l<i2} (1 - q_l)
            for i2 in range(i1 + 1, m):
                b2 = order[:, i2]
                p2 = p1 * gap2 * q[:, i2]
                total += p2 * below[:, i2 + 1] * (A[i1, b1] + B[i2, b2] + H[b1, b2, nobody])
                gap3 = np.ones(count)
                for i3 in range(i2 + 1, m):
                    b3 = order[:, i3]
                    total += p2 * gap3 * q[:, i3] * (A[i1, b1] + B[i2, b2] + C[i3, b3] + H[b1, b2, b3])
                    gap3 = gap3 * miss[:, i3]
                gap2 = gap2 * miss[:, i2]
        return total

    def value_by_patterns(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T`` as the sum over all ``2^n`` activation patterns (``n <= 16``): a
        cross-check of :meth:`value` through the same step means as :meth:`run`."""
        order = self._as_orderings(orderings)
        n = self.n_behaviors
        if n > MAX_PATTERN_BEHAVIORS:
            raise ValueError(f"the pattern sum has 2^{n} patterns; at most n = {MAX_PATTERN_BEHAVIORS}")
        bits = ((np.arange(1 << n)[:, None] >> np.arange(n)) & 1).astype(bool)
        probs = np.prod(np.where(bits, self.activation_probs, 1 - self.activation_probs), axis=1)
        means = self._step_means(order[:, None, :], np.broadcast_to(bits, (order.shape[0],) + bits.shape))
        return means @ probs

    def config(self) -> dict[str, Any]:
        return {**super().config(), "shape": "higher-order"}


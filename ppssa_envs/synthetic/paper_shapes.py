"""A synthetic PPSSA task family with exact values: ``task="synthetic"`` in the meta-environment.

The paper checks its methods on "a synthetic abstract problem" it never defines (§III). This is
one (``docs/synthetic.md``). An **instance** is drawn from ``instance_seed``: ``n`` behaviours,
each with its own activation probability ``p_j``, and a table of mean rewards. Every step of an
episode, independently:

1. every behaviour ``j`` is active with probability ``p_j`` (independently; or, with
   ``correlation > 0``, through a binary latent factor, below), whether or not it is in ``T``;
2. arbitration as in every PPSSA (:func:`ppssa_envs.core.ppssa.arbitrate`): the highest active layer
   of ``T`` controls, the next active layer below it is "next active";
3. the reward is the mean of the situation plus Gaussian noise ``N(0, noise²)``:

   * ``shape="zo"`` (a zero-order world): ``mu[i, T(i)]`` when layer ``i`` controls — what the
     reward depends on is the controlling behaviour and its layer, ZO's representation (6);
   * ``shape="fo"`` (a first-order world): ``mu[T(c), T(q) + 1]`` when layer ``c`` controls and
     layer ``q`` is next active, ``mu[T(c), 0]`` when nobody is next — FO's representation (16),
     (19);
   * ``idle_reward`` (default 0) when no layer of ``T`` is active.

Mean tables are drawn i.i.d. ``N(0, reward_scale²)``: ``(n, n)`` for ZO (row = layer), ``(n, n+1)``
for FO (column 0 = nobody next). ``p_j ~ U(p_low, p_high)``. The episode reward is the mean over
``horizon`` steps and ``robots`` robots (each robot draws its own activations: independent
copies), so ``E[episode reward] = V_T`` (4). Episode randomness is a function of the episode seed
only (counter-based SplitMix64, as in the lifting task): the same seed under two orderings is the
same activations and noise — common random numbers.

**Correlated activations** (``correlation = c`` in [0, 1]): each step (and robot) draws a latent
factor ``F ∈ {0, 1}`` with ``P(F = 1) = 1/2``, and given ``F`` the behaviours are independent with
``p_j(F) = p_j + (2F - 1) · sqrt(c) · λ_j · min(p_j, 1 - p_j)``, ``λ_j = ±1`` drawn per instance
(the loadings). The marginals stay ``p_j``; ``Cov(a_j, a_k) = c λ_j λ_k m_j m_k`` with
``m_j = min(p_j, 1-p_j)``, so two behaviours with ``p = 1/2`` have correlation ``±c`` (never more
in absolute value). The activation law is thus a mixture of independent ("product") laws: one
component without correlation, two with.

**Exact values.** For a product law, layer ``i`` controls with probability
``p_{T(i)} Π_{q<i} (1 - p_{T(q)})``; layer ``c`` controls with ``q`` next with probability
``p_{T(c)} Π_{c<l<q} (1 - p_{T(l)}) p_{T(q)} Π_{l<c} (1 - p_{T(l)})``; a mixture averages the
components. :meth:`SyntheticTask.value` evaluates ``V_T`` of any batch of orderings in
``O(m · n)`` each, and :meth:`SyntheticTask.value_by_patterns` the same as an exact sum over all
``2^n`` activation patterns (``n <= 16``; a cross-check).

**The exact best ordering** (:meth:`SyntheticTask.best`): both values split into per-layer terms
that depend only on the *set* ``S`` of behaviours placed above, not on their order:

* ZO: placing ``j`` below ``S`` earns ``mu[|S|, j] · p_j · Π_{q∈S} (1 - p_q)``;
* FO: ``c`` controls with ``j`` next exactly when ``c`` is the only active behaviour of ``S`` and
  ``j`` is active, so placing ``j`` earns ``p_j Σ_{c∈S} mu[c, j+1] p_c Π_{q∈S\\{c}} (1 - p_q)``; the
  final set ``F`` adds ``Σ_{c∈F} mu[c, 0] p_c Π_{F\\{c}} (1 - p_q)`` and ``idle · Π_F (1 - p_q)``

(per mixture component, then averaged). So dynamic programming over the placed sets
(:func:`ppssa_envs.core.subset_dp.subset_dp`) is exact: ``Σ_k C(n, k) · n`` moves, about
``2^n · n`` for ``m = n`` — 4·10^4 for ``n = 12``, 2·10^7 for ``n = 20`` (a second or two here),
against 4.8·10^8 orderings for 12! and 2.4·10^18 for 20!. The per-set quantities
(``Π (1 - p)``, and for FO ``Σ_c mu[c, ·] p_c Π_{S\\{c}} (1 - p)``) are carried from each set to
the sets one larger, so nothing is recomputed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ppssa_envs.core.seeding import episode_uniforms  # counter-based SplitMix64: per-episode streams
from ppssa_envs.core.subset_dp import subset_dp
from ppssa_envs.core.validation import check_int, check_number
from ppssa_envs.core.orderings import n_orderings
from ppssa_envs.core.ppssa import NO_LAYER, arbitrate
from ppssa_envs.core.task import EpisodeBatch, OutcomeField, Task

__all__ = ["SHAPES", "SyntheticInstance", "SyntheticTask", "instance_sizes"]

SHAPES = ("zo", "fo")
#: the largest n for which value_by_patterns / pattern_distribution enumerate 2^n patterns
MAX_PATTERN_BEHAVIORS = 16
#: the largest n for which best() runs the exact DP (2^n sets)
MAX_EXACT_BEHAVIORS = 20


@dataclass(frozen=True)
class SyntheticInstance:
    """One drawn instance: activation law and mean rewards.

    Attributes:
        activation_probs: (n,) marginal activation probability ``p_j``.
        weights, component_probs: the activation law as a mixture of product laws: component
            ``k`` has weight ``weights[k]`` and activation probabilities ``component_probs[k]``.
        loadings: (n,) ``λ_j = ±1``, the latent factor's sign per behaviour.
        means: ``(n, n)`` ``mu[layer, behaviour]`` (ZO) or ``(n, n + 1)`` ``mu[controlling, next+1]``
            with column 0 = nobody next (FO).
    """

    shape: str
    activation_probs: np.ndarray
    weights: np.ndarray
    component_probs: np.ndarray
    loadings: np.ndarray
    means: np.ndarray
    idle_reward: float



def instance_sizes(n_behaviors: Any, n_layers: Any, instance_seed: Any) -> tuple[int, int, int]:
    """``(n, m, instance_seed)`` of a synthetic instance, checked in the words every synthetic
    shape uses (``m`` defaults to ``n``)."""
    n = check_int("n_behaviors", n_behaviors, 1)
    if n_layers is not None:
        check_int(f"n_layers (m <= n_behaviors = {n})", n_layers, 1, n)
    return n, n if n_layers is None else int(n_layers), check_int("instance_seed", instance_seed, 0)


class SyntheticTask(Task):
    """The synthetic task (module docstring) as a meta-environment task.

    Its reward is not declared a function of the controlling-behaviour sequence
    (``controlling_sequence_reward`` False): the mean table is indexed by layer positions, and the
    first-order shape's also by the next-active layer.

    Args:
        n_behaviors: ``n >= 1`` (2 to 20 and more; exact optimum for ``n <= 20``).
        n_layers: default ``m`` of :meth:`best` (``1 <= m <= n``; default ``n``). Through
            ``gymnasium.make`` the env's own ``n_layers`` sets the orderings' length, and
            :meth:`run` accepts any ``m <= n``.
        instance_seed: seed that draws the instance (probabilities, loadings, mean table).
        shape: ``"zo"`` or ``"fo"`` (what the reward depends on).
        noise: standard deviation ``>= 0`` of the per-step Gaussian noise.
        p_low, p_high: range of the drawn activation probabilities (``0 <= p_low <= p_high <= 1``).
        activation_probs: the ``n`` probabilities themselves, instead of drawing them.
        correlation: ``c`` in [0, 1], the latent factor's strength (0: independent).
        means: the mean table itself, instead of drawing it.
        reward_scale: standard deviation of the drawn means.
        idle_reward: mean reward of a step in which no layer is active.
        horizon: steps per episode; robots: robots per episode (independent copies).
    """

    name = "synthetic"

    def __init__(self, n_behaviors: int = 5, n_layers: int | None = None, instance_seed: int = 0,
                 shape: str = "zo", noise: float = 0.5, p_low: float = 0.1, p_high: float = 0.6,
                 activation_probs: Any = None, correlation: float = 0.0, means: Any = None,
                 reward_scale: float = 1.0, idle_reward: float = 0.0, horizon: int = 20,
                 robots: int = 1) -> None:
        self.n_behaviors, self.n_layers, self.instance_seed = instance_sizes(n_behaviors, n_layers, instance_seed)
        n = self.n_behaviors
        if shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
        self.shape = shape
        self.noise = check_number("noise (a standard deviation)", noise, 0.0)
        self.p_low = check_number("p_low (a probability)", p_low, 0.0, 1.0)
        self.p_high = check_number("p_high (a probability)", p_high, 0.0, 1.0)
        if self.p_low > self.p_high:
            raise ValueError(f"p_low must be <= p_high, got p_low={p_low!r} > p_high={p_high!r}")
        self.correlation = check_number("correlation", correlation, 0.0, 1.0)
        self.reward_scale = check_number("reward_scale", reward_scale, 0.0)
        self.idle_reward = check_number("idle_reward", idle_reward)
        self.horizon = check_int("horizon", horizon, 1)
        self.n_robots = check_int("robots", robots, 1)
        self.behavior_names = tuple(f"b{j}" for j in range(n))

        rng = np.random.default_rng(self.instance_seed)
        drawn_p = rng.uniform(self.p_low, self.p_high, size=n)  # drawn first: same p for both shapes
        loadings = np.where(rng.random(n) < 0.5, -1.0, 1.0)
        mean_shape = (n, n) if shape == "zo" else (n, n + 1)
        drawn_means = self.reward_scale * rng.standard_normal(mean_shape)
        if activation_probs is not None:
            probs = np.asarray(activation_probs, dtype=np.float64)
            if probs.shape != (n,):
                raise ValueError(f"activation_probs must have shape ({n},), got {probs.shape}")
            if not np.isfinite(probs).all() or (probs < 0).any() or (probs > 1).any():
                raise ValueError(f"activation_probs must be probabilities in [0, 1], got {probs.tolist()}")
        else:
            probs = drawn_p
        if means is not None:
            table = np.asarray(means, dtype=np.float64)
            if table.shape != mean_shape:
                raise ValueError(f"means must have shape {mean_shape} for shape={shape!r}, got {table.shape}")
            if not np.isfinite(table).all():
                raise ValueError("means must be finite")
        else:
            table = drawn_means
        if self.correlation > 0:
            swing = math.sqrt(self.correlation) * loadings * np.minimum(probs, 1 - probs)
            components = np.clip(np.stack([probs - swing, probs + swing]), 0.0, 1.0)
            weights = np.array([0.5, 0.5])
        else:
            components, weights = probs[None, :].copy(), np.ones(1)
        for array in (probs, components, weights, loadings, table):
            array.setflags(write=False)
        self.instance = SyntheticInstance(shape=shape, activation_probs=probs, weights=weights,
                                          component_probs=components, loadings=loadings, means=table,
                                          idle_reward=self.idle_reward)

    # ------------------------------------------------------------------ Task interface
    def outcome_schema(self) -> dict[str, OutcomeField]:
        return {"expected_reward": OutcomeField(np.float64, (), "the ordering's true value (mean over robots)")}

    def config(self) -> dict[str, Any]:
        return {"task": self.name, "n_behaviors": self.n_behaviors, "n_layers": self.n_layers,
                "instance_seed": self.instance_seed, "shape": self.shape, "noise": self.noise,
                "p_low": self.p_low, "p_high": self.p_high,
                "activation_probs": self.instance.activation_probs.tolist(),
                "correlation": self.correlation, "reward_scale": self.reward_scale,
                "idle_reward": self.idle_reward, "horizon": self.horizon, "robots": self.n_robots}

    def _orderings(self, orderings: Any, batch: int) -> np.ndarray:
        """Orderings as ``(batch, robots, m)``, validated."""
        array = np.asarray(orderings)
        if array.ndim == 1:
            array = np.broadcast_to(array, (batch, self.n_robots, array.shape[0]))
        elif array.ndim == 2:
            array = np.broadcast_to(array[:, None, :], (array.shape[0], self.n_robots, array.shape[1]))
        if array.ndim != 3 or array.shape[:2] != (batch, self.n_robots):
            raise ValueError(f"orderings must be (m,), ({batch}, m) or ({batch}, {self.n_robots}, m), "
                             f"got shape {np.shape(orderings)}")
        return self._checked(array)

    def _checked(self, array: np.ndarray) -> np.ndarray:
        """``array`` (..., m) of orderings, checked: integers, in range, no repeats, 1 <= m <= n."""
        if not np.issubdtype(array.dtype, np.integer):
            raise ValueError("orderings must hold integer behaviour indices")
        m = array.shape[-1]
        if not 1 <= m <= self.n_behaviors:
            raise ValueError(f"orderings must have 1 to {self.n_behaviors} layers, got {m}")
        if (array < 0).any() or (array >= self.n_behaviors).any():
            raise ValueError(f"behaviour indices must be in [0, {self.n_behaviors})")
        ordered = np.sort(array, axis=-1)
        if (ordered[..., 1:] == ordered[..., :-1]).any():
            raise ValueError("an ordering repeats a behaviour: every layer must hold a different one")
        return array.astype(np.int64)

    def run(self, orderings: Any, seeds: Any, record: str = "trace") -> EpisodeBatch:
        """Run episode ``b`` under ``orderings[b]`` from ``seeds[b]`` (all at once, batch-first)."""
        if record not in ("full", "trace", "none"):
            raise ValueError(f"record must be 'full', 'trace' or 'none', got {record!r}")
        seeds = np.atleast_1d(np.asarray(seeds))
        if seeds.ndim != 1 or seeds.size == 0 or not np.issubdtype(seeds.dtype, np.integer) or (seeds < 0).any():
            raise ValueError(f"episode seeds must be a non-empty 1-d array of non-negative integers, got {seeds!r}")
        batch, horizon, robots, n = seeds.size, self.horizon, self.n_robots, self.n_behaviors
        order = self._orderings(orderings, batch)  # (B, R, m)
        active, noise = self._draw(seeds.astype(np.uint64))  # (B, H, R, n), (B, H, R)
        # arbitration per (episode, robot): fold robots into the batch axis
        act = active.transpose(0, 2, 1, 3).reshape(batch * robots, horizon, n)
        ctrl, nxt = arbitrate(act, order.reshape(batch * robots, -1))
        ctrl = ctrl.reshape(batch, robots, horizon).transpose(0, 2, 1)
        nxt = nxt.reshape(batch, robots, horizon).transpose(0, 2, 1)
        mean = self._step_means(order, ctrl, nxt)
        reward = mean + self.noise * noise
        episode_reward = reward.mean(axis=(1, 2))
        keep = record != "none"
        expected = self.value(order.reshape(batch * robots, -1)).reshape(batch, robots).mean(axis=1)
        return EpisodeBatch(
            orderings=order, episode_reward=episode_reward,
            n_steps=np.full(batch, horizon, dtype=np.int64),
            active=active if keep else None, controlling=ctrl if keep else None,
            next_active=nxt if keep else None, reward=reward,
            outcome={"expected_reward": expected},
        )

    def _draw(self, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        batch, horizon, robots, n = seeds.size, self.horizon, self.n_robots, self.n_behaviors
        cells = horizon * robots
        draws = episode_uniforms(seeds, cells * (n + 3)).reshape(batch, horizon, robots, n + 3)
        inst = self.instance
        if inst.weights.size == 1:
            probs = inst.component_probs[0]
        else:
            factor = (draws[..., n] < 0.5).astype(np.int64)  # F = 1 with probability 1/2
            probs = inst.component_probs[factor]  # (B, H, R, n)
        active = draws[..., :n] < probs
        # Box-Muller from two more uniforms per cell
        radius = np.sqrt(-2.0 * np.log1p(-draws[..., n + 1]))
        noise = radius * np.cos(2.0 * np.pi * draws[..., n + 2])
        return active, noise

    def _step_means(self, order: np.ndarray, ctrl: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """Mean reward of every step (B, H, R) given the layers."""
        means = self.instance.means
        per_step = np.broadcast_to(order[:, None, :, :], ctrl.shape + (order.shape[2],))
        top = np.take_along_axis(per_step, np.maximum(ctrl, 0)[..., None], axis=-1)[..., 0]
        if self.shape == "zo":
            value = means[np.maximum(ctrl, 0), top]
        else:
            below = np.take_along_axis(per_step, np.maximum(nxt, 0)[..., None], axis=-1)[..., 0]
            value = means[top, np.where(nxt >= 0, below + 1, 0)]
        return np.where(ctrl == NO_LAYER, self.idle_reward, value)

    # ------------------------------------------------------------------ exact values
    def _as_orderings(self, orderings: Any) -> np.ndarray:
        array = np.atleast_2d(np.asarray(orderings))
        if array.ndim != 2:
            raise ValueError(f"orderings must be (m,) or (K, m), got shape {np.shape(orderings)}")
        return self._checked(array)

    def value(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T = E[r_t]`` (4) of each ordering ``(K, m)`` (or one ``(m,)``): closed form."""
        order = self._as_orderings(orderings)
        inst = self.instance
        w, probs, mu = inst.weights, inst.component_probs, inst.means  # (C,), (C, n)
        count, m = order.shape
        survive = np.ones((count, w.size))
        total = np.zeros(count)
        if self.shape == "fo":
            sole = np.zeros((count, w.size, self.n_behaviors + 1))  # Σ_c mu[c,:] P(c sole active so far)
        rows = np.arange(count)
        for layer in range(m):
            j = order[:, layer]
            pj = probs[:, j].T  # (K, C)
            if self.shape == "zo":
                total += mu[layer, j] * ((survive * pj) @ w)
            else:
                total += (sole[rows, :, j + 1] * pj) @ w
                sole = (1 - pj)[..., None] * sole + (pj * survive)[..., None] * mu[j][:, None, :]
            survive = survive * (1 - pj)
        if self.shape == "fo":
            total += sole[:, :, 0] @ w
        return total + self.idle_reward * (survive @ w)

    def layer_probabilities(self, ordering: Any) -> np.ndarray:
        """``P(L_i controls)`` of each layer of one ordering (paper (7)); sums to 1 - P(none)."""
        order = self._as_orderings(ordering)[0]
        inst = self.instance
        survive = np.ones(inst.weights.size)
        result = np.zeros(order.size)
        for layer, j in enumerate(order):
            pj = inst.component_probs[:, j]
            result[layer] = (survive * pj) @ inst.weights
            survive = survive * (1 - pj)
        return result

    def pattern_distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """Every activation pattern ``(2^n, n)`` bool and its exact probability (``n <= 16``)."""
        n = self.n_behaviors
        if n > MAX_PATTERN_BEHAVIORS:
            raise ValueError(f"the pattern distribution has 2^{n} patterns; at most n = {MAX_PATTERN_BEHAVIORS}")
        bits = ((np.arange(1 << n)[:, None] >> np.arange(n)) & 1).astype(bool)
        inst = self.instance
        probs = np.zeros(1 << n)
        for weight, p in zip(inst.weights, inst.component_probs):
            probs += weight * np.prod(np.where(bits, p, 1 - p), axis=1)
        return bits, probs

    def value_by_patterns(self, orderings: Any) -> np.ndarray:
        """Exact ``V_T`` as the sum over all ``2^n`` activation patterns (``n <= 16``): a
        cross-check of :meth:`value` through :func:`~ppssa_envs.core.ppssa.arbitrate`."""
        order = self._as_orderings(orderings)
        bits, probs = self.pattern_distribution()
        ctrl, nxt = arbitrate(np.broadcast_to(bits, (order.shape[0],) + bits.shape), order)
        mean = self._step_means(order[:, None, :], ctrl[:, :, None], nxt[:, :, None])[:, :, 0]
        return mean @ probs

    def best(self, n_layers: int | None = None) -> tuple[tuple[int, ...], float]:
        """The exact best ordering of ``m`` layers and its value, by DP over placed sets."""
        m = self.n_layers if n_layers is None else n_layers
        n_orderings(self.n_behaviors, m)  # validates m
        if self.n_behaviors > MAX_EXACT_BEHAVIORS:
            raise ValueError(f"the exact optimum needs 2^n sets; at most n = {MAX_EXACT_BEHAVIORS}")
        return self._best(int(m))

    @cached_property
    def _cache(self) -> dict[int, tuple[tuple[int, ...], float]]:
        return {}

    def _best(self, m: int) -> tuple[tuple[int, ...], float]:
        if m in self._cache:
            return self._cache[m]

        inst = self.instance
        w, probs, mu = inst.weights, inst.component_probs, inst.means
        zo = self.shape == "zo"
        state: dict[str, np.ndarray] = {}

        def advance(parent, added):
            if parent is None:
                state["survive"] = np.ones((1, w.size))
                if not zo:
                    state["sole"] = np.zeros((1, w.size, self.n_behaviors + 1))
                return
            pb = probs[:, added].T  # (L, C)
            survive = state["survive"][parent]
            if not zo:
                state["sole"] = ((1 - pb)[..., None] * state["sole"][parent]
                                 + (pb * survive)[..., None] * mu[added][:, None, :])
            state["survive"] = survive * (1 - pb)

        def gains(k, subsets, parent, added):
            advance(parent, added)
            if zo:
                return mu[k] * (state["survive"] @ (w[:, None] * probs))
            return np.einsum("lcj,c,cj->lj", state["sole"][:, :, 1:], w, probs)

        def terminal(subsets, parent, added):
            advance(parent, added)
            end = self.idle_reward * (state["survive"] @ w)
            return end if zo else end + state["sole"][:, :, 0] @ w

        ordering, _ = subset_dp(self.n_behaviors, m, gains, terminal)
        result = (ordering, float(self.value(np.array([ordering]))[0]))
        self._cache[m] = result
        return result

    def random_value(self, n_layers: int | None = None, samples: int = 4096, seed: int = 0) -> float:
        """Mean exact value of uniformly random orderings (a Monte-Carlo mean over orderings)."""
        m = self.n_layers if n_layers is None else n_layers
        rng = np.random.default_rng(seed)
        orders = np.argsort(rng.random((samples, self.n_behaviors)), axis=1)[:, :m]
        return float(self.value(orders).mean())

"""The statistics the benchmarks report: Student-t intervals, paired differences, the top class.

The top equivalence class (``docs/design.md`` §3): with every ordering evaluated on the same
episodes, an ordering is in it when the 95% interval of its paired per-episode difference to the
best ordering contains 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["CONFIDENCE", "t_critical", "mean_ci", "mean_and_ci", "paired_difference", "top_equivalence_class"]

CONFIDENCE = 0.95


def t_critical(dof: int, confidence: float = CONFIDENCE) -> float:
    """Two-sided Student-t critical value with ``dof`` degrees of freedom."""
    if dof < 1:
        raise ValueError(f"a confidence interval needs at least 2 samples (dof >= 1), got dof={dof}")
    from scipy.special import stdtrit  # here, not at import: scipy.stats alone takes about 1 s to import

    q = 0.5 + confidence / 2
    return float(stdtrit(dof, q))  # scipy.stats.t.ppf(q, dof) is this very call (t_gen._ppf), a second later


def mean_ci(samples: np.ndarray, axis: int = -1, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """Mean along ``axis`` and the half-width of its Student-t confidence interval."""
    samples = np.asarray(samples, dtype=np.float64)
    n = samples.shape[axis]
    mean = samples.mean(axis=axis)
    if n < 2:
        return mean, np.full_like(mean, np.inf)
    sem = samples.std(axis=axis, ddof=1) / math.sqrt(n)
    return mean, t_critical(n - 1, confidence) * sem


def mean_and_ci(samples: np.ndarray) -> dict[str, float]:
    """``{"mean", "ci95"}`` of 1-d samples (ci95 = NaN for a single sample)."""
    samples = np.asarray(samples, dtype=float)
    mean, half = mean_ci(samples) if samples.size > 1 else (samples.mean(), np.nan)
    return {"mean": float(mean), "ci95": float(half)}


def paired_difference(a: np.ndarray, b: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Mean of the per-episode difference ``a - b`` and its confidence half-width."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two 1-d arrays of equal length, got {a.shape} and {b.shape}")
    mean, half = mean_ci(a - b, confidence=confidence)
    return float(mean), float(half)


def top_equivalence_class(rewards: np.ndarray, confidence: float = CONFIDENCE) -> dict[str, Any]:
    """The top equivalence class of a ``(n_orderings, n_episodes)`` per-episode rewards matrix.

    Row ``i`` holds ordering ``i``'s reward on each of the common episodes. The best row is the
    one with the highest mean (lowest index on ties). Row ``i`` is in the class when the
    confidence interval of the mean of ``rewards[i] - rewards[best]`` contains 0; a row equal to
    the best's is in (its difference is exactly 0).

    Returns a dict: ``best`` (int), ``mask`` (bool, per row), ``diff`` (mean paired difference
    to the best, <= 0), ``diff_ci`` (its half-width).
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    if rewards.ndim != 2 or rewards.shape[0] < 1 or rewards.shape[1] < 2:
        raise ValueError(
            f"rewards must be (n_orderings >= 1, n_episodes >= 2), got shape {rewards.shape}"
        )
    if not np.isfinite(rewards).all():
        raise ValueError("rewards contain NaN or infinite values")
    means = rewards.mean(axis=1)
    best = int(np.argmax(means))
    differences = rewards - rewards[best]
    diff, diff_ci = mean_ci(differences, axis=1, confidence=confidence)
    identical = (differences == 0).all(axis=1)
    diff = np.where(identical, 0.0, diff)
    diff_ci = np.where(identical, 0.0, diff_ci)
    mask = identical | (np.abs(diff) <= diff_ci)
    return {"best": best, "mask": mask, "diff": diff, "diff_ci": diff_ci}

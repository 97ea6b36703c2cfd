"""The argument checks every public entry point shares: one place, one wording.

Each check returns the value converted to a plain Python type, or raises ``ValueError`` naming
the argument, the bad value and what was expected. ``bool`` is never accepted as a number
(``True`` is an ``int`` to Python, but never what a caller meant by a count or a rate).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["is_integer", "is_number", "check_int", "check_number", "check_choice", "check_seed",
           "SEED_MAX", "EPISODE_SEED_MAX"]

#: seeds and episode seeds are integers in ``[0, SEED_MAX]`` everywhere (what numpy's generators
#: and the per-episode SplitMix64 streams accept without wrapping)
SEED_MAX = 2**63 - 1
#: an episode seed names one episode (per-episode SplitMix64 streams take any 64-bit value)
EPISODE_SEED_MAX = 2**64 - 1


def is_integer(value: Any) -> bool:
    """An int or numpy integer, not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_number(value: Any) -> bool:
    """A real int/float/numpy number, not a bool (and not complex)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer in ``[minimum, maximum]`` (either bound optional)."""
    if not is_integer(value) or (minimum is not None and value < minimum) or (
            maximum is not None and value > maximum):
        low = "-inf" if minimum is None else str(minimum)
        high = "inf" if maximum is None else str(maximum)
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_number(name: str, value: Any, low: float | None = None, high: float | None = None, *,
                 low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number in the interval given by ``low`` / ``high`` (closed unless ``*_open``)."""
    ok = is_number(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        left = "(" if low_open or low is None else "["
        right = ")" if high_open or high is None else "]"
        interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
        raise ValueError(f"{name} must be a finite number in {interval}, got {value!r}")
    return float(value)


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> Any:
    """One of ``choices`` (compared with ``==`` after a type check against the choices' types)."""
    if not any(type(value) is type(c) and value == c for c in choices):
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_seed(name: str, value: Any, allow_none: bool = True) -> int | None:
    """A seed: ``None`` (when allowed) or an integer in ``[0, SEED_MAX]``."""
    if value is None and allow_none:
        return None
    return check_int(name, value, 0, SEED_MAX)

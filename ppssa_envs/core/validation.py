"""The argument checks every public entry point shares: one place, one wording.

Each check returns the value converted to a plain Python type, or raises ``ValueError`` naming
the argument, the bad value and what was expected: one error type for one kind of mistake,
wherever it is made. Nothing is coerced: ``bool`` is never a number (``True`` is an ``int`` to
Python, but never what a caller meant by a count or a rate), a float is never a count (``5.7``
behaviours is refused, not truncated to 5; so is ``5.0``), a string is never a number (``"3"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["is_integer", "is_number", "check_int", "check_number", "check_choice", "check_seed", "check_bool",
           "check_seeds", "check_type", "check_array", "ArgumentError", "SEED_MAX", "EPISODE_SEED_MAX"]

#: seeds and episode seeds are integers in ``[0, SEED_MAX]`` everywhere (what numpy's generators
#: and the per-episode SplitMix64 streams accept without wrapping)
SEED_MAX = 2**63 - 1
#: an episode seed names one episode (per-episode SplitMix64 streams take any 64-bit value)
EPISODE_SEED_MAX = 2**64 - 1


class ArgumentError(TypeError, ValueError):
    """An argument of the wrong type (a dict for a params object, ``1`` for a flag) or an unknown
    keyword argument. Both a ``TypeError`` (Python's convention for these) and a ``ValueError``
    (this project's for every bad argument), so the same mistake is caught by the same ``except``
    wherever it is made."""


def is_integer(value: Any) -> bool:
    """An int or numpy integer, not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_number(value: Any) -> bool:
    """A real int/float/numpy number, not a bool (and not complex)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _int_range(minimum: int | None, maximum: int | None) -> str:
    if minimum is None and maximum is None:
        return "an integer"
    if maximum is None:
        return f"an integer >= {minimum}"
    if minimum is None:
        return f"an integer <= {maximum}"
    return f"an integer in [{minimum}, {maximum}]"


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer in ``[minimum, maximum]`` (either bound optional)."""
    if not is_integer(value) or (minimum is not None and value < minimum) or (
            maximum is not None and value > maximum):
        raise ValueError(f"{name} must be {_int_range(minimum, maximum)}, got {value!r}")
    return int(value)


def check_bool(name: str, value: Any) -> bool:
    """``True`` or ``False`` (a Python or numpy bool; ``0``/``1`` and strings are refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ArgumentError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_type(name: str, value: Any, expected: type | tuple[type, ...], what: str | None = None) -> Any:
    """An instance of ``expected``; otherwise an :class:`ArgumentError` naming the type given."""
    if not isinstance(value, expected):
        wanted = what or (expected.__name__ if isinstance(expected, type) else
                          " or ".join(t.__name__ for t in expected))
        raise ArgumentError(f"{name} must be {wanted}, got {type(value).__name__} {value!r}")
    return value


def check_seeds(name: str, seeds: Any, maximum: int = SEED_MAX) -> np.ndarray:
    """A non-empty 1-d array of integer seeds in ``[0, maximum]``, as ``int64`` (``maximum <=
    SEED_MAX``) or ``uint64``. Checked before any conversion: a seed ``>= 2**63`` is refused
    naming it, never wrapped to a negative one; floats and bools are refused."""
    items = seeds.tolist() if isinstance(seeds, np.ndarray) else seeds
    if is_integer(items):
        items = [items]
    try:
        flat = list(items)
    except TypeError:
        raise ValueError(f"{name} must be a 1-d sequence of integers in [0, {maximum}], got {seeds!r}") from None
    if not flat or any(isinstance(item, (list, tuple)) for item in flat):
        raise ValueError(f"{name} must be a non-empty 1-d sequence of integers in [0, {maximum}], got {seeds!r}")
    for item in flat:
        if not is_integer(item) or not 0 <= item <= maximum:
            raise ValueError(f"{name} must be integers in [0, {maximum}], got {item!r}")
    return np.array([int(item) for item in flat], dtype=np.int64 if maximum <= SEED_MAX else np.uint64)


def check_number(name: str, value: Any, low: float | None = None, high: float | None = None, *,
                 low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number in the interval given by ``low`` / ``high`` (closed unless ``*_open``)."""
    ok = is_number(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        if low is None and high is None:
            wanted = "a finite number"
        elif high is None:
            wanted = f"a finite number {'>' if low_open else '>='} {low}"
        elif low is None:
            wanted = f"a finite number {'<' if high_open else '<='} {high}"
        else:
            wanted = f"a finite number in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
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


def check_array(name: str, value: Any, dtype: Any, shape: Sequence[int | None] | None = None, *,
                minimum: float | None = None, maximum: float | None = None) -> np.ndarray:
    """``value`` as a new array of ``dtype``, without coercion: a bool array only from bools, an
    integer array only from integers (no floats, no bools), a float array from numbers (no bools,
    no strings) and then finite. ``shape`` (``None`` entries match any length), ``minimum`` and
    ``maximum`` (inclusive) are checked too. An empty sequence is an empty array of any kind."""
    dtype = np.dtype(dtype)
    try:
        array = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} is not an array of {dtype}") from None
    kind, wanted = array.dtype.kind, dtype.kind
    fits = {"b": kind == "b", "i": kind in "iu", "u": kind in "iu", "f": kind in "iuf"}.get(wanted, kind == wanted)
    if not fits and not (array.size == 0 and kind in "biuf"):
        raise ValueError(f"{name} must be an array of {dtype}, got one of {array.dtype}")
    if shape is not None and (array.ndim != len(shape) or any(
            want is not None and got != want for got, want in zip(array.shape, shape))):
        expected = tuple("*" if want is None else want for want in shape)
        raise ValueError(f"{name} has shape {array.shape}, expected {expected}")
    if wanted == "f" and not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    if minimum is not None and array.size and array.min() < minimum:
        raise ValueError(f"{name} contains negative entries" if minimum == 0 else
                         f"{name} contains entries below {minimum}")
    if maximum is not None and array.size and array.max() > maximum:
        raise ValueError(f"{name} contains entries above {maximum}")
    try:
        return array.astype(dtype)  # a copy: the caller's array is never shared
    except OverflowError:
        raise ValueError(f"{name} has entries out of the range of {dtype}") from None

"""What an executor runs in a worker and hands back: :func:`call_unit` (one unit, timed, where it
ran), :func:`call_shared` (the same in a process pool's worker, the function and the shared
arguments unpickled once per worker), :class:`UnitResult`; and :func:`usable_cpus`. The
executors are in :mod:`benchmarks.executor`; this module needs nothing beyond the standard library.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

__all__ = ["UnitResult", "call_unit", "call_shared", "one_line", "usable_cpus"]

U = TypeVar("U")


@dataclass(frozen=True)
class UnitResult(Generic[U]):
    """One finished unit: ``value`` (what the unit function returned) or ``error``.

    ``error`` is one line, ``"ExceptionType: message"`` (``None`` when the unit succeeded);
    ``detail`` the traceback or Ray's report; ``worker`` the ``(host, pid)`` that ran it (``None``
    when its worker died); ``seconds`` and ``cpu_seconds`` the wall and CPU time (of the whole
    worker process) the unit took: a CPU share well below 1 means the worker waited for a core.
    """

    unit: U
    value: Any = None
    error: str | None = None
    detail: str | None = None
    worker: tuple[str, int] | None = None
    seconds: float | None = None
    cpu_seconds: float | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text and text[0] else type(error).__name__


def call_unit(function: Callable[..., Any], unit: Any, *common: Any) -> tuple[Any, tuple[str, int], float, float]:
    """Run one unit; return its value, the ``(host, pid)`` that ran it, its wall and CPU seconds."""
    start, cpu = time.perf_counter(), time.process_time()
    value = function(unit, *common)
    return value, (socket.gethostname(), os.getpid()), time.perf_counter() - start, time.process_time() - cpu


_WORKER_SHARED: dict[str, tuple] = {}  # in a pool's worker: the run's (function, common), by token


def call_shared(shared: tuple[str, bytes], unit: Any) -> tuple[Any, tuple[str, int], float, float]:
    """:func:`call_unit` in a process pool's worker, the function and shared arguments
    unpickled once per worker and run (the last run's only)."""
    import pickle

    token, payload = shared
    if token not in _WORKER_SHARED:
        _WORKER_SHARED.clear()
        _WORKER_SHARED[token] = pickle.loads(payload)
    function, common = _WORKER_SHARED[token]
    return call_unit(function, unit, *common)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the platform tells it)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return os.cpu_count() or 1

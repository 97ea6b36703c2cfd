"""Running a benchmark's independent units in this process or as Ray tasks (``--executor``).

A benchmark that runs many independent *units* (learning runs, batches of runs, instances)
plans them, skips those its ledger says are finished, and hands the rest to an executor::

    with make_executor(args.executor, address=args.ray_address, workers=args.ray_workers) as executor:
        for result in executor.run(run_batch, batches, common=(config, oracle), desc="compare"):
            if result.ok:
                record(result.value)          # append rows + ledger line, per finished unit
        report = executor.report()            # workers, wall time, failures: for summary.json

Executors (:data:`EXECUTORS`):

* ``"local"`` (:class:`LocalExecutor`): the units run one after another in this process, in the
  order given; no dependency beyond the project's.
* ``"ray"`` (:class:`RayExecutor`): every unit is one Ray task (``num_cpus=1``), at most
  ``workers`` at a time. With no address (and no ``RAY_ADDRESS`` in the environment) a local Ray
  instance of ``workers`` CPUs (default: this machine's CPUs) is started for the ``with`` block
  and shut down after it; with ``address`` (``"auto"``, ``"HOST:6379"`` or ``"ray://HOST:10001"``,
  default ``RAY_ADDRESS``) the driver joins that cluster and only disconnects from it at the end.
  If this process already called ``ray.init``, that instance is used and left running. Ray is an
  optional extra (``pip install -e .[ray]``); without it a :class:`RayMissingError` says so.
  Ray's own output is kept quiet: ``log_to_driver=False`` (workers' prints and logs stay in
  Ray's session logs, ``/tmp/ray/session_latest/logs``), no dashboard, driver logging at
  WARNING; the raylet still prints a line when a worker dies.

**Results and order.** :meth:`Executor.run` yields one :class:`UnitResult` per unit *as units
finish* (completion order: with Ray, not the order given), so the caller can write each one
before the next arrives; it must write its final files in a fixed order (sorted by unit key),
which makes them byte-identical whichever executor ran the units and in whichever order they
finished. That holds only if a unit's output is a function of its own arguments: seeds and
options passed in, no global random state, no dependence on which process ran it or which units
ran before it in the same process (Ray reuses worker processes). The project's units meet this:
every learner and episode is seeded from the unit's own seed index
(:func:`ppssa_learners.common.loop.episode_seed_table`, :func:`benchmarks.compare.learner_seed`), and
torch runs single-threaded (:mod:`ppssa_learners.baselines.sb3_baselines`), as it does in Ray's workers.

**Failures.** A unit that raises is reported as failed (``result.error`` names the exception,
``result.detail`` has the traceback); it is not retried, because it would raise again. A unit
whose worker process dies (killed, out of memory, a crash, a lost node) is resubmitted up to
``max_retries`` times (Ray's task retries) and reported as failed when they run out. Either way
the other units go on and their results are delivered: only the failed unit is lost, and a
benchmark with a ledger redoes just that one on ``--resume``. :func:`raise_for_failures` turns
the failures into one :class:`UnitsFailedError` naming every failed unit. ``KeyboardInterrupt``
is not a unit failure: it stops the run (Ray tasks still pending are cancelled); results
already yielded stay with the caller.

**Code on the workers.** Ray pickles the unit function by reference (module and name), so every
worker imports the project itself: a local Ray instance inherits this process's environment
(``PYTHONPATH`` included), a cluster's nodes need the same checkout installed (``pip install -e
.[ray]`` on each) — or a mismatch in code silently breaks the identical-results guarantee.

**Batches.** Units that learn in lockstep batches are cheaper per unit in a big batch (the
simulation is vectorised over it); :func:`balanced_batches` cuts them into as few batches as a size
limit allows, in rounds of one batch per worker, so that the workers finish together.

**Progress and cost.** One tqdm bar over all units (``weight`` per unit, e.g. its episodes)
advances as units finish. :meth:`Executor.report` returns what ran where: the executor, the
address, the worker slots (``workers``), how many distinct worker processes and nodes ran units,
the start-up time and the wall time of the runs, and the counts of finished and failed units.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, TypeVar

from benchmarks.common import BenchmarkError
from benchmarks.units import UnitResult, call_shared, call_unit, one_line, usable_cpus

__all__ = ["EXECUTORS", "RAY_EXTRA", "DEFAULT_MAX_RETRIES", "ExecutorError", "RayMissingError",
           "UnitsFailedError", "UnitResult", "Executor", "LocalExecutor", "ProcessExecutor", "RayExecutor", "usable_cpus",
           "make_executor",
           "require_ray", "resolve_address", "check_reachable", "balanced_batches", "raise_for_failures",
           "add_executor_arguments", "executor_from_args", "workers_from_args"]

EXECUTORS = ("local", "processes", "ray")
RAY_EXTRA = "pip install -e .[ray]"
#: resubmissions of a unit whose worker process died (Ray's ``max_retries``)
DEFAULT_MAX_RETRIES = 2

U = TypeVar("U")


class ExecutorError(BenchmarkError, ValueError):
    """A bad executor option (name, worker count, address)."""


class RayMissingError(BenchmarkError, ImportError):
    """``--executor ray`` without Ray installed."""


class UnitsFailedError(BenchmarkError):
    """Some units failed; ``failures`` holds their :class:`UnitResult`."""

    def __init__(self, message: str, failures: Sequence[UnitResult]) -> None:
        super().__init__(message)
        self.failures = list(failures)


def require_ray():
    """The ``ray`` module, or a :class:`RayMissingError` naming ``pip install -e .[ray]``."""
    try:
        import ray
    except ImportError as error:
        raise RayMissingError(f"--executor ray needs Ray, an optional extra: {RAY_EXTRA} "
                              f"(import failed: {error})") from None
    return ray


def resolve_address(address: str | None) -> str | None:
    """The cluster to join: ``address``, else ``RAY_ADDRESS`` from the environment, else ``None``
    (start a local instance). An empty string counts as not given."""
    if address is not None and not isinstance(address, str):
        raise ExecutorError(f"ray address must be a string such as 'auto' or 'HOST:6379', got {address!r}")
    chosen = (address or os.environ.get("RAY_ADDRESS") or "").strip()
    return chosen or None


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast (:class:`ExecutorError`) when ``HOST:PORT`` / ``ray://HOST:PORT`` does not accept a
    connection: ``ray.init`` would otherwise retry for minutes. Other forms (``"auto"``) are left to Ray."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as error:
        raise ExecutorError(f"cannot reach the Ray cluster at {address!r} (from --ray-address or RAY_ADDRESS): "
                            f"{error.strerror or error}; start one with 'ray start --head' or fix the address") from None


def _check_workers(workers: Any) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ExecutorError(f"workers must be an integer >= 1 (or None for every CPU), got {workers!r}")
    return int(workers)


def _check_retries(max_retries: Any) -> int:
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise ExecutorError(f"max_retries must be an integer >= 0, got {max_retries!r}")
    return int(max_retries)


def _after_retries(count: int) -> str:
    return f"after {count} retr{'y' if count == 1 else 'ies'}"


def _label(unit: Any) -> str:
    """A unit for a message: its ``key`` when it has one; a batch (list or tuple) by its first few."""
    if isinstance(unit, list) or (isinstance(unit, tuple) and any(hasattr(u, "key") for u in unit)):
        shown = ", ".join(_label(u) for u in unit[:3])
        return f"[{shown}{f', ... {len(unit)} in all' if len(unit) > 3 else ''}]"
    key = getattr(unit, "key", None)
    return repr(unit) if key is None else repr(key)


def raise_for_failures(results: Sequence[UnitResult], what: str = "units", resumable: bool = False) -> None:
    """Raise one :class:`UnitsFailedError` naming every failed unit (none failed: return).

    ``resumable``: the command has a ledger and ``--resume`` (the message then says so)."""
    failures = [r for r in results if not r.ok]
    if not failures:
        return
    shown = "; ".join(f"{_label(r.unit)}: {r.error}" for r in failures[:10])
    more = f"; and {len(failures) - 10} more" if len(failures) > 10 else ""
    after = ("the others were recorded and --resume reruns only the failed ones" if resumable else
             "fix the cause and rerun")
    raise UnitsFailedError(f"{len(failures)} of the {what} failed ({shown}{more}); {after}", failures)


@dataclass
class _Tally:
    units: int = 0
    failed: int = 0
    wall_s: float = 0.0
    unit_s: float = 0.0
    unit_cpu_s: float = 0.0
    workers_seen: set = field(default_factory=set)


class Executor:
    """Runs units with :meth:`run`; a context manager (``with make_executor(...) as e:``).

    Subclasses: :class:`LocalExecutor`, :class:`RayExecutor`.
    """

    name = "base"

    def __init__(self, *, progress: bool = True) -> None:
        self.progress = bool(progress)
        self.startup_s = 0.0
        self._tally = _Tally()

    # ------------------------------------------------------------------ lifetime
    def start(self) -> Executor:
        return self

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self.start()

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ running
    @property
    def workers(self) -> int:
        """How many units can run at the same time."""
        raise NotImplementedError

    def run(self, function: Callable[..., Any], units: Sequence[U], *, common: Sequence[Any] = (),
            weight: Callable[[U], float] | None = None, desc: str = "units",
            bar_unit: str = "unit") -> Iterator[UnitResult[U]]:
        """Call ``function(unit, *common)`` for every unit; yield a :class:`UnitResult` per unit
        as it finishes (see the module docstring for the order and for failures).

        ``function`` must be importable by name (a module-level function) for the Ray executor;
        ``common`` are arguments every unit shares (sent to the workers once); ``weight(unit)``
        is the unit's share of the progress bar (default 1), counted in ``bar_unit``. Closing the
        iterator early (a ``break``, an exception in the caller's loop, ``KeyboardInterrupt``)
        stops the run; so does leaving the executor's ``with`` block.
        """
        units = list(units)
        if not callable(function):
            raise TypeError(f"function must be callable, got {function!r}")
        weights = [1.0 if weight is None else float(weight(u)) for u in units]
        if all(w.is_integer() for w in weights):  # counts (episodes, units): the bar shows integers
            weights = [int(w) for w in weights]
        if any(not w >= 0 for w in weights):
            raise ValueError(f"weight(unit) must be a number >= 0, got {min(weights)!r}")
        return self._stream(function, units, tuple(common), weights, desc, bar_unit)

    def _stream(self, function, units, common, weights, desc, bar_unit):
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(weights), desc=desc, unit=bar_unit, disable=not self.progress, dynamic_ncols=True)
        started = time.perf_counter()
        failed = 0
        try:
            for index, result in self._run(function, units, common):
                self._tally.units += 1
                if result.worker is not None:
                    self._tally.workers_seen.add(result.worker)
                self._tally.unit_s += result.seconds or 0.0
                self._tally.unit_cpu_s += result.cpu_seconds or 0.0
                if not result.ok:
                    failed += 1
                    self._tally.failed += 1
                    bar.set_postfix_str(f"{failed} failed")
                bar.update(weights[index])
                yield result
        finally:
            self._tally.wall_s += time.perf_counter() - started
            bar.close()

    def _run(self, function: Callable[..., Any], units: list[U],
             common: tuple[Any, ...]) -> Iterator[tuple[int, UnitResult[U]]]:
        raise NotImplementedError

    def report(self) -> dict[str, Any]:
        """What ran where, JSON-ready: executor, address, worker slots, distinct worker processes
        and nodes that ran units, start-up and run wall time (s), finished and failed units, and
        the units' summed wall and CPU seconds (``unit_s``, ``unit_cpu_s``: their ratio is the
        share of a core the workers got)."""
        seen = self._tally.workers_seen
        return {"executor": self.name, "address": getattr(self, "address", None), "workers": self.workers,
                "worker_processes": len(seen), "nodes": len({host for host, _ in seen}),
                "startup_s": self.startup_s, "wall_s": self._tally.wall_s,
                "units": self._tally.units, "failed_units": self._tally.failed,
                "unit_s": self._tally.unit_s, "unit_cpu_s": self._tally.unit_cpu_s}


class LocalExecutor(Executor):
    """Units one after another in this process, in the given order (today's behaviour)."""

    name = "local"

    @property
    def workers(self) -> int:
        return 1

    def _run(self, function, units, common):
        for index, unit in enumerate(units):
            start = time.perf_counter()
            try:
                value, worker, seconds, cpu_seconds = call_unit(function, unit, *common)
            except Exception as error:  # a failed unit; KeyboardInterrupt and SystemExit stop the run
                yield index, UnitResult(unit, error=one_line(error), detail=traceback.format_exc(),
                                        worker=(socket.gethostname(), os.getpid()),
                                        seconds=time.perf_counter() - start)
                continue
            yield index, UnitResult(unit, value=value, worker=worker, seconds=seconds, cpu_seconds=cpu_seconds)


class RayExecutor(Executor):
    """Units as Ray tasks, at most ``workers`` at a time (see the module docstring).

    Args:
        address: the cluster to join; ``None``: ``RAY_ADDRESS``, else a local instance.
        workers: CPUs of the local instance / units running at once (default: this machine's
            CPUs for a local instance, every CPU of the cluster when joining one).
        max_retries: resubmissions of a unit whose worker died (integer >= 0).
        progress: show the progress bar.
    """

    name = "ray"

    def __init__(self, *, address: str | None = None, workers: int | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES, progress: bool = True) -> None:
        super().__init__(progress=progress)
        self.address = resolve_address(address)
        self._requested_workers = _check_workers(workers)
        self.max_retries = _check_retries(max_retries)
        self._ray = require_ray()
        if self.address is not None:
            check_reachable(self.address)  # now, before the caller spends time on anything else
        self._owns_connection = False
        self._started_instance = False
        self._slots: int | None = None
        self._remote = None
        self._active: list[dict[Any, int]] = []  # per run() not finished yet: its tasks -> unit indices

    @property
    def workers(self) -> int:
        if self._slots is None:
            raise RuntimeError("the Ray executor is not started: use it in a with block (or call start())")
        return self._slots

    @property
    def started_instance(self) -> bool:
        """Whether this executor started (and will shut down) a local Ray instance."""
        return self._started_instance

    def start(self) -> RayExecutor:
        if self._slots is not None:
            return self
        ray = self._ray
        begin = time.perf_counter()
        quiet = dict(log_to_driver=False, logging_level=logging.WARNING, include_dashboard=False)
        if ray.is_initialized():  # the caller's own instance: use it, leave it running
            pass
        elif self.address is None:
            cpus = self._requested_workers or os.cpu_count() or 1
            # "local" starts a new instance even when RAY_ADDRESS is set (it was resolved above)
            try:
                ray.init(address="local", num_cpus=cpus, **quiet)
            except Exception as error:  # a local start-up failure (ports, /tmp, memory): one line of ours
                raise ExecutorError(f"cannot start a local Ray instance: {one_line(error)}") from None
            self._owns_connection = self._started_instance = True
        else:
            try:
                ray.init(address=self.address, **quiet)
            except (ConnectionError, ValueError, RuntimeError) as error:
                raise ExecutorError(f"cannot join the Ray cluster at {self.address!r} (from --ray-address or "
                                    f"RAY_ADDRESS; start one with 'ray start --head'): {one_line(error)}") from None
            self._owns_connection = True
        cluster_cpus = int(ray.cluster_resources().get("CPU", 0))
        if cluster_cpus < 1:
            self.close()
            raise ExecutorError(f"the Ray cluster at {self.address or 'this machine'} has no CPUs to run units on")
        self._slots = min(self._requested_workers or cluster_cpus, cluster_cpus)
        self._remote = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(call_unit)
        self.startup_s = time.perf_counter() - begin
        return self

    def close(self) -> None:
        for in_flight in self._active:  # a run() left unfinished (its iterator not closed yet)
            self._cancel(in_flight)
        if self._owns_connection and self._ray.is_initialized():
            self._ray.shutdown()  # stops a local instance we started; only disconnects from a cluster
        self._owns_connection = self._started_instance = False
        self._slots, self._remote = None, None

    def _run(self, function, units, common):
        ray = self._ray
        self.start()
        shared = [ray.put(value) for value in common]  # sent once, resolved on the workers
        window = 2 * self._slots  # keep every slot busy without queueing the whole sweep
        waiting = list(range(len(units)))[::-1]
        in_flight: dict[Any, int] = {}
        self._active.append(in_flight)
        try:
            while waiting or in_flight:
                while waiting and len(in_flight) < window:
                    index = waiting.pop()
                    in_flight[self._remote.remote(function, units[index], *shared)] = index
                ready, _ = ray.wait(list(in_flight), num_returns=1)
                ref = ready[0]
                index = in_flight.pop(ref)
                yield index, self._collect(ref, units[index])
        finally:  # interrupted or closed early: stop what still runs
            self._cancel(in_flight)
            self._active.remove(in_flight)

    def _cancel(self, in_flight: dict[Any, int]) -> None:
        for ref in list(in_flight):
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # already finished, or its worker is gone
                pass
            del in_flight[ref]

    def _collect(self, ref: Any, unit: Any) -> UnitResult:
        ray = self._ray
        try:
            value, worker, seconds, cpu_seconds = ray.get(ref)
        except ray.exceptions.RayTaskError as error:  # the unit function raised
            cause = error.cause if isinstance(getattr(error, "cause", None), BaseException) else error
            return UnitResult(unit, error=one_line(cause), detail=str(error))
        except ray.exceptions.RayError as error:  # its worker died (retries used up), a node was lost, ...
            return UnitResult(unit, error=f"{type(error).__name__} {_after_retries(self.max_retries)}: "
                                          f"{str(error).strip().splitlines()[0]}", detail=str(error))
        return UnitResult(unit, value=value, worker=tuple(worker), seconds=seconds, cpu_seconds=cpu_seconds)


class ProcessExecutor(Executor):
    """Units in a pool of worker processes on this machine (the standard library's
    :class:`concurrent.futures.ProcessPoolExecutor`), at most ``workers`` at a time; no dependency
    beyond the project's.

    Workers are started with ``"fork"`` where the platform has it and forking is safe (Linux:
    they inherit the imported project and the compiled kernel, so they start in milliseconds),
    else with ``"spawn"`` (macOS, Windows: each imports the project). The unit function and the
    shared arguments travel by value (cloudpickle, as Ray sends them: a task whose behaviours are
    lambdas or local functions is fine), once per worker; units and results by pickle.

    **Failures.** A unit that raises is reported as failed with the worker's traceback, not
    retried. A worker process that dies takes the pool down with the units running beside it; they
    are rerun one at a time in a fresh pool, so that the unit that kills its worker is told from
    the others: it runs at most ``1 + max_retries`` times (once more with ``max_retries = 0``
    when other units ran beside it) and is then reported as failed; the others finish.
    ``KeyboardInterrupt`` (or closing the iterator) stops the run and terminates the workers;
    results already yielded stay with the caller.

    Args:
        workers: processes at once (default: the CPUs this process may run on).
        max_retries: resubmissions of a unit whose worker died (integer >= 0).
        progress: show the progress bar.
        start_method: ``"fork"``, ``"spawn"`` or ``"forkserver"`` (default: as above).
    """

    name = "processes"

    def __init__(self, *, workers: int | None = None, max_retries: int = DEFAULT_MAX_RETRIES,
                 progress: bool = True, start_method: str | None = None) -> None:
        import multiprocessing

        super().__init__(progress=progress)
        self._workers = _check_workers(workers) or usable_cpus()
        self.max_retries = _check_retries(max_retries)
        methods = multiprocessing.get_all_start_methods()
        if start_method is None:
            start_method = "fork" if "fork" in methods and sys.platform.startswith("linux") else "spawn"
        if start_method not in methods:
            raise ExecutorError(f"start_method must be one of {', '.join(methods)} here, got {start_method!r}")
        self.start_method = start_method
        self._context = multiprocessing.get_context(start_method)

    @property
    def workers(self) -> int:
        return self._workers

    def _pool(self, workers: int):
        from concurrent.futures import ProcessPoolExecutor

        begin = time.perf_counter()
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=self._context)
        self.startup_s += time.perf_counter() - begin
        return pool

    def _run(self, function, units, common):
        import uuid
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        import cloudpickle

        # the function and the shared arguments by value (a task may hold lambdas), loaded once per
        # worker: a token names them
        shared = (uuid.uuid4().hex, cloudpickle.dumps((function, common)))

        waiting = list(range(len(units)))[::-1]
        suspects: list[int] = []  # in flight when a worker died: rerun one at a time
        attempts = [0] * len(units)
        idle_breaks = 0  # pools that broke before taking a unit, in a row
        pool = None
        in_flight: dict[Any, int] = {}
        try:
            while waiting or suspects:
                queue = suspects if suspects else waiting
                slots = 1 if suspects else min(self._workers, len(waiting))
                alone = slots == 1  # a worker that dies then tells which unit killed it
                pool = self._pool(slots)
                broken = False
                while (queue or in_flight) and not broken:
                    while queue and len(in_flight) < slots and not broken:
                        index = queue.pop()
                        try:
                            future = pool.submit(call_shared, shared, units[index])
                        except BrokenProcessPool:  # a worker died between two units: not this unit's doing
                            queue.append(index)
                            broken = True
                            idle_breaks += 1
                            if idle_breaks > 3:
                                raise ExecutorError("the worker processes keep dying before they run a unit "
                                                    "(memory? a process limit?); rerun with --executor local") from None
                            break
                        attempts[index] += 1
                        in_flight[future] = index
                    if not in_flight:
                        break
                    done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
                    for future in done:
                        index = in_flight.pop(future)
                        try:
                            value, worker, seconds, cpu_seconds = future.result()
                        except BrokenProcessPool:  # a worker died: every unit in flight is a suspect
                            broken = True
                            if alone and attempts[index] > self.max_retries:
                                yield index, UnitResult(units[index], error=f"WorkerDied {_after_retries(self.max_retries)}: "
                                                        "its worker process ended without a result (killed, out "
                                                        "of memory or a crash)")
                            else:
                                suspects.append(index)
                            continue
                        except Exception as error:  # the unit raised (or its value could not be pickled)
                            yield index, UnitResult(units[index], error=one_line(error),
                                                    detail="".join(traceback.format_exception(error)))
                            continue
                        idle_breaks = 0
                        yield index, UnitResult(units[index], value=value, worker=tuple(worker), seconds=seconds,
                                                cpu_seconds=cpu_seconds)
                if broken:  # the others in flight in the broken pool (units not started stay waiting)
                    suspects.extend(in_flight.values())
                    in_flight.clear()
                self._shutdown(pool)
                pool = None
        finally:  # interrupted or closed early: stop what still runs
            if pool is not None:
                self._shutdown(pool, terminate=True)

    @staticmethod
    def _shutdown(pool, terminate: bool = False) -> None:
        workers = dict(getattr(pool, "_processes", None) or {}) if terminate else {}
        pool.shutdown(wait=not terminate, cancel_futures=True)
        for process in workers.values():  # shutdown() leaves a unit that is running to finish
            if process.is_alive():
                process.terminate()


def balanced_batches(units: Sequence[U], max_size: int, workers: int,
                     group: Callable[[U], Hashable] | None = None) -> list[list[U]]:
    """``units`` cut into batches for ``workers`` workers: per ``group(unit)`` (units of different
    groups never share a batch; groups in order of first appearance), consecutive units in as few
    batches of at most ``max_size`` as possible, their number rounded up to a multiple of
    ``workers`` and their sizes differing by at most one.

    For benchmarks whose units learn in lockstep batches: a batch is much cheaper per unit than
    single units (the simulation is vectorised over it), so keep batches big, but give every worker
    a share of about the same cost in every round. Sort ``units`` so that a batch mixes their kinds
    (e.g. seed-major) to make batches cost about the same.
    """
    if isinstance(max_size, bool) or not isinstance(max_size, int) or max_size < 1:
        raise ExecutorError(f"max_size must be an integer >= 1, got {max_size!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ExecutorError(f"workers must be an integer >= 1, got {workers!r}")
    groups: dict[Hashable, list[U]] = {}
    for unit in units:
        groups.setdefault(None if group is None else group(unit), []).append(unit)
    batches = []
    for members in groups.values():
        count = -(-len(members) // max_size)  # as few as the size limit allows ...
        count = min(len(members), -(-count // workers) * workers)  # ... a multiple of workers
        size, extra = divmod(len(members), count)
        start = 0
        for b in range(count):
            end = start + size + (1 if b < extra else 0)
            batches.append(members[start:end])
            start = end
    return batches


def make_executor(name: str = "local", *, address: str | None = None, workers: int | None = None,
                  max_retries: int = DEFAULT_MAX_RETRIES, progress: bool = True) -> Executor:
    """The executor ``name`` (:data:`EXECUTORS`). ``workers`` and ``max_retries`` are the process
    pool's and Ray's options, ``address`` Ray's; the local executor ignores them (they come from
    ``--workers``, the ``--ray-*`` options and ``RAY_ADDRESS``, which a local run need not clear)."""
    if name not in EXECUTORS:
        raise ExecutorError(f"executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if name == "local":
        return LocalExecutor(progress=progress)
    if name == "processes":
        return ProcessExecutor(workers=workers, max_retries=max_retries, progress=progress)
    return RayExecutor(address=address, workers=workers, max_retries=max_retries, progress=progress)


# --------------------------------------------------------------------------- command line
def add_executor_arguments(parser, default: str = "local") -> None:
    """``--executor`` (default ``default``), ``--workers``, ``--ray-address``, ``--ray-workers``,
    ``--ray-retries``."""
    from benchmarks.common import positive_int

    if default not in EXECUTORS:
        raise ExecutorError(f"default must be one of {', '.join(EXECUTORS)}, got {default!r}")
    said = {name: " (default)" if name == default else "" for name in EXECUTORS}
    group = parser.add_argument_group("executor (where the units run; results do not depend on it)")
    group.add_argument("--executor", choices=EXECUTORS, default=default,
                       help=f"local: one after another in this process{said['local']}; processes: a pool of "
                            f"worker processes on this machine{said['processes']}; ray: as Ray tasks on a local "
                            f"Ray instance or a cluster (needs {RAY_EXTRA}){said['ray']}")
    group.add_argument("--workers", type=positive_int, default=None, metavar="N",
                       help="worker processes of --executor processes (default: every CPU this process may use)")
    group.add_argument("--ray-address", default=None, metavar="ADDRESS",
                       help="Ray cluster to join ('auto', HOST:6379 or ray://HOST:10001); default: "
                            "$RAY_ADDRESS, else a local Ray instance is started for the run")
    group.add_argument("--ray-workers", type=positive_int, default=None, metavar="N",
                       help="CPUs of the local Ray instance / units at once on a cluster "
                            "(default: every CPU)")
    group.add_argument("--ray-retries", type=int, default=DEFAULT_MAX_RETRIES, metavar="N",
                       help="resubmissions of a unit whose worker died, with --executor ray or processes "
                            f"(default {DEFAULT_MAX_RETRIES})")


def executor_from_args(args, progress: bool = True) -> Executor:
    """The executor the ``add_executor_arguments`` options ask for (not started yet)."""
    return make_executor(args.executor, address=args.ray_address, workers=workers_from_args(args),
                         max_retries=args.ray_retries, progress=progress)


def workers_from_args(args) -> int | None:
    """The worker count the options give the chosen executor: ``--workers`` for the process pool,
    ``--ray-workers`` for Ray."""
    return getattr(args, "workers", None) if args.executor == "processes" else args.ray_workers

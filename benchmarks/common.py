"""Small helpers shared by the benchmark commands.

* :func:`prepare_out_dir` creates an output folder and proves it is writable (a probe file),
  raising :class:`OutputDirError` with a message that names the path;
* :func:`atomic_write` and the ``write_*_atomic`` helpers write a file through a temporary file
  in the same folder and ``os.replace`` it into place, so a reader never sees half a file and an
  interrupted run never leaves one behind;
* orderings as strings, ``"stop_at_goal>slow_down>hurry_up>dont_go_fast>push_more"`` (top layer
  first, :data:`ppssa_envs.BEHAVIOR_NAMES`): :func:`ordering_to_str` / :func:`ordering_from_str`;
* :class:`~ppssa_envs.LiftingParams` to and from JSON-ready dicts, and the command-line options
  that override task parameters (:func:`add_params_arguments` / :func:`params_from_args`).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import platform
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from ppssa_envs import BEHAVIOR_NAMES, LiftingParams, validate_ordering
from ppssa_envs.core.validation import SEED_MAX, is_number

__all__ = [
    "BenchmarkError",
    "OutputDirError",
    "prepare_out_dir",
    "atomic_write",
    "write_text_atomic",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_csv_atomic",
    "to_jsonable",
    "ORDERING_SEPARATOR",
    "ordering_to_str",
    "ordering_from_str",
    "as_ordering",
    "params_to_dict",
    "params_from_dict",
    "add_params_arguments",
    "params_from_args",
    "machine_info",
    "positive_int",
    "probability",
    "claim_out_dir",
    "check_arguments",
    "check_finite_options",
    "check_task_args",
    "check_cache_dir",
]

ORDERING_SEPARATOR = ">"


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: mode of files written by atomic_write (mkstemp creates 0600; plain files get 0666 & ~umask)
_FILE_MODE = 0o666 & ~_current_umask()


class BenchmarkError(Exception):
    """An error the CLI reports as one line (no traceback): bad input, unwritable output, ..."""


class OutputDirError(BenchmarkError, OSError):
    """The output folder cannot be created or written to."""


# --------------------------------------------------------------------------- output folder
def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (and its parents) and check that a file can be written in it.

    Returns the folder as a :class:`~pathlib.Path`. Raises :class:`OutputDirError` naming the
    path when it cannot be created (e.g. a parent is a regular file) or is not writable.
    """
    if not str(path).strip():
        raise OutputDirError("the output folder name is empty; give --out a folder")
    out = Path(path).expanduser()
    try:
        if out.exists() and not out.is_dir():
            raise OutputDirError(f"output folder {str(out)!r} exists and is not a folder")
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:  # a parent that is a file, a name too long, no permission, ...
        raise OutputDirError(
            f"cannot create output folder {str(out)!r}: {error.strerror or error}"
        ) from error
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=out)
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as error:
        raise OutputDirError(
            f"output folder {str(out)!r} is not writable: {error.strerror or error}"
        ) from error
    return out


#: what a run keeps in its output folder besides its results (not "results" themselves)
LOCK_NAME = ".lock"


def existing_results(out: Path) -> list[str]:
    """Names of the result files already in ``out`` (hidden files and folders aside)."""
    if not out.is_dir():
        return []
    return sorted(p.name for p in out.iterdir() if not p.name.startswith("."))


def _shown(names: Sequence[str]) -> str:
    return ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")


@contextlib.contextmanager
def claim_out_dir(path: str | os.PathLike, *, force: bool = False, resume: bool = False,
                  ledger: str | None = None, command: str | None = None) -> Iterator[Path]:
    """Prepare ``path`` (:func:`prepare_out_dir`), hold its lock, and refuse to write over results.

    * The lock is an ``fcntl`` lock on ``.lock`` (which holds the owner's process id). Taking it
      is atomic: of any number of runs started at once exactly one gets in, and the others stop at
      once with an error naming the running one. The kernel drops the lock of a run that dies
      (killed, crashed), so a ``.lock`` left behind is simply taken over.
    * A folder that already holds results is refused unless ``force`` (overwrite) or ``resume``
      (continue an interrupted run) is given; the error names both and suggests a new folder.
    * ``resume`` needs the command's own ledger (the file named ``ledger``) among those results:
      a folder holding anything else (another command's results) is refused, naming what is there.
    """
    out = prepare_out_dir(path)
    handle = _take_lock(out / LOCK_NAME, out)
    try:
        found = existing_results(out)
        who = f"{command} " if command else ""
        if found and not (force or resume):
            raise OutputDirError(
                f"output folder {str(out)!r} already holds results ({_shown(found)}); pass --resume to continue an "
                "interrupted run (where the command supports it), --force to overwrite, or choose a new --out")
        if found and resume and not force and (ledger is None or ledger not in found):
            what = f"no {ledger}" if ledger else "no ledger"
            raise OutputDirError(
                f"--resume: output folder {str(out)!r} holds {what} of a {who}run to continue, but other results "
                f"({_shown(found)}); choose another --out, or pass --force to overwrite them")
        yield out
    finally:
        with contextlib.suppress(OSError):
            os.unlink(out / LOCK_NAME)
        handle.close()  # closing the file drops the lock


def _take_lock(lock: Path, out: Path) -> IO:
    """Open ``lock`` and hold an exclusive ``fcntl`` lock on it, or raise :class:`OutputDirError`.

    The lock file is unlinked when a run ends, so a run that opened it just before may lock an
    inode no longer in the folder: the lock counts only when ``lock`` still names the locked file.
    """
    import fcntl

    for _ in range(100):
        try:
            handle = open(lock, "a+", encoding="utf-8")
        except IsADirectoryError:
            raise OutputDirError(f"lock file {str(lock)!r} is a folder, not a lock this command wrote; "
                                 "remove it and rerun") from None
        except OSError as error:
            raise OutputDirError(f"cannot create lock file {str(lock)!r}: {error.strerror or error}") from None
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            owner = handle.read().strip()
            handle.close()
            running = f" (process {owner})" if owner.isdigit() else ""
            raise OutputDirError(f"another run{running} is writing into {str(out)!r}; wait for it "
                                 "to finish or choose another --out") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(handle.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            handle.truncate(0)
            handle.write(str(os.getpid()))
            handle.flush()
            return handle
        handle.close()  # the run before us removed it as we locked it: lock the new one
    raise OutputDirError(f"could not lock {str(out)!r}; other runs keep starting there")  # pragma: no cover


# --------------------------------------------------------------------------- atomic writes
@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success ``os.replace`` it onto ``path``.

    ``mode`` is ``"w"`` (text, UTF-8 unless ``encoding`` is given) or ``"wb"``. If the block
    raises, the temporary file is removed and ``path`` is left as it was.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write supports mode 'w' or 'wb', got {mode!r}")
    target = Path(path)
    if mode == "w":
        open_kwargs.setdefault("encoding", "utf-8")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent or ".")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            if hasattr(os, "fchmod"):
                os.fchmod(handle.fileno(), _FILE_MODE)
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise


def start_pyplot_import() -> None:
    """Import matplotlib's pyplot (Agg) in a daemon thread, so that the import (about a second
    here) overlaps a wait on worker processes instead of following it.

    Call it only once the workers exist: a fork while the import runs would copy its module locks
    into the child. An import error is left to the drawing code, which imports pyplot again."""
    import threading

    def run() -> None:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401
        except Exception:  # reported where the plots are drawn
            pass

    threading.Thread(target=run, name="import-pyplot", daemon=True).start()


def run_forked_alongside(tasks: Sequence[Callable[[], None]]) -> None:
    """Run ``tasks[0]`` here while each of ``tasks[1:]`` runs in a child process forked from this
    one (so it has every module and array this process has), then wait for them. For work that
    only writes files, atomically: the plots, whose figures take as long to draw as the rest of a
    small ``reproduce``. A task whose child did not end with status 0 is run again here, so that
    its error is raised as any other. Where ``os.fork`` is missing or unsafe (not Linux), or with
    one task, they all run here, in order.

    Call it only where no other thread holds a lock the tasks take (a fork copies the lock, not
    the thread that would release it)."""
    if len(tasks) < 2 or sys.platform != "linux":
        for task in tasks:
            task()
        return
    sys.stdout.flush()  # else the children would write what is buffered here once more
    sys.stderr.flush()
    children = []
    for task in tasks[1:]:
        with warnings.catch_warnings():  # Python 3.12+ warns of any thread; see above
            warnings.filterwarnings("ignore", r"This process .* is multi-threaded", DeprecationWarning)
            pid = os.fork()
        if pid == 0:  # the child: run the task and end, never return into the caller
            status = 1
            try:
                task()
                status = 0
            except BaseException:  # noqa: BLE001 - reported by the rerun in the parent
                pass
            finally:
                os._exit(status)
        children.append((pid, task))
    try:
        tasks[0]()
    finally:
        failed = [task for pid, task in children if os.waitpid(pid, 0)[1] != 0]
    for task in failed:
        task()


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    with atomic_write(path, "w") as handle:
        handle.write(text)
    return Path(path)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_write(path, "wb") as handle:
        handle.write(data)
    return Path(path)


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays, tuples, paths and dataclasses turned into JSON types.

    Non-finite floats become ``None`` (JSON has no NaN/Infinity).
    """
    if isinstance(obj, LiftingParams):
        return params_to_dict(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    text = json.dumps(to_jsonable(obj), indent=indent, sort_keys=False, allow_nan=False)
    return write_text_atomic(path, text + "\n")


def write_csv_atomic(path: str | os.PathLike, rows: Iterable[Mapping[str, Any] | Sequence[Any]],
                     header: Sequence[str] | None = None) -> Path:
    """Write ``rows`` (dicts keyed by ``header``, or sequences) as CSV, atomically.

    With dict rows and no ``header`` the keys of the first row are the header.
    """
    rows = list(rows)
    if header is None and rows and isinstance(rows[0], Mapping):
        header = list(rows[0].keys())
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\n")
    if header is not None:
        writer.writerow(header)
    for row in rows:
        values = [row[k] for k in header] if isinstance(row, Mapping) else list(row)
        writer.writerow([_csv_value(v) for v in values])
    return write_text_atomic(path, buffer.getvalue())


def _csv_value(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


# --------------------------------------------------------------------------- orderings
def ordering_to_str(ordering: Sequence[int] | np.ndarray, names: Sequence[str] = BEHAVIOR_NAMES) -> str:
    """``(2, 4, 3, 1, 0)`` -> ``"stop_at_goal>slow_down>hurry_up>dont_go_fast>push_more"``."""
    ordering = validate_ordering(ordering, len(names), names=names)
    return ORDERING_SEPARATOR.join(names[b] for b in ordering)


def ordering_from_str(text: str, names: Sequence[str] = BEHAVIOR_NAMES) -> tuple[int, ...]:
    """Inverse of :func:`ordering_to_str`; spaces around the separators are ignored.

    Raises ``ValueError`` naming an unknown or repeated behaviour.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"an ordering string looks like 'a>b>c', got {text!r}")
    parts = [part.strip() for part in text.split(ORDERING_SEPARATOR)]
    return validate_ordering(parts, len(names), names=names)


def as_ordering(ordering: Any, names: Sequence[str] = BEHAVIOR_NAMES) -> tuple[int, ...]:
    """An ordering given as indices, names or an ``"a>b>c"`` string, as a tuple of indices."""
    if isinstance(ordering, str):
        return ordering_from_str(ordering, names)
    return validate_ordering(ordering, len(names), names=names)


# --------------------------------------------------------------------------- parameters
def params_to_dict(params: LiftingParams | None) -> dict[str, Any]:
    """A JSON-ready dict of every field of ``params`` (defaults when None): :meth:`LiftingParams.to_dict`."""
    return (LiftingParams() if params is None else params).to_dict()


def params_from_dict(data: Mapping[str, Any]) -> LiftingParams:
    """Inverse of :func:`params_to_dict`: :meth:`LiftingParams.replace` on the defaults (which
    names unknown fields and turns the JSON list of ``mass_range`` back into a tuple)."""
    return LiftingParams().replace(**dict(data))


def _parse_param_assignment(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--param expects NAME=VALUE, got {text!r}")
    name, raw = (s.strip() for s in text.split("=", 1))
    defaults = LiftingParams()
    if not hasattr(defaults, name):
        known = ", ".join(f.name for f in dataclasses.fields(LiftingParams))
        raise argparse.ArgumentTypeError(f"unknown lifting parameter {name!r}; known: {known}")
    default = getattr(defaults, name)
    try:
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(raw)
            value: Any = raw.lower() in ("true", "1", "yes")
        elif isinstance(default, int):
            value = int(raw)
        elif isinstance(default, float):
            value = float(raw)
        elif isinstance(default, tuple):
            value = tuple(float(x) for x in raw.strip("()[] ").split(","))
        else:
            value = raw
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"bad value {raw!r} for lifting parameter {name} (default {default!r})"
        ) from None
    return name, value


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """Options that override :class:`~ppssa_envs.LiftingParams` fields (defaults: the task's)."""
    group = parser.add_argument_group("task parameters (default: ppssa_envs.LiftingParams())")
    group.add_argument("--horizon", type=int, default=None, metavar="STEPS",
                       help=f"steps per episode (default {LiftingParams().horizon})")
    group.add_argument("--delta-z", type=float, default=None, metavar="DZ",
                       help=f"overshoot tolerance δz of reward (34) (default {LiftingParams().delta_z}; "
                            "paper: 0.2 for ZO runs, 0.05 for FO runs)")
    group.add_argument("--hurry-up-literal", action="store_true", default=None,
                       help="use the paper's printed max(v+Δv, v_max) for hurry_up (default: min)")
    group.add_argument("--param", action="append", type=_parse_param_assignment, default=[],
                       metavar="NAME=VALUE",
                       help="set any other LiftingParams field, e.g. --param tilt_limit=12 (repeatable)")


def params_from_args(args: argparse.Namespace) -> LiftingParams:
    """The :class:`~ppssa_envs.LiftingParams` chosen by :func:`add_params_arguments` options.

    Raises :class:`BenchmarkError` with the validation message for invalid values.
    """
    changes: dict[str, Any] = dict(getattr(args, "param", None) or [])
    if getattr(args, "horizon", None) is not None:
        changes["horizon"] = args.horizon
    if getattr(args, "delta_z", None) is not None:
        changes["delta_z"] = args.delta_z
    if getattr(args, "hurry_up_literal", None):
        changes["hurry_up_literal"] = True
    try:
        return LiftingParams().replace(**changes)
    except (TypeError, ValueError) as error:
        raise BenchmarkError(f"invalid task parameters: {error}") from error


# --------------------------------------------------------------------------- argparse types
def int_at_least(minimum: int) -> Callable[[str], int]:
    """argparse type: an integer >= ``minimum`` (and at most the seed range, ``2**63 - 1``)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if not minimum <= value <= SEED_MAX:
            raise argparse.ArgumentTypeError(f"expected an integer in [{minimum}, {SEED_MAX}], got {value}")
        return value

    parse.__name__ = f"int_at_least_{minimum}"
    return parse


#: argparse types: counts >= 1, seeds >= 0, sample sizes >= 2
positive_int = int_at_least(1)
nonnegative_int = int_at_least(0)
at_least_two = int_at_least(2)


def probability(text: str) -> float:
    """argparse type: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value}")
    return value


def parse_task_arg(text: str) -> tuple[str, Any]:
    """argparse type of ``--task-arg NAME=VALUE``: VALUE read as JSON, else kept as a string."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--task-arg expects NAME=VALUE, got {text!r}")
    name, raw = (part.strip() for part in text.split("=", 1))
    if not name.isidentifier():
        raise argparse.ArgumentTypeError(f"--task-arg name must be a Python identifier, got {name!r}")
    try:
        return name, json.loads(raw)
    except json.JSONDecodeError:
        return name, raw


# --------------------------------------------------------------------------- checks before work
def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_finite_options(args: argparse.Namespace) -> None:
    """Every float option (alone or in a list) is a finite number: ``nan`` and ``inf`` parse as
    floats, and a time limit of ``nan`` never ends. Raises :class:`BenchmarkError` naming it."""
    for name, value in vars(args).items():
        values = value if isinstance(value, (list, tuple)) else [value]
        for item in values:
            if isinstance(item, float) and not math.isfinite(item):
                raise BenchmarkError(f"{_option(name)} must be a finite number, got {item!r}")


def check_task_args(args: argparse.Namespace) -> None:
    """Every ``--task-arg NAME=VALUE`` is a keyword argument the chosen task takes, checked before
    any work: a task whose factory takes ``**kwargs`` (lifting: the ``LiftingParams`` fields) names
    what it does not take itself; another task's names are checked against its constructor.
    Raises :class:`BenchmarkError` naming the argument."""
    task_args = list(getattr(args, "task_arg", None) or [])
    if not task_args:
        return
    task = getattr(args, "task", "lifting")
    names = [name for name, _ in task_args]
    import inspect

    from ppssa_envs.core.task import TASKS

    if task not in TASKS:
        return  # the command names the unknown task with the known ones
    try:
        parameters = inspect.signature(TASKS.get(task)).parameters
    except (TypeError, ValueError):  # a factory without a signature: the task checks its arguments
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return  # the task names the arguments it does not take (e.g. a params dataclass's fields)
    accepted = [n for n, p in parameters.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = [n for n in names if n not in accepted]
    if unknown:
        raise BenchmarkError(f"--task-arg {', '.join(unknown)}: task {task!r} takes no such argument; "
                             f"it takes {', '.join(accepted)}")


def check_cache_dir(args: argparse.Namespace) -> None:
    """A ``--cache-dir`` that is a file, cannot be created (a name too long, no permission) or is
    not writable is one error naming it, before any work."""
    cache_dir = getattr(args, "cache_dir", None)
    if cache_dir is None or getattr(args, "no_cache", False):
        return
    try:
        prepare_out_dir(cache_dir)
    except OutputDirError as error:
        raise BenchmarkError(f"--cache-dir: {str(error).replace('output folder', 'folder')}") from None


def check_arguments(args: argparse.Namespace) -> None:
    """The checks every command gets before it starts working (:func:`check_finite_options`,
    :func:`check_task_args`, :func:`check_cache_dir`)."""
    check_finite_options(args)
    check_task_args(args)
    check_cache_dir(args)


def is_wall_time_table(wall_s: Any, budgets: Iterable[int], length: int) -> bool:
    """Whether a ledger's ``wall_s`` is what a run of ``length`` episodes records: a finite,
    non-negative number of seconds for every budget up to ``length`` (keys as strings)."""
    if not isinstance(wall_s, dict) or set(wall_s) != {str(b) for b in budgets if b <= length}:
        return False
    return all(is_number(v) and math.isfinite(v) and v >= 0 for v in wall_s.values())


# --------------------------------------------------------------------------- machine
def machine_info() -> dict[str, Any]:
    """Where a result was produced: platform, Python, numpy, CPU count and affinity."""
    try:
        affinity = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = None
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
    }

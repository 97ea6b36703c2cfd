"""Command-line options every command shares, as frozen values: the task and the executor.

Every command parses its options into one frozen config dataclass; the parts that several
commands take live here so that each is spelled and checked once:

* :class:`TaskChoice` (``--task NAME``, ``--task-arg NAME=VALUE``, and the lifting shorthands
  ``--horizon``, ``--delta-z``, ``--hurry-up-literal``, ``--param``, which become keyword
  arguments of the task like ``--task-arg``): builds the task through
  :func:`ppssa_envs.core.task.make_task`, whatever the task;
* :class:`ExecutorOptions` (``--executor``, ``--workers``, ``--ray-*``);
* ``--optuna-backend`` (:func:`add_optuna_backend_argument`, :func:`check_optuna_backend`,
  :func:`optuna_backend_options`, :func:`optuna_backend_identity`): the optuna method's TPE;
* :func:`add_deprecated_alias`: an old flag spelling that still works and says its new name;
* :func:`learner_seed`: the learner's seed of a learning run;
* :func:`command_config`: a command's frozen config dataclass made from its own options (one
  field per option, its default the option's), for the commands whose options are the config.

The seed scheme of every command (``--seed S``): the oracle's episodes are
``benchmarks.oracle.episode_seeds(S, N)``; learning run ``r`` of a method plays the episodes of row
``r`` of ``ppssa_learners.common.loop.episode_seed_table(S, ...)`` (the same for every method) and
seeds its learner with ``learner_seed(S, method, r)`` (independent of the other methods chosen);
``docs/design.md`` ("Seeds") has the table.
"""

from __future__ import annotations

import argparse
import copy
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, make_dataclass
from typing import Any

import numpy as np

from benchmarks.common import BenchmarkError

__all__ = ["TaskChoice", "ExecutorOptions", "add_task_arguments", "add_deprecated_alias", "learner_seed",
           "command_config", "add_optuna_backend_argument", "check_optuna_backend", "optuna_backend_options",
           "optuna_backend_identity"]


def learner_seed(seed: int, method: str, index: int) -> int:
    """The learner's seed of run ``index`` of ``method`` under ``--seed seed``: independent of the
    other methods chosen."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(method.encode()), int(index)]).generate_state(1)[0])


def add_task_arguments(parser: argparse.ArgumentParser) -> None:
    """``--task`` and ``--task-arg`` (the lifting shorthands come from
    :func:`benchmarks.common.add_params_arguments`)."""
    from benchmarks.common import parse_task_arg

    parser.add_argument("--task", default="lifting", metavar="NAME",
                        help="a registered task (default lifting; e.g. lunar_lander)")
    parser.add_argument("--task-arg", action="append", type=parse_task_arg, default=[], metavar="NAME=VALUE",
                        help="a keyword argument of the task, VALUE read as JSON (repeatable)")


#: the lifting shorthand flags and the keyword argument each sets
_SHORTHANDS = (("--horizon", "horizon"), ("--delta-z", "delta_z"), ("--hurry-up-literal", "hurry_up_literal"))


@dataclass(frozen=True)
class TaskChoice:
    """A task by registered name and keyword arguments (JSON-ready), buildable anywhere (a Ray
    worker included). ``shorthands`` names the lifting flags that set some of the arguments, for
    the error when the task does not take them."""

    name: str = "lifting"
    kwargs: dict[str, Any] = field(default_factory=dict)
    shorthands: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise BenchmarkError(f"--task must be a task name, got {self.name!r}")
        if not isinstance(self.kwargs, dict) or not all(isinstance(k, str) for k in self.kwargs):
            raise BenchmarkError(f"task arguments must be a dict of names to values, got {self.kwargs!r}")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "TaskChoice":
        """The task chosen by ``--task``/``--task-arg`` and the lifting shorthand flags."""
        kwargs = dict(getattr(args, "task_arg", None) or [])
        set_by: dict[str, str] = {name: "--task-arg" for name in kwargs}
        values = {"horizon": getattr(args, "horizon", None), "delta_z": getattr(args, "delta_z", None),
                  "hurry_up_literal": True if getattr(args, "hurry_up_literal", None) else None}
        flags = [(flag, name, values[name]) for flag, name in _SHORTHANDS]
        flags += [("--param", name, value) for name, value in (getattr(args, "param", None) or [])]
        used = []
        for flag, name, value in flags:
            if value is None:
                continue
            if name in set_by:
                raise BenchmarkError(f"{flag} and {set_by[name]} both set the task argument {name!r}")
            kwargs[name], set_by[name] = value, flag
            if flag != "--horizon":  # every task takes a horizon
                used.append(flag)
        return cls(args.task, kwargs, tuple(dict.fromkeys(used)))

    def build(self) -> Any:
        """The task, made by :func:`ppssa_envs.core.task.make_task`; a bad name or argument is one
        :class:`BenchmarkError` line."""
        from ppssa_envs.core.task import TASKS, is_task_reference, make_task, unknown_task_message

        if not is_task_reference(self.name) and self.name not in TASKS:
            raise BenchmarkError(unknown_task_message(self.name))
        try:
            return make_task(self.name, **self.kwargs)
        except ImportError as error:
            raise BenchmarkError(str(error)) from error
        except (TypeError, ValueError) as error:
            if self.shorthands:
                raise BenchmarkError(f"{', '.join(self.shorthands)} set lifting parameters, which task "
                                     f"{self.name!r} does not take ({error}); use --task-arg NAME=VALUE") from error
            raise BenchmarkError(f"invalid arguments for task {self.name!r}: {error}") from error

    def identity(self) -> dict[str, Any]:
        return {"task": self.name, "task_kwargs": dict(self.kwargs)}


@dataclass(frozen=True)
class ExecutorOptions:
    """``--executor``, ``--workers`` and the ``--ray-*`` options (where the units run; results do not
    depend on it)."""

    name: str = "local"
    address: str | None = None
    workers: int | None = None
    retries: int = 2

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "ExecutorOptions":
        from benchmarks.executor import workers_from_args

        return cls(args.executor, args.ray_address, workers_from_args(args), args.ray_retries)

    def make(self, progress: bool = True) -> Any:
        """The executor (not started yet)."""
        from benchmarks.executor import make_executor

        return make_executor(self.name, address=self.address, workers=self.workers, max_retries=self.retries,
                             progress=progress)


def add_optuna_backend_argument(parser: argparse.ArgumentParser) -> None:
    """``--optuna-backend {optuna,rustuna}`` (default ``optuna``)."""
    from ppssa_learners.baselines.optuna_search import BACKENDS

    parser.add_argument("--optuna-backend", choices=BACKENDS, default="optuna",
                        help="the optuna method's TPE: Optuna's (default) or Rustuna's, the Optuna project's in Rust "
                             "(much faster at 1000 trials; other random numbers, so other runs)")


def check_optuna_backend(backend: str) -> None:
    """A :class:`BenchmarkError` unless ``backend`` is one of the optuna method's backends."""
    from ppssa_learners.baselines.optuna_search import BACKENDS

    if backend not in BACKENDS:
        raise BenchmarkError(f"optuna_backend must be one of {', '.join(BACKENDS)}, got {backend!r}")


def optuna_backend_options(method: str, backend: str) -> dict[str, Any]:
    """The learner options ``method`` takes for ``backend``: ``backend=`` for the optuna method
    on another backend than Optuna's (its default), else none."""
    import ppssa_learners

    return {"backend": backend} if backend != "optuna" and ppssa_learners.spec(method).group == "optuna" else {}


def optuna_backend_identity(backend: str) -> dict[str, Any]:
    """What the backend adds to a command's identity: nothing for Optuna's, as before backends
    existed (so earlier results still resume), else its name."""
    return {} if backend == "optuna" else {"optuna_backend": backend}


class _DeprecatedAlias(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.metavar}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, new: str, dest: str, **kwargs: Any) -> None:
    """``old`` as a hidden spelling of ``new`` (same ``dest``) that warns once used."""
    parser.add_argument(old, dest=dest, action=_DeprecatedAlias, metavar=new, help=argparse.SUPPRESS, **kwargs)


def command_config(name: str, add_arguments: Callable[[argparse.ArgumentParser], None], module: str) -> type:
    """A frozen dataclass ``module.name`` with one field per option that ``add_arguments`` adds
    (the option's ``dest``, default the option's default) and ``from_args(namespace)``.

    Assign it to ``name`` in ``module`` (so that a Ray worker can unpickle it). A command that
    reads ``args.x`` reads ``config.x`` alike, from a value that cannot change under it."""
    parser = argparse.ArgumentParser(add_help=False)
    add_arguments(parser)
    specs, seen = [], set()
    for action in parser._actions:
        if action.dest in seen or action.dest == argparse.SUPPRESS:
            continue  # a deprecated alias shares its option's dest
        seen.add(action.dest)
        default = action.default
        if isinstance(default, (list, dict, set)):
            specs.append((action.dest, Any, field(default_factory=lambda d=default: copy.deepcopy(d))))
        else:
            specs.append((action.dest, Any, field(default=default)))
    cls = make_dataclass(name, specs, frozen=True)
    cls.__module__ = module  # where pickle (a Ray worker) finds it
    cls.__doc__ = f"The options of ``{module}`` as one frozen value (:func:`benchmarks.options.command_config`)."

    def from_args(config_cls: type, args: argparse.Namespace) -> Any:
        return config_cls(**{f.name: getattr(args, f.name) for f in fields(config_cls)})

    cls.from_args = classmethod(from_args)
    return cls

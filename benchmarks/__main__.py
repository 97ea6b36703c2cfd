"""``python -m benchmarks <command> [options]``: the PPSSA benchmark CLI.

Commands live in their own modules and are registered in :data:`COMMANDS` (name -> module
path). A command module exposes

* ``add_arguments(parser)``: add its options to an :class:`argparse.ArgumentParser`;
* ``main(args) -> int | None``: run with the parsed namespace (``None`` means success);
* optionally ``HELP``: a one-line summary (else the first line of the module docstring).

Adding a command is one name in :data:`COMMANDS` plus its module ``benchmarks.<name>``. Modules are imported lazily:
running a command imports only that command's module; ``--help`` imports all of them to list
them (a module that fails to import is listed with the reason and refuses to run).

and optionally ``default_out(args) -> str``, the output folder when ``--out`` is not given
(where it depends on other options), and ``LEDGER``, the file that ``--resume`` continues from.

Before a command runs, every command gets the same guard (:func:`benchmarks.common.claim_out_dir`):
its output folder is created, checked for writability, locked against a second run, and refused
when it holds results (unless ``--force``, or ``--resume`` over the command's own ``LEDGER``); and
the same argument checks (:func:`benchmarks.common.check_arguments`: finite float options,
``--task-arg`` names, ``--cache-dir``). A failure is one line naming what was refused, exit
status 2, as is a :class:`benchmarks.common.BenchmarkError` or ``ValueError`` raised by a
command. Ctrl-C at any moment, start-up included, is one line and exit status 130 (with the
``--resume`` hint where the command has it).
"""

from __future__ import annotations

import gc
import os
import signal
import sys


def _interrupted_while_starting(signum, frame):  # noqa: ARG001 - a signal handler's signature
    """Ctrl-C while the command is being loaded (imports take seconds): one line, exit 130.

    Nothing has been written yet, and an exception raised here could surface inside a C
    extension's import as an ImportError with two tracebacks: end the process at once."""
    print("python -m benchmarks: interrupted while starting", file=sys.stderr, flush=True)
    os._exit(130)


#: whether the garbage collection is off while the command loads (only as the CLI: main() freezes
#: what the imports made, then turns it on again)
_LOADING_WITHOUT_GC = False

if __name__ == "__main__":  # only when run as the CLI: importing this module installs nothing
    signal.signal(signal.SIGINT, _interrupted_while_starting)
    # no garbage collection while the command loads: the imports make some 10^5 long-lived
    # objects, which each full collection would walk (70 ms at start-up); main() freezes them
    _LOADING_WITHOUT_GC = True
    gc.disable()

import argparse  # noqa: E402 - after the handler, so that Ctrl-C during the imports is ours
import importlib  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from types import ModuleType  # noqa: E402

from benchmarks.common import BenchmarkError, check_arguments, claim_out_dir  # noqa: E402
from ppssa_envs.core.registry import Registry  # noqa: E402

#: name -> module path of every command (a registry like the tasks' and the learners': a taken
#: name is refused)
COMMANDS: Registry[str] = Registry("command")
for _name in ("rank", "throughput", "reproduce", "synthetic", "compare", "flat", "suite", "direct_ppo",
              "executor_speedup", "learner_speed"):
    COMMANDS.register(_name, f"benchmarks.{_name}")

PROG = "python -m benchmarks"


def _load(name: str) -> ModuleType:
    module = importlib.import_module(COMMANDS.get(name))
    for attribute in ("add_arguments", "main"):
        if not callable(getattr(module, attribute, None)):
            raise ImportError(f"command module {COMMANDS.get(name)} has no {attribute}() function")
    return module


def _summary(module: ModuleType) -> str:
    text = getattr(module, "HELP", None) or (module.__doc__ or "").strip().splitlines()[:1]
    return text if isinstance(text, str) else (text[0] if text else "")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The CLI parser. With ``only``, just that command's module is imported."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Benchmarks of the PPSSA project: each command writes CSV/JSON/Markdown/PNG "
                    "files into its --out folder.",
    )
    sub = parser.add_subparsers(dest="command", metavar="<command>", required=True)
    for name in COMMANDS:
        if only is not None and name != only:
            sub.add_parser(name)
            continue
        try:
            module = _load(name)
        except Exception as error:  # listed, but refuses to run
            broken = sub.add_parser(name, help=f"(unavailable: {error})")
            broken.set_defaults(_module=None, _import_error=error)
            continue
        summary = _summary(module)
        command_parser = sub.add_parser(
            name, help=summary, description=getattr(module, "DESCRIPTION", None) or summary,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command_parser)
        # every command writes into --out: a folder that holds results is refused without --force
        command_parser.add_argument("--force", action="store_true",
                                    help="overwrite the results already in --out (otherwise refused; "
                                         "where supported, --resume continues an interrupted run instead)")
        command_parser.set_defaults(_module=module, _import_error=None)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = None
    try:
        if signal.getsignal(signal.SIGINT) is _interrupted_while_starting:
            signal.signal(signal.SIGINT, signal.default_int_handler)  # from here on, KeyboardInterrupt
        argv = list(sys.argv[1:] if argv is None else argv)
        chosen = next((a for a in argv if not a.startswith("-")), None)
        only = chosen if chosen in COMMANDS and not {"-h", "--help"} & set(argv[: argv.index(chosen)]) else None
        parser = build_parser(only)
        args = parser.parse_args(argv)
        global _LOADING_WITHOUT_GC
        if _LOADING_WITHOUT_GC:  # what the imports made stays, unwalked by every later collection
            _LOADING_WITHOUT_GC = False
            gc.freeze()
            gc.enable()
        return _run(args)
    except KeyboardInterrupt:
        command = f" {args.command}" if args is not None else ""
        hint = ("; rerun with --resume (same options) to continue without redoing finished runs"
                if args is not None and hasattr(args, "resume") else "")
        print(f"{PROG}{command}: interrupted{hint}", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    module = getattr(args, "_module", None)
    if module is None:
        error = getattr(args, "_import_error", None)
        print(f"{PROG} {args.command}: error: the command cannot be loaded: {error}", file=sys.stderr)
        return 2
    try:
        check_arguments(args)
        if hasattr(args, "out"):
            if args.out is None and callable(getattr(module, "default_out", None)):
                args.out = module.default_out(args)
            if args.out is not None:
                with claim_out_dir(args.out, force=getattr(args, "force", False),
                                   resume=getattr(args, "resume", False), ledger=getattr(module, "LEDGER", None),
                                   command=args.command):
                    return int(module.main(args) or 0)
        return int(module.main(args) or 0)
    except (BenchmarkError, ValueError) as error:  # bad input, named by the check that refused it
        print(f"{PROG} {args.command}: error: {error}", file=sys.stderr)
        return 2


def _exit(code: int) -> None:
    """Exit with ``code``. After a Ctrl-C, CPython may still end the process by SIGINT (status
    -2, not 130) when the interrupt passed through an embedded interpreter call while a library
    was being imported; so the exit handlers are run here and the process ends with 130 itself.
    After any other status, a Ctrl-C during the teardown is ignored."""
    if code != 130:
        # the command has ended and its outputs are written: a Ctrl-C during the interpreter's
        # teardown (exit handlers, module cleanup) would only add a traceback or end the process
        # by the signal (status -2, seen when a run had just finished), so it is ignored
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # the interpreter's teardown would walk every object the command made (numba's types,
        # matplotlib's artists) in its final garbage collections, some 0.1-0.3 s after the work
        # is done; frozen, they are freed by reference counts alone, cyclic garbage by the OS
        gc.freeze()
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


if __name__ == "__main__":
    _exit(main())

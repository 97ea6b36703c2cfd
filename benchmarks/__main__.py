"""``python -m benchmarks <command> [options]``: the PPSSA benchmark CLI.

Commands live in their own modules and are registered in :data:`COMMANDS` (name -> module
path). A command module exposes

* ``add_arguments(parser)``: add its options to an :class:`argparse.ArgumentParser`;
* ``main(args) -> int | None``: run with the parsed namespace (``None`` means success);
* optionally ``HELP``: a one-line summary (else the first line of the module docstring).

Adding a command is one name in :data:`COMMANDS` plus its module ``benchmarks.<name>``. Modules are imported lazily:
running a command imports only that command's module; ``--help`` imports all of them to list
them (a module that fails to import is listed with the reason and refuses to run).

When the parsed options have an ``out`` attribute, the output folder is created and checked
for writability (a probe file) before the command runs; a failure is reported as one line that
names the path, with exit status 2. A :class:`benchmarks.common.BenchmarkError` raised by a
command is reported the same way.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from benchmarks.common import BenchmarkError, claim_out_dir
from ppssa_envs.core.registry import Registry

#: name -> module path of every command (a registry like the tasks' and the learners': a taken
#: name is refused)
COMMANDS: Registry[str] = Registry("command")
for _name in ("rank", "throughput", "reproduce", "synthetic", "compare", "flat", "suite", "direct_ppo",
              "executor_speedup"):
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
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    only = chosen if chosen in COMMANDS and not {"-h", "--help"} & set(argv[: argv.index(chosen)]) else None
    parser = build_parser(only)
    args = parser.parse_args(argv)
    module = getattr(args, "_module", None)
    if module is None:
        error = getattr(args, "_import_error", None)
        print(f"{PROG} {args.command}: error: the command cannot be loaded: {error}", file=sys.stderr)
        return 2
    try:
        if getattr(args, "out", None) is not None:
            with claim_out_dir(args.out, force=getattr(args, "force", False), resume=getattr(args, "resume", False)):
                result = module.main(args)
        else:
            result = module.main(args)
    except (BenchmarkError, ValueError) as error:  # bad input, named by the check that refused it
        print(f"{PROG} {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())

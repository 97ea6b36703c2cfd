"""Check that the README's two commands install no CUDA build, as pip resolves them from PyPI alone.

``python tools/check_readme_install.py [--python PYTHON ...]`` reads the README's first ```bash
block (the two commands: install + reproduce, install + tests), takes every ``pip install``
target of each, and asks pip in a new, empty virtual env (``python -m venv``) what it would
install: ``pip install --isolated --dry-run --report`` — ``--isolated`` ignores this machine's
pip configuration and local wheel folders, so the answer is the one a user anywhere gets from
PyPI. It fails (exit 1, naming the command and the packages) when the answer holds ``torch``,
``triton`` or any ``nvidia-*`` / ``*cuda*`` package, or when a command installs torch itself.
CI (``.ci/run``) runs it before the tests. It needs network access to PyPI.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def readme_commands(readme: Path = REPO / "README.md") -> list[str]:
    """The lines of the README's first ```bash block (its two commands)."""
    match = re.search(r"```bash\n(.*?)```", readme.read_text(encoding="utf-8"), flags=re.S)
    if not match:
        raise ValueError(f"{readme} has no ```bash block")
    return [line.strip() for line in match.group(1).splitlines() if line.strip()]


def pip_targets(command: str) -> list[list[str]]:
    """The arguments of every ``pip install`` in a shell command line (``a && b && c``)."""
    targets = []
    for part in re.split(r"&&|;|\|\|", command):
        words = shlex.split(part)
        for i in range(len(words) - 1):
            if words[i] == "pip" and words[i + 1] == "install":
                targets.append(words[i + 2:])
                break
    return targets


def forbidden(report: dict) -> list[str]:
    """The packages of a ``pip install --report`` that are a CUDA build or torch itself."""
    names = [item["metadata"]["name"] for item in report.get("install", [])]
    return sorted(name for name in names
                  if re.fullmatch(r"(torch|triton|nvidia-.*|.*cuda.*)", name.lower().replace("_", "-")))


def resolve(arguments: list[str], python: str) -> dict:
    """What ``pip install arguments`` would install into a new venv of ``python``, from PyPI alone."""
    with tempfile.TemporaryDirectory() as folder:
        venv = Path(folder) / "venv"
        subprocess.run([python, "-m", "venv", str(venv)], check=True)
        report = Path(folder) / "report.json"
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--isolated", "--dry-run",
                        "--ignore-installed", "--quiet", "--disable-pip-version-check", "--report", str(report),
                        *arguments], check=True, cwd=REPO)
        return json.loads(report.read_text(encoding="utf-8"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", action="append", default=None, metavar="PYTHON",
                        help="interpreter(s) to resolve for (default: this one)")
    args = parser.parse_args(argv)
    commands = readme_commands()
    if len(commands) != 2:
        print(f"the README's first bash block must hold exactly two commands, it holds {len(commands)}")
        return 1
    failures = []
    for python in args.python or [sys.executable]:
        for command in commands:
            for arguments in pip_targets(command):
                if any(re.match(r"torch\b", a) for a in arguments):
                    failures.append(f"{command!r} installs torch itself")
                    continue
                report = resolve(arguments, python)
                bad = forbidden(report)
                version = report.get("environment", {}).get("python_full_version", python)
                print(f"python {version}: pip install {' '.join(arguments)} -> {len(report['install'])} packages"
                      f"{', CUDA/torch: ' + ', '.join(bad) if bad else ', no torch, no CUDA'}")
                if bad:
                    failures.append(f"{command!r} (python {version}) would install {', '.join(bad)}")
    for failure in failures:
        print(f"FAIL: {failure}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

"""Module sizes and the longest functions of the three packages, for reviews of the structure.

    python tools/structure_report.py [ROOT]      # ROOT: a checkout (default: this one)
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGES = ("ppssa_envs", "ppssa_learners", "benchmarks")


def report(root: Path) -> str:
    modules, functions = [], []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            name = str(path.relative_to(root))
            modules.append((len(text.splitlines()), name))
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    functions.append((node.end_lineno - node.lineno + 1, f"{name}:{node.name}"))
    modules.sort(reverse=True)
    functions.sort(reverse=True)
    return "\n".join([
        f"modules: {len(modules)}, lines: {sum(n for n, _ in modules)}",
        "longest modules: " + ", ".join(f"{name} {n}" for n, name in modules[:6]),
        "longest functions: " + ", ".join(f"{name} {n}" for n, name in functions[:8]),
        f"functions over 80 lines: {sum(1 for n, _ in functions if n > 80)}",
    ])


if __name__ == "__main__":
    print(report(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]))

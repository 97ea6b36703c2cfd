"""The packages form layers: ppssa_envs <- ppssa_learners <- benchmarks, never an import upward.

Every import statement of every module is read (ast), including those inside functions, so a
lazy import cannot hide an upward edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"ppssa_envs": 0, "ppssa_learners": 1, "benchmarks": 2}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(LAYERS)


MODULES = sorted(p for package in LAYERS for p in (ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_goes_up_a_layer(path):
    own = path.relative_to(ROOT).parts[0]
    upward = {package for package in imported_packages(path) if LAYERS[package] > LAYERS[own]}
    assert not upward, f"{path.relative_to(ROOT)} ({own}) imports {sorted(upward)}, a higher layer"


def test_the_layers_are_all_there():
    assert {p.relative_to(ROOT).parts[0] for p in MODULES} == set(LAYERS)
    assert len(MODULES) > 20


def test_the_reader_sees_lazy_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from benchmarks.oracle import Ranking\n    import ppssa_learners.common.loop\n")
    assert imported_packages(module) == {"benchmarks", "ppssa_learners"}

"""The packages form layers: ppssa_envs <- ppssa_learners <- benchmarks, never an import upward;
and inside them sub-layers: the core imports no task, no task imports another, the meta-env
imports only the core; the learners' common interface imports no learner family, and the
families do not import each other, except that the trace learners may build on the
decompositions' tables (``trace-eb`` keeps its ZO/FO models in the semi-bandits' CTS learners),
never the other way round.

Every import statement of every module is read (ast), including those inside functions, so a
lazy import cannot hide an edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"ppssa_envs": 0, "ppssa_learners": 1, "benchmarks": 2}

#: sub-package -> the sub-packages of the same package it may import (itself always). A module
#: outside every sub-package (the package's __init__, the versioned public aliases) may import any.
SUBLAYERS = {
    "ppssa_envs": {"core": set(), "lifting": {"core"}, "synthetic": {"core"}, "worlds": {"core"},
                   "meta": {"core"}},
    "ppssa_learners": {"common": set(), "decomposition": {"common"},
                       "trace": {"common", "decomposition"},
                       "baselines": {"common"}},
}
#: top-level modules that belong to a sub-package (the PettingZoo-style versioned aliases)
ALIASES = {"ppssa_envs": {"lifting_v0": "lifting", "lifting_v1": "lifting"}}


def imported_modules(source: str, filename: str = "<module>") -> set[str]:
    """Every module an import statement names, dotted: ``import a.b`` -> ``a.b``; ``from a import
    b`` -> ``a`` and ``a.b`` (``b`` may be a module or a name in ``a``)."""
    found = set()
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def imported_packages(path: Path) -> set[str]:
    names = imported_modules(path.read_text(encoding="utf-8"), str(path))
    return {name.split(".")[0] for name in names} & set(LAYERS)


def sublayer(dotted: str) -> tuple[str, str | None] | None:
    """``(package, sub-package)`` of a dotted module name inside a package with sub-layers;
    sub-package None for the package itself or a name its ``__init__`` holds (which imports the
    sub-packages); None outside those packages."""
    parts = dotted.split(".")
    package = parts[0]
    if package not in SUBLAYERS:
        return None
    if len(parts) == 1:
        return package, None
    sub = ALIASES.get(package, {}).get(parts[1], parts[1])
    return package, sub if sub in SUBLAYERS[package] else None


def sublayer_violations(module_path: str, source: str) -> list[str]:
    """The imports of the module at ``module_path`` (relative, ``ppssa_envs/core/x.py``) that break
    :data:`SUBLAYERS`: ``"<own sub-package> imports <module>"``."""
    parts = Path(module_path).with_suffix("").parts
    own = sublayer(".".join(parts))
    if own is None or own[1] is None or parts[-1] == "__init__" and len(parts) == 2:
        return []
    package, sub = own
    allowed = SUBLAYERS[package][sub] | {sub}
    bad = []
    for name in sorted(imported_modules(source, module_path)):
        target = sublayer(name)
        if target is None or target[0] != package:
            continue  # another package: the layers above decide
        if target[1] is None:
            # "from ppssa_envs import X" runs ppssa_envs/__init__, which imports the sub-packages;
            # but "from ppssa_envs.core import x" names a sub-package module, decided below
            if name.count(".") == 0 or name.split(".")[1] not in SUBLAYERS[package]:
                bad.append(f"{sub} imports {name} (the package root, which imports every sub-package)")
            continue
        if target[1] not in allowed:
            bad.append(f"{sub} imports {name} ({target[1]})")
    return bad


MODULES = sorted(p for package in LAYERS for p in (ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_goes_up_a_layer(path):
    own = path.relative_to(ROOT).parts[0]
    upward = {package for package in imported_packages(path) if LAYERS[package] > LAYERS[own]}
    assert not upward, f"{path.relative_to(ROOT)} ({own}) imports {sorted(upward)}, a higher layer"


SUBLAYERED = [p for p in MODULES if p.relative_to(ROOT).parts[0] in SUBLAYERS]


@pytest.mark.parametrize("path", SUBLAYERED, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_crosses_a_sublayer(path):
    relative = path.relative_to(ROOT).as_posix()
    bad = sublayer_violations(relative, path.read_text(encoding="utf-8"))
    assert not bad, f"{relative}: {bad}"


def test_the_layers_are_all_there():
    assert {p.relative_to(ROOT).parts[0] for p in MODULES} == set(LAYERS)
    assert len(MODULES) > 20
    for package, subs in SUBLAYERS.items():
        present = {p.relative_to(ROOT).parts[1] for p in SUBLAYERED if p.relative_to(ROOT).parts[0] == package}
        assert set(subs) <= present, (package, set(subs) - present)


def test_the_reader_sees_lazy_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from benchmarks.oracle import Ranking\n    import ppssa_learners.common.loop\n")
    assert imported_packages(module) == {"benchmarks", "ppssa_learners"}


@pytest.mark.parametrize("module_path, source", [
    # the core imports no task package (nor the package root, which imports them all)
    ("ppssa_envs/core/x.py", "def f():\n    from ppssa_envs.lifting import model\n"),
    ("ppssa_envs/core/x.py", "import ppssa_envs.synthetic.paper_shapes\n"),
    ("ppssa_envs/core/x.py", "from ppssa_envs.worlds.lunar_lander import LunarLanderTask\n"),
    ("ppssa_envs/core/x.py", "from ppssa_envs.meta import architecture_selection\n"),
    ("ppssa_envs/core/x.py", "from ppssa_envs import HAND_DESIGNED\n"),
    ("ppssa_envs/core/x.py", "from ppssa_envs import lifting_v1\n"),
    # no task package imports another
    ("ppssa_envs/lifting/x.py", "from ppssa_envs.synthetic.paper_shapes import SyntheticTask\n"),
    ("ppssa_envs/synthetic/x.py", "from ppssa_envs.lifting.simulator import simulate\n"),
    ("ppssa_envs/worlds/x.py", "from ppssa_envs import lifting_v0\n"),
    # the meta-env imports only the core
    ("ppssa_envs/meta/x.py", "from ppssa_envs.lifting.task import LiftingTask\n"),
    ("ppssa_envs/meta/x.py", "import ppssa_envs\n"),
    # the learners' common interface imports no learner family
    ("ppssa_learners/common/x.py", "from ppssa_learners.decomposition.zero_order import ZeroOrderLearner\n"),
    ("ppssa_learners/common/x.py", "def f():\n    import ppssa_learners.trace.learner\n"),
    ("ppssa_learners/common/x.py", "from ppssa_learners.baselines import bandits\n"),
    # learner families do not import each other (trace may build on decomposition, not on the rest)
    ("ppssa_learners/trace/x.py", "from ppssa_learners.baselines.bandits import ThompsonSampling\n"),
    ("ppssa_learners/decomposition/x.py", "from ppssa_learners.trace.empirical_bayes import TraceEB\n"),
    ("ppssa_learners/baselines/x.py", "from ppssa_learners.trace.learner import TraceLearner\n"),
    ("ppssa_learners/decomposition/x.py", "from ppssa_learners import make\n"),
])
def test_each_sublayer_rule_catches_a_violation(module_path, source):
    assert sublayer_violations(module_path, source), (module_path, source)


@pytest.mark.parametrize("module_path, source", [
    ("ppssa_envs/lifting/x.py", "from ppssa_envs.core.ppssa import arbitrate\nfrom ppssa_envs.lifting import model\n"),
    ("ppssa_envs/meta/x.py", "from ppssa_envs.core.task import make_task\nimport numpy\n"),
    ("ppssa_envs/core/x.py", "from ppssa_envs.core import ppssa\n"),
    ("ppssa_learners/trace/x.py", "from ppssa_learners.common.scores import TIES\nfrom ppssa_envs.core import trace\n"),
    ("ppssa_learners/trace/x.py", "from ppssa_learners.decomposition.semi_bandits import CTSZeroOrder\n"),
    ("ppssa_envs/__init__.py", "from ppssa_envs.lifting.simulator import HAND_DESIGNED\n"),
    ("ppssa_envs/lifting_v1.py", "from ppssa_envs.lifting.lifting import parallel_env\n"),
])
def test_allowed_imports_are_not_flagged(module_path, source):
    assert sublayer_violations(module_path, source) == []


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_cycles_of_two(modules: dict[str, str]) -> list[tuple[str, str]]:
    """Pairs of modules (name -> source) that import each other, lazily or not (package
    ``__init__`` modules aside: a submodule naturally imports its package)."""
    edges = {name: {m for m in imported_modules(source) if m in modules and m != name}
             for name, source in modules.items()}
    return sorted((a, b) for a in edges for b in edges[a]
                  if a < b and a in edges[b] and not (a.startswith(b + ".") or b.startswith(a + ".")))


def test_no_two_modules_import_each_other():
    """E.g. the lifting vector envs and their SB3 faces: the SB3 module imports the vector modules,
    never the reverse (the ``sb3_vec_env`` factories live in ``ppssa_envs.lifting.sb3``)."""
    modules = {module_name(p): p.read_text(encoding="utf-8") for p in MODULES}
    assert import_cycles_of_two(modules) == []


def test_the_cycle_check_catches_a_lazy_cycle():
    modules = {"pkg.a": "from pkg.b import x\n", "pkg.b": "def f():\n    from pkg import a\n", "pkg": ""}
    assert import_cycles_of_two(modules) == [("pkg.a", "pkg.b")]

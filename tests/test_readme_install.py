"""The README's two commands are torch-free, and CI runs its test command verbatim after the
no-CUDA check (``tools/check_readme_install.py``, which needs PyPI: CI runs it, not the tests)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("check_readme_install", REPO / "tools" / "check_readme_install.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def test_the_readme_opens_with_two_commands_and_no_torch():
    commands = check.readme_commands()
    assert len(commands) == 2
    assert [len(check.pip_targets(c)) for c in commands] == [1, 1]
    assert "benchmarks reproduce" in commands[0] and commands[1].endswith("python -m pytest")
    for command in commands:
        assert "torch" not in command and "sb3" not in command


def test_ci_checks_the_install_then_runs_the_readme_test_command_verbatim():
    lines = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    test_command = check.readme_commands()[1]
    assert lines[-1] == test_command
    assert lines.index("python tools/check_readme_install.py") < lines.index(test_command)


def test_the_sb3_line_names_the_cpu_index():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert ('pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu && pip install -e ".[sb3]"'
            in text)
    assert not re.search(r"pip install torch==[\d.]+ &&", text)  # no bare torch pin from PyPI


def test_the_targets_are_read_from_a_command_line():
    assert check.pip_targets('pip install -e ".[a,b]" && python -m x') == [["-e", ".[a,b]"]]
    assert check.pip_targets("pip install torch --index-url U && pip install -e .") == [
        ["torch", "--index-url", "U"], ["-e", "."]]


def test_cuda_and_torch_packages_are_flagged():
    def report(*names):
        return {"install": [{"metadata": {"name": n}} for n in names]}

    assert check.forbidden(report("numpy", "gymnasium", "pettingzoo", "numba")) == []
    assert check.forbidden(report("numpy", "torch", "nvidia-cublas-cu12", "triton", "nvidia_nccl_cu12",
                                  "cuda-bindings")) == ["cuda-bindings", "nvidia-cublas-cu12", "nvidia_nccl_cu12",
                                                        "torch", "triton"]

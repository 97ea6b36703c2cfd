"""The README's Stable-Baselines3 example runs as written, learns (beats doing nothing, clearly),
and prints what the README says it prints."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3", reason="the SB3 extra is not installed "
                    "(README, Install: the CPU build of torch, then pip install -e .[sb3])")
import torch  # noqa: E402

README = Path(__file__).resolve().parents[1] / "README.md"
MARKER = "<!-- readme-sb3-example -->"


def example() -> tuple[str, str]:
    """The ```python block after the marker, and the line the README says it prints."""
    text = README.read_text(encoding="utf-8")
    after = text[text.index(MARKER) + len(MARKER):]
    code = re.match(r"\s*```python\n(.*?)```", after, flags=re.S)
    assert code, f"no ```python block right after {MARKER} in the README"
    printed = re.search(r"It prints `([^`]*)`", after[code.end():])
    assert printed, "the README does not say what the example prints"
    return code.group(1), printed.group(1)


def test_the_example_uses_the_exported_helpers():
    code, _ = example()
    assert "from ppssa_envs.lifting.training import" in code and "sb3_training_env(" in code
    assert "deterministic" in code or "evaluate_policy(" in code


def test_the_readme_sb3_example_learns(capsys):
    code, claimed = example()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as measured; the work is small matrices
    try:
        namespace: dict = {"__name__": "__readme__"}
        exec(compile(code, str(README), "exec"), namespace)
    finally:
        torch.set_num_threads(threads)
    learned, hand, idle = namespace["learned"], namespace["hand"], namespace["idle"]
    assert learned > idle + 0.1, f"PPO {learned:.3f} does not clearly beat doing nothing ({idle:.3f})"
    assert hand > learned  # 256 episodes are not enough to pass the ordering (docs/flat.md)
    assert capsys.readouterr().out.strip().splitlines()[-1] == claimed

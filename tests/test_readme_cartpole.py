"""The "your own behaviours" example runs as written: the first ```python block under its heading
in the README (docs/lunar_lander.md carries the same block)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "README.md"
DOCS_COPY = REPO / "docs" / "lunar_lander.md"
HEADING = "## Your own behaviours"


def example_code(path: Path = DOC, heading: str = HEADING) -> str:
    text = path.read_text(encoding="utf-8")
    start = text.index(heading)
    match = re.search(r"```python\n(.*?)```", text[start:], flags=re.S)
    assert match, f"no ```python block under {heading!r} in {path}"
    return match.group(1)


def test_the_docs_carry_the_same_example():
    assert example_code(DOCS_COPY) == example_code()


def test_the_example_is_about_twenty_lines():
    lines = [line for line in example_code().splitlines() if line.strip()]
    assert 15 <= len(lines) <= 30


def test_the_example_runs_as_written_and_learns_a_good_ordering(capsys):
    namespace: dict = {"__name__": "__example__"}
    exec(compile(example_code(), str(DOC), "exec"), namespace)
    task, best = namespace["task"], namespace["best"]
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    assert printed == " > ".join(task.behavior_names[b] for b in best)
    assert best[-1] == task.behavior_names.index("recenter")  # the always-active one at the bottom
    # and that ordering is as good as it gets on fresh episodes
    value = task.run(np.array([best] * 5), np.arange(5), record="none").episode_reward
    assert value.mean() > 0.9  # the pole up for more than 90% of the 500 steps

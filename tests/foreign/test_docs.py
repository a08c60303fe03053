"""docs/your-own-environment.md: its examples run, and the counter example prints what it says."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

PAGE = Path(__file__).parents[2] / "docs" / "your-own-environment.md"
BLOCKS = re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)


def test_the_page_has_its_two_examples_of_at_most_15_lines() -> None:
    assert len(BLOCKS) == 2
    assert all(len([x for x in b.splitlines() if not x.startswith("#")]) <= 15 for b in BLOCKS)


@pytest.mark.parametrize("index", [0, 1])
def test_an_example_runs(index: int) -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[index], f"{PAGE.name} example {index}", "exec"), {})
    printed = out.getvalue().strip().splitlines()
    assert printed
    if index == 0:  # the counter example's numbers, as the page shows them
        said = re.search(r"# (\{'a0'.*?\)) \{", BLOCKS[0])
        assert said is not None
        assert printed[-1].startswith(said.group(1))
        assert "'down_ticks': 6" in printed[-1] and "'slips': 10" in printed[-1]

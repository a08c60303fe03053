"""docs/your-own-environment.md: its examples run, the counter example prints what it
says, and the SB3 example trains, saves and plays a model under slip (it needs the sb3
and lbf extras, and skips without them)."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
from pathlib import Path

import pytest

PAGE = Path(__file__).parents[2] / "docs" / "your-own-environment.md"
BLOCKS = re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)


def test_the_page_has_its_three_examples_of_at_most_15_lines() -> None:
    assert len(BLOCKS) == 3
    assert all(len([x for x in b.splitlines() if not x.startswith("#")]) <= 15 for b in BLOCKS)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_an_example_runs(index: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if index == 2:
        for package in ("stable_baselines3", "lbforaging"):
            if importlib.util.find_spec(package) is None:
                pytest.skip(f"{package} is not installed (the sb3 and lbf extras)")
        monkeypatch.chdir(tmp_path)  # it saves ppo.zip in the working directory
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
    if index == 2:  # five team returns of a foraging team (at most 1 each, normalised)
        returns = eval(printed[-1])
        assert len(returns) == 5 and all(0.0 <= r <= 1.0 + 1e-9 for r in returns)
        assert (tmp_path / "ppo.zip").is_file()


RESULTS = PAGE.parents[0] / "results"
# (the doc's words, the committed table that holds them, that table's words)
QUOTED = [
    ("67 % [57, 75], 0.73", "lbf/tables/completion.csv", 'ppo,100,33,"67% [57, 75]"'),
    ("96 % [90, 98], 0.97", "lbf/tables/returns.csv", 'ppo_sampled,100,"0.97 [0.94, 0.99]"'),
    ("(-65 [-74, -56] points)", "lbf/tables/family_curves.csv", '"31% [23, 41]","-65% [-74, -56]"'),
    (
        "+0.17 [0.12, 0.21] of the horizon",
        "lbf/tables/family_curves.csv",
        '"0.42 [0.37, 0.47]","0.17 [0.12, 0.21]"',
    ),
    ("-37.7 [-40.1, -35.5]", "spread/tables/returns.csv", 'ppo,100,"-37.74 [-40.06, -35.53]"'),
    (
        "argmax -43.4 [-48.8, -38.2]",
        "spread/tables/family_returns.csv",
        '"-43.39 [-48.84, -38.15]"',
    ),
    (
        "4.09 [3.67, 4.54] | 5.04 [4.68, 5.40]",
        "rware/tables/returns.csv",
        '"5.04 [4.68, 5.40]","0.95 [0.46, 1.43] vs ppo"',
    ),
    ("dropout 0.6: -2.57 and -3.07", "rware/tables/family_returns.csv", '"-3.07 [-3.43, -2.71]"'),
]


@pytest.mark.parametrize(("said", "table", "holds"), QUOTED)
def test_the_pages_results_are_the_committed_tables(said: str, table: str, holds: str) -> None:
    assert said in " ".join(PAGE.read_text().split())
    assert holds in (RESULTS / table).read_text()

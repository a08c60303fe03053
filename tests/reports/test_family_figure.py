"""The robustness small multiples tell teams apart by line style, for any number of teams."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from reports import figures


def curve_rows(teams: list[int]) -> pd.DataFrame:
    rows = [
        {
            "family": "loss",
            "policy": policy,
            "team": team,
            "position": position,
            "success": 0.9 - 0.2 * position,
            "success_low": 0.8 - 0.2 * position,
            "success_high": 1.0 - 0.2 * position,
        }
        for policy in ("dqn", "cedqn")
        for team in teams
        for position in range(3)
    ]
    return pd.DataFrame(rows)


def test_every_team_has_a_legend_entry_and_the_first_four_distinct_styles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn: list[Any] = []
    monkeypatch.setattr(figures.plt, "close", drawn.append)  # keep the figure to read it
    teams = [1, 2, 3, 4, 5]
    labels = {"loss": ["0", "0.1", "0.3"]}
    figures.family_curves(
        curve_rows(teams), labels, {"loss": "p"}, "success", tmp_path / "f.png", "success"
    )
    (legend,) = drawn[0].legends
    styles = {
        text.get_text(): line.get_linestyle()
        for text, line in zip(legend.get_texts(), legend.get_lines(), strict=True)
    }
    assert [styles[f"team {t}"] for t in teams] == ["-", "--", ":", "-.", "-"]
    assert {"dqn", "cedqn"} <= set(styles)

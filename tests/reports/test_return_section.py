"""The report's "Returns" section (reports.document.return_section) on synthetic episodes of a
foreign env whose returns are known: paired differences from the base and between
policies, and one reading per family that says a loss only when the interval shows it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports.document.blocks import Figure, Report, TableBlock
from reports.document.return_section import add_env_returns
from reports.stats.robustness import Family

FAMILY = Family("slip", "slip", "p", (0.2, 0.4, 0.6), 0.0, ("0.2", "0.4", "0.6"))


def episodes(loss: dict[str, list[float]], n: int = 60, seeds: int = 3) -> pd.DataFrame:
    """Each policy's return on episode e at position k is ``offset_e + 10 * i - loss[k]``
    (``i`` the policy's index): every episode carries its own noise, shared across
    policies and levels as common random numbers make it."""
    offset = np.random.default_rng(0).normal(0.0, 5.0, n)
    rows = []
    for i, (policy, losses) in enumerate(loss.items()):
        for position, lost in enumerate(losses):
            for e in range(n):
                rows.append(
                    {
                        "policy": policy,
                        "team": 0,
                        "cell_seed": e % seeds,
                        "episode_seed": e,
                        "family": "base" if position == 0 else FAMILY.name,
                        "level": position,
                        "completed": False,
                        "completion_time": np.nan,
                        "horizon": 50.0,
                        "team_return": offset[e] + 10.0 * i - lost,
                    }
                )
    return pd.DataFrame(rows)


def test_returns_are_paired_on_the_same_episodes(tmp_path: Path) -> None:
    """Per-episode noise of std 5 would hide a loss of 1 in unpaired intervals over 60
    episodes; paired, the loss is exact and its interval is a point."""
    report = Report(tmp_path)
    data = episodes({"flat": [0, 0, 0, 0], "falls": [0, 1, 2, 3]})
    add_env_returns(report, data, [FAMILY], resamples=200)
    ((title, items),) = report.sections
    assert title == "Returns"
    base, curves = (i.frame for i in items if isinstance(i, TableBlock))
    # best first; each row's paired difference from the next: exactly 10, a point interval
    assert list(base["policy"]) == ["falls", "flat"]
    assert base.loc[0, "vs next"] == "10.00 [10.00, 10.00] vs flat"
    falls = curves[curves["policy"] == "falls"]
    assert list(falls["vs base"]) == [
        "-",
        "-1.00 [-1.00, -1.00]",
        "-2.00 [-2.00, -2.00]",
        "-3.00 [-3.00, -3.00]",
    ]
    readings = [i for i in items if isinstance(i, str) and i.startswith("**slip**")]
    assert readings == [
        "**slip** at its harshest level (0.6), the team return against the base: falls -3.00 "
        "[-3.00, -3.00] (a loss); flat 0.00 [0.00, 0.00] (nothing shown)."
    ]
    figure = next(i for i in items if isinstance(i, Figure))
    assert figure.path.is_file()


def test_a_noisy_difference_whose_interval_holds_zero_is_nothing_shown(tmp_path: Path) -> None:
    data = episodes({"a": [0, 0, 0, 0]})
    harsh = (data["family"] == "slip") & (data["level"] == 3)
    noise = np.random.default_rng(1).normal(0.0, 3.0, int(harsh.sum()))
    data.loc[harsh, "team_return"] += noise - noise.mean()  # mean 0, spread 3
    report = Report(tmp_path)
    add_env_returns(report, data, [FAMILY], resamples=400)
    reading = next(i for i in report.sections[0][1] if isinstance(i, str) and "**slip**" in i)
    assert "(nothing shown)" in reading
    data.loc[harsh, "team_return"] -= 3.0  # now a loss of 3 against a spread of 3 / sqrt(60)
    report = Report(tmp_path)
    add_env_returns(report, data, [FAMILY], resamples=400)
    reading = next(i for i in report.sections[0][1] if isinstance(i, str) and "**slip**" in i)
    assert "(a loss)" in reading


def test_the_curve_table_refuses_an_unknown_value() -> None:
    from reports.stats.robustness import curve_table

    with pytest.raises(ValueError, match="are not among"):
        curve_table(episodes({"a": [0, 0, 0, 0]}), FAMILY, values=("speed",))

"""The report's "Returns" section, for a campaign over a foreign env: the team's return
per policy at the base, and against each fault family's level, with paired intervals.

A foreign env's success predicate is optional and may be coarse (MPE's simple_spread
rarely covers every landmark within 0.1; the warehouse has no terminal state at all), so
the env's own reward is the measure that always exists. Every policy and fault level
plays the same episodes, so each level's loss is a paired difference from the base, one
episode against itself (``reports.stats.robustness.curve_table``), and each policy's lead over
another at the base is paired too.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from reports import figures
from reports.document.blocks import Figure, Report, TableBlock
from reports.stats import robustness
from reports.stats.tables import RESAMPLES, format_ci


def add_env_returns(
    report: Report,
    episodes: pd.DataFrame,
    families: list[robustness.Family],
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> None:
    """The base table of returns and, with families, the return curves, their table and
    one sentence per family naming what each policy loses at the harshest level. A swept
    axis (``robustness.axis_columns``) keeps its points apart in every row (never pooled);
    the curves are then a table per point, without the figure and the sentences."""
    axes = robustness.axis_columns(episodes)
    base = robustness.base_rows(episodes)
    items: list[object] = [
        "The team's return (the sum over agents of the env's own reward in an episode), with "
        "95% bootstrap intervals over episodes within seeds; differences are paired on the "
        "same episodes.",
        TableBlock(
            _base_table(base, axes, seed, resamples),
            "returns",
            "Team return per policy on the clean base, and each policy's paired difference "
            "from the next one down the table" + (" (per sweep point)." if axes else "."),
        ),
    ]
    curves = (
        pd.concat(  # curve_table keeps each sweep point apart
            [
                robustness.curve_table(episodes, f, seed, resamples, values=("return",))
                for f in families
            ]
        )
        if families
        else pd.DataFrame()
    )
    if families and axes:
        items.append(
            TableBlock(
                _curve_table(curves),
                "family_returns",
                "Per sweep point, family, policy and level: team return with its 95% interval "
                "and its paired difference from the base.",
                inline=False,
            )
        )
    elif families:
        labels = {f.name: f.tick_labels() for f in families}
        units = {f.name: f.unit for f in families}
        items += [
            Figure(
                figures.family_curves(
                    curves,
                    labels,
                    units,
                    "return",
                    report.folder / "figures" / "family_return.png",
                    "team return",
                    shares=False,
                ),
                "Team return against each family's level, a line per policy (95% band).",
            ),
            TableBlock(
                _curve_table(curves),
                "family_returns",
                "Per family, policy and level: team return with its 95% interval and its "
                "paired difference from the base.",
                inline=False,
            ),
            *_readings(curves, families),
        ]
    report.add("Returns", *items)


def _base_table(base: pd.DataFrame, axes: Sequence[str], seed: int, resamples: int) -> pd.DataFrame:
    """Per sweep point (``axes``; the whole base without), one row per policy, best first:
    episodes, team return [CI], and the paired difference from the policy below it (the
    same episodes, one to one: a pairing that is not is refused, never pooled)."""
    keys = robustness.episode_keys(base)
    points = base.groupby(list(axes), sort=True) if axes else [((), base)]
    rows = []
    for point, group in points:
        at = dict(zip(axes, point if isinstance(point, tuple) else (point,), strict=True))
        means = group.groupby("policy")["team_return"].mean().sort_values(ascending=False)
        for k, policy in enumerate(means.index):
            mine = group[group["policy"] == policy]
            point_, low, high = robustness.mean_ci(
                mine["team_return"], mine["cell_seed"], seed, resamples
            )
            row = {
                **at,
                "policy": policy,
                "episodes": len(mine),
                "team return": format_ci(point_, low, high, 2),
                "vs next": "-",
            }
            if k + 1 < len(means):
                below = group[group["policy"] == means.index[k + 1]]
                joined = mine[[*keys, "team_return"]].merge(
                    below[[*keys, "team_return"]], on=keys, validate="one_to_one"
                )
                d, d_low, d_high = robustness.mean_ci(
                    joined["team_return_x"] - joined["team_return_y"],
                    joined["cell_seed"],
                    seed,
                    resamples,
                )
                row["vs next"] = f"{format_ci(d, d_low, d_high, 2)} vs {means.index[k + 1]}"
            rows.append(row)
    return pd.DataFrame(rows)


def _curve_table(curves: pd.DataFrame) -> pd.DataFrame:
    axes = robustness.axis_columns(curves)
    out = curves[[*axes, "family", "policy", "label", "episodes"]].copy()
    out["team return"] = [
        format_ci(r.value, r.value_low, r.value_high, 2)
        for r in curves.rename(columns=_named("return")).itertuples()
    ]
    out["vs base"] = [
        "-" if pd.isna(r.vs) else format_ci(r.vs, r.vs_low, r.vs_high, 2)
        for r in curves.rename(columns=_named("return_vs_base", "vs")).itertuples()
    ]
    return out.reset_index(drop=True)


def _named(column: str, as_: str = "value") -> dict[str, str]:
    return {column: as_, f"{column}_low": f"{as_}_low", f"{column}_high": f"{as_}_high"}


def _readings(curves: pd.DataFrame, families: list[robustness.Family]) -> list[str]:
    """Per family: each policy's paired loss at the harshest level, and whether the
    interval shows a loss, a gain or nothing."""
    lines = []
    for family in families:
        mine = curves[(curves["family"] == family.name) & (curves["position"] == family.n_levels)]
        parts = []
        for row in mine.sort_values("policy").itertuples():
            low, high = row.return_vs_base_low, row.return_vs_base_high
            told = "a loss" if high < 0 else "a gain" if low > 0 else "nothing shown"
            shown = format_ci(row.return_vs_base, low, high, 2)
            parts.append(f"{row.policy} {shown} ({told})")
        lines.append(
            f"**{family.name}** at its harshest level ({family.tick_labels()[-1]}), the "
            f"team return against the base: {'; '.join(parts)}."
        )
    return lines

"""The report's "Fault families" section: a robustness campaign's families summarised
per policy (reports.stats.robustness), with the figures, tables and one reading per family."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from reports import figures
from reports.document.blocks import Figure, Report, TableBlock
from reports.stats import robustness
from reports.stats.tables import RESAMPLES, format_ci


def add_families(
    report: Report,
    episodes: pd.DataFrame,
    families: list[robustness.Family],
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> None:
    """The fault families of a robustness campaign: a summary per (family, policy) ranked by
    the area under the success curve, a heat map, the curves, the paired comparisons the
    reading rests on, and a sentence per family."""
    names = [f.name for f in families]
    out = report.folder / "figures"
    pooled = robustness.summary(episodes, families, seed=seed, resamples=resamples)
    if pooled.empty:
        report.add("Fault families", "No family has every level of one episode stored yet.")
        return
    pooled["rank"] = pooled.groupby("family")["area"].rank(ascending=False, method="min")
    by_team = robustness.summary(episodes, families, ["team"], seed, resamples)
    curves = pd.concat([robustness.curve_table(episodes, f, seed, resamples) for f in families])
    compared = robustness.comparisons(episodes, families, seed=seed, resamples=resamples)
    labels = {f.name: f.tick_labels() for f in families}
    units = {f.name: f.unit for f in families}
    # one team (a one-team campaign, or a foreign env's, which has none) is not "pooled"
    pooled_over = ["teams"] if episodes["team"].nunique() > 1 else []
    pooled_over += [f"`{a}`" for a in robustness.axis_columns(episodes)]
    teams = f" ({' and '.join(pooled_over)} pooled)" if pooled_over else ""
    items: list[Any] = [
        "Each family is one fault varied from the clean base (position 0) through its levels, "
        "every other setting at the base; every policy and level plays the same episodes. "
        "**Area**: the area under a policy's success-vs-level curve, levels spaced evenly on "
        "[0, 1] (1 = succeeds at every level); **drop**: success at the base minus the area "
        "(0 = loses nothing). Intervals are 95% bootstrap intervals over episodes within "
        "seeds, but for a share of episodes (success at a level, base success), whose "
        "interval is Wilson's; differences are paired on the same episodes.",
        Figure(
            figures.robustness_heatmap(pooled, names, out / "robustness_heatmap.png"),
            f"Area under the success curve and success lost, per fault family and policy{teams}.",
        ),
        TableBlock(
            _family_ranking(pooled, names),
            "robustness_ranking",
            "Per family, each policy's area under the success curve with its 95% interval and "
            f"its rank{teams}.",
        ),
        TableBlock(
            _family_summary_table(pooled, names),
            "robustness_summary",
            f"Per family and policy{teams}: area, drop, base success and the area "
            "under the completion-time curve (share of the horizon), with 95% intervals.",
            inline=False,
        ),
        TableBlock(
            _family_summary_table(by_team, names, ["team"]),
            "robustness_summary_by_team",
            "The same per team.",
            inline=False,
        ),
        Figure(
            figures.family_curves(
                curves, labels, units, "success", out / "family_success.png", "success rate"
            ),
            "Success against each family's level, a line per policy (95% band), a line style "
            "per team.",
        ),
        Figure(
            figures.family_curves(
                curves,
                labels,
                units,
                "time",
                out / "family_completion.png",
                "completion / horizon",
            ),
            "Restricted-mean completion time as a share of the horizon (censored runs count as "
            "the horizon) against each family's level.",
        ),
        TableBlock(
            _family_curve_table(curves),
            "family_curves",
            "Per family, team, policy and level: success and restricted-mean completion (share "
            "of the horizon) with 95% intervals, and each level's paired difference from the "
            "base.",
            inline=False,
        ),
    ]
    if not compared.empty:
        items.append(
            TableBlock(
                _family_comparison_table(compared),
                "robustness_comparisons",
                f"Paired differences of area and drop per family{teams}: "
                "communication (CE-DQN against DQN, trained as long as CE-DQN where the "
                "campaign has that DQN) and training under faults (robust against "
                "clean-trained at the same budget where there).",
            )
        )
    items += _family_reading(episodes, families, compared, pooled, curves, seed, resamples)
    report.add("Fault families", *items)


def _family_ranking(table: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """Families as rows, policies as columns: 'area [low, high] #rank'."""
    cells = table.assign(
        text=[
            f"{format_ci(r.area, r.area_low, r.area_high, 2)} #{int(r.rank)}"
            for r in table.itertuples()
        ]
    )
    wide = cells.pivot(index="family", columns="policy", values="text").reindex(names)
    return wide.reset_index().rename_axis(columns=None).fillna("-")


def _family_summary_table(
    table: pd.DataFrame, names: list[str], by: list[str] | None = None
) -> pd.DataFrame:
    order = {n: i for i, n in enumerate(names)}
    keys = ["family", *(by or []), "policy"]
    frame = table.assign(_order=table["family"].map(order)).sort_values(
        ["_order", *(by or []), "area"], ascending=[True, *([True] * len(by or [])), False]
    )
    out = frame[keys].copy()
    out["area"] = [format_ci(r.area, r.area_low, r.area_high, 2) for r in frame.itertuples()]
    out["drop"] = [format_ci(r.drop, r.drop_low, r.drop_high, 2) for r in frame.itertuples()]
    out["base success"] = [
        format_ci(r.base, r.base_low, r.base_high, 0, True) for r in frame.itertuples()
    ]
    out["time area"] = [
        format_ci(r.time_area, r.time_area_low, r.time_area_high, 2) for r in frame.itertuples()
    ]
    out["episodes"] = frame["episodes"].astype(int)
    return out.reset_index(drop=True)


def _family_curve_table(curves: pd.DataFrame) -> pd.DataFrame:
    axes = robustness.axis_columns(curves)  # a row per sweep point too, when one is swept
    out = curves[["family", "team", *axes, "policy", "label", "episodes"]].copy()
    for value, digits, percent in (("success", 0, True), ("time", 2, False)):
        out[value] = [
            format_ci(
                getattr(r, value),
                getattr(r, f"{value}_low"),
                getattr(r, f"{value}_high"),
                digits,
                percent,
            )
            for r in curves.itertuples()
        ]
        name = f"{value}_vs_base"
        out[f"{value} vs base"] = [
            "-"
            if pd.isna(getattr(r, name, np.nan))
            else format_ci(
                getattr(r, name),
                getattr(r, f"{name}_low"),
                getattr(r, f"{name}_high"),
                digits,
                percent,
            )
            for r in curves.itertuples()
        ]
    return out.reset_index(drop=True)


def _family_comparison_table(compared: pd.DataFrame) -> pd.DataFrame:
    out = compared[["family", "comparison"]].copy()
    for value in ("area", "drop"):
        out[f"{value} difference"] = [
            format_ci(getattr(r, value), getattr(r, f"{value}_low"), getattr(r, f"{value}_high"), 2)
            for r in compared.itertuples()
        ]
    out["pairs"] = compared["pairs"].astype(int)
    return out.reset_index(drop=True)


def _verdict(low: float, high: float, up: str, down: str) -> str:
    """``up`` when the interval lies above 0, ``down`` below it, else that nothing is shown."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "not estimable"
    if low > 0:
        return up
    if high < 0:
        return down
    return "nothing shown (the interval holds 0)"


def _family_reading(
    episodes: pd.DataFrame,
    families: list[robustness.Family],
    compared: pd.DataFrame,
    pooled: pd.DataFrame,
    curves: pd.DataFrame,
    seed: int,
    resamples: int,
) -> list[str]:
    """One sentence per family: who degrades least, and what communication and training
    under faults change, each with its paired interval, or that nothing is shown.

    A family is called harmless only when the intervals show it: every policy's drop
    below 5 points and, at every level, its paired success difference from the base above
    -5 points (an average over levels alone would hide one level that loses much)."""
    lines = []
    for family in families:
        parts = []
        mine = pooled[pooled["family"] == family.name]
        levels = curves[curves["family"] == family.name]["success_vs_base_low"].dropna()
        harmless = (
            bool((mine["drop_high"] < 0.05).all() and (levels > -0.05).all())
            if len(mine)
            else False
        )
        best = robustness.least_degraded(episodes, family, seed, resamples)
        if harmless:
            parts.append("no policy loses as much as 5 points of success at these levels")
        elif best is None:
            parts.append("fewer than two policies succeed at the base half the time or more")
        else:
            leader, second, (point, low, high, _) = best
            drop = mine.set_index("policy").loc[leader]
            told = _verdict(
                low, high, f"it loses {point:.2f} [{low:.2f}, {high:.2f}] less than {second}", ""
            )
            if told.startswith("nothing"):
                told = f"not told apart from {second} ({point:+.2f} [{low:+.2f}, {high:+.2f}])"
            lost = format_ci(drop["drop"], drop["drop_low"], drop["drop_high"], 2)
            parts.append(f"least degraded: {leader} (drop {lost}), {told}")
        mine_compared = compared[compared["family"] == family.name] if len(compared) else compared
        for row in mine_compared.itertuples():
            verdict = _verdict(row.area_low, row.area_high, "helps", "hurts")
            parts.append(
                f"{row.comparison}: area {format_ci(row.area, row.area_low, row.area_high, 2)}, "
                f"{verdict}"
            )
        levels = f"{family.labels[0]} to {family.labels[-1]}"
        lines.append(f"**{family.name}** ({family.title}; {levels}): " + "; ".join(parts) + ".")
    return lines

"""The report's sections of a swept campaign: a curve and paired differences per fault
axis of the sweep (``[sweep]`` axes under ``runtime.``, ``faults.`` or the disturbance
count), and the messages the policies sent against what they achieved."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from reports import figures
from reports.document.blocks import Figure, Report, TableBlock
from reports.stats import paired
from reports.stats.claims import TASK
from reports.stats.tables import RESAMPLES, completion_table, message_table, pretty, summarize_group

FAULT_PREFIXES = ("runtime.", "faults.", "scenario.team.disturbance")


def add_sweep_robustness(
    report: Report,
    episodes: pd.DataFrame,
    axes: list[str],
    mode: str,
    bases: dict[str, Any] | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> None:
    """A curve per fault axis. In one-at-a-time sweeps, only the points where every
    other axis sits at its base (first) value, so each curve varies one thing.

    Beside each axis's table: paired differences of every policy against the axis's
    base value (``bases[axis]``, the sweep's first value: the clean point; the lowest
    value when unknown), and CE-DQN - DQN at each level, on matched episodes."""
    base = episodes.iloc[0]
    bases = bases or {}
    items: list[Any] = []
    for axis in axes:
        if not axis.startswith(FAULT_PREFIXES) or episodes[axis].nunique() < 2:
            continue
        if not pd.api.types.is_numeric_dtype(episodes[axis]):
            continue
        data = episodes
        moving = [o for o in axes if o != axis and _moves_with(episodes, axis, o)]
        if mode == "one_at_a_time":
            keep = np.ones(len(episodes), dtype=bool)
            for other in axes:
                if other != axis and other not in moving:
                    keep &= (episodes[other] == base[other]).to_numpy()
            data = episodes[keep]
        name = "_".join(axis.split(".")[-2:])
        facet = "team" if data["team"].nunique() > 1 and axis != "team" else None
        fig = figures.completion_vs(
            data,
            axis,
            report.folder / "figures" / f"robustness_{name}.png",
            facet=facet,
            x_label=axis,
        )
        table = completion_table(data, [axis, "policy"])
        items += [
            Figure(fig, f"Robustness to {axis}: completion time and success, one line per policy."),
            TableBlock(
                pretty(table),
                f"robustness_{name}",
                f"Completion per {axis} and policy (all teams pooled).",
            ),
            _trend_sentence(table, axis),
        ]
        within = [c for c in ("team", TASK, *axes) if c != axis and c not in moving]
        items += _paired_robustness(
            data, axis, name, base_value(data, axis, bases), within, seed, resamples
        )
    if items:
        report.add("Robustness", *items)


def base_value(data: pd.DataFrame, axis: str, bases: dict[str, Any]) -> Any:
    """The axis's base value: the sweep's first value if it is in the data, else the lowest."""
    values = set(data[axis].dropna().tolist())
    if axis in bases and bases[axis] in values:
        return bases[axis]
    return min(values)


def sweep_bases(spec: dict[str, Any]) -> dict[str, Any]:
    """The first value of every swept axis (zipped axes included): the sweep's base point."""
    bases: dict[str, Any] = {}
    for name, value in spec.get("sweep", {}).items():
        if name == "zip":
            for group in value if isinstance(value, list) else [value]:
                bases.update({k: v[0] for k, v in group.items() if v})
        elif isinstance(value, list) and value:
            bases[name] = value[0]
    return bases


def _paired_robustness(
    data: pd.DataFrame,
    axis: str,
    name: str,
    base: Any,
    within: list[str],
    seed: int,
    resamples: int,
) -> list[Any]:
    """Tables of paired differences along one fault axis: each policy at each level
    against itself at the base value, and CE-DQN - DQN at each level."""
    column = axis.removeprefix("scenario.").removeprefix("runtime.")
    levels = sorted(data[axis].dropna().unique())
    stats = ("success", "rmst")
    rows, head = [], []
    unpaired = 0
    for policy in sorted(data["policy"].unique()):
        mine = data[data["policy"] == policy]
        reference = mine[mine[axis] == base]
        for level in levels:
            if level == base:
                continue
            here = mine[mine[axis] == level]
            if here.empty or reference.empty:
                continue
            d = paired.compare(here, reference, within, stats, seed=seed, resamples=resamples)
            unpaired += not d["rmst"].paired
            rows.append({column: level, "policy": policy, **_diff_columns(d, "Δ")})
    if {"dqn", "cedqn"} <= set(data["policy"]):
        for level in levels:
            at = data[data[axis] == level]
            a, b = at[at["policy"] == "cedqn"], at[at["policy"] == "dqn"]
            if a.empty or b.empty:
                continue
            d = paired.compare(a, b, within, stats, seed=seed, resamples=resamples)
            unpaired += not d["rmst"].paired
            head.append({column: level, **_diff_columns(d, "CE-DQN - DQN")})
    items: list[Any] = []
    if rows:
        items.append(
            TableBlock(
                pd.DataFrame(rows),
                f"robustness_{name}_paired",
                f"Each policy at each {axis} against itself at the base value {base:g}: "
                "Δ = level - base of success and of restricted-mean completion time, paired "
                "on matched episodes (same seed and episode_seed, same team and other "
                "settings), with 95% bootstrap intervals over pairs stratified by seed.",
            )
        )
    if head:
        items.append(
            TableBlock(
                pd.DataFrame(head),
                f"robustness_{name}_cedqn_vs_dqn",
                f"CE-DQN - DQN at each {axis}: success and restricted-mean completion "
                "differences (negative completion: CE-DQN faster), paired on matched episodes, "
                "95% bootstrap intervals over pairs stratified by seed.",
            )
        )
    if unpaired:
        items.append(
            f"{unpaired} of {len(rows) + len(head)} comparisons along {axis} found no matched "
            "episodes (no common random numbers between those cells): their rows have "
            "paired = False and unpaired intervals (each group resampled on its own)."
        )
    return items


def _diff_columns(d: dict[str, paired.PairedDiff], label: str) -> dict[str, object]:
    """The columns of one paired comparison: success and restricted-mean differences."""
    return {
        f"{label} success": paired.format_diff(d["success"], 1, percent=True),
        f"{label} completion (restricted mean)": paired.format_diff(d["rmst"]),
        "pairs": d["rmst"].n_pairs,
        "paired": d["rmst"].paired,
    }


def _moves_with(episodes: pd.DataFrame, axis: str, other: str) -> bool:
    """Whether ``other`` is zipped with ``axis`` (one value of ``other`` per value of ``axis``,
    and it does vary)."""
    if other == "team" or episodes[other].nunique() < 2:
        return False
    return bool((episodes.groupby(axis)[other].nunique() == 1).all())


def _trend_sentence(table: pd.DataFrame, axis: str) -> str:
    parts = []
    for policy, g in table.groupby("policy"):
        g = g.sort_values(axis)
        first, last = g.iloc[0], g.iloc[-1]
        parts.append(
            f"{policy}: success {first.success:.0%} → {last.success:.0%}, "
            f"restricted-mean completion {first.rmst:.1f} → {last.rmst:.1f}"
        )
    return (
        f"From {axis} = {table[axis].min():g} to {table[axis].max():g}: " + "; ".join(parts) + "."
    )


def add_messages(
    report: Report, episodes: pd.DataFrame, axes: list[str], bases: dict[str, Any]
) -> None:
    if episodes["messages_sent"].sum() == 0:
        return
    # per setting: pooling settings (bandwidth caps, task sizes) would mix their traffic
    settings = [a for a in axes if episodes[a].nunique() > 1]
    by = [*(settings or (["team"] if episodes["team"].nunique() > 1 else [])), "policy"]
    table = message_table(episodes, by)
    report.add(
        "Messages",
        TableBlock(
            table,
            "messages",
            "Messages per episode and the gate's send rate (messages per decision) per "
            "setting; drop rate over delivered + dropped copies.",
        ),
        *_tradeoff(report, episodes, axes, bases),
    )


def _tradeoff(
    report: Report, episodes: pd.DataFrame, axes: list[str], bases: dict[str, Any]
) -> list[Any]:
    """The messages-against-results figure, on the base setting of every swept axis but
    the team and the task size (other axes, a bandwidth cap say, would mix settings into
    one point); with several task sizes, the smallest (the training task)."""
    others = [a for a in axes if a != "team" and episodes[a].nunique(dropna=False) > 1]
    rows = episodes
    for axis in others:
        rows = rows[rows[axis] == base_value(rows, axis, bases)]
    points = []
    for (team, policy), group in rows.groupby(["team", "policy"], sort=True):
        sent, decisions = group["messages_sent"].sum(), group["decisions"].sum()
        points.append(
            {
                "team": team,
                "policy": policy,
                "send_rate": sent / max(decisions, 1),
                **summarize_group(group),
            }
        )
    path = figures.message_tradeoff(
        pd.DataFrame(points), report.folder / "figures" / "message_tradeoff.png"
    )
    where = f" ({', '.join(f'{a} = {rows[a].iloc[0]}' for a in others)})" if others else ""
    return [
        Figure(
            path,
            "Messages against results per team" + where + ": each policy's send rate "
            "(messages per robot decision) against its success and restricted-mean completion, "
            "95% intervals (bootstrap stratified by seed).",
        )
    ]

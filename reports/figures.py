"""Report figures (matplotlib, PNG): learning curves, completion time, robustness, replays.

Every figure has labelled axes with units, a legend, and 95% interval bands.
Completion time is the restricted mean up to the horizon (censoring-aware,
see ``reports.stats.tables``); success rate is drawn beside it so a fast but rarely
successful policy cannot look good.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.typing import LineStyleType

from reports.stats.robustness import axis_columns
from reports.stats.tables import summarize_group

matplotlib.use("Agg")
import matplotlib.pyplot as plt

POLICY_COLORS = {
    "dqn": "tab:blue",
    "cedqn": "tab:red",
    "dqn_shared": "tab:purple",
    "random": "0.55",
    "greedy": "tab:green",
    "sharing_greedy": "tab:olive",
    "oracle": "black",
}


def distinct_colors(policies: Sequence[str]) -> dict[str, Any]:
    """One colour per policy, no two alike (up to 20): the fixed colour of a known name,
    else the next colour of tab20 that no other policy of the figure has."""
    fixed = {p: POLICY_COLORS[p] for p in policies if p in POLICY_COLORS}
    named = matplotlib.colors.to_rgb
    taken = {named(c) for c in fixed.values()}
    tab20 = plt.get_cmap("tab20")
    palette = [named(tab20(i / 19)) for i in range(20)]
    free = iter(c for c in palette if c not in taken)
    return {p: fixed.get(p) or next(free, "0.3") for p in dict.fromkeys(policies)}


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_symlink():  # a file of this folder, never one a link points into
        path.unlink()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def learning_curves(curves: pd.DataFrame, path: Path, bin_size: int | None = None) -> Path:
    """Return and success per training episode: mean over seeds with a 95% band, per team.

    ``curves`` has columns policy, team, seed, episode, return, success.
    Episodes are grouped in bins of ``bin_size`` (default: about 40 bins per
    curve); the band is mean +- 1.96 standard errors across seeds of the
    per-seed bin means.
    """
    if bin_size is None:
        bin_size = max(
            5, int(curves.groupby(["policy", "team", "seed"])["episode"].max().min()) // 40
        )
    teams = sorted(curves["team"].unique())
    colors = distinct_colors(sorted(curves["policy"].astype(str).unique()))
    fig, axes = plt.subplots(
        2, len(teams), figsize=(4.2 * len(teams), 6.4), squeeze=False, sharex="col"
    )
    for col, team in enumerate(teams):
        for policy, group in curves[curves["team"] == team].groupby("policy", sort=True):
            group = group.assign(bin=(group["episode"] // bin_size) * bin_size + bin_size / 2)
            per_seed = group.groupby(["seed", "bin"])[["return", "success"]].mean().reset_index()
            for row, metric in enumerate(("return", "success")):
                stats = per_seed.groupby("bin")[metric].agg(["mean", "std", "count"])
                half = 1.96 * stats["std"].fillna(0) / np.sqrt(stats["count"])
                ax = axes[row][col]
                ax.plot(
                    stats.index,
                    stats["mean"],
                    color=colors[str(policy)],
                    label=f"{policy} ({per_seed['seed'].nunique()} seeds)",
                )
                ax.fill_between(
                    stats.index,
                    stats["mean"] - half,
                    stats["mean"] + half,
                    color=colors[str(policy)],
                    alpha=0.2,
                )
        axes[0][col].set_title(f"team {team}")
        axes[0][col].set_ylabel("team return per episode")
        axes[1][col].set_ylabel("success rate")
        axes[1][col].set_xlabel("training episode")
        axes[1][col].set_ylim(-0.05, 1.05)
        axes[0][col].legend(fontsize=8)
    return _save(fig, path)


def _curve_rows(frame: pd.DataFrame, x: str, by: Sequence[str]) -> pd.DataFrame:
    rows = []
    for key, group in frame.groupby([*by, x], sort=True):
        keys = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip([*by, x], keys, strict=True)), **summarize_group(group)})
    return pd.DataFrame(rows)


def completion_vs(
    frame: pd.DataFrame, x: str, path: Path, facet: str | None = None, x_label: str | None = None
) -> Path:
    """Restricted mean completion time and success against ``x``, a line per policy.

    One column of panels per value of ``facet`` (e.g. team), if given.
    """
    facets = sorted(frame[facet].unique()) if facet else [None]
    fig, axes = plt.subplots(
        2, len(facets), figsize=(4.2 * len(facets), 6.4), squeeze=False, sharex=True
    )
    by = ["policy"] + ([facet] if facet else [])
    table = _curve_rows(frame, x, by)
    policies = list(dict.fromkeys(frame["policy"]))
    colors = distinct_colors([str(p) for p in policies])
    horizon = float(frame["horizon"].max())
    for col, value in enumerate(facets):
        sub = table if facet is None else table[table[facet] == value]
        for policy in policies:
            line = sub[sub["policy"] == policy].sort_values(x)
            if line.empty:
                continue
            c = colors[str(policy)]
            for row, (metric, scale) in enumerate((("rmst", 1.0), ("success", 1.0))):
                ax = axes[row][col]
                ax.plot(line[x], line[metric] * scale, marker="o", color=c, label=str(policy))
                ax.fill_between(
                    line[x].astype(float),
                    line[f"{metric}_low"],
                    line[f"{metric}_high"],
                    color=c,
                    alpha=0.2,
                )
        top = axes[0][col]
        top.set_title(f"{facet} {value}" if facet else "")
        top.set_ylabel("completion time (time units)\nrestricted mean, censored at horizon")
        if len(frame["horizon"].unique()) == 1:
            top.axhline(horizon, color="0.7", linestyle=":", linewidth=1)
        axes[1][col].set_ylabel("success rate")
        axes[1][col].set_ylim(-0.05, 1.05)
        axes[1][col].set_xlabel(x_label or x)
        values = pd.to_numeric(frame[x], errors="coerce")
        if values.min() > 0 and values.max() / values.min() > 100:  # e.g. MTBF from 20 to 1e9
            axes[1][col].set_xscale("log")
        top.legend(fontsize=8)
    return _save(fig, path)


def replay_strip(
    frames: list[tuple[float, Any]], scenario: Any, path: Path, title: str = ""
) -> Path:
    """A strip of world frames (time, WorldState) from one replayed episode."""
    from testbed.world.render import draw_frame

    fig, axes = plt.subplots(1, len(frames), figsize=(2.6 * len(frames), 3.0), squeeze=False)
    for ax, (t, state) in zip(axes[0], frames, strict=True):
        draw_frame(state, scenario, ax=ax)
        ax.set_title(f"t = {t:.1f}\nlifted {int(state.lifted[0])}/{scenario.task_size}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=9, y=1.0)
        fig.subplots_adjust(top=0.8)
    return _save(fig, path)


def factor_effects(table: pd.DataFrame, settings: list[str], path: Path) -> Path:
    """A forest plot of ablation factors: each factor's effect on the gap ``a - b`` in
    success (points) and restricted-mean completion, with its 95% interval over training
    seeds, one row per factor and setting; the dotted line is "no effect"."""
    rows = table[table["episodes"] > 0].reset_index(drop=True)
    labels = [
        row["factor"]
        + "".join(
            f", {s.split('.')[-1]}={row[s]}" for s in settings if s in row and not pd.isna(row[s])
        )
        for _, row in rows.iterrows()
    ]
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.38 * len(rows) + 1.6), sharey=True)
    y = np.arange(len(rows))[::-1]
    for ax, (stat, scale, title) in zip(
        axes,
        (
            ("success", 100.0, "effect on success gap (points)"),
            ("rmst", 1.0, "effect on completion gap (time units, < 0 faster)"),
        ),
        strict=True,
    ):
        point = rows[f"{stat}_effect"].to_numpy(float) * scale
        low = rows[f"{stat}_effect_low"].to_numpy(float) * scale
        high = rows[f"{stat}_effect_high"].to_numpy(float) * scale
        ax.errorbar(
            point,
            y,
            xerr=[point - low, high - point],
            fmt="o",
            color="tab:red",
            ecolor="0.35",
            capsize=3,
            label="effect, 95% CI over seeds",
        )
        ax.axvline(0.0, color="0.3", linestyle=":", linewidth=1)
        ax.set_xlabel(title)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y)
    axes[0].set_yticklabels(labels, fontsize=8)
    axes[0].legend(loc="best", fontsize=8)
    return _save(fig, path)


def message_tradeoff(points: pd.DataFrame, path: Path) -> Path:
    """Messages against results, one column per team: the send rate (messages per robot
    decision) of each policy against its success (top) and restricted-mean completion
    (bottom), with 95% intervals. Policies that never send sit at 0; the points of the
    communicating policies are joined in send-rate order, so the trade-off reads as a
    curve. ``points`` has columns team, policy, send_rate and the success / rmst columns of
    :func:`reports.stats.tables.summarize_group`."""
    teams = sorted(points["team"].unique())
    colors = distinct_colors(sorted(points["policy"].astype(str).unique()))
    fig, axes = plt.subplots(
        2, len(teams), figsize=(4.2 * len(teams), 6.4), squeeze=False, sharex="col"
    )
    for col, team in enumerate(teams):
        rows = points[points["team"] == team].sort_values("send_rate")
        talking = rows[rows["send_rate"] > 0]
        for r, (stat, scale, label) in enumerate(
            (("success", 100.0, "success (%)"), ("rmst", 1.0, "completion (restricted mean)"))
        ):
            ax = axes[r][col]
            if len(talking) > 1:
                ax.plot(talking["send_rate"], talking[stat] * scale, color="0.7", zorder=1)
            for _, row in rows.iterrows():
                point = row[stat] * scale
                err = [[point - row[f"{stat}_low"] * scale], [row[f"{stat}_high"] * scale - point]]
                ax.errorbar(
                    row["send_rate"],
                    point,
                    yerr=err,
                    fmt="o",
                    color=colors[str(row["policy"])],
                    capsize=3,
                    zorder=2,
                )
                ax.annotate(
                    str(row["policy"]),
                    (row["send_rate"], point),
                    textcoords="offset points",
                    xytext=(4, 4),
                    fontsize=7,
                )
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0][col].set_title(f"team {team}")
        axes[1][col].set_xlabel("messages per robot decision")
    return _save(fig, path)


def family_curves(
    curves: pd.DataFrame,
    labels: dict[str, list[str]],
    units: dict[str, str],
    metric: str,
    path: Path,
    y_label: str,
    shares: bool = True,
) -> Path:
    """Small multiples, one panel per fault family: ``metric`` (success, time or return)
    against the family's level (base first), a line per policy with its 95% band, a line
    style per team; ``shares``: the metric is a share, drawn on [0, 1].

    ``curves`` holds :func:`reports.stats.robustness.curve_table` rows of every family;
    ``labels`` each family's tick labels and ``units`` the label of its x axis.
    """
    families = list(labels)
    cols = min(6, len(families))
    rows = -(-len(families) // cols)
    # panels get smaller as they get more: one or two families still read at full size
    width, height = (3.1, 2.7) if cols >= 3 else (4.6, 3.4)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    policies = sorted(curves["policy"].astype(str).unique())
    colors = distinct_colors(policies)
    teams = sorted(curves["team"].unique())
    line_styles: tuple[LineStyleType, ...] = ("-", "--", ":", "-.")
    styles = {t: line_styles[k] if k < len(line_styles) else "-" for k, t in enumerate(teams)}
    for k, family in enumerate(families):
        ax = axes[k // cols][k % cols]
        sub = curves[curves["family"] == family]
        # one line per policy, team and sweep point
        keys = ["policy", "team", *axis_columns(sub)]
        for point, line in sub.groupby(keys, sort=True):
            policy, team = point[0], point[1]
            line = line.sort_values("position")
            c = colors[str(policy)]
            ax.plot(line["position"], line[metric], styles[team], color=c, marker=".")
            ax.fill_between(
                line["position"],
                line[f"{metric}_low"],
                line[f"{metric}_high"],
                color=c,
                alpha=0.12,
            )
        ax.set_title(family, fontsize=9)
        ax.set_xlabel(units.get(family, ""), fontsize=7)
        ax.set_xticks(range(len(labels[family])))
        ax.set_xticklabels(labels[family], fontsize=6, rotation=20)
        if shares:
            ax.set_ylim(-0.05, 1.05)
        ax.tick_params(axis="y", labelsize=7)
        if k % cols == 0:
            ax.set_ylabel(y_label, fontsize=8)
    for k in range(len(families), rows * cols):
        axes[k // cols][k % cols].axis("off")
    handles = [plt.Line2D([], [], color=colors[p], label=p) for p in policies]
    if list(teams) != [0]:  # team 0: a foreign env's campaign, which has no teams
        handles += [
            plt.Line2D([], [], color="0.3", linestyle=styles[t], label=f"team {t}") for t in teams
        ]
    ncol = min(len(handles), max(3, 2 * cols))  # a legend no wider than the panels
    legend_rows = -(-len(handles) // ncol)
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=8)
    fig.tight_layout(rect=(0, 0.3 * legend_rows / (height * rows), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def retained_heatmap(table: pd.DataFrame, path: Path) -> Path:
    """Fault levels (rows, in the campaign's order) by policies (columns): the share of
    the value of communication retained (``retained_point``; NaN, drawn grey, where it is
    undefined), each cell annotated."""
    policies = sorted(table["policy"].astype(str).unique())
    rows = table.sort_values("order").drop_duplicates("order")
    names = [f"{f} {lv}" for f, lv in zip(rows["family"], rows["level"], strict=True)]
    grid = table.pivot_table(index="order", columns="policy", values="retained_point")
    grid = grid.reindex(index=rows["order"], columns=policies).to_numpy()
    fig, ax = plt.subplots(figsize=(2.6 + 1.3 * len(policies), 0.9 + 0.26 * len(names)))
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="0.8")
    image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), v in np.ndenumerate(grid):
        ax.text(j, i, f"{v:.2f}" if np.isfinite(v) else "-", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(policies)))
    ax.set_xticklabels(policies, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=7)
    ax.set_title("value of communication retained (success; 1 = nothing lost)", fontsize=9)
    fig.colorbar(image, ax=ax, fraction=0.04)
    return _save(fig, path)


def robustness_heatmap(table: pd.DataFrame, families: Sequence[str], path: Path) -> Path:
    """Families (rows) by policies (columns): the area under the success curve (left) and
    the degradation from the base (right), each cell annotated with its value."""
    policies = sorted(table["policy"].astype(str).unique())
    fig, axes = plt.subplots(
        1, 2, figsize=(2.0 + 1.5 * len(policies), 0.9 + 0.34 * len(families)), squeeze=False
    )
    for ax, (value, title, cmap, vmax) in zip(
        axes[0],
        (
            ("area", "area under the success curve (1 = always succeeds)", "viridis", 1.0),
            ("drop", "success lost across the family (base minus area)", "magma_r", None),
        ),
        strict=True,
    ):
        grid = table.pivot_table(index="family", columns="policy", values=value).reindex(
            index=families, columns=policies
        )
        top = vmax if vmax is not None else max(0.05, float(np.nanmax(grid.to_numpy())))
        image = ax.imshow(grid.to_numpy(), cmap=cmap, vmin=0.0, vmax=top, aspect="auto")
        for (i, j), v in np.ndenumerate(grid.to_numpy()):
            if np.isfinite(v):
                shade = image.norm(v)
                ax.text(
                    j,
                    i,
                    f"{v:.2f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if (shade < 0.5) == (cmap == "viridis") else "black",
                )
        ax.set_xticks(range(len(policies)))
        ax.set_xticklabels(policies, rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(len(families)))
        ax.set_yticklabels(list(families) if ax is axes[0][0] else [], fontsize=8)
        ax.set_title(title, fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.04)
    return _save(fig, path)

"""``testbed report DIR``: tables, figures and a plain-language reading of a campaign folder.

Reads only what the campaign stored (the SQLite store, learning curves,
replays). Works on a partial campaign: it reports what is there and says how
much is missing. Writes ``report.md``, a self-contained ``report.html``
(images embedded), ``tables/*.csv|md`` and ``figures/*.png``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from reports import ablation, figures, paired, robustness
from reports.blocks import Figure, Report, TableBlock, write_document
from reports.claims import warm_started
from reports.family_section import add_families
from reports.paired import PairedDiff
from reports.tables import (
    RESAMPLES,
    completion_table,
    format_ci,
    message_table,
    summarize_group,
)
from testbed.campaign.store import Store
from testbed.runtime.kernel import from_snapshot
from testbed.scenario import PAPER_TEAMS, paper_team_of

TASK = "scenario.task_size"
FAULT_PREFIXES = ("runtime.", "faults.", "scenario.team.disturbance")


def _team_of(scenario: dict[str, Any]) -> int | None:
    return paper_team_of(scenario["team"]["standard"], scenario["team"]["disturbance"])


def load_curves(training: pd.DataFrame, folder: Path | None = None) -> pd.DataFrame:
    """All learning curves with policy, team and seed columns.

    Curves are looked up where training wrote them, else under ``folder/policies``
    (a campaign folder copied or cloned elsewhere).
    """
    frames = []
    for row in training.itertuples():
        path = Path(row.curve)
        if not path.is_absolute() and folder is not None:  # stored relative to the folder
            path = folder / path
        if not path.exists() and folder is not None:
            path = folder / "policies" / path.name
        if not path.exists():
            continue
        curve = pd.read_csv(path)
        curve["policy"] = row.policy
        curve["seed"] = row.seed
        curve["team"] = _team_of(json.loads(row.scenario))
        frames.append(curve)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def pretty(frame: pd.DataFrame) -> pd.DataFrame:
    """The human version of a completion table: one 'value [low, high]' string per statistic."""
    keys = [
        c
        for c in frame.columns
        if not any(c.startswith(s) for s in _STATS) and c not in ("episodes", "censored")
    ]
    out = frame[keys].copy()
    out.columns = [c.removeprefix("scenario.").removeprefix("runtime.") for c in keys]
    out["episodes"] = frame["episodes"].astype(int)
    out["censored"] = frame["censored"].astype(int)
    out["success"] = [
        format_ci(r.success, r.success_low, r.success_high, 0, True) for r in frame.itertuples()
    ]
    out["completion (restricted mean)"] = [
        format_ci(r.rmst, r.rmst_low, r.rmst_high) for r in frame.itertuples()
    ]
    out["KM median"] = [
        format_ci(r.km_median, r.km_median_low, r.km_median_high) for r in frame.itertuples()
    ]
    out["mean of completed"] = [
        format_ci(r.mean_completed, r.mean_completed_low, r.mean_completed_high)
        for r in frame.itertuples()
    ]
    return out


_STATS = ("success", "rmst", "mean_completed", "iqm_completed", "km_median")


def write_report(folder: str | Path) -> Path:
    """Write the report of the campaign in ``folder``; returns the path of report.md."""
    folder = Path(folder)
    store = Store.open(folder)
    try:
        episodes = store.episodes_frame()
        training = store.training_frame()
        counts = store.counts()
        spec = json.loads(store.get_meta("spec") or "{}")
        command = store.get_meta("command")
        extensions = json.loads(store.get_meta("extensions") or "[]")
    finally:
        store.close()
    report = Report(folder)
    done, pending = counts.get("done", 0), counts.get("pending", 0)
    status = f"{done} of {done + pending} cells done ({counts['episodes']} episodes)."
    if pending:
        status += " **This campaign is partial:** the numbers below cover the finished cells only."
    name = spec.get("name", folder.name)
    # the command stored by the run that made the folder; folders from before it was kept
    # name the campaign file by the campaign's name
    command = command or f"testbed campaign run campaigns/{name}.toml --out {folder}"
    regenerate = (
        f"Regenerate with `{command} && testbed report {folder}` "
        "(a rerun resumes: only missing cells run)."
    )
    added = [
        f"Extended with `{e['name']}`: {e.get('description', '')}"
        + (f" (`{e['command']}`, after the command above)" if e.get("command") else "")
        for e in extensions
    ]
    report.add(
        "Campaign",
        f"`{name}`: {spec.get('description', '')}",
        *added,
        status,
        _pairing_mode_sentence(spec.get("pairing")),
        regenerate,
    )
    if episodes.empty:
        report.add("Results", "No episodes stored yet.")
        return write_document(report, spec)

    axes = [c for c in _swept(spec) if c in episodes.columns]
    if "team" not in episodes.columns:
        episodes["team"] = 0
    families = robustness.families_of(spec)
    every = episodes
    episodes = robustness.base_rows(episodes)  # the sections below read the clean base
    curves = load_curves(training, folder)
    _learning(report, curves)
    _main_table(report, episodes, axes)
    if families:
        add_families(report, every, families)
    _robustness(report, episodes, axes, spec.get("sweep_mode", "product"), sweep_bases(spec))
    _messages(report, episodes, axes, sweep_bases(spec))
    _head_to_head(report, episodes, axes)
    _factors(report, episodes, axes, spec.get("factors", []))
    for cedqn, dqn, label, suffix in CLAIM_PAIRS:
        _source_claims(report, *_as_pair(episodes, curves, cedqn, dqn), axes, label, suffix)
    _replay(report, folder, episodes, spec)
    return write_document(report, spec)


_PAIRING = {
    "policy_and_faults": (
        "every policy, fault level and team of one size plays the same episodes (the same "
        "layout, box queue, clocks and fault draws), so differences are computed per episode"
    ),
    "policy": (
        "the policies of one setting play the same episodes; fault levels do not, so only "
        "comparisons between policies are paired"
    ),
    "none": "every cell has its own episodes: no comparison is paired",
}


def _pairing_mode_sentence(pairing: str | None) -> str:
    """What the campaign's common random numbers make comparable."""
    if pairing not in _PAIRING:
        return "Episodes are not paired (a campaign from before common random numbers)."
    return f'Common random numbers (`pairing = "{pairing}"`): {_PAIRING[pairing]}.'


def _swept(spec: dict[str, Any]) -> list[str]:
    axes: list[str] = []
    for name, value in spec.get("sweep", {}).items():
        if name == "zip":
            for group in value if isinstance(value, list) else [value]:
                axes += list(group)
        else:
            axes.append(name)
    return axes


def _learning(report: Report, curves: pd.DataFrame) -> None:
    if curves.empty:
        return
    fig = figures.learning_curves(curves, report.folder / "figures" / "learning_curves.png")
    items: list[Any] = [
        Figure(
            fig,
            "Learning curves: team return and success per training episode; mean over seeds, 95% "
            "band (1.96 SE across seeds).",
        )
    ]
    early = curves[curves["episode"] < 1000]
    for team, group in curves.groupby("team"):
        means = {
            p: g.groupby("seed")["return"].mean()
            for p, g in early[early["team"] == team].groupby("policy")
        }
        finals = {}
        for policy, g in group.groupby("policy"):
            # each seed's own last 10 %: seeds end after different numbers of episodes
            last = g[g["episode"] >= g.groupby("seed")["episode"].transform("max") * 0.9]
            finals[policy] = last.groupby("seed")["return"].mean()
        if "dqn" in finals and "cedqn" in finals:
            items.append(
                _compare_sentence(
                    f"Team {team}, final return (last 10% of episodes, per-seed means)",
                    finals["cedqn"],
                    finals["dqn"],
                )
            )
        if "dqn" in means and "cedqn" in means:
            if warm_started(group[group["policy"] == "cedqn"]):
                items.append(
                    f"Team {team}: CE-DQN is warm-started from this DQN, so their early "
                    "training episodes are the same network's; early learning is not compared."
                )
            else:
                seen = int(min(early[early["team"] == team].groupby(["policy", "seed"]).size()))
                items.append(
                    _compare_sentence(
                        f"Team {team}, mean return over the first {seen} training episodes",
                        means["cedqn"],
                        means["dqn"],
                    )
                )
    report.add("Learning curves", *items)


def _compare_sentence(what: str, a: pd.Series, b: pd.Series) -> str:
    """CE-DQN (a) against DQN (b): means with 1.96 SE intervals and a plain verdict."""

    def ci(s: pd.Series) -> tuple[float, float, float]:
        half = 1.96 * s.std(ddof=1) / np.sqrt(len(s)) if len(s) > 1 else np.nan
        return float(s.mean()), float(s.mean() - half), float(s.mean() + half)

    ma, la, ha = ci(a)
    mb, lb, hb = ci(b)
    if np.isnan(la) or np.isnan(lb):
        verdict = "too few seeds to compare"
    elif la > hb:
        verdict = "CE-DQN is higher (intervals do not overlap)"
    elif lb > ha:
        verdict = "DQN is higher: CE-DQN does **not** beat DQN here (intervals do not overlap)"
    else:
        verdict = "no clear difference (intervals overlap)"
    return (
        f"{what}: CE-DQN {format_ci(ma, la, ha, 2)} vs DQN {format_ci(mb, lb, hb, 2)} "
        f"over {len(a)}/{len(b)} seeds: {verdict}."
    )


def _main_table(report: Report, episodes: pd.DataFrame, axes: list[str]) -> None:
    setting = [a for a in ("team", TASK) if a in axes] or ["team"]
    others = [a for a in axes if a not in setting]
    table = completion_table(episodes, [*setting, *others, "policy"])
    items: list[Any] = [
        TableBlock(
            pretty(table),
            "completion",
            "Completion per setting and policy. Success with 95% stratified bootstrap CI; "
            "completion time as restricted mean up to the horizon (censored runs count as the "
            "horizon, i.e. censored, never as completions), Kaplan-Meier median ('not reached' "
            "when fewer than half complete) and the mean over completed runs only.",
        ),
    ]
    if TASK in axes:
        fig = figures.completion_vs(
            episodes,
            TASK,
            report.folder / "figures" / "completion_vs_task_size.png",
            facet="team",
            x_label="task size K (boxes)",
        )
        items.append(
            Figure(
                fig,
                "Completion time (restricted mean, 95% CI band) and success against task size, "
                "per team.",
            )
        )
    report.add("Completion time", *items)


def _robustness(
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
            data, axis, name, _base_value(data, axis, bases), within, seed, resamples
        )
    if items:
        report.add("Robustness", *items)


def _base_value(data: pd.DataFrame, axis: str, bases: dict[str, Any]) -> Any:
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


def _messages(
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
        rows = rows[rows[axis] == _base_value(rows, axis, bases)]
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


def _head_to_head(
    report: Report,
    episodes: pd.DataFrame,
    axes: list[str],
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> None:
    """P(CE-DQN faster than DQN) per setting on matched episodes (paired), beside the
    all-pairs (unpaired) figure, and the CE-DQN - DQN restricted-mean completion
    difference with its paired/unpaired width ratio."""
    policies = set(episodes["policy"])
    if not {"dqn", "cedqn"} <= policies:
        return
    keys = [a for a in axes] or ["team"]
    rows = []
    completion: list[PairedDiff] = []
    for key, group in episodes.groupby(keys, sort=True):
        keys_t = key if isinstance(key, tuple) else (key,)
        a, b = group[group["policy"] == "cedqn"], group[group["policy"] == "dqn"]
        if a.empty or b.empty:
            continue
        diffs = paired.compare(
            a,
            b,
            within=keys,
            statistics=("faster", "rmst", "success"),
            seed=seed,
            resamples=resamples,
        )
        faster, rmst, success = diffs["faster"], diffs["rmst"], diffs["success"]
        completion.append(rmst)
        verdict = (
            "CE-DQN faster"
            if faster.low > 0.5
            else ("DQN faster" if faster.high < 0.5 else "no clear difference")
        )
        rows.append(
            {
                **dict(zip(keys, keys_t, strict=True)),
                "P(CE-DQN faster than DQN)": paired.format_diff(faster, 2),
                "all pairs (unpaired)": paired.format_unpaired(faster, 2),
                "CE-DQN - DQN completion": paired.format_diff(rmst),
                "width ratio": rmst.width_ratio,
                "CE-DQN - DQN success": paired.format_diff(success, 1, percent=True),
                "non-inferior": non_inferior(success, rmst),
                "pairs": faster.n_pairs,
                "paired": faster.paired,
                "reading": verdict,
            }
        )
    if not rows:
        return
    table = pd.DataFrame(rows)
    passed = int(table["non-inferior"].sum())
    wins = (table["reading"] == "CE-DQN faster").sum()
    losses = (table["reading"] == "DQN faster").sum()
    report.add(
        "CE-DQN against DQN",
        TableBlock(
            table,
            "cedqn_vs_dqn",
            "P(CE-DQN faster than DQN): where `paired`, on matched episodes (the same "
            "episode_seed and seed), the share of episodes CE-DQN completes sooner than DQN "
            "did on the same episode (censored runs rank last, ties count half), with a 95% "
            "bootstrap interval over pairs stratified by seed; where not paired, the all-pairs "
            "figure. 'All pairs (unpaired)': the probability that a random CE-DQN episode "
            "completes sooner than a random DQN episode, for reference. CE-DQN - DQN "
            "completion: restricted-mean difference (negative: CE-DQN faster), paired likewise; "
            "width ratio: its paired interval's width over the unpaired one's. Non-inferior: "
            f"success at most {NI_MARGIN * 100:.0f} points below DQN's and completion not "
            "clearly slower.",
        ),
        f"CE-DQN is clearly faster in {wins} of {len(table)} settings, clearly slower in "
        f"{losses}, and indistinguishable in {len(table) - wins - losses}. "
        f"These are {len(table)} separate 95% intervals: even with no real difference, "
        f"about {0.05 * len(table):.1f} of them would exclude 0.5 by chance, so "
        "a few isolated verdicts are not evidence on their own.",
        _pairing_sentence(completion, len(table)),
        f"Non-inferiority (CE-DQN's success at most {NI_MARGIN * 100:.0f} points below DQN's, "
        "point estimate on matched episodes, and its completion not clearly slower: the "
        f"paired interval of the difference reaches 0 or below): met in {passed} of "
        f"{len(table)} settings.",
    )


NI_MARGIN = 0.03  # success points CE-DQN may trail DQN by and still count as non-inferior


def non_inferior(success: PairedDiff, rmst: PairedDiff) -> bool:
    """CE-DQN non-inferior to DQN in one setting: its success no more than ``NI_MARGIN``
    below (point estimate of the paired difference) and its restricted-mean completion not
    clearly worse (the paired interval of CE-DQN - DQN reaches 0 or below)."""
    return bool(success.point >= -NI_MARGIN and rmst.low <= 0.0)


def _factors(
    report: Report, episodes: pd.DataFrame, axes: list[str], factors: list[dict[str, Any]]
) -> None:
    """The campaign's ablation factors (``[[factors]]``): each one's effect on the gap
    between its two policies, per setting it holds fixed, on matched episodes, with 95%
    t intervals over training seeds (reports.ablation); a table, a forest plot and a
    sentence per factor and setting on what it explains."""
    if not factors:
        return
    arms = [
        (
            f["name"],
            ablation.Arm(f["base"]["a"], f["base"]["b"], f["base"].get("where", {})),
            ablation.Arm(f["level"]["a"], f["level"]["b"], f["level"].get("where", {})),
        )
        for f in factors
    ]
    table = ablation.factor_table(episodes, arms, axes)
    if table.empty or not (table["episodes"] > 0).any():
        report.add("Ablation", "No factor has matched episodes yet: nothing is shown.")
        return
    settings = [a for a in axes if a in table.columns]
    shown = table[table["episodes"] > 0]

    def ci(row: pd.Series, name: str, scale: float, digits: int) -> str:
        point, low, high = (row[f"{name}{s}"] * scale for s in ("", "_low", "_high"))
        return format_ci(point, low, high, digits)

    rows = []
    for _, row in shown.iterrows():
        rows.append(
            {
                "factor": row["factor"],
                # a setting the factor does not hold fixed (it varies with the factor) is "-"
                **{s: ("-" if pd.isna(row[s]) else row[s]) for s in settings},
                "success gap, base (pts)": ci(row, "success_base", 100.0, 1),
                "success gap, level (pts)": ci(row, "success_level", 100.0, 1),
                "effect on success gap (pts)": ci(row, "success_effect", 100.0, 1),
                "completion gap, base": ci(row, "rmst_base", 1.0, 1),
                "completion gap, level": ci(row, "rmst_level", 1.0, 1),
                "effect on completion gap": ci(row, "rmst_effect", 1.0, 1),
                "seeds": int(row["seeds"]),
                "episodes": int(row["episodes"]),
            }
        )
    missing = table[table["episodes"] == 0]["factor"].tolist()
    path = figures.factor_effects(table, settings, report.folder / "figures" / "ablation.png")
    sentences = []
    for _, row in shown.iterrows():
        where = ", ".join(f"{s} = {row[s]}" for s in settings if not pd.isna(row[s]))
        sentences.append(
            f"**{row['factor']}** ({where}): {ablation.explains(row, 'success')} "
            f"Completion: {ablation.explains(row, 'rmst')}"
        )
    report.add(
        "Ablation",
        "Each factor compares two arms, each a gap between two policies (e.g. CE-DQN - DQN) "
        "on the rows its `where` selects; its effect is how much the gap moves from the base "
        "arm to the level arm, computed per episode on the episodes all four groups played "
        "(common random numbers), then averaged. Intervals are 95% Student t intervals over "
        "training seeds (each seed's episodes give one mean), so they include the variation "
        "from one trained network to the next. Success in points, completion as the "
        "restricted mean up to the horizon (censored runs count as the horizon).",
        TableBlock(
            pd.DataFrame(rows),
            "ablation",
            "Ablation factors: the gap in each arm and the factor's effect on it, with 95% "
            "t intervals over training seeds.",
        ),
        Figure(path, "Ablation: each factor's effect on the gap, 95% t interval over seeds."),
        *sentences,
        *(
            [f"No matched episodes for: {', '.join(missing)} (nothing is shown for them)."]
            if missing
            else []
        ),
    )


def _pairing_sentence(completion: list[PairedDiff], settings: int) -> str:
    """What pairing bought: the median paired/unpaired width ratio of the CE-DQN - DQN
    completion interval over the settings, or a plain note that nothing paired."""
    n_paired = sum(d.paired for d in completion)
    if n_paired == 0:
        return (
            "No CE-DQN and DQN episodes matched (this campaign did not use common random "
            'numbers, or ran with pairing = "none"): every figure above is unpaired.'
        )
    ratio = paired.median_width_ratio(completion)
    text = (
        f"Pairing on matched episodes: over {n_paired} of {settings} settings, the paired 95% "
        "interval of the CE-DQN - DQN restricted-mean completion difference has a median width "
        f"of {ratio:.2f} times the unpaired one"
        if np.isfinite(ratio)
        else f"Pairing on matched episodes in {n_paired} of {settings} settings (no width ratio: "
        "the intervals are degenerate)"
    )
    if n_paired < settings:
        text += f"; {settings - n_paired} settings had no matched episodes and are unpaired"
    return text + "."


# The CE-DQN / DQN pairs the source claims are checked for, each under its own title when
# the campaign has both policies: (CE-DQN's name, DQN's name, title suffix, table suffix).
# Beside the defaults: DQN trained on as long as CE-DQN (its warm start's budget), CE-DQN
# from scratch (the source's method, DQN's budget), and the source training profile.
CLAIM_PAIRS: tuple[tuple[str, str, str, str], ...] = (
    ("cedqn", "dqn", "", ""),
    ("cedqn", "dqn_long", " (against DQN trained as long)", "_long"),
    ("cedqn_scratch", "dqn", " (CE-DQN from scratch)", "_scratch"),
    ("cedqn_source", "dqn_source", " (source profile)", "_source"),
)


def _as_pair(
    episodes: pd.DataFrame, curves: pd.DataFrame, cedqn: str, dqn: str
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The rows of one CE-DQN / DQN pair, renamed ``cedqn`` and ``dqn``."""
    names = {cedqn: "cedqn", dqn: "dqn"}

    def pick(frame: pd.DataFrame) -> pd.DataFrame:
        if frame.empty or "policy" not in frame.columns:
            return frame
        rows = frame[frame["policy"].isin(list(names))]
        return rows.assign(policy=rows["policy"].map(names))

    return pick(episodes), pick(curves)


def _source_claims(
    report: Report,
    episodes: pd.DataFrame,
    curves: pd.DataFrame,
    axes: list[str] | None = None,
    label: str = "",
    suffix: str = "",
) -> None:
    """The source paper's six claims about CE-DQN, each with its measure and verdict."""
    from reports import claims

    if not {"dqn", "cedqn"} <= set(episodes["policy"]) or TASK not in episodes.columns:
        return  # the claims are about task sizes: only campaigns that sweep them
    items: list[Any] = [
        claims.__doc__.split("\n\n")[1].replace("\n", " ") if claims.__doc__ else ""
    ]
    if not curves.empty:
        learning = claims.learning_claims(curves)
        if not learning.empty:
            items.append(
                TableBlock(
                    learning,
                    f"claims_learning{suffix}",
                    "Claims 1-3, per team: per-seed means with t intervals over seeds; the "
                    "verdict compares CE-DQN with DQN seed by seed (same training seeds).",
                )
            )
    table = claims.completion_claims(episodes, within=axes or ())
    if table.empty:
        report.add(f"Source claims{label}", *items)
        return
    shown = table.drop(columns=["gap"])
    shown.columns = [str(c).removeprefix("scenario.") for c in shown.columns]
    items.append(
        TableBlock(
            shown,
            f"claims_completion{suffix}",
            "Claim 4, per team and task size: restricted-mean completion time (censored at the "
            "horizon); DQN - CE-DQN > 0 means CE-DQN is faster. Where `paired`, DQN - CE-DQN "
            "and CE-DQN - DQN success are means of per-episode differences on matched "
            "episodes (same seed and episode_seed), with 95% bootstrap intervals over pairs "
            "stratified by seed, and the verdict uses that interval; 'unpaired' is the "
            "independent-groups interval on the same rows, and the width ratio is paired over "
            "unpaired. Rows not paired use the unpaired interval.",
        )
    )
    if not table["paired"].all():
        items.append(
            f"{int((~table['paired']).sum())} of {len(table)} claim-4 settings had no matched "
            "CE-DQN and DQN episodes (no common random numbers): their verdicts use unpaired "
            "intervals."
        )
    holds = (table["verdict"] == "holds").sum()
    fails = table["verdict"].str.startswith("fails").sum()
    items.append(
        f"Claim 4 (CE-DQN faster for every team): holds in {holds} of {len(table)} settings, "
        f"fails (DQN faster) in {fails}, not shown in {len(table) - holds - fails}."
    )
    if TASK in table.columns and "team" in table.columns:
        for team, group in table.groupby("team"):
            items.append(f"Claim 5, team {team}: {claims.gap_trend(group, TASK)}.")
        with_d = table.assign(
            disturbance=[PAPER_TEAMS.get(int(t), (0, np.nan))[1] for t in table["team"]]
        )
        items.append(f"Claim 6 (all task sizes): {claims.gap_trend(with_d, 'disturbance')}.")
    report.add(f"Source claims{label}", *items)


# Which stored replay the report shows: the user's own policy first, then a learned one,
# then a baseline (by kind, never by the name a campaign gives it).
_REPLAY_PREFERENCE = ("import", "cedqn", "dqn", "dqn_shared", "greedy", "random")


def _replay(
    report: Report, folder: Path, episodes: pd.DataFrame, spec: dict[str, Any] | None = None
) -> None:
    by_policy = episodes.drop_duplicates("cell").set_index("cell")["policy"]
    # replays of the cells reported on (a robustness campaign's: the clean base's)
    replays = [p for p in sorted((folder / "replays").glob("*.jsonl")) if p.stem in by_policy]
    if not replays:
        return
    policies = (spec or {}).get("policies", [])
    order = {p["name"]: i for i, p in enumerate(policies)}
    kinds = {p["name"]: p.get("kind", "") for p in policies}

    def rank(path: Path) -> tuple[int, int, str]:
        name = str(by_policy.get(path.stem, ""))
        kind = kinds.get(name, "")
        place = _REPLAY_PREFERENCE.index(kind) if kind in _REPLAY_PREFERENCE else 0
        return (place, order.get(name, len(order)), path.stem)

    path = min(replays, key=rank)
    snaps = [json.loads(line) for line in path.read_text().splitlines() if line]
    cell = episodes[episodes["cell"] == path.stem].iloc[0]
    scenario = _scenario_of(folder, path.stem)
    picks = np.unique(np.linspace(0, len(snaps) - 1, min(8, len(snaps))).astype(int))
    frames = [(snaps[i]["t"], from_snapshot(snaps[i], scenario)) for i in picks]
    fig = figures.replay_strip(
        frames,
        scenario,
        folder / "figures" / "replay.png",
        title=f"{cell['policy']}, team {cell.get('team', '')}, cell {path.stem[:8]}, episode 0",
    )
    report.add(
        "Replay",
        Figure(
            fig,
            f"Eight frames of one stored episode of `{cell['policy']}` (robots: blue standard, "
            "orange disturbance, grey X crashed; boxes: light tan weight 1, dark brown "
            "weight 2).",
        ),
    )


def _scenario_of(folder: Path, key: str) -> Any:
    from testbed.scenario import Scenario

    store = Store.open(folder)
    try:
        row = store.db.execute("SELECT config FROM cells WHERE key = ?", (key,)).fetchone()
    finally:
        store.close()
    return Scenario.model_validate(json.loads(row[0])["scenario"])

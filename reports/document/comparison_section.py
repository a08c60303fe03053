"""The report's sections that compare two policies: CE-DQN against DQN per setting
(paired, with non-inferiority), the campaign's ablation factors, and the source paper's
six claims for each CE-DQN / DQN pair the campaign holds."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from reports import figures
from reports.document.blocks import Figure, Report, TableBlock
from reports.stats import ablation, paired
from reports.stats.claims import TASK
from reports.stats.paired import PairedDiff
from reports.stats.tables import RESAMPLES, format_ci
from testbed.world.scenario import PAPER_TEAMS


def add_head_to_head(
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
                "non-inferior": non_inferior(success, rmst, float(group["horizon"].max())),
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
            f"the interval of the success difference above -{NI_MARGIN * 100:.0f} points and "
            "that of the completion difference below "
            f"+{NI_COMPLETION_MARGIN * 100:.0f} % of the horizon.",
        ),
        f"CE-DQN is clearly faster in {wins} of {len(table)} settings, clearly slower in "
        f"{losses}, and indistinguishable in {len(table) - wins - losses}. "
        f"These are {len(table)} separate 95% intervals: even with no real difference, "
        f"about {0.05 * len(table):.1f} of them would exclude 0.5 by chance, so "
        "a few isolated verdicts are not evidence on their own.",
        _pairing_sentence(completion, len(table)),
        f"Non-inferiority (the paired 95% interval of CE-DQN - DQN success above "
        f"-{NI_MARGIN * 100:.0f} points, and that of the restricted-mean completion "
        f"difference below +{NI_COMPLETION_MARGIN * 100:.0f} % of the horizon): shown in "
        f"{passed} of {len(table)} settings; where it is not, the intervals are too wide or "
        "CE-DQN is worse, and the table's intervals say which.",
    )


NI_MARGIN = 0.03  # success CE-DQN may trail DQN by (3 points) and still be non-inferior
# restricted-mean completion CE-DQN may trail DQN by, as a share of the horizon (the
# restriction): 15 control periods at the paper's horizon of 500
NI_COMPLETION_MARGIN = 0.03


def non_inferior(success: PairedDiff, rmst: PairedDiff, horizon: float) -> bool:
    """CE-DQN non-inferior to DQN in one setting, a statement about intervals: the paired
    95% interval of the success difference CE-DQN - DQN lies above ``-NI_MARGIN`` (its
    lower bound) and that of the restricted-mean completion difference below
    ``+NI_COMPLETION_MARGIN * horizon`` (its upper bound). A point estimate inside the
    margins with an interval that crosses one is not enough: nothing is shown there."""
    return bool(success.low > -NI_MARGIN and rmst.high < NI_COMPLETION_MARGIN * horizon)


def add_factors(
    report: Report, episodes: pd.DataFrame, axes: list[str], factors: list[dict[str, Any]]
) -> None:
    """The campaign's ablation factors (``[[factors]]``): each one's effect on the gap
    between its two policies, per setting it holds fixed, on matched episodes, with 95%
    t intervals over training seeds (reports.stats.ablation); a table, a forest plot and a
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


def as_pair(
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


def add_source_claims(
    report: Report,
    episodes: pd.DataFrame,
    curves: pd.DataFrame,
    axes: list[str] | None = None,
    label: str = "",
    suffix: str = "",
) -> None:
    """The source paper's six claims about CE-DQN, each with its measure and verdict."""
    from reports.stats import claims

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

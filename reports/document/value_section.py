"""The report's "Value of communication" section (``reports.stats.value``): for each policy that
the campaign plays with no channel, what its messages are worth on the perfect channel
of the clean base, and what share of that each network and body fault level leaves.

A campaign asks for it with a family named ``no_channel`` (:data:`NO_CHANNEL`): one level
at which every message is lost (``runtime.network.loss = { kind = "bernoulli", p = 1.0 }``),
beside a base whose channel is perfect. Every other family's levels are then read as
value retained.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from reports import figures
from reports.document.blocks import Figure, Report, TableBlock
from reports.stats import paired, robustness, value
from reports.stats.tables import RESAMPLES, format_ci, proportion_ci

NO_CHANNEL = "no_channel"
# (a, b): how much more of its value policy a keeps than b at each level, paired
RETAINED_PAIRS = (("cedqn_robust", "cedqn"), ("cedqn_async_robust", "cedqn_async"))
# the silent twin every communicating policy is compared with on the perfect channel: the
# first of these the campaign holds (DQN at the warm-started policies' budget first)
SILENT_TWINS = ("dqn_long", "dqn")
CLIFF = 0.5  # a fall of half the value or more between two adjacent levels is a cliff


def add_value_of_communication(
    report: Report,
    episodes: pd.DataFrame,
    families: list[robustness.Family],
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> None:
    """Value of communication per policy and team, value retained per family and level
    (table and heat map), and one reading per family."""
    if NO_CHANNEL not in {f.name for f in families} or "family" not in episodes.columns:
        return
    base = episodes[episodes["family"] == robustness.BASE]
    silent = episodes[episodes["family"] == NO_CHANNEL]
    talkers = _talkers(base, silent)
    worth = _value_table(base, silent, talkers, seed, resamples)
    triples = _triples(episodes, base, silent, families, talkers)
    retained = _retained_table(triples, seed, resamples)
    compared = _compared_table(triples, seed, resamples)
    items: list[Any] = [
        "The clean base is the perfect channel (instant, lossless) and the `no_channel` "
        "level loses every message; both play the same episodes as every fault level. "
        "**Value of communication**: perfect minus none, paired per episode (success in "
        "points; restricted-mean completion in periods, negative = messages make the team "
        "faster). **Value retained** at a fault level: (fault - none) / (perfect - none), a "
        "ratio of means over the episodes played in all three arms, with a 95% bootstrap "
        "interval over those episodes within seeds (above 100 %: the level did better than "
        "the perfect channel); where the value of communication itself is not shown (its "
        "interval reaches 0) the share is undefined and says so. Policies that send no "
        "message on the perfect channel have no value to retain and are left out.",
        TableBlock(
            worth,
            "value_of_communication",
            "Per policy and team: success on the perfect channel and with none (Wilson "
            "intervals), and the paired value of communication with 95% intervals.",
        ),
    ]
    twin = next((t for t in SILENT_TWINS if t in set(base["policy"].astype(str))), None)
    if twin is not None:
        items.append(
            TableBlock(
                _against(base, talkers, twin, seed, resamples),
                "communicating_vs_silent",
                f"On the perfect channel, each communicating policy minus `{twin}` (which "
                "sends nothing), paired on the same episodes, with 95% intervals: what the "
                "policy with its messages does against a learner of the same budget alone.",
            )
        )
    if not retained.empty:
        out = report.folder / "figures" / "value_retained.png"
        teams = " (teams pooled)" if episodes["team"].nunique() > 1 else ""
        items += [
            Figure(
                figures.retained_heatmap(retained, out),
                "Share of the value of communication (success) each fault level leaves, per "
                f"policy{teams}; grey: undefined (no value to retain).",
            ),
            TableBlock(
                retained.drop(columns=["retained_point", "order"]),
                "value_retained",
                f"Per family, level and policy{teams}: value retained in success and "
                "in restricted-mean completion, with 95% intervals, and the matched episodes.",
                inline=False,
            ),
            *_readings(retained, families),
        ]
    if not compared.empty:
        items.append(
            TableBlock(
                compared,
                "value_retained_compared",
                "Per family and level: the share of its value one policy keeps minus the "
                "share the other keeps, paired on the episodes both played (95% bootstrap "
                "interval; positive: the first keeps more).",
                inline=False,
            )
        )
    report.add("Value of communication", *items)


def _talkers(base: pd.DataFrame, silent: pd.DataFrame) -> list[str]:
    """The policies played with no channel that send messages on the perfect one."""
    played = set(silent["policy"].astype(str))
    if "messages_sent" not in base.columns:
        return sorted(played)
    sent = base.groupby(base["policy"].astype(str))["messages_sent"].sum()
    return sorted(p for p in played if sent.get(p, 0) > 0)


def _value_table(
    base: pd.DataFrame, silent: pd.DataFrame, talkers: list[str], seed: int, resamples: int
) -> pd.DataFrame:
    rows = []
    for policy in talkers:
        for team in sorted(set(silent["team"])):
            a = base[(base["policy"] == policy) & (base["team"] == team)]
            b = silent[(silent["policy"] == policy) & (silent["team"] == team)]
            if a.empty or b.empty:
                continue
            diffs = paired.compare(
                a, b, statistics=("success", "rmst"), seed=seed, resamples=resamples
            )
            rmst_none = float(value.outcome(b, "rmst").mean())
            rows.append(
                {
                    "policy": policy,
                    "team": team,
                    "success, perfect": _share(a),
                    "success, none": _share(b),
                    "value (success)": paired.format_diff(diffs["success"], 1, percent=True),
                    "value (completion)": paired.format_diff(diffs["rmst"]),
                    "completion shorter by": f"{-diffs['rmst'].point / rmst_none * 100:.0f} %",
                    "pairs": diffs["success"].n_pairs,
                }
            )
    return pd.DataFrame(rows)


Triples = dict[tuple[int, str, str, str], pd.DataFrame]  # (order, family, level, policy)


def _triples(
    episodes: pd.DataFrame,
    base: pd.DataFrame,
    silent: pd.DataFrame,
    families: list[robustness.Family],
    talkers: list[str],
) -> Triples:
    """The matched (fault, perfect, none) episodes of every level and policy, in the
    campaign's order of families and levels."""
    out: Triples = {}
    order = 0
    for family in families:
        if family.name == NO_CHANNEL:
            continue
        levels = episodes[episodes["family"] == family.name]
        for level, label in enumerate(family.labels, start=1):
            at = levels[levels["level"] == level]
            order += 1
            for policy in talkers:
                fault, perfect, none = (f[f["policy"] == policy] for f in (at, base, silent))
                triples = value.match_triples(fault, perfect, none, within=["team"])
                if not triples.empty:
                    out[(order, family.name, label, policy)] = triples
    return out


def _against(
    base: pd.DataFrame, talkers: list[str], twin: str, seed: int, resamples: int
) -> pd.DataFrame:
    rows = []
    b = base[base["policy"] == twin]
    for policy in talkers:
        a = base[base["policy"] == policy]
        diffs = paired.compare(
            a, b, within=["team"], statistics=("success", "rmst"), seed=seed, resamples=resamples
        )
        rows.append(
            {
                "policy": policy,
                "against": twin,
                "success": paired.format_diff(diffs["success"], 1, percent=True),
                "completion (restricted mean)": paired.format_diff(diffs["rmst"]),
                "pairs": diffs["success"].n_pairs,
            }
        )
    return pd.DataFrame(rows)


def _share(frame: pd.DataFrame) -> str:
    """Success with its Wilson interval."""
    return format_ci(*proportion_ci(int(frame["completed"].sum()), len(frame)), 0, True)


def _retained_table(triples: Triples, seed: int, resamples: int) -> pd.DataFrame:
    rows = []
    for (order, family, label, policy), matched in triples.items():
        success = value.retained_of(matched, "success", seed, resamples)
        rmst = value.retained_of(matched, "rmst", seed, resamples)
        rows.append(
            {
                "family": family,
                "level": label,
                "policy": policy,
                "retained (success)": value.format_retained(success),
                "retained (completion)": value.format_retained(rmst),
                "pairs": success.n_pairs,
                "retained_point": success.point if success.defined else np.nan,
                "order": order,
            }
        )
    return pd.DataFrame(rows)


def _compared_table(triples: Triples, seed: int, resamples: int) -> pd.DataFrame:
    rows = []
    for (order, family, label, policy), matched in triples.items():
        for a, b in RETAINED_PAIRS:
            other = triples.get((order, family, label, b))
            if policy != a or other is None:
                continue
            row: dict[str, Any] = {"family": family, "level": label, "a - b": f"{a} - {b}"}
            for statistic, name in (("success", "success"), ("rmst", "completion")):
                point, low, high, n = value.retained_difference(
                    matched, other, statistic, seed, resamples
                )
                row[f"retained, {name}"] = (
                    f"{point * 100:+.0f} [{low * 100:+.0f}, {high * 100:+.0f}] points"
                    if np.isfinite(point)
                    else "undefined"
                )
                row["episodes"] = n
            rows.append(row)
    return pd.DataFrame(rows)


def _readings(retained: pd.DataFrame, families: list[robustness.Family]) -> list[str]:
    """One sentence per family and policy: graceful, or a cliff and where."""
    out = []
    for family in families:
        part = retained[retained["family"] == family.name]
        if part.empty:
            continue
        clauses = []
        for policy, rows in part.groupby("policy", sort=True):
            shares = [1.0, *rows.sort_values("order")["retained_point"].to_list()]
            labels = ["the base", *rows.sort_values("order")["level"].astype(str).to_list()]
            if not np.all(np.isfinite(shares)):
                clauses.append(f"{policy}: undefined at some level (no value to retain)")
                continue
            falls = -np.diff(shares)
            k = int(np.argmax(falls))
            last = f"{shares[-1] * 100:.0f} % left at {labels[-1]}"
            if falls[k] >= CLIFF:
                clauses.append(
                    f"{policy}: a cliff between {labels[k]} and {labels[k + 1]} "
                    f"({shares[k] * 100:.0f} % to {shares[k + 1] * 100:.0f} %), {last}"
                )
            else:
                clauses.append(f"{policy}: graceful, {last}")
        out.append(
            f"**{family.title}** (point estimates; intervals in the table): "
            + "; ".join(clauses)
            + "."
        )
    return out

"""The source paper's claims about CE-DQN against DQN, checked point by point on stored results.

Wu & Suh (IMECE2024) claim that CE-DQN's learning curve (1) rises faster
early (about the first 1000 training episodes) and (2) is smoother, (3) ends
at a higher reward, and (4) completes tasks faster for every team, (5) with
the gap growing with task size and (6) with the number of disturbance robots.
Each check below states its measure; a claim "holds" only where the 95%
intervals separate, "fails" where they separate the other way, and is "not
shown" where they overlap. Completion (claim 4) is compared on matched
episodes where the campaign used common random numbers (``reports.stats.paired``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from reports.stats.paired import compare
from reports.stats.tables import observed_times, proportion_ci

TASK = "scenario.task_size"


def _seed_ci(values: pd.Series) -> tuple[float, float, float]:
    """Mean over seeds with a t interval (seeds are the independent units)."""
    v = values.dropna().to_numpy(float)
    if len(v) < 2:
        return (float(v.mean()) if len(v) else np.nan, np.nan, np.nan)
    half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return (float(v.mean()), float(v.mean() - half), float(v.mean() + half))


def _verdict(diff: tuple[float, float, float]) -> str:
    _, low, high = diff
    if np.isnan(low):
        return "not shown (too few seeds)"
    if low > 0:
        return "holds"
    if high < 0:
        return "fails (DQN is ahead)"
    return "not shown (intervals overlap)"


def _paired_diff(a: pd.Series, b: pd.Series) -> tuple[float, float, float]:
    """CE-DQN minus DQN per seed (seeds pair the two: same training seed)."""
    joined = pd.concat([a.rename("a"), b.rename("b")], axis=1).dropna()
    return _seed_ci(joined["a"] - joined["b"])


NOT_TESTED_WARM = "not tested (CE-DQN starts as this DQN: its early curve is the DQN's)"


def warm_started(curves: pd.DataFrame) -> bool:
    """Whether these curves begin with a DQN phase (a warm start's ``phase`` 0 rows)."""
    return "phase" in curves.columns and bool((curves["phase"] == 0).any())


def learning_claims(curves: pd.DataFrame, early: int = 1000) -> pd.DataFrame:
    """Claims 1-3 per team from learning curves (policy, team, seed, episode, return).

    A CE-DQN warm-started from DQN (``phase`` column) spends its first episodes as that
    very DQN, so claims 1 and 2, about how it learns from scratch, are not tested there;
    claim 3 compares the ends of training (CE-DQN's after its message phase)."""
    rows = []
    for team, group in curves.groupby("team"):
        per: dict[str, dict[str, pd.Series]] = {}
        for policy, g in group.groupby("policy"):
            by_seed = g.sort_values("episode").groupby("seed")
            last = g[g["episode"] >= g.groupby("seed")["episode"].transform("max") * 0.9]
            per[str(policy)] = {
                "early": g[g["episode"] < early].groupby("seed")["return"].mean(),
                # roughness: std of the return's episode-to-episode change (lower = smoother)
                "rough": by_seed["return"].apply(lambda r: float(np.std(np.diff(r.to_numpy())))),
                "final": last.groupby("seed")["return"].mean(),
            }
        if not {"dqn", "cedqn"} <= per.keys():
            continue
        for claim, key, sign in (
            ("1. rises faster early (mean return, first 1000 episodes)", "early", 1.0),
            (
                "2. smoother (std of episode-to-episode return change; lower is smoother)",
                "rough",
                -1.0,
            ),
            ("3. higher final reward (mean return, last 10% of episodes)", "final", 1.0),
        ):
            warm = key != "final" and warm_started(group[group["policy"] == "cedqn"])
            diff = _paired_diff(per["cedqn"][key] * sign, per["dqn"][key] * sign)
            rows.append(
                {
                    "claim": claim,
                    "team": team,
                    "CE-DQN": "-" if warm else _fmt(_seed_ci(per["cedqn"][key])),
                    "DQN": _fmt(_seed_ci(per["dqn"][key])),
                    "verdict": NOT_TESTED_WARM if warm else _verdict(diff),
                }
            )
    return pd.DataFrame(rows)


def completion_claims(
    episodes: pd.DataFrame,
    within: Sequence[str] = (),
    seed: int = 0,
    resamples: int = 2000,
) -> pd.DataFrame:
    """Claim 4 per team and task size: restricted-mean completion time, DQN minus CE-DQN
    (positive: CE-DQN faster), paired on matched episodes (same ``cell_seed`` and
    ``episode_seed``, and the same value of every ``within`` column, e.g. the other
    swept axes), with a 95% bootstrap interval over pairs stratified by seed.

    Columns: the setting, each policy's mean completion and success, ``DQN - CE-DQN``
    (the interval the verdict uses: paired, or unpaired when nothing matched),
    ``DQN - CE-DQN unpaired`` (the independent-groups interval on the same rows, for
    reference), ``width ratio`` (paired/unpaired), ``CE-DQN - DQN success`` (paired
    like the completion difference), ``pairs``, ``paired``, ``gap`` (the point
    estimate of ``DQN - CE-DQN``) and ``verdict``.
    """
    rows = []
    keys = [k for k in ("team", TASK) if k in episodes.columns]
    for key, group in episodes.groupby(keys):
        keys_t = key if isinstance(key, tuple) else (key,)
        a, b = group[group["policy"] == "cedqn"], group[group["policy"] == "dqn"]
        if a.empty or b.empty:
            continue
        ta, tb = observed_times(a), observed_times(b)
        diffs = compare(
            b,
            a,
            within=[*keys, *within],
            statistics=("rmst", "success"),
            seed=seed,
            resamples=resamples,
        )
        diff, success = diffs["rmst"], diffs["success"].negated()
        success_a = proportion_ci(int(a["completed"].sum()), len(a))
        success_b = proportion_ci(int(b["completed"].sum()), len(b))
        rows.append(
            {
                **dict(zip(keys, keys_t, strict=True)),
                "CE-DQN completion": f"{ta.mean():.1f}",
                "DQN completion": f"{tb.mean():.1f}",
                "DQN - CE-DQN": _fmt(diff.interval()),
                "DQN - CE-DQN unpaired": _fmt(diff.unpaired_interval()),
                "width ratio": diff.width_ratio,
                "CE-DQN success": _fmt(success_a, percent=True),
                "DQN success": _fmt(success_b, percent=True),
                "CE-DQN - DQN success": _fmt(success.interval(), percent=True),
                "pairs": diff.n_pairs,
                "paired": diff.paired,
                "gap": float(diff.point),
                "verdict": _verdict(diff.interval()),
            }
        )
    return pd.DataFrame(rows)


def gap_trend(table: pd.DataFrame, by: str) -> str:
    """Claims 5 and 6: does the gap (DQN - CE-DQN) grow with ``by``? Spearman's rank correlation."""
    if table.empty or table[by].nunique() < 3:
        return f"not enough values of {by} to judge a trend"
    rho, p = stats.spearmanr(table[by], table["gap"])
    direction = "grows" if rho > 0 else "shrinks"
    strength = "significant" if p < 0.05 else "not significant"
    return f"the gap {direction} with {by} (Spearman rho = {rho:.2f}, p = {p:.3f}, {strength})"


def _fmt(ci: tuple[float, float, float], percent: bool = False) -> str:
    point, low, high = ci
    scale, unit = (100.0, "%") if percent else (1.0, "")
    if np.isnan(point):
        return "-"
    if np.isnan(low):
        return f"{point * scale:.2f}{unit}"
    return f"{point * scale:.2f}{unit} [{low * scale:.2f}, {high * scale:.2f}]"

"""Fault families (a campaign's ``[[families]]``): curves against severity, one number per
policy and family, and the paired comparisons a robustness reading rests on.

A family's curve has the clean base at position 0 and its levels at positions 1..n. With
common random numbers every position plays the same episodes, so each episode (a policy,
team, seed and episode seed) has one outcome per position, and any weighted sum of those
outcomes is a per-episode number whose mean has an ordinary (stratified bootstrap)
interval, and whose difference between two policies is paired on the same episodes.

* **Area** (``area``): the area under the success-vs-position curve, positions spaced
  evenly on [0, 1] (trapezoid rule), so it lies in [0, 1]: 1 is a policy that succeeds
  at every level. Evenly spaced positions make it independent of each family's units.
* **Degradation** (``drop``): success at the base minus the area: how much success the
  policy loses across the family on average (0: nothing lost).
* The same for restricted-mean completion (``min(T, horizon)``, censored runs at the
  horizon), as a share of the horizon (``time_area``).

An episode missing at one position (a cell not yet run) is left out of that policy's
numbers, and the tables count the episodes used.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from reports.stats.tables import RESAMPLES, bootstrap_ci, observed_times, proportion_ci

BASE = "base"  # the family label of the clean base point (testbed.campaign.schema.BASE_FAMILY)
EPISODE = ("team", "cell_seed", "episode_seed")  # what identifies one played episode
# a swept axis's column in the episodes frame: its sweep path (``team`` is in EPISODE)
AXIS_PREFIXES = ("scenario.", "env.", "runtime.", "faults.", "network.")


def axis_columns(frame: pd.DataFrame) -> list[str]:
    """The swept axes' columns of an episodes frame (beside ``team``)."""
    return [c for c in frame.columns if isinstance(c, str) and c.startswith(AXIS_PREFIXES)]


def episode_keys(frame: pd.DataFrame) -> list[str]:
    """What identifies one played episode in ``frame``: :data:`EPISODE` and the swept
    axes, so that two sweep points whose episodes share their seeds (an axis that leaves
    the world as it is, such as an env's ``between``) are never paired with each other."""
    return [*(k for k in EPISODE if k in frame.columns), *axis_columns(frame)]


# The comparisons the reading makes, as (a, candidates for b, what a - b says): b is the
# first candidate the campaign holds. A warm-started policy (CE-DQN, the robust ones) trains
# 1.5 times as long as a plain DQN, so its twin is DQN at that budget (``dqn_long``) when
# the campaign has one: the difference is then the messages, or the faults, alone.
COMPARISONS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("cedqn", ("dqn_long", "dqn"), "communication"),
    ("dqn_robust", ("dqn_long", "dqn"), "training under faults, DQN"),
    ("cedqn_robust", ("cedqn",), "training under faults, CE-DQN"),
    ("cedqn_robust", ("dqn_robust",), "communication after training under faults"),
)


@dataclass(frozen=True)
class Family:
    """What the report needs of a campaign's family (``testbed.campaign.schema.FamilySpec``)."""

    name: str
    title: str
    unit: str
    severity: tuple[float, ...]
    base_severity: float
    labels: tuple[str, ...]

    @classmethod
    def from_spec(cls, spec: dict[str, Any]) -> Family:
        severity = tuple(float(s) for s in spec["severity"])
        labels = tuple(spec.get("labels") or (f"{s:g}" for s in severity))
        return cls(
            spec["name"],
            spec.get("title") or spec["name"],
            spec.get("unit", ""),
            severity,
            float(spec.get("base_severity", 0.0)),
            labels,
        )

    @property
    def n_levels(self) -> int:
        return len(self.severity)

    def tick_labels(self) -> list[str]:
        return [f"base ({self.base_severity:g})", *self.labels]


def families_of(spec: dict[str, Any]) -> list[Family]:
    """The families of a stored campaign spec (JSON), in the file's order."""
    return [Family.from_spec(f) for f in spec.get("families", [])]


def base_rows(episodes: pd.DataFrame) -> pd.DataFrame:
    """The episodes at the clean base point (all of them in a campaign without families)."""
    if "family" not in episodes.columns:
        return episodes
    return episodes[episodes["family"] == BASE]


def family_rows(episodes: pd.DataFrame, family: Family) -> pd.DataFrame:
    """The base and ``family``'s levels, with ``position`` (0 = base) and ``severity``."""
    rows = episodes[episodes["family"].isin([BASE, family.name])].copy()
    rows["position"] = np.where(rows["family"] == BASE, 0, rows["level"]).astype(int)
    scale = np.array([family.base_severity, *family.severity])
    rows["severity"] = scale[rows["position"].to_numpy()]
    return rows


def area_weights(n_levels: int) -> np.ndarray:
    """Trapezoid weights of positions 0..n spaced evenly on [0, 1]; they sum to 1."""
    if n_levels < 1:
        raise ValueError(f"n_levels: need at least one level after the base, got {n_levels}")
    weights = np.full(n_levels + 1, 1.0 / n_levels)
    weights[[0, -1]] = 0.5 / n_levels
    return weights


def episode_areas(rows: pd.DataFrame, n_levels: int) -> pd.DataFrame:
    """Per played episode and policy: ``area``, ``base`` success, ``drop`` and
    ``time_area`` over positions 0..n_levels; episodes missing a position are left out.

    ``rows`` are :func:`family_rows` (columns policy, position, completed, completion_time,
    horizon and the :data:`EPISODE` keys).
    """
    keys = ["policy", *episode_keys(rows)]
    frame = rows.assign(
        success=rows["completed"].astype(float),
        time=observed_times(rows) / rows["horizon"].to_numpy(float),
    )
    weights = area_weights(n_levels)
    out: dict[str, pd.Series] = {}
    for value in ("success", "time"):
        wide = frame.pivot_table(index=keys, columns="position", values=value, aggfunc="first")
        wide = wide.reindex(columns=range(n_levels + 1)).dropna()
        out[value] = wide.to_numpy() @ weights
        out[f"{value}_base"] = wide[0].to_numpy()
        index = wide.index
    result = pd.DataFrame(
        {
            "area": out["success"],
            "base": out["success_base"],
            "time_area": out["time"],
        },
        index=index,
    )
    result["drop"] = result["base"] - result["area"]
    return result.reset_index()


def mean_ci(values: pd.Series, strata: pd.Series, seed: int, resamples: int) -> tuple[float, ...]:
    """The mean of ``values`` and its 95% bootstrap interval, resampling within ``strata``
    (the cell seeds)."""
    return bootstrap_ci(
        values.to_numpy(float), np.mean, strata.to_numpy(), seed=seed, resamples=resamples
    )


def summary(
    episodes: pd.DataFrame,
    families: Sequence[Family],
    by: Sequence[str] = (),
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> pd.DataFrame:
    """One row per (family, ``by``..., policy): area, base success, drop and time area with
    95% intervals (episodes resampled within seeds), and the episodes used."""
    rows = []
    for family in families:
        areas = episode_areas(family_rows(episodes, family), family.n_levels)
        for key, group in areas.groupby([*by, "policy"], sort=True):
            keys = key if isinstance(key, tuple) else (key,)
            row: dict[str, Any] = {
                "family": family.name,
                **dict(zip([*by, "policy"], keys, strict=True)),
            }
            for name in ("area", "base", "drop", "time_area"):
                if name == "base":  # a share of episodes: Wilson, right at 0 and 1 too
                    point, low, high = proportion_ci(int(group[name].sum()), len(group))
                else:
                    point, low, high = mean_ci(group[name], group["cell_seed"], seed, resamples)
                row[name], row[f"{name}_low"], row[f"{name}_high"] = point, low, high
            row["episodes"] = len(group)
            rows.append(row)
    return pd.DataFrame(rows)


def paired_difference(
    areas: pd.DataFrame, a: str, b: str, value: str, seed: int = 0, resamples: int = RESAMPLES
) -> tuple[float, float, float, int]:
    """Policy ``a`` minus ``b`` of per-episode ``value`` on the episodes both played:
    (point, low, high, pairs); NaNs and 0 pairs when they share none."""
    keys = episode_keys(areas)
    left = areas[areas["policy"] == a].set_index(keys)[value]
    right = areas[areas["policy"] == b].set_index(keys)[value]
    joined = pd.concat([left.rename("a"), right.rename("b")], axis=1, join="inner")
    if joined.empty:
        return (np.nan, np.nan, np.nan, 0)
    diff = (joined["a"] - joined["b"]).reset_index()
    point, low, high = mean_ci(diff[0], diff["cell_seed"], seed, resamples)
    return (point, low, high, len(diff))


def comparisons(
    episodes: pd.DataFrame,
    families: Sequence[Family],
    pairs: Iterable[tuple[str, tuple[str, ...], str]] = COMPARISONS,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> pd.DataFrame:
    """Per family and comparison ``a - b`` (of the policies present; ``b`` the first of its
    candidates present): the paired difference of area and of drop, pooled over teams."""
    rows = []
    pairs = list(pairs)
    for family in families:
        areas = episode_areas(family_rows(episodes, family), family.n_levels)
        present = set(areas["policy"])
        for a, candidates, what in pairs:
            b = next((c for c in candidates if c in present), None)
            if a not in present or b is None:
                continue
            row: dict[str, Any] = {
                "family": family.name,
                "a": a,
                "b": b,
                "comparison": f"{what} ({a} - {b})",
            }
            for value in ("area", "drop"):
                point, low, high, n = paired_difference(areas, a, b, value, seed, resamples)
                row[value], row[f"{value}_low"], row[f"{value}_high"] = point, low, high
                row["pairs"] = n
            rows.append(row)
    return pd.DataFrame(rows)


def least_degraded(
    episodes: pd.DataFrame,
    family: Family,
    seed: int = 0,
    resamples: int = RESAMPLES,
    min_base: float = 0.5,
) -> tuple[str, str, tuple[float, float, float, int]] | None:
    """Among the policies that succeed at the base at least ``min_base`` of the time (a
    policy that never succeeds cannot degrade), the one with the smallest drop on
    ``family``, the runner-up, and the paired difference runner-up minus leader of their
    drops (positive: the leader loses less). None with fewer than two such policies."""
    areas = episode_areas(family_rows(episodes, family), family.n_levels)
    grouped = areas.groupby("policy")
    able = grouped["base"].mean() >= min_base
    means = grouped["drop"].mean()[able].sort_values()
    if len(means) < 2:
        return None
    leader, second = str(means.index[0]), str(means.index[1])
    return leader, second, paired_difference(areas, second, leader, "drop", seed, resamples)


#: what :func:`curve_table` can follow, each from an episode's stored columns
CURVE_VALUES = ("success", "time", "return")


def curve_table(
    episodes: pd.DataFrame,
    family: Family,
    seed: int = 0,
    resamples: int = RESAMPLES,
    values: tuple[str, ...] = ("success", "time"),
) -> pd.DataFrame:
    """Per (team, swept axes, policy, position), each of ``values`` with its 95% interval,
    and each level's paired difference from the base (same policy, point and episodes): success (a
    share, Wilson's interval), restricted-mean completion as a share of the horizon, and
    the team's return (bootstrap intervals within seeds)."""
    unknown = set(values) - set(CURVE_VALUES)
    if unknown:
        raise ValueError(f"values: {sorted(unknown)} are not among {CURVE_VALUES}")
    rows = family_rows(episodes, family)
    columns = {
        "success": lambda: rows["completed"].astype(float),
        "time": lambda: observed_times(rows) / rows["horizon"].to_numpy(float),
        "return": lambda: rows["team_return"].astype(float),
    }
    rows = rows.assign(**{value: columns[value]() for value in values})
    keys = episode_keys(rows)
    axes = axis_columns(rows)
    out = []
    for point, group in rows.groupby(["team", *axes, "policy"], sort=True):
        team, *at, policy = point
        base = group[group["position"] == 0].set_index(keys)
        for position, level in group.groupby("position", sort=True):
            row: dict[str, Any] = {
                "family": family.name,
                "team": team,
                **dict(zip(axes, at, strict=True)),
                "policy": policy,
                "position": int(position),
                "severity": float(level["severity"].iloc[0]),
                "label": family.tick_labels()[int(position)],
                "episodes": len(level),
            }
            for value in values:
                if value == "success":  # a share of episodes: Wilson, right at 0 and 1 too
                    point, low, high = proportion_ci(int(level[value].sum()), len(level))
                else:
                    point, low, high = mean_ci(level[value], level["cell_seed"], seed, resamples)
                row[value], row[f"{value}_low"], row[f"{value}_high"] = point, low, high
                if position == 0:
                    continue
                here = level.set_index(keys)[value]
                joined = pd.concat([here.rename("a"), base[value].rename("b")], axis=1).dropna()
                diff = (joined["a"] - joined["b"]).reset_index()
                point, low, high = mean_ci(diff[0], diff["cell_seed"], seed, resamples)
                name = f"{value}_vs_base"
                row[name], row[f"{name}_low"], row[f"{name}_high"] = point, low, high
            out.append(row)
    return pd.DataFrame(out)

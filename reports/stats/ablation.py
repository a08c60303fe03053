"""Ablation factors: how much one change moves the gap between two policies, on the same episodes.

A factor (``testbed.campaign.schema.FactorSpec``) names two arms. Each arm is a
comparison ``a - b`` (e.g. CE-DQN minus DQN) on the rows whose swept values
match its ``where``. The factor's *effect* is how much the gap moves from the
base arm to the level arm:

    effect = (a_level - b_level) - (a_base - b_base)

computed per episode on the episodes all four groups played (matched on
``cell_seed``, ``episode_seed`` and the settings held fixed), then averaged.
Two statistics, as in :mod:`reports.stats.paired`: ``success`` (completed, 0/1) and
``rmst`` (completion time with censored runs at the horizon).

Which settings are held fixed: every swept axis that neither arm's ``where``
names and that takes the same values in both arms (``team``, say). An axis
that moves together with a ``where`` axis in a zip group (``runtime.jitter``
beside ``runtime.lockstep``) takes different values in the two arms and is
not held fixed. The effect is estimated separately in each group of the fixed
settings.

Intervals. A training factor's effect varies from one trained network to the
next, so the unit of replication is the training seed: each seed's episodes
give one mean (episodes of one seed share its trained networks), and the
interval is the Student t interval over those per-seed means. With five seeds
it is wide, and it should be: it answers "would another five seeds tell the
same story?", which an interval conditioned on the trained networks (episodes
resampled within fixed seeds, as in :mod:`reports.stats.paired`) does not. On
synthetic campaigns with a seed-to-seed training offset the t interval covers
at its nominal rate where the conditioned one and a percentile bootstrap over
five seeds do not (``tests/reports/test_ablation.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from reports.stats.paired import PAIR_KEYS
from reports.stats.tables import CONFIDENCE, observed_times

STATISTICS = ("success", "rmst")
_GROUPS = ("a_level", "b_level", "a_base", "b_base")


@dataclass(frozen=True)
class Arm:
    """Policy ``a`` against policy ``b`` on the rows matching ``where``."""

    a: str
    b: str
    where: Mapping[str, Any]


@dataclass(frozen=True)
class Estimate:
    """A mean with its 95% t interval over training seeds (:func:`seed_level_ci`)."""

    point: float
    low: float
    high: float

    def excludes_zero(self) -> bool:
        return bool(self.low > 0 or self.high < 0)


@dataclass(frozen=True)
class Effect:
    """One factor's effect on one statistic in one setting, with both arms' gaps."""

    statistic: str
    effect: Estimate
    base_gap: Estimate
    level_gap: Estimate
    n_episodes: int
    n_seeds: int


def _rows(episodes: pd.DataFrame, policy: str, where: Mapping[str, Any]) -> pd.DataFrame:
    mask = episodes["policy"] == policy
    for column, value in where.items():
        if column not in episodes.columns:
            return episodes.iloc[:0]
        mask &= episodes[column] == value
    return episodes[mask]


def held_fixed(episodes: pd.DataFrame, axes: list[str], base: Arm, level: Arm) -> list[str]:
    """The swept axes the factor holds fixed: named by neither arm's ``where`` and taking
    the same set of values in the base arm's rows as in the level arm's."""
    named = set(base.where) | set(level.where)
    rows_base, rows_level = (
        pd.concat([_rows(episodes, arm.a, arm.where), _rows(episodes, arm.b, arm.where)])
        for arm in (base, level)
    )
    fixed = []
    for axis in axes:
        if axis in named or axis not in episodes.columns:
            continue
        if set(rows_base[axis].dropna()) == set(rows_level[axis].dropna()):
            fixed.append(axis)
    return fixed


def matched(episodes: pd.DataFrame, base: Arm, level: Arm, within: list[str]) -> pd.DataFrame:
    """One row per episode played by all four groups: the keys, ``cell_seed``, and per
    statistic the base gap, the level gap and the effect (columns ``{stat}_base``,
    ``{stat}_level``, ``{stat}_effect``)."""
    keys = [*PAIR_KEYS, *within]
    sides = {
        "a_level": (level.a, level.where),
        "b_level": (level.b, level.where),
        "a_base": (base.a, base.where),
        "b_base": (base.b, base.where),
    }
    joined: pd.DataFrame | None = None
    for name, (policy, where) in sides.items():
        rows = _rows(episodes, policy, where)
        if rows.duplicated(keys).any():
            raise ValueError(
                f"factor arm {name} ({policy}, where {dict(where)}) repeats an episode key "
                f"{keys}: name the axis that tells the rows apart in its `where`"
            )
        part = rows[keys].assign(
            **{f"success_{name}": rows["completed"].to_numpy(float)},
            **{f"rmst_{name}": observed_times(rows)},
        )
        joined = part if joined is None else joined.merge(part, on=keys, how="inner")
    assert joined is not None
    for stat in STATISTICS:
        base_gap = joined[f"{stat}_a_base"] - joined[f"{stat}_b_base"]
        level_gap = joined[f"{stat}_a_level"] - joined[f"{stat}_b_level"]
        joined[f"{stat}_base"] = base_gap
        joined[f"{stat}_level"] = level_gap
        joined[f"{stat}_effect"] = level_gap - base_gap
    return joined.reset_index(drop=True)


def seed_level_ci(values: np.ndarray, seeds: np.ndarray) -> Estimate:
    """The mean of the per-seed means of ``values`` and its 95% Student t interval over
    seeds (``n_seeds - 1`` degrees of freedom); no interval from a single seed."""
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return Estimate(np.nan, np.nan, np.nan)
    means = pd.Series(values).groupby(np.asarray(seeds)).mean().to_numpy()
    point = float(means.mean())
    if len(means) < 2:
        return Estimate(point, np.nan, np.nan)
    spread = float(stats.sem(means))
    if spread == 0.0:
        return Estimate(point, point, point)
    low, high = stats.t.interval(CONFIDENCE, len(means) - 1, loc=point, scale=spread)
    return Estimate(point, float(low), float(high))


def effects(rows: pd.DataFrame) -> dict[str, Effect]:
    """Each statistic's effect and both gaps, from the rows of :func:`matched` (one setting)."""
    seeds = rows["cell_seed"].to_numpy()
    out = {}
    for stat in STATISTICS:
        out[stat] = Effect(
            stat,
            seed_level_ci(rows[f"{stat}_effect"].to_numpy(), seeds),
            seed_level_ci(rows[f"{stat}_base"].to_numpy(), seeds),
            seed_level_ci(rows[f"{stat}_level"].to_numpy(), seeds),
            len(rows),
            int(rows["cell_seed"].nunique()),
        )
    return out


def factor_table(
    episodes: pd.DataFrame,
    factors: list[tuple[str, Arm, Arm]],
    axes: list[str],
) -> pd.DataFrame:
    """A row per factor and setting of the axes it holds fixed: the base and level gaps and
    the effect for each statistic (point, low, high), the episodes and seeds matched."""
    records = []
    for name, base, level in factors:
        if any(
            _rows(episodes, policy, arm.where).empty
            for arm in (base, level)
            for policy in (arm.a, arm.b)
        ):
            records.append({"factor": name, "episodes": 0, "seeds": 0})
            continue
        within = held_fixed(episodes, axes, base, level)
        rows = matched(episodes, base, level, within)
        if rows.empty:
            records.append({"factor": name, "episodes": 0, "seeds": 0})
            continue
        groups = rows.groupby(within, sort=True) if within else [((), rows)]
        for key, group in groups:
            key_t = key if isinstance(key, tuple) else (key,)
            found = effects(group)
            record: dict[str, Any] = {"factor": name, **dict(zip(within, key_t, strict=True))}
            for stat, effect in found.items():
                for label, estimate in (
                    ("base", effect.base_gap),
                    ("level", effect.level_gap),
                    ("effect", effect.effect),
                ):
                    record[f"{stat}_{label}"] = estimate.point
                    record[f"{stat}_{label}_low"] = estimate.low
                    record[f"{stat}_{label}_high"] = estimate.high
            record["episodes"] = found["success"].n_episodes
            record["seeds"] = found["success"].n_seeds
            records.append(record)
    return pd.DataFrame(records)


def explains(row: Mapping[str, Any], statistic: str) -> str:
    """A sentence on what a factor explains of the base gap, from a :func:`factor_table` row."""
    percent = statistic == "success"
    scale, unit = (100.0, " points") if percent else (1.0, " time units")

    def estimate(label: str) -> Estimate:
        return Estimate(*(row[f"{statistic}_{label}{s}"] for s in ("", "_low", "_high")))

    def ci(label: str) -> str:
        e = estimate(label)
        return f"{e.point * scale:+.1f} [{e.low * scale:+.1f}, {e.high * scale:+.1f}]"

    effect, base = estimate("effect"), estimate("base")
    what = "success" if percent else "restricted-mean completion"
    head = (
        f"the gap in {what} moves from {ci('base')} to {ci('level')}{unit}: "
        f"effect {ci('effect')}{unit}"
    )
    if not effect.excludes_zero():
        return head + ", indistinguishable from no effect: this factor does not explain the gap."
    if base.excludes_zero() and np.sign(effect.point) == -np.sign(base.point):
        share = -effect.point / base.point * 100
        return head + f", closing about {share:.0f}% of the base gap."
    return head + ", a clear effect, though not one that closes a clear base gap."

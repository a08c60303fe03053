"""Paired comparisons on common random numbers: matched episodes and paired bootstrap intervals.

Why. A campaign with common random numbers plays the same episodes (world
layout, spawns, clocks, fault instants) in several cells: two episode rows
played the same episode if and only if they share ``episode_seed``. Much of an
episode's completion time is set by its draw (a far box, an early crash), and
both sides of a comparison share that draw; the per-episode difference cancels
it. A mean of per-episode differences therefore gets a much narrower interval
than the same difference of means treated as two independent groups, from the
same runs.

What. :func:`match_pairs` aligns two groups of rows (A and B: two policies of
one setting, or one policy at two fault levels) on (``cell_seed``,
``episode_seed``) plus any setting columns the comparison holds fixed (an inner
join). :func:`compare` then gives, for A minus B,

* ``success``: the mean of ``completed_A - completed_B``;
* ``rmst``: the restricted-mean completion difference, the mean of
  ``min(T, horizon)_A - min(T, horizon)_B``;
* ``faster``: P(A faster than B) on matched episodes, the mean over pairs of
  ``1[T_A < T_B] + 0.5 * 1[T_A == T_B]`` with censored runs at ``+inf`` (two
  censored runs tie).

Each is a mean of per-pair values, so one one-sample bootstrap over *pairs*,
stratified by ``cell_seed`` (:func:`reports.stats.tables.bootstrap_ci`), gives its 95%
percentile interval. Beside it is the unpaired reference on the same rows: each
group resampled on its own, stratified by ``cell_seed`` the same way
(:func:`reports.stats.tables.mean_difference_ci`), and for ``faster`` the all-pairs
statistic :func:`reports.stats.tables.probability_of_improvement`. The width ratio
paired/unpaired isolates what pairing buys.

When no row matches (a campaign without common random numbers, or
``pairing = "none"``), every result falls back to the unpaired figures on all
rows and says so (``paired`` is False).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from reports.stats.tables import (
    RESAMPLES,
    bootstrap_ci,
    format_ci,
    mean_difference_ci,
    observed_times,
    probability_of_improvement,
)

PAIR_KEYS = ("cell_seed", "episode_seed")
STATISTICS = ("success", "rmst", "faster")


@dataclass(frozen=True)
class Pairs:
    """Matched rows of two groups: row ``i`` of ``a`` and row ``i`` of ``b`` played the
    same episode. ``unmatched_a`` / ``unmatched_b`` count the rows left without a partner."""

    a: pd.DataFrame
    b: pd.DataFrame
    keys: tuple[str, ...]
    unmatched_a: int
    unmatched_b: int

    @property
    def n(self) -> int:
        """The number of matched pairs."""
        return len(self.a)


@dataclass(frozen=True)
class PairedDiff:
    """One comparison A against B: the interval used (paired when ``paired``, else the
    unpaired fallback) and the unpaired reference, both 95% percentile bootstrap intervals."""

    point: float
    low: float
    high: float
    unpaired_point: float
    unpaired_low: float
    unpaired_high: float
    n_pairs: int
    paired: bool

    @property
    def width_ratio(self) -> float:
        """Width of the paired interval over the unpaired one; NaN when not paired or
        either width is undefined or the unpaired one is zero."""
        width = self.high - self.low
        reference = self.unpaired_high - self.unpaired_low
        if not self.paired or not np.isfinite(width) or not np.isfinite(reference):
            return np.nan
        return float(width / reference) if reference > 0 else np.nan

    def interval(self) -> tuple[float, float, float]:
        """(point, low, high) of the interval used."""
        return (self.point, self.low, self.high)

    def unpaired_interval(self) -> tuple[float, float, float]:
        """(point, low, high) of the unpaired reference."""
        return (self.unpaired_point, self.unpaired_low, self.unpaired_high)

    def negated(self) -> PairedDiff:
        """The same difference the other way round (B minus A); for ``success`` and
        ``rmst`` only (P(A faster) does not negate to P(B faster))."""
        # 0.0 - x, not -x: a zero stays 0.0 (no '-0.00' in the tables)
        return PairedDiff(
            0.0 - self.point,
            0.0 - self.high,
            0.0 - self.low,
            0.0 - self.unpaired_point,
            0.0 - self.unpaired_high,
            0.0 - self.unpaired_low,
            self.n_pairs,
            self.paired,
        )


def match_pairs(a: pd.DataFrame, b: pd.DataFrame, within: Sequence[str] = ()) -> Pairs:
    """Align the rows of ``a`` and ``b`` that played the same episode (inner join).

    Rows match when they share ``cell_seed`` and ``episode_seed`` and every column of
    ``within`` present in both frames (the setting the comparison holds fixed, e.g.
    ``team`` when rows of several teams are pooled: teams of one size share episode
    seeds). Pairs are in ``a``'s row order. A frame without ``episode_seed`` or
    ``cell_seed`` (an old campaign) matches nothing. Raises ``ValueError`` when one
    frame holds the same key twice: the pairing would be ambiguous, and a
    ``within`` column is missing.
    """
    keys = (*PAIR_KEYS, *(c for c in within if c in a.columns and c in b.columns))
    keys = tuple(dict.fromkeys(keys))
    if not all(k in a.columns and k in b.columns for k in PAIR_KEYS):
        return Pairs(a.iloc[:0], b.iloc[:0], keys, len(a), len(b))
    for name, frame in (("a", a), ("b", b)):
        if frame.duplicated(list(keys)).any():
            raise ValueError(
                f"rows of {name} repeat a key {keys}: pair within one setting "
                "(add the columns that tell the rows apart to `within`)"
            )
    left = a[list(keys)].reset_index(drop=True).assign(_row_a=np.arange(len(a)))
    right = b[list(keys)].reset_index(drop=True).assign(_row_b=np.arange(len(b)))
    joined = left.merge(right, on=list(keys), how="inner").sort_values("_row_a")
    rows_a, rows_b = joined["_row_a"].to_numpy(), joined["_row_b"].to_numpy()
    return Pairs(
        a.iloc[rows_a].reset_index(drop=True),
        b.iloc[rows_b].reset_index(drop=True),
        keys,
        len(a) - len(rows_a),
        len(b) - len(rows_b),
    )


def ranked_times(frame: pd.DataFrame) -> np.ndarray:
    """Completion time where completed, ``+inf`` where censored (censored runs rank last)."""
    return np.where(frame["completed"], frame["completion_time"], np.inf).astype(float)


def pair_values(pairs: Pairs, statistic: str) -> np.ndarray:
    """The per-pair values whose mean is ``statistic`` (one of :data:`STATISTICS`)."""
    a, b = pairs.a, pairs.b
    if statistic == "success":
        return a["completed"].to_numpy(float) - b["completed"].to_numpy(float)
    if statistic == "rmst":
        return observed_times(a) - observed_times(b)
    if statistic == "faster":
        ta, tb = ranked_times(a), ranked_times(b)
        return (ta < tb).astype(float) + 0.5 * (ta == tb)
    raise ValueError(f"unknown statistic {statistic!r}; one of {STATISTICS}")


def _strata(frame: pd.DataFrame) -> np.ndarray | None:
    return frame["cell_seed"].to_numpy() if "cell_seed" in frame.columns else None


def unpaired_difference(
    a: pd.DataFrame, b: pd.DataFrame, statistic: str, seed: int = 0, resamples: int = RESAMPLES
) -> tuple[float, float, float]:
    """The unpaired reference A minus B: each group resampled on its own within its
    ``cell_seed`` strata; for ``faster`` the all-pairs P(a random A episode is faster
    than a random B episode) of :func:`reports.stats.tables.probability_of_improvement`."""
    if statistic == "faster":
        return probability_of_improvement(a, b, seed=seed, resamples=resamples)
    if statistic == "success":
        x, y = a["completed"].to_numpy(float), b["completed"].to_numpy(float)
    elif statistic == "rmst":
        x, y = observed_times(a), observed_times(b)
    else:
        raise ValueError(f"unknown statistic {statistic!r}; one of {STATISTICS}")
    return mean_difference_ci(x, y, _strata(a), _strata(b), seed=seed, resamples=resamples)


def compare(
    a: pd.DataFrame,
    b: pd.DataFrame,
    within: Sequence[str] = (),
    statistics: Sequence[str] = STATISTICS,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> dict[str, PairedDiff]:
    """A against B for each of ``statistics``, paired on matched episodes.

    The paired interval resamples pairs within ``cell_seed``; the unpaired reference
    is computed on the same matched rows (so the width ratio isolates pairing). When
    nothing matches, both are the unpaired figures on all rows and ``paired`` is False.
    """
    pairs = match_pairs(a, b, within)
    out: dict[str, PairedDiff] = {}
    for statistic in statistics:
        if pairs.n == 0:
            ref = unpaired_difference(a, b, statistic, seed=seed, resamples=resamples)
            out[statistic] = PairedDiff(*ref, *ref, n_pairs=0, paired=False)
            continue
        values = pair_values(pairs, statistic)
        point, low, high = bootstrap_ci(
            values, np.mean, _strata(pairs.a), seed=seed, resamples=resamples
        )
        ref = unpaired_difference(pairs.a, pairs.b, statistic, seed=seed, resamples=resamples)
        out[statistic] = PairedDiff(point, low, high, *ref, n_pairs=pairs.n, paired=True)
    return out


def format_diff(diff: PairedDiff, digits: int = 1, percent: bool = False) -> str:
    """'point [low, high]' of the interval used (paired, or the unpaired fallback)."""
    return format_ci(diff.point, diff.low, diff.high, digits, percent)


def format_unpaired(diff: PairedDiff, digits: int = 1, percent: bool = False) -> str:
    """'point [low, high]' of the unpaired reference."""
    return format_ci(diff.unpaired_point, diff.unpaired_low, diff.unpaired_high, digits, percent)


def median_width_ratio(diffs: Sequence[PairedDiff]) -> float:
    """The median paired/unpaired width ratio over the comparisons that paired (NaN if none)."""
    ratios = np.array([d.width_ratio for d in diffs], dtype=float)
    ratios = ratios[np.isfinite(ratios)]
    return float(np.median(ratios)) if len(ratios) else np.nan

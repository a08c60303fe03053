"""What communication is worth, and how much of it a network fault leaves.

For a communicating policy, two reference arms play the same episodes as every fault
level (common random numbers): a *perfect* channel and *no* channel (every message
lost). On matched episodes (``reports.stats.paired``):

* the **value of communication** is ``perfect - none``, the paired difference of success
  and of restricted-mean completion (``min(T, horizon)``; negative is faster);
* the **value retained** at a fault level is ``(fault - none) / (perfect - none)``: 1 when
  the fault takes nothing, 0 when the team does no better than with no channel at all.

The ratio is of means over matched triples (one episode played at the fault level, on
the perfect channel and on none), so it reads the same for success and for completion
(for completion both differences are negative where messages help). Its 95% interval is
a percentile bootstrap over triples, resampled within ``cell_seed`` strata (a training
seed's episodes stay together), with both means of each replicate from the same triples.

Small denominator. The ratio is only as good as its denominator: where the value of
communication is not shown (its own bootstrap interval, from the same replicates,
reaches 0 or the wrong side of it) the value retained is *undefined* and reported as
such, not as a wide number; a replicate whose denominator has the wrong sign or is 0 is
dropped from the ratio's percentiles (at most 2.5 % of them where it is defined).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from reports.stats.paired import PAIR_KEYS
from reports.stats.tables import CONFIDENCE, RESAMPLES, observed_times

STATISTICS = ("success", "rmst")
ARMS = ("fault", "perfect", "none")


@dataclass(frozen=True)
class Retained:
    """Value retained at one fault level, with the value of communication it divides by."""

    point: float
    low: float
    high: float
    value: float  # perfect - none, the denominator
    value_low: float
    value_high: float
    n_pairs: int

    @property
    def defined(self) -> bool:
        """Whether the value of communication is shown (its interval excludes 0), so that
        a share of it means something."""
        return bool(self.value_low > 0.0 or self.value_high < 0.0)


def outcome(frame: pd.DataFrame, statistic: str) -> np.ndarray:
    """Per episode: success (0/1) or the restricted completion time ``min(T, horizon)``."""
    if statistic == "success":
        return frame["completed"].to_numpy(float)
    if statistic == "rmst":
        return observed_times(frame)
    raise ValueError(f"unknown statistic {statistic!r}; one of {STATISTICS}")


def match_triples(
    fault: pd.DataFrame,
    perfect: pd.DataFrame,
    none: pd.DataFrame,
    within: Sequence[str] = (),
) -> pd.DataFrame:
    """The episodes played in all three arms: one row per matched episode, with the
    columns ``cell_seed``, ``fault``, ``perfect`` and ``none`` for each statistic
    (``success_fault`` ...). Matched on ``(cell_seed, episode_seed)`` plus ``within``."""
    keys = [*PAIR_KEYS, *within]
    arms = []
    for name, frame in zip(ARMS, (fault, perfect, none), strict=True):
        part = frame[keys].copy()
        for statistic in STATISTICS:
            part[f"{statistic}_{name}"] = outcome(frame, statistic)
        arms.append(part.drop_duplicates(keys))
    out = arms[0].merge(arms[1], on=keys).merge(arms[2], on=keys)
    return out.reset_index(drop=True)


def value_retained(
    fault: np.ndarray,
    perfect: np.ndarray,
    none: np.ndarray,
    strata: np.ndarray | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> Retained:
    """``(mean(fault) - mean(none)) / (mean(perfect) - mean(none))`` over matched triples
    (arrays of one per-episode outcome), with stratified percentile bootstrap intervals
    of the ratio and of its denominator (module docstring)."""
    fault, perfect, none = (np.asarray(x, dtype=float) for x in (fault, perfect, none))
    n = len(fault)
    if n == 0:
        return Retained(*(np.nan,) * 6, n_pairs=0)
    if n < 2:
        num, den = float((fault - none).mean()), float((perfect - none).mean())
        point = num / den if den != 0.0 else np.nan
        return Retained(point, np.nan, np.nan, den, np.nan, np.nan, n_pairs=n)
    index = _resample(n, strata, np.random.default_rng(seed), resamples)  # [R, n]
    return _retained(fault, perfect, none, index)[0]


def _retained(
    fault: np.ndarray, perfect: np.ndarray, none: np.ndarray, index: np.ndarray
) -> tuple[Retained, np.ndarray, np.ndarray]:
    """The share on at least two triples with its bootstrap over the replicates
    ``index`` [R, n], and each replicate's numerator and denominator means [R]."""
    gain, value = fault - none, perfect - none
    num, den = float(gain.mean()), float(value.mean())
    point = num / den if den != 0.0 else np.nan
    nums, dens = gain[index].mean(axis=1), value[index].mean(axis=1)
    alpha = (1.0 - CONFIDENCE) / 2.0
    value_low, value_high = (float(q) for q in np.quantile(dens, [alpha, 1.0 - alpha]))
    usable = np.sign(dens) == np.sign(den) if den != 0.0 else np.zeros(len(dens), bool)
    low = high = np.nan
    if usable.any():
        ratios = nums[usable] / dens[usable]
        low, high = (float(q) for q in np.quantile(ratios, [alpha, 1.0 - alpha]))
    share = Retained(point, low, high, den, value_low, value_high, n_pairs=len(fault))
    return share, nums, dens


def retained_difference(
    a: pd.DataFrame,
    b: pd.DataFrame,
    statistic: str,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> tuple[float, float, float, int]:
    """Value retained by policy A minus by policy B at one fault level, on the episodes
    both played (their :func:`match_triples` rows matched on ``cell_seed, episode_seed``):
    (point, low, high, episodes). Both ratios of each bootstrap replicate come from the
    same resampled episodes, so the interval is paired; NaN where either policy's value of
    communication is not shown."""
    both = a.merge(b, on=list(PAIR_KEYS), suffixes=("_a", "_b"))
    n = len(both)
    if n < 2:
        return (np.nan, np.nan, np.nan, n)
    index = _resample(n, both["cell_seed"].to_numpy(), np.random.default_rng(seed), resamples)
    sides = []
    for side in ("a", "b"):
        fault, perfect, none = (both[f"{statistic}_{arm}_{side}"].to_numpy(float) for arm in ARMS)
        sides.append(_retained(fault, perfect, none, index))
    if not all(share.defined for share, _, _ in sides):
        return (np.nan, np.nan, np.nan, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        (share_a, nums_a, dens_a), (share_b, nums_b, dens_b) = sides
        diffs = nums_a / dens_a - nums_b / dens_b
    diffs = diffs[np.isfinite(diffs)]
    alpha = (1.0 - CONFIDENCE) / 2.0
    low, high = (float(q) for q in np.quantile(diffs, [alpha, 1.0 - alpha]))
    return (float(share_a.point - share_b.point), low, high, n)


def _resample(
    n: int, strata: np.ndarray | None, rng: np.random.Generator, resamples: int
) -> np.ndarray:
    """Bootstrap indices [resamples, n], drawn within each stratum (pooled when a stratum
    has a single member, as ``reports.stats.tables.bootstrap_ci`` does)."""
    if strata is None:
        return rng.integers(0, n, size=(resamples, n))
    strata = np.asarray(strata)
    groups = [np.nonzero(strata == s)[0] for s in pd.unique(strata)]
    if any(len(g) < 2 for g in groups):
        return rng.integers(0, n, size=(resamples, n))
    parts = [g[rng.integers(0, len(g), size=(resamples, len(g)))] for g in groups]
    return np.concatenate(parts, axis=1)


def retained_of(
    triples: pd.DataFrame, statistic: str, seed: int = 0, resamples: int = RESAMPLES
) -> Retained:
    """:func:`value_retained` of one statistic on :func:`match_triples` rows."""
    return value_retained(
        triples[f"{statistic}_fault"].to_numpy(),
        triples[f"{statistic}_perfect"].to_numpy(),
        triples[f"{statistic}_none"].to_numpy(),
        triples["cell_seed"].to_numpy(),
        seed=seed,
        resamples=resamples,
    )


def format_retained(r: Retained) -> str:
    """'point [low, high]' as percentages of the value, or why there is none."""
    if r.n_pairs == 0:
        return "no matched episodes"
    if not r.defined:
        return "undefined (no value of communication shown)"
    return f"{r.point * 100:.0f} % [{r.low * 100:.0f}, {r.high * 100:.0f}]"

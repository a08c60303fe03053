"""Report tables: completion and success with honest intervals, from stored episode rows.

Censoring. An episode that hits its horizon is censored at the horizon: we
never average its horizon in as if it were a completion time. Every table
gives, per group:

* ``success``: completion rate, with a 95% stratified bootstrap interval;
* ``km_median``: the Kaplan-Meier median completion time (censored runs
  enter as censored; ``inf`` means "not reached": fewer than half completed),
  vectorised over bootstrap resamples (``km_median``; a test checks it against
  exact rational arithmetic);
* ``rmst``: the restricted mean completion time up to the horizon, the mean
  of ``min(T, horizon)``; with censoring only at the horizon this is the
  exact area under the Kaplan-Meier curve, so it is a censoring-aware mean;
* ``mean_completed`` and ``iqm_completed``: the mean and interquartile mean
  over *completed* episodes only (conditional on success; biased towards
  easy episodes, shown because the source paper reports it).

Intervals are percentile bootstrap intervals (``scipy.stats.bootstrap``)
stratified by seed: each seed's episodes are resampled within the seed. Success, a
share, gets the Wilson score interval instead (:func:`proportion_ci`), which stays
honest at 0 and 1 where a bootstrap collapses to a point.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000


def _strata(values: np.ndarray, strata: np.ndarray | None) -> tuple[np.ndarray, ...]:
    if strata is None:
        return (values,)
    groups = tuple(values[strata == s] for s in pd.unique(strata))
    return tuple(g for g in groups if len(g))


# A statistic of the last axis, vectorised over the leading ones (``np.mean``, ``iqm``):
# the bootstrap hands it every resample at once.
Statistic = Callable[..., Any]


def bootstrap_ci(
    values: np.ndarray,
    statistic: Statistic,
    strata: np.ndarray | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> tuple[float, float, float]:
    """Point estimate and 95% percentile bootstrap interval, resampling within strata.
    ``statistic(x, axis=-1)`` reduces the last axis of ``x`` (every resample in one
    call, as ``np.mean`` does)."""
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return (np.nan, np.nan, np.nan)
    point = float(statistic(values))
    samples = _strata(values, strata)
    if len(values) < 2:
        return (point, np.nan, np.nan)
    if any(len(s) < 2 for s in samples):
        # a stratum of one cannot be resampled within itself: fall back to pooling
        samples = (values,)

    def pooled(*groups: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.asarray(statistic(np.concatenate(groups, axis=axis), axis=axis))

    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        result = _bootstrap(samples, pooled, resamples, seed)
    low, high = result.confidence_interval
    return (point, float(low), float(high))


def _bootstrap(samples: tuple[np.ndarray, ...], pooled: Any, resamples: int, seed: int) -> Any:
    return stats.bootstrap(
        samples,
        pooled,
        n_resamples=resamples,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(seed),
    )


def iqm(values: np.ndarray, axis: int = -1) -> Any:
    """Interquartile mean: the mean of the middle 50% (robust to outliers), along ``axis``."""
    values = np.asarray(values, dtype=float)
    if values.shape[axis] == 0:
        return np.nan
    return stats.trim_mean(values, 0.25, axis=axis)


_ROUNDING = 1e-9  # far below any survival step of a sample this project draws


def km_median(times: np.ndarray, completed: np.ndarray) -> Any:
    """Kaplan-Meier median completion time along the last axis: the first time at which
    the survival function, the product of ``(n - d) / n`` over distinct times (``n`` at
    risk, ``d`` completed there), is at most 1/2; ``inf`` when it never is (fewer than
    half complete; censored runs enter as censored). Vectorised over leading axes, each
    row one sample, for the bootstrap. The comparison with 1/2 allows for rounding, so a
    survival of exactly 1/2 counts whichever way the products round (a test checks it
    against exact rational arithmetic)."""
    times = np.asarray(times, dtype=float)
    completed = np.asarray(completed, dtype=bool)
    n = times.shape[-1]
    if n == 0:
        return np.nan
    order = np.argsort(times, axis=-1, kind="stable")
    t = np.take_along_axis(times, order, axis=-1)
    died = np.take_along_axis(completed, order, axis=-1).astype(float)
    index = np.broadcast_to(np.arange(n), t.shape)
    first = np.diff(t, axis=-1, prepend=-np.inf) > 0  # first of each distinct time
    last = np.diff(t, axis=-1, append=np.inf) > 0  # last of each distinct time
    start = np.maximum.accumulate(np.where(first, index, 0), axis=-1)
    at_risk = n - start
    deaths_so_far = np.cumsum(died, axis=-1)
    before = np.take_along_axis(deaths_so_far - died, start, axis=-1)
    deaths = deaths_so_far - before  # at a distinct time's last entry: its completions
    factor = np.where(last, (at_risk - deaths) / at_risk, 1.0)
    reached = np.cumprod(factor, axis=-1) <= 0.5 + _ROUNDING
    at = np.argmax(reached, axis=-1)
    median = np.where(
        reached.any(axis=-1), np.take_along_axis(t, at[..., None], axis=-1)[..., 0], np.inf
    )
    return float(median) if median.ndim == 0 else median


def observed_times(frame: pd.DataFrame) -> np.ndarray:
    """Completion time where completed, the horizon where censored."""
    return np.where(frame["completed"], frame["completion_time"], frame["horizon"]).astype(float)


def proportion_ci(successes: int, n: int) -> tuple[float, float, float]:
    """A share and its 95% Wilson score interval: right at the boundary, where a
    bootstrap of 0 of 20 can only say [0, 0] (Wilson: [0, 16 %])."""
    if n == 0:
        return (np.nan, np.nan, np.nan)
    interval = stats.binomtest(int(successes), int(n)).proportion_ci(CONFIDENCE, "wilson")
    return (successes / n, float(interval.low), float(interval.high))


def summarize_group(group: pd.DataFrame, seed: int = 0) -> dict[str, float]:
    """One row of a completion table for one group of episodes."""
    completed = group["completed"].to_numpy(bool)
    times = observed_times(group)
    strata = group["cell_seed"].to_numpy() if "cell_seed" in group else None
    done_times = times[completed]
    done_strata = strata[completed] if strata is not None else None
    row: dict[str, float] = {"episodes": float(len(group)), "censored": float((~completed).sum())}
    row["success"], row["success_low"], row["success_high"] = proportion_ci(
        int(completed.sum()), len(completed)
    )
    for name, values, stat, s in (
        ("rmst", times, np.mean, strata),
        ("mean_completed", done_times, np.mean, done_strata),
        ("iqm_completed", done_times, iqm, done_strata),
    ):
        point, low, high = bootstrap_ci(values, stat, s, seed=seed)
        row[name], row[f"{name}_low"], row[f"{name}_high"] = point, low, high

    def km(values: np.ndarray, axis: int = -1) -> Any:
        # values encode (time, completed) as time for completed and -time for censored
        values = np.moveaxis(values, axis, -1)
        return km_median(np.abs(values), values > 0)

    encoded = np.where(completed, times, -times)
    point, low, high = bootstrap_ci(encoded, km, strata, seed=seed, resamples=500)
    row["km_median"], row["km_median_low"], row["km_median_high"] = point, low, high
    return row


def completion_table(frame: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Completion statistics per group of ``by`` columns (e.g. team, task_size, policy)."""
    by = [c for c in by if c in frame.columns]
    rows = []
    for key, group in frame.groupby(list(by), sort=True, dropna=False):
        keys = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, keys, strict=True)), **summarize_group(group)})
    return pd.DataFrame(rows)


def message_table(frame: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Messages per episode (sent, delivered, dropped, duplicated) and the gate's send rate."""
    by = [c for c in by if c in frame.columns]
    grouped = frame.groupby(list(by), sort=True)
    out = grouped[
        ["messages_sent", "messages_delivered", "messages_dropped", "messages_duplicated"]
    ].mean()
    out["send_rate"] = grouped["messages_sent"].sum() / grouped["decisions"].sum().clip(lower=1)
    out["drop_rate"] = grouped["messages_dropped"].sum() / (
        grouped["messages_delivered"].sum() + grouped["messages_dropped"].sum()
    ).clip(lower=1)
    out["mean_age_at_use"] = grouped["mean_age_at_use"].mean()
    return out.reset_index()


def probability_of_improvement(
    a: pd.DataFrame, b: pd.DataFrame, seed: int = 0, resamples: int = 1000
) -> tuple[float, float, float]:
    """P(a random episode of ``a`` finishes sooner than one of ``b``), censored runs last.

    Censored episodes rank after every completion (they took longer than the
    horizon); two censored episodes tie (counted 1/2). Interval: bootstrap over
    episodes of both groups.
    """
    ta = np.where(a["completed"], a["completion_time"], np.inf).astype(float)
    tb = np.where(b["completed"], b["completion_time"], np.inf).astype(float)
    if len(ta) == 0 or len(tb) == 0:
        return (np.nan, np.nan, np.nan)

    def prob(x: np.ndarray, y: np.ndarray) -> float:
        less = (x[:, None] < y[None, :]).mean()
        ties = (x[:, None] == y[None, :]).mean()
        return float(less + 0.5 * ties)

    return two_sample_ci(ta, tb, prob, seed=seed, resamples=resamples)


def two_sample_ci(
    x: np.ndarray,
    y: np.ndarray,
    statistic: Callable[[np.ndarray, np.ndarray], float],
    seed: int = 0,
    resamples: int = 1000,
) -> tuple[float, float, float]:
    """``statistic(x, y)`` and its percentile bootstrap interval, each sample resampled
    on its own (with replacement, its own size), ``x`` before ``y`` in every draw."""
    point = float(statistic(x, y))
    rng = np.random.default_rng(seed)
    draws = [statistic(rng.choice(x, len(x)), rng.choice(y, len(y))) for _ in range(resamples)]
    low, high = np.quantile(draws, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2])
    return (point, float(low), float(high))


def mean_difference_ci(
    x: np.ndarray,
    y: np.ndarray,
    x_strata: np.ndarray | None = None,
    y_strata: np.ndarray | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> tuple[float, float, float]:
    """``mean(x) - mean(y)`` with a 95% percentile bootstrap interval, the two samples
    resampled independently, each within its own strata (as :func:`bootstrap_ci` does
    for one sample; a sample with a stratum of one is resampled pooled; no interval
    when a sample has fewer than two values).

    This is the unpaired (independent-groups) interval of a difference of means: the
    reference a paired interval is compared with."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) == 0 or len(y) == 0:
        return (np.nan, np.nan, np.nan)
    point = float(x.mean() - y.mean())
    if len(x) < 2 or len(y) < 2:
        return (point, np.nan, np.nan)
    xs, ys = _strata(x, x_strata), _strata(y, y_strata)
    if any(len(s) < 2 for s in xs):
        xs = (x,)
    if any(len(s) < 2 for s in ys):
        ys = (y,)
    n_x = len(xs)

    def difference(*groups: np.ndarray, axis: int = -1) -> np.ndarray:
        a = np.concatenate(groups[:n_x], axis=axis)
        b = np.concatenate(groups[n_x:], axis=axis)
        return np.asarray(a.mean(axis=axis) - b.mean(axis=axis))

    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        result = _bootstrap((*xs, *ys), difference, resamples, seed)
    low, high = result.confidence_interval
    return (point, float(low), float(high))


def format_ci(point: float, low: float, high: float, digits: int = 1, percent: bool = False) -> str:
    """'12.3 [10.1, 14.2]'; 'not reached' for an infinite median."""
    if np.isnan(point):
        return "-"
    if np.isinf(point):
        return "not reached"
    scale, unit = (100.0, "%") if percent else (1.0, "")
    text = f"{point * scale:.{digits}f}{unit}"
    if np.isnan(low) or np.isnan(high):
        return text
    hi = "inf" if np.isinf(high) else f"{high * scale:.{digits}f}"
    return f"{text} [{low * scale:.{digits}f}, {hi}]"


# the statistic columns of a completion table (each with _low and _high)
_STATS = ("success", "rmst", "mean_completed", "iqm_completed", "km_median")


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

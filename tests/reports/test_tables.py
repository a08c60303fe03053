"""Report tables on synthetic results whose answers are known by hand."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reports.stats.tables import (
    bootstrap_ci,
    completion_table,
    format_ci,
    iqm,
    km_median,
    probability_of_improvement,
    two_sample_ci,
)


def episodes(
    policy: str, times: list[float | None], horizon: float = 100.0, seed: int = 0
) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "policy": policy,
            "cell_seed": seed,
            "completed": [t is not None for t in times],
            "completion_time": [np.nan if t is None else t for t in times],
            "horizon": horizon,
        }
    )


def test_hand_computed_rows_with_censoring() -> None:
    frame = pd.concat(
        [
            episodes("a", [10, 20, 30, None]),  # one censored at the horizon 100
            episodes("never", [None, None, None]),
        ]
    )
    table = completion_table(frame, ["policy"]).set_index("policy")
    a = table.loc["a"]
    assert a.episodes == 4 and a.censored == 1
    assert a.success == pytest.approx(0.75)
    assert a.rmst == pytest.approx((10 + 20 + 30 + 100) / 4)  # censored counts as the horizon
    assert a.mean_completed == pytest.approx(20.0)  # completed runs only
    # Kaplan-Meier: S drops to 3/4, 2/4 (at 20), 1/4 -> median is 20
    assert a.km_median == pytest.approx(20.0)
    never = table.loc["never"]
    assert never.success == 0.0 and never.censored == 3
    assert np.isinf(never.km_median)
    assert never.rmst == pytest.approx(100.0)
    assert np.isnan(never.mean_completed)
    assert format_ci(never.km_median, never.km_median_low, never.km_median_high) == "not reached"


def test_km_median_when_censoring_decides_it() -> None:
    # 2 completions out of 5: the median is not reached
    assert np.isinf(km_median(np.array([5, 7, 100, 100, 100.0]), np.array([1, 1, 0, 0, 0], bool)))
    # 3 of 5 complete: median at the third completion
    assert km_median(np.array([5, 7, 9, 100, 100.0]), np.array([1, 1, 1, 0, 0], bool)) == 9.0


def _exact_km_median(times: np.ndarray, completed: np.ndarray) -> float:
    """The reference: the Kaplan-Meier estimate in exact fractions, distinct time by
    distinct time, and the first time where survival is at most 1/2."""
    survival = Fraction(1)
    for t in sorted(set(times.tolist())):
        at_risk = int((times >= t).sum())
        done = int(((times == t) & completed).sum())
        survival *= Fraction(at_risk - done, at_risk)
        if survival <= Fraction(1, 2):
            return float(t)
    return np.inf


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 12), st.booleans()),  # few distinct times: many ties
        min_size=1,
        max_size=30,
    )
)
def test_km_median_is_the_exact_estimate_row_by_row(rows: list[tuple[int, bool]]) -> None:
    """The vectorised Kaplan-Meier median gives the exact estimate, ties between
    completions and censorings and survival of exactly 1/2 included, and a batch of
    samples gives each row's own."""
    times = np.array([t for t, _ in rows], dtype=float)
    completed = np.array([c for _, c in rows], dtype=bool)
    assert km_median(times, completed) == _exact_km_median(times, completed)
    rng = np.random.default_rng(len(rows))
    picks = rng.integers(0, len(rows), size=(7, len(rows)))  # bootstrap-like resamples
    batch = km_median(times[picks], completed[picks])
    assert batch.tolist() == [_exact_km_median(times[p], completed[p]) for p in picks]


def test_km_median_agrees_with_scipy_away_from_one_half() -> None:
    """Where survival does not sit at exactly 1/2, scipy.stats.ecdf's estimate agrees."""
    from scipy import stats

    rng = np.random.default_rng(5)
    for _ in range(200):
        times = rng.exponential(100.0, size=21).round(1)
        completed = rng.random(21) < 0.8
        if not completed.any():
            continue
        data = stats.CensoredData(uncensored=times[completed], right=times[~completed])
        cdf = stats.ecdf(data).cdf
        reached = np.nonzero(cdf.probabilities >= 0.5)[0]
        expected = float(cdf.quantiles[reached[0]]) if len(reached) else np.inf
        assert km_median(times, completed) == expected


def test_iqm_batches_give_each_row_s_own() -> None:
    rng = np.random.default_rng(3)
    rows = rng.exponential(10.0, size=(5, 13))
    assert iqm(rows) == pytest.approx([iqm(r) for r in rows])


def test_iqm_matches_hand_value() -> None:
    assert iqm(np.array([1, 2, 3, 4, 5, 6, 7, 100.0])) == pytest.approx(np.mean([3, 4, 5, 6]))


def test_probability_of_improvement_by_hand() -> None:
    fast = episodes("fast", [1, 2])
    slow = episodes("slow", [3, None])
    p, _low, _high = probability_of_improvement(fast, slow)
    assert p == 1.0
    # censored against censored ties: 1/2
    p_tie, _, _ = probability_of_improvement(episodes("x", [None]), episodes("y", [None]))
    assert p_tie == 0.5
    p_rev, _, _ = probability_of_improvement(slow, fast)
    assert p_rev == 0.0


def test_bootstrap_interval_covers_at_about_nominal_rate() -> None:
    """95% intervals for the mean of exponential(10) data, 3 strata of 30: over 300
    simulated data sets the coverage should be 0.95; percentile intervals on skewed data
    under-cover slightly, so we accept [0.88, 0.99] (binomial sd at 300 draws is 0.013)."""
    rng = np.random.default_rng(42)
    hits = 0
    trials = 300
    for _ in range(trials):
        values = rng.exponential(10.0, size=90)
        strata = np.repeat([0, 1, 2], 30)
        _, low, high = bootstrap_ci(
            values, np.mean, strata, seed=int(rng.integers(1 << 30)), resamples=400
        )
        hits += low <= 10.0 <= high
    assert 0.88 <= hits / trials <= 0.99


def test_stratified_bootstrap_keeps_strata_sizes() -> None:
    """With one stratum of all-zeros and one of all-ones, a stratified resample of the
    mean is always exactly 0.5: the interval collapses; an unstratified one does not."""
    values = np.r_[np.zeros(20), np.ones(20)]
    strata = np.r_[np.zeros(20), np.ones(20)]
    _, low, high = bootstrap_ci(values, np.mean, strata)
    assert low == pytest.approx(0.5) and high == pytest.approx(0.5)
    _, low_u, high_u = bootstrap_ci(values, np.mean, None)
    assert low_u < 0.45 and high_u > 0.55


def test_two_sample_interval_covers_the_true_difference_near_nominal() -> None:
    """Percentile bootstrap of a difference of means, 150 fixed-seed trials of n = 30 + 40:
    coverage of the true difference within [0.85, 0.99] (nominal 0.95; percentile
    intervals run a little narrow at these sizes, and 150 trials give +-0.035 at 2 s.e.)."""
    rng = np.random.default_rng(7)
    covered = 0
    for trial in range(150):
        x, y = rng.normal(0.0, 1.0, 30), rng.exponential(2.0, 40)  # true y - x: 2.0
        point, low, high = two_sample_ci(
            x, y, lambda a, b: float(b.mean() - a.mean()), seed=trial, resamples=400
        )
        assert low <= point <= high
        covered += low <= 2.0 <= high
    assert 0.85 <= covered / 150 <= 0.99

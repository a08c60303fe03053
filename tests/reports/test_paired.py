"""Paired comparisons: matching on (cell_seed, episode_seed), hand-computed per-pair
statistics, coverage and width of paired intervals, the unpaired fallback, and the
report sections that use them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from reports.document.blocks import Report, TableBlock
from reports.document.comparison_section import add_head_to_head
from reports.document.sweep_section import add_sweep_robustness
from reports.stats import tables
from reports.stats.paired import PairedDiff, compare, match_pairs, pair_values
from reports.stats.tables import mean_difference_ci, probability_of_improvement

NAN = float("nan")


def rows(
    times: list[float | None],
    cell_seed: int | list[int] = 0,
    episode_seed: list[int] | None = None,
    horizon: float = 100.0,
    **extra: object,
) -> pd.DataFrame:
    """Episode rows; ``None`` is a censored run (completion_time NaN)."""
    return pd.DataFrame(
        {
            "cell_seed": cell_seed,
            "episode_seed": episode_seed if episode_seed is not None else range(len(times)),
            "completed": [t is not None for t in times],
            "completion_time": [NAN if t is None else t for t in times],
            "horizon": horizon,
            **extra,
        }
    )


# -- matching -----------------------------------------------------------------------------


def test_match_pairs_needs_the_same_episode_seed_and_cell_seed() -> None:
    a = rows([1, 2, 3, 4], cell_seed=[0, 0, 1, 1], episode_seed=[10, 11, 12, 13])
    # b's (seed 0, episode 13): a has episode 13 only under seed 1, so no pair;
    # (0, 11) pairs with a's second row; (1, 99): no such episode in a; (1, 13) pairs
    # with a's last row; a's episodes 10 and 12 have no partner
    b = rows([5, 6, 7, 8], cell_seed=[0, 0, 1, 1], episode_seed=[13, 11, 99, 13])
    pairs = match_pairs(a, b)
    assert pairs.n == 2
    assert pairs.a["episode_seed"].tolist() == [11, 13]
    assert pairs.b["episode_seed"].tolist() == [11, 13]
    # aligned row by row: a's 2 with b's 6, a's 4 with b's 8
    assert pairs.a["completion_time"].tolist() == [2, 4]
    assert pairs.b["completion_time"].tolist() == [6, 8]
    assert (pairs.unmatched_a, pairs.unmatched_b) == (2, 2)


def test_match_pairs_within_setting_columns() -> None:
    # two teams share episode seeds (same size): without `within` the key repeats
    a = rows([1, 2, 3, 4], episode_seed=[1, 2, 1, 2], team=[1, 1, 4, 4])
    b = rows([5, 6, 7, 8], episode_seed=[2, 1, 2, 1], team=[4, 4, 1, 1])
    with pytest.raises(ValueError, match="within"):
        match_pairs(a, b)
    pairs = match_pairs(a, b, within=["team"])
    assert pairs.n == 4
    assert (pairs.a["team"].to_numpy() == pairs.b["team"].to_numpy()).all()
    # team 1, episode 1: a's 1 with b's 8; team 4, episode 2: a's 4 with b's 5
    assert pairs.b["completion_time"].tolist() == [8, 7, 6, 5]


def test_frames_without_episode_seed_match_nothing() -> None:
    a = rows([1, 2]).drop(columns="episode_seed")
    pairs = match_pairs(a, rows([3, 4]))
    assert pairs.n == 0 and (pairs.unmatched_a, pairs.unmatched_b) == (2, 2)


# -- per-pair statistics by hand ------------------------------------------------------------


def test_per_pair_values_with_censoring_ties() -> None:
    # pairs: (5, 10) A faster; (cens, cens) tie; (10, cens) A faster; (cens, 3) B faster;
    # (7, 7) tie
    a = rows([5, None, 10, None, 7])
    b = rows([10, None, None, 3, 7])
    pairs = match_pairs(a, b)
    assert pair_values(pairs, "faster").tolist() == [1.0, 0.5, 1.0, 0.0, 0.5]
    assert pair_values(pairs, "success").tolist() == [0, 0, 1, -1, 0]
    # min(T, 100): A 5, 100, 10, 100, 7 against B 10, 100, 100, 3, 7
    assert pair_values(pairs, "rmst").tolist() == [-5, 0, -90, 97, 0]
    diffs = compare(a, b, resamples=200)
    assert diffs["faster"].point == pytest.approx(3.0 / 5.0)
    assert diffs["success"].point == pytest.approx(0.0)
    assert diffs["rmst"].point == pytest.approx(2.0 / 5.0)
    # the unpaired P(faster) is the all-pairs statistic: A's {5, 10, 7, inf, inf}
    # against B's {10, 3, 7, inf, inf}, 25 comparisons
    less = sum(x < y for x in (5, 10, 7, np.inf, np.inf) for y in (10, 3, 7, np.inf, np.inf))
    ties = sum(x == y for x in (5, 10, 7, np.inf, np.inf) for y in (10, 3, 7, np.inf, np.inf))
    assert diffs["faster"].unpaired_point == pytest.approx((less + 0.5 * ties) / 25)
    assert diffs["faster"].unpaired_point == probability_of_improvement(a, b)[0]
    assert all(d.paired and d.n_pairs == 5 for d in diffs.values())


def test_fallback_when_nothing_matches() -> None:
    a = rows([10, 20, 30, None], episode_seed=[1, 2, 3, 4])
    b = rows([15, 25, None, None], episode_seed=[5, 6, 7, 8])
    diffs = compare(a, b, resamples=300)
    rmst = diffs["rmst"]
    assert not rmst.paired and rmst.n_pairs == 0
    # the interval used is the unpaired one, on all rows
    assert (rmst.point, rmst.low, rmst.high) == (
        rmst.unpaired_point,
        rmst.unpaired_low,
        rmst.unpaired_high,
    )
    assert rmst.point == pytest.approx((10 + 20 + 30 + 100) / 4 - (15 + 25 + 100 + 100) / 4)
    assert np.isnan(rmst.width_ratio)
    assert diffs["faster"].point == probability_of_improvement(a, b)[0]


def test_width_ratio_and_negation() -> None:
    d = PairedDiff(1.0, 0.5, 1.5, 1.0, -1.0, 3.0, 10, True)
    assert d.width_ratio == pytest.approx(0.25)
    n = d.negated()
    assert (n.point, n.low, n.high) == (-1.0, -1.5, -0.5)
    assert (n.unpaired_low, n.unpaired_high) == (-3.0, 1.0)
    assert n.width_ratio == pytest.approx(0.25)


def test_unpaired_difference_is_stratified_per_group() -> None:
    """Each group all-zeros in one seed and all-ones in the other: a stratified resample of
    either mean is exactly 0.5, so the interval of the difference collapses to 0."""
    x = np.r_[np.zeros(10), np.ones(10)]
    s = np.r_[np.zeros(10), np.ones(10)]
    _, low, high = mean_difference_ci(x, x.copy(), s, s, resamples=300)
    assert low == pytest.approx(0.0) and high == pytest.approx(0.0)
    _, low_u, high_u = mean_difference_ci(x, x.copy(), resamples=300)
    assert low_u < -0.1 and high_u > 0.1


# -- coverage and width on simulated campaigns ----------------------------------------------


def simulated(rng: np.random.Generator, delta: float, shared_sd: float) -> pd.DataFrame:
    """3 seeds x 30 episodes of A and B on the same episode seeds. A's time: a per-seed
    effect + a per-episode component of sd ``shared_sd`` shared with B + noise (sd 2); B's:
    A's time + ``delta`` + noise (sd 2), so the true A - B is ``-delta``. When
    ``shared_sd`` is 0, B's time is drawn independently of A's instead (sd 50 each)."""
    seeds = np.repeat([0, 1, 2], 30)
    episode = np.arange(90)
    cell = rng.normal(0.0, 20.0, 3)[seeds]
    if shared_sd > 0:
        ta = 300.0 + cell + rng.normal(0.0, shared_sd, 90) + rng.normal(0.0, 2.0, 90)
        tb = ta + delta + rng.normal(0.0, 2.0, 90)
    else:
        ta = 300.0 + cell + rng.normal(0.0, 50.0, 90)
        tb = 300.0 + cell + delta + rng.normal(0.0, 50.0, 90)
    frame = pd.DataFrame(
        {
            "cell_seed": np.r_[seeds, seeds],
            "episode_seed": np.r_[episode, episode] * 7919 + np.r_[seeds, seeds],
            "completed": True,
            "completion_time": np.r_[ta, tb],
            "horizon": 10_000.0,  # never reached: the restricted mean is the mean
            "policy": ["a"] * 90 + ["b"] * 90,
        }
    )
    # shuffle B's rows: matching must not rely on row order
    b = frame[frame["policy"] == "b"].sample(frac=1.0, random_state=int(rng.integers(1 << 30)))
    return pd.concat([frame[frame["policy"] == "a"], b], ignore_index=True)


def test_paired_interval_covers_at_nominal_rate_and_is_narrower() -> None:
    """200 fixed-seed simulated campaigns with a large shared per-episode component (sd 60)
    and delta = 5: the paired 95% interval of the restricted-mean difference covers -5 in
    [0.88, 0.99] of them (binomial sd at 200 draws is 0.015; percentile intervals run a
    little narrow at n = 90), and its median width is under half the unpaired one (theory:
    about 2.8 / 60 ~ 0.05)."""
    rng = np.random.default_rng(2024)
    covered, ratios = 0, []
    trials = 200
    for trial in range(trials):
        frame = simulated(rng, delta=5.0, shared_sd=60.0)
        a, b = frame[frame["policy"] == "a"], frame[frame["policy"] == "b"]
        d = compare(a, b, statistics=("rmst",), seed=trial, resamples=400)["rmst"]
        assert d.paired and d.n_pairs == 90
        covered += d.low <= -5.0 <= d.high
        ratios.append(d.width_ratio)
    assert 0.88 <= covered / trials <= 0.99
    assert np.median(ratios) < 0.5


def test_independent_pairs_give_similar_widths() -> None:
    """With no shared component, var(A - B) over pairs equals var(A) + var(B): the paired and
    unpaired intervals estimate the same spread, so the median width ratio over 60 campaigns
    lies in [0.85, 1.15] (each ratio varies by about 0.1; the median by about 0.02)."""
    rng = np.random.default_rng(99)
    ratios = []
    for trial in range(60):
        frame = simulated(rng, delta=5.0, shared_sd=0.0)
        a, b = frame[frame["policy"] == "a"], frame[frame["policy"] == "b"]
        d = compare(a, b, statistics=("rmst",), seed=trial, resamples=400)["rmst"]
        ratios.append(d.width_ratio)
    assert 0.85 <= np.median(ratios) <= 1.15


# -- the report sections --------------------------------------------------------------------


def campaign_frame(paired: bool) -> pd.DataFrame:
    """Two teams of one size (sharing episode seeds), loss 0 and 0.3, dqn and cedqn, 2 seeds x
    8 episodes. Times: a shared per-episode component + the policy's and the loss's effect.
    ``paired=False`` gives every cell its own episode seeds (no common random numbers)."""
    rng = np.random.default_rng(5)
    shared = rng.normal(0.0, 40.0, (2, 8))
    out = []
    for cell, (team, loss, policy) in enumerate(
        (t, p, pol) for t in (1, 4) for p in (0.0, 0.3) for pol in ("dqn", "cedqn")
    ):
        for seed in range(2):
            for e in range(8):
                t = 200.0 + shared[seed, e] + 50.0 * loss + (-10.0 if policy == "cedqn" else 0)
                out.append(
                    {
                        "team": team,
                        "runtime.network.loss.p": loss,
                        "policy": policy,
                        "cell_seed": seed,
                        "episode": e,
                        "episode_seed": 1000 * seed + e + (100_000 * cell if not paired else 0),
                        "completed": True,
                        "completion_time": t + rng.normal(0.0, 1.0),
                        "horizon": 1000.0,
                    }
                )
    return pd.DataFrame(out)


def _items(report: Report, title: str) -> list[object]:
    return next(items for name, items in report.sections if name == title)


def _table(items: list[object], name: str) -> pd.DataFrame:
    return next(i.frame for i in items if isinstance(i, TableBlock) and i.name == name)


@pytest.mark.parametrize("paired", [True, False])
def test_head_to_head_pairs_and_says_so(tmp_path: Path, paired: bool) -> None:
    report = Report(tmp_path)
    axes = ["team", "runtime.network.loss.p"]
    add_head_to_head(report, campaign_frame(paired), axes, resamples=300)
    items = _items(report, "CE-DQN against DQN")
    table = _table(items, "cedqn_vs_dqn")
    assert len(table) == 4
    assert (table["paired"] == paired).all()
    assert (table["pairs"] == (16 if paired else 0)).all()
    sentence = str(items[-2])
    if paired:
        # CE-DQN is 10 faster on every matched episode (noise sd 1.4): P(faster) = 1
        assert (table["reading"] == "CE-DQN faster").all()
        assert (table["width ratio"] < 0.5).all()
        # equal success, CE-DQN faster on every episode: non-inferior everywhere
        assert table["non-inferior"].all()
        assert "shown in 4 of 4 settings" in str(items[-1])
        assert "median width" in sentence
    else:
        assert table["width ratio"].isna().all()
        assert "No CE-DQN and DQN episodes matched" in sentence


@pytest.fixture
def fast_completion_tables(monkeypatch: pytest.MonkeyPatch) -> None:
    """Cap the resamples of the completion tables and figures (not under test here) at 50;
    the paired module imported ``bootstrap_ci`` itself and keeps the resamples it is given."""
    slow = tables.bootstrap_ci

    def fast(*args: Any, **kwargs: Any) -> tuple[float, float, float]:
        kwargs["resamples"] = min(kwargs.get("resamples", 50), 50)
        return slow(*args, **kwargs)

    monkeypatch.setattr(tables, "bootstrap_ci", fast)


@pytest.mark.usefixtures("fast_completion_tables")
@pytest.mark.parametrize("paired", [True, False])
def test_robustness_tables_pair_against_the_base_level(tmp_path: Path, paired: bool) -> None:
    report = Report(tmp_path)
    frame = campaign_frame(paired)
    axes = ["team", "runtime.network.loss.p"]
    add_sweep_robustness(
        report, frame, axes, "product", {"runtime.network.loss.p": 0.0}, resamples=300
    )
    items = _items(report, "Robustness")
    vs_base = _table(items, "robustness_loss_p_paired")
    assert set(vs_base["policy"]) == {"dqn", "cedqn"}
    assert (vs_base["network.loss.p"] == 0.3).all()  # the base level is not compared to itself
    head = _table(items, "robustness_loss_p_cedqn_vs_dqn")
    assert sorted(head["network.loss.p"]) == [0.0, 0.3]
    for table in (vs_base, head):
        assert (table["paired"] == paired).all()
        # both teams pooled, paired within each team: 2 teams x 2 seeds x 8 episodes
        assert (table["pairs"] == (32 if paired else 0)).all()
    unpaired_note = [i for i in items if isinstance(i, str) and "no matched" in i]
    assert bool(unpaired_note) == (not paired)
    if paired:
        # loss 0.3 adds 15 to every episode: the paired interval of Δ completion excludes 0
        low = float(vs_base["Δ completion (restricted mean)"].iloc[0].split("[")[1].split(",")[0])
        assert low > 0


def test_non_inferiority_is_a_statement_about_intervals() -> None:
    """At, above and below the margins (3 points of success; 3 % of the horizon, 15 periods
    at 500): the interval's bound decides, never the point estimate."""
    from reports.document.comparison_section import non_inferior

    def diff(point: float, low: float, high: float) -> PairedDiff:
        return PairedDiff(point, low, high, point, low, high, n_pairs=100, paired=True)

    fast = diff(-5.0, -12.0, 2.0)  # completion clearly inside its margin
    level = diff(0.0, -0.02, 0.02)  # success clearly inside its margin
    assert non_inferior(level, fast, 500.0)
    # success: the lower bound decides, whatever the point estimate
    assert non_inferior(diff(-0.025, -0.029, -0.02), fast, 500.0)  # bound just above -3
    assert not non_inferior(diff(-0.02, -0.03, -0.01), fast, 500.0)  # bound on the margin
    assert not non_inferior(diff(0.0, -0.08, 0.08), fast, 500.0)  # point 0, interval too wide
    assert not non_inferior(diff(-0.04, -0.1, 0.02), fast, 500.0)  # 4 points down
    # completion: the upper bound decides, against 3 % of the horizon
    assert non_inferior(level, diff(10.0, 5.0, 14.9), 500.0)  # slower, but inside 15
    assert not non_inferior(level, diff(10.0, 5.0, 15.0), 500.0)  # on the margin
    assert not non_inferior(level, diff(0.0, -20.0, 20.0), 500.0)  # too wide
    assert non_inferior(level, diff(0.0, -20.0, 20.0), 1000.0)  # the margin scales: 30

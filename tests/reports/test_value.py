"""The value-retained estimator on synthetic episode triples with a known answer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports.stats.value import format_retained, match_triples, retained_of, value_retained


def _triples(
    rng: np.random.Generator, n: int, p_perfect: float, p_none: float, retained: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Success of n episodes on a perfect channel, on none and under a fault that keeps
    ``retained`` of the value, correlated as common random numbers make them: one
    uniform per episode decides all three arms."""
    u = rng.random(n)
    p_fault = p_none + retained * (p_perfect - p_none)
    return (u < p_fault).astype(float), (u < p_perfect).astype(float), (u < p_none).astype(float)


def test_interval_covers_the_true_share_at_its_nominal_rate() -> None:
    """200 synthetic studies of 100 triples (5 strata), true value retained 0.5: the 95 %
    interval covers 0.5 in 95 % of them. Tolerance: 200 draws of a 0.95 coin fall in
    [0.90, 0.99] with probability > 0.999, and the percentile bootstrap of a ratio may
    run slightly below nominal at this size, hence the 0.90 floor."""
    rng = np.random.default_rng(7)
    strata = np.repeat(np.arange(5), 20)
    covered, widths = [], []
    for k in range(200):
        f, p, none = _triples(rng, 100, 0.9, 0.2, 0.5)
        r = value_retained(f, p, none, strata, seed=k, resamples=400)
        assert r.defined  # a value of 70 points is always shown at n = 100
        covered.append(r.low <= 0.5 <= r.high)
        widths.append(r.high - r.low)
    assert 0.90 <= np.mean(covered) <= 0.99
    assert 0.1 < np.median(widths) < 0.5  # an interval, not a point or the whole line


@pytest.mark.parametrize(("retained", "expected"), [(0.0, 0.0), (1.0, 1.0), (0.25, 0.25)])
def test_point_estimate_is_the_share_of_the_value(retained: float, expected: float) -> None:
    rng = np.random.default_rng(1)
    f, p, none = _triples(rng, 4000, 0.8, 0.1, retained)
    r = value_retained(f, p, none, seed=0, resamples=200)
    assert r.point == pytest.approx(expected, abs=0.04)
    assert r.value == pytest.approx(0.7, abs=0.03)


def test_without_a_value_of_communication_the_share_is_undefined() -> None:
    """Perfect channel and no channel equal: nothing to retain, and the report says so
    instead of printing a ratio of noise."""
    rng = np.random.default_rng(3)
    u = rng.random(60)
    same = (u < 0.5).astype(float)
    fault = (rng.random(60) < 0.5).astype(float)
    r = value_retained(fault, same, same.copy(), seed=0, resamples=300)
    assert not r.defined
    assert format_retained(r).startswith("undefined")


def test_completion_reads_the_same_way_round() -> None:
    """For restricted-mean completion messages make episodes shorter: both differences are
    negative, and the share is still fault - none over perfect - none."""
    none = np.full(50, 300.0)
    perfect = np.full(50, 100.0)
    fault = np.full(50, 250.0)  # keeps 50 of the 200 periods messages save
    r = value_retained(fault, perfect, none, seed=0, resamples=100)
    assert r.defined and r.point == pytest.approx(0.25)


def test_triples_match_on_the_played_episode() -> None:
    def arm(completed: list[bool], seeds: list[int]) -> pd.DataFrame:
        return pd.DataFrame(
            {
                "cell_seed": 0,
                "episode_seed": seeds,
                "completed": completed,
                "completion_time": [10.0 if c else np.nan for c in completed],
                "horizon": 100.0,
            }
        )

    triples = match_triples(
        arm([True, False, True], [1, 2, 3]),
        arm([True, True], [3, 1]),  # another order, and episode 2 missing
        arm([False, False, True], [1, 2, 3]),
    )
    assert sorted(triples["episode_seed"]) == [1, 3]
    one = triples.set_index("episode_seed").loc[1]
    assert (one["success_fault"], one["success_perfect"], one["success_none"]) == (1, 1, 0)
    assert one["rmst_none"] == 100.0  # censored at the horizon
    r = retained_of(triples, "success", resamples=50)
    assert r.n_pairs == 2


def test_the_difference_of_two_policies_shares_is_paired_and_covers_the_truth() -> None:
    """Policy A keeps 0.8 of its value at a fault level, policy B 0.3, on the same 300
    episodes: the paired interval of A - B holds the true 0.5 and excludes 0."""
    from reports.stats.value import retained_difference

    rng = np.random.default_rng(11)

    def frame(retained: float) -> pd.DataFrame:
        f, p, none = _triples(rng, 300, 0.9, 0.1, retained)
        data = {"cell_seed": np.repeat(np.arange(5), 60), "episode_seed": np.arange(300)}
        for arm, x in zip(("fault", "perfect", "none"), (f, p, none), strict=True):
            data[f"success_{arm}"] = x
        return pd.DataFrame(data)

    point, low, high, n = retained_difference(frame(0.8), frame(0.3), "success", resamples=500)
    assert n == 300
    assert low <= 0.5 <= high and low > 0.0
    assert point == pytest.approx(0.5, abs=0.12)


def test_the_report_section_reads_value_retained_per_family_and_level(tmp_path: Path) -> None:
    """A synthetic campaign: on the perfect channel every episode completes at t = 100,
    with no channel none does; under loss level 1 CE-DQN completes where u < 0.5 and the
    robust CE-DQN where u < 0.9, level 2 halves both. The section finds the value (+100
    points), each share, the robust policy's paired advantage, and calls the fall a cliff
    where it is one."""
    from reports.document.blocks import Report, TableBlock
    from reports.document.value_section import add_value_of_communication
    from reports.stats.robustness import Family

    u = np.random.default_rng(0).permutation(200) / 200  # shares exact: u < q for 200 q
    keep = {"cedqn": 0.5, "cedqn_robust": 0.9}
    rows = []
    for policy in keep:
        for family, level, done in (
            ("base", 0, np.ones(200, bool)),
            ("no_channel", 1, np.zeros(200, bool)),
            ("loss", 1, u < keep[policy]),
            ("loss", 2, u < keep[policy] / 10),
        ):
            rows.append(
                pd.DataFrame(
                    {
                        "policy": policy,
                        "team": 3,
                        "family": family,
                        "level": level,
                        "cell_seed": np.repeat(np.arange(4), 50),
                        "episode_seed": np.arange(200),
                        "completed": done,
                        "completion_time": np.where(done, 100.0, np.nan),
                        "horizon": 300.0,
                        "messages_sent": 50,
                    }
                )
            )
    silent_twin = rows[0].assign(policy="dqn_long", completed=u < 0.25, messages_sent=0)
    silent_twin["completion_time"] = np.where(silent_twin["completed"], 200.0, np.nan)
    mute = rows[1].assign(policy="dqn_long")  # played with no channel too, sending nothing
    episodes = pd.concat([*rows, silent_twin, mute], ignore_index=True)
    families = [
        Family("no_channel", "No channel", "p", (1.0,), 0.0, ("1",)),
        Family("loss", "Loss", "p", (0.5, 0.9), 0.0, ("0.5", "0.9")),
    ]
    report = Report(tmp_path)
    add_value_of_communication(report, episodes, families, resamples=300)
    items = next(items for name, items in report.sections if name == "Value of communication")
    tables = {i.name: i.frame for i in items if isinstance(i, TableBlock)}
    worth = tables["value_of_communication"].set_index("policy")
    assert worth.loc["cedqn", "value (success)"].startswith("100.0%")
    assert worth.loc["cedqn", "completion shorter by"] == "67 %"  # 300 -> 100
    kept = tables["value_retained"].set_index(["policy", "level"])["retained (success)"]
    assert kept.loc[("cedqn", "0.5")].startswith("50 % [")
    assert kept.loc[("cedqn_robust", "0.5")].startswith("90 % [")
    compared = tables["value_retained_compared"].set_index("level")
    point = float(compared.loc["0.5", "retained, success"].split()[0])
    assert point == 40  # robust keeps 40 points more of its value
    against = tables["communicating_vs_silent"].set_index("policy")
    assert against.loc["cedqn", "against"] == "dqn_long"
    assert against.loc["cedqn", "success"].startswith("75.0%")  # 100 % against 25 %
    assert talkers_only(tables["value_of_communication"]) == {"cedqn", "cedqn_robust"}
    readings = " ".join(i for i in items if isinstance(i, str))
    assert "cedqn_robust: a cliff between 0.5 and 0.9" in readings  # 0.9 -> 0.09
    assert (tmp_path / "figures" / "value_retained.png").exists()


def talkers_only(table: pd.DataFrame) -> set[str]:
    return set(table["policy"])


def test_shares_at_the_boundary_get_an_interval() -> None:
    """0 of 20 and 20 of 20 are not certainties: Wilson gives [0, 16.1 %] and
    [83.9 %, 100 %]. Over a grid of true shares, 20 episodes each, the 95 % interval
    covers the truth in at least 93 % of 4000 simulated studies on average (Wilson's
    coverage oscillates with p at small n; the average is close to nominal)."""
    from reports.stats.tables import proportion_ci

    assert proportion_ci(0, 20)[1:] == pytest.approx((0.0, 0.1611), abs=1e-3)
    assert proportion_ci(20, 20)[1:] == pytest.approx((0.8389, 1.0), abs=1e-3)
    rng = np.random.default_rng(5)
    coverage = []
    for p in (0.02, 0.1, 0.3, 0.5, 0.8, 0.95):
        hits = rng.binomial(20, p, size=4000)
        ci = {k: proportion_ci(int(k), 20) for k in np.unique(hits)}
        coverage.append(np.mean([ci[k][1] <= p <= ci[k][2] for k in hits]))
    assert np.mean(coverage) >= 0.93
    assert min(coverage) >= 0.85

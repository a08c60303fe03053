"""Ablation factors on synthetic campaigns with known effects: the effect estimate, its
two-stage interval (coverage when trained networks vary from seed to seed), which settings
a factor holds fixed, and the sentence saying what a factor explains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports.document.blocks import Report, TableBlock
from reports.document.comparison_section import add_factors
from reports.stats.ablation import (
    Arm,
    explains,
    factor_table,
    held_fixed,
    matched,
    seed_level_ci,
)
from reports.stats.tables import bootstrap_ci
from testbed.campaign.schema import CampaignSpec

HORIZON = 400.0


def campaign(
    offsets: dict[str, float],
    success: dict[str, float] | None = None,
    seed_spread: float = 0.0,
    seeds: int = 5,
    episodes: int = 40,
    rng_seed: int = 0,
) -> pd.DataFrame:
    """Episode rows of teams 1 and 4 under two runtimes (a zip of lockstep and jitter).

    Every policy plays the same episodes: episode difficulty ``d`` is shared, a policy
    adds ``offsets[policy]`` (plus, per trained seed, a N(0, seed_spread) offset of its
    own: the seed-to-seed variation of training) and N(0, 5) noise. ``success[policy]``
    is its completion probability (censored runs at the horizon)."""
    rng = np.random.default_rng(rng_seed)
    success = success or {}
    out = []
    for team in (1, 4):
        for lockstep, jitter in ((False, 0.05), (True, 0.0)):
            for s in range(seeds):
                difficulty = rng.uniform(50, 250, episodes)
                for policy, offset in offsets.items():
                    trained = rng.normal(0, seed_spread)
                    times = difficulty + offset + trained + rng.normal(0, 5, episodes)
                    done = rng.random(episodes) < success.get(policy, 1.0)
                    out.append(
                        pd.DataFrame(
                            {
                                "policy": policy,
                                "team": team,
                                "runtime.lockstep": lockstep,
                                "runtime.jitter": jitter,
                                "cell_seed": s,
                                "episode_seed": np.arange(episodes) + 1000 * s + 10 * team,
                                "completed": done,
                                "completion_time": np.where(done, times, np.nan),
                                "horizon": HORIZON,
                            }
                        )
                    )
    return pd.concat(out, ignore_index=True)


AXES = ["team", "runtime.lockstep", "runtime.jitter"]
SHARED = (
    "networks",
    Arm("cedqn", "dqn", {}),
    Arm("cedqn_shared", "dqn_shared", {}),
)
OFFSETS = {"dqn": 0.0, "cedqn": 40.0, "dqn_shared": -5.0, "cedqn_shared": 5.0}


def test_the_effect_is_the_change_of_the_gap_per_setting() -> None:
    # base gap +40, level gap +10: the effect is -30 in every team and runtime
    table = factor_table(campaign(OFFSETS), [SHARED], AXES)
    assert len(table) == 4  # 2 teams x 2 runtimes, each held fixed
    assert set(table["team"]) == {1, 4}
    for _, row in table.iterrows():
        assert row["rmst_base"] == pytest.approx(40.0, abs=3.0)
        assert row["rmst_level"] == pytest.approx(10.0, abs=3.0)
        assert row["rmst_effect"] == pytest.approx(-30.0, abs=3.0)
        assert row["rmst_effect_low"] < -30.0 < row["rmst_effect_high"]
        assert row["success_effect"] == 0.0  # every run completes
        assert row["episodes"] == 200 and row["seeds"] == 5


def test_an_evaluation_factor_holds_the_team_fixed_but_not_its_zip_partner() -> None:
    episodes = campaign(OFFSETS)
    base = Arm("cedqn", "dqn", {"runtime.lockstep": False})
    level = Arm("cedqn", "dqn", {"runtime.lockstep": True})
    # jitter moves with lockstep (a zip group), so it is not a setting to hold fixed
    assert held_fixed(episodes, AXES, base, level) == ["team"]
    table = factor_table(episodes, [("runtime", base, level)], AXES)
    assert list(table["team"]) == [1, 4]
    # the same policies under both runtimes: no true effect
    for _, row in table.iterrows():
        assert row["rmst_effect_low"] < 0.0 < row["rmst_effect_high"]


def test_only_episodes_all_four_groups_played_count() -> None:
    episodes = campaign(OFFSETS)
    dropped = episodes[
        ~((episodes["policy"] == "dqn_shared") & (episodes["episode_seed"] % 4 == 0))
    ]
    rows = matched(dropped, SHARED[1], SHARED[2], ["team", "runtime.lockstep"])
    assert len(rows) == 4 * 5 * 30  # settings x seeds x the 30 of 40 episodes left
    assert (rows["episode_seed"] % 4 != 0).all()


def test_an_axis_left_unheld_is_refused_not_pooled() -> None:
    with pytest.raises(ValueError, match="repeats an episode key"):
        matched(campaign(OFFSETS), SHARED[1], SHARED[2], within=["team"])


def test_success_effects_and_what_they_explain() -> None:
    success = {"dqn": 0.95, "cedqn": 0.55, "dqn_shared": 0.95, "cedqn_shared": 0.95}
    episodes = campaign(OFFSETS, success, episodes=80, rng_seed=3)
    table = factor_table(episodes, [SHARED], AXES)
    row = table.iloc[0]
    assert row["success_effect"] == pytest.approx(0.40, abs=0.08)
    assert row["success_effect_low"] > 0.2
    sentence = explains(row, "success")
    assert "closing about" in sentence
    share = float(sentence.split("closing about ")[1].split("%")[0])
    assert 75 <= share <= 125

    null = factor_table(
        campaign({**OFFSETS, "cedqn_shared": 35.0, "dqn_shared": -5.0}, success, rng_seed=4),
        [("nothing", Arm("cedqn", "dqn", {}), Arm("cedqn", "dqn", {}))],
        AXES,
    )
    # an arm against itself: exactly no effect, and the sentence says so
    assert (null["rmst_effect"] == 0).all()
    assert "does not explain" in explains(null.iloc[0], "rmst")


def test_seed_level_intervals_cover_when_trained_networks_vary() -> None:
    """With a seed-to-seed training offset (sd 10 against episode noise sd 5), an interval
    conditioned on the five trained networks (episodes resampled within seeds) covers the
    true mean 0 far below 95%; the t interval over per-seed means stays near 95%. 200
    synthetic campaigns with fixed seeds; tolerances are about 3 binomial standard errors."""
    covered_seed_level, covered_within = 0, 0
    reps = 200
    for rep in range(reps):
        rng = np.random.default_rng(rep)
        seeds = np.repeat(np.arange(5), 30)
        values = rng.normal(0, 10, 5)[seeds] + rng.normal(0, 5, len(seeds))
        interval = seed_level_ci(values, seeds)
        covered_seed_level += interval.low < 0.0 < interval.high
        if rep < 40:  # the bootstrap is slower; 40 campaigns show its undercoverage
            _, low, high = bootstrap_ci(values, np.mean, seeds, seed=rep, resamples=400)
            covered_within += low < 0.0 < high
    assert covered_seed_level / reps >= 0.90
    assert covered_within / 40 <= 0.5


def test_seed_level_interval_edge_cases() -> None:
    assert np.isnan(seed_level_ci(np.array([]), np.array([])).point)
    one = seed_level_ci(np.array([1.0, 3.0]), np.array([0, 0]))
    assert one.point == 2.0 and np.isnan(one.low)
    flat = seed_level_ci(np.array([1.0, 1.0, 1.0]), np.array([0, 1, 2]))
    assert (flat.low, flat.high) == (1.0, 1.0)


def test_the_report_section_reads_factors_from_the_campaign(tmp_path: Path) -> None:
    success = {"dqn": 0.95, "cedqn": 0.55, "dqn_shared": 0.95, "cedqn_shared": 0.95}
    episodes = campaign(OFFSETS, success, episodes=60, rng_seed=5)
    factors = [
        {
            "name": "shared networks",
            "base": {"a": "cedqn", "b": "dqn"},
            "level": {"a": "cedqn_shared", "b": "dqn_shared"},
        },
        {
            "name": "a policy nobody ran",
            "base": {"a": "cedqn", "b": "dqn"},
            "level": {"a": "cedqn_400k", "b": "dqn_400k"},
        },
    ]
    report = Report(tmp_path)
    add_factors(report, episodes, AXES, factors)
    ((title, items),) = report.sections
    assert title == "Ablation"
    table = next(i for i in items if isinstance(i, TableBlock)).frame
    assert len(table) == 4 and set(table["factor"]) == {"shared networks"}
    text = " ".join(i for i in items if isinstance(i, str))
    assert text.count("**shared networks**") == 4 and "closing about" in text
    assert "No matched episodes for: a policy nobody ran" in text
    assert (tmp_path / "figures" / "ablation.png").exists()


def test_a_factor_must_name_campaign_policies_and_swept_axes() -> None:
    base = {
        "name": "x",
        "seeds": [0],
        "sweep": {"team": [1, 4]},
        "policies": [{"name": "greedy", "kind": "greedy"}, {"name": "r", "kind": "random"}],
    }
    good = {"name": "f", "base": {"a": "greedy", "b": "r"}, "level": {"a": "r", "b": "greedy"}}
    CampaignSpec.model_validate({**base, "factors": [good]})
    with pytest.raises(ValueError, match="no policy named 'dqn'"):
        CampaignSpec.model_validate(
            {**base, "factors": [{**good, "level": {"a": "dqn", "b": "r"}}]}
        )
    with pytest.raises(ValueError, match="not a swept axis"):
        CampaignSpec.model_validate(
            {**base, "factors": [{**good, "base": {"a": "greedy", "b": "r", "where": {"seed": 1}}}]}
        )


def test_figure_colours_are_distinct_per_policy() -> None:
    import matplotlib.colors as mcolors

    from reports.figures import POLICY_COLORS, distinct_colors

    names = ["dqn", "cedqn", "greedy", *(f"cedqn_c{i}" for i in range(12))]
    colours = distinct_colors(names)
    rgb = [mcolors.to_rgb(colours[n]) for n in names]
    assert len(set(rgb)) == len(names)
    assert colours["dqn"] == POLICY_COLORS["dqn"]

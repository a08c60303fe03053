"""The fault-family summary (reports.stats.robustness) on synthetic curves with known areas."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from reports.stats.robustness import (
    Family,
    area_weights,
    comparisons,
    curve_table,
    episode_areas,
    family_rows,
    least_degraded,
    summary,
)

FAMILY = Family("loss", "loss", "p", (0.2, 0.5, 0.8), 0.0, ("0.2", "0.5", "0.8"))
HORIZON = 100.0


def frame(success: dict[str, list[float]], episodes: int = 400, seeds: int = 4) -> pd.DataFrame:
    """Episodes of each policy at the base and every level of FAMILY: episode e succeeds at
    position k iff its uniform draw u_e < success[policy][k] (so each episode's outcomes
    are nested across levels, as common random numbers make them), completing at time
    20 * (1 + k) when it does."""
    rng = np.random.default_rng(0)
    u = rng.random(episodes)
    rows = []
    for policy, curve in success.items():
        for position, p in enumerate(curve):
            for e in range(episodes):
                done = bool(u[e] < p)
                rows.append(
                    {
                        "policy": policy,
                        "team": 1,
                        "cell_seed": e % seeds,
                        "episode_seed": e,
                        "family": "base" if position == 0 else FAMILY.name,
                        "level": position,
                        "completed": done,
                        "completion_time": 20.0 * (1 + position) if done else np.nan,
                        "horizon": HORIZON,
                    }
                )
    return pd.DataFrame(rows)


def test_area_weights_are_the_trapezoid_rule() -> None:
    np.testing.assert_allclose(area_weights(3), [1 / 6, 1 / 3, 1 / 3, 1 / 6])
    assert area_weights(1).tolist() == [0.5, 0.5]
    assert area_weights(7).sum() == pytest.approx(1.0)
    with pytest.raises(ValueError):
        area_weights(0)


def test_known_curves_give_their_areas() -> None:
    """Flat at 1: area 1; linear 1 -> 0: area 0.5 in expectation; a step 1,1,1,0:
    1/6 + 1/3 + 1/3 = 5/6. Against the sample: the trapezoid of the sampled success rates."""
    curves = {"flat": [1, 1, 1, 1], "linear": [1, 2 / 3, 1 / 3, 0], "step": [1, 1, 1, 0]}
    data = frame(curves)
    table = summary(data, [FAMILY], resamples=500).set_index("policy")
    u = np.random.default_rng(0).random(400)
    for policy, curve in curves.items():
        expected = sum(w * np.mean(u < p) for w, p in zip(area_weights(3), curve, strict=True))
        assert table.loc[policy, "area"] == pytest.approx(expected)
        low, high = table.loc[policy, "area_low"], table.loc[policy, "area_high"]
        assert low - 1e-12 <= expected <= high + 1e-12
    assert table.loc["flat", "area"] == 1.0 and table.loc["flat", "drop"] == 0.0
    assert table.loc["linear", "area"] == pytest.approx(0.5, abs=0.06)  # 400 draws: SE 0.015
    assert table.loc["step", "area"] == pytest.approx(5 / 6)
    assert table.loc["step", "drop"] == pytest.approx(1 / 6)
    # completion as a share of the horizon: flat completes at 20, 40, 60, 80 of 100
    assert table.loc["flat", "time_area"] == pytest.approx(0.5)


def test_an_episode_missing_a_level_is_left_out() -> None:
    data = frame({"flat": [1, 1, 1, 1]}, episodes=10)
    gone = data[~((data["episode_seed"] == 3) & (data["level"] == 2))]
    areas = episode_areas(family_rows(gone, FAMILY), FAMILY.n_levels)
    assert len(areas) == 9 and 3 not in set(areas["episode_seed"])


def test_paired_comparisons_and_the_least_degraded() -> None:
    data = frame({"dqn": [0.9, 0.6, 0.3, 0.1], "cedqn": [0.9, 0.8, 0.7, 0.6], "random": [0] * 4})
    compared = comparisons(data, [FAMILY], resamples=500).set_index("a")
    row = compared.loc["cedqn"]
    assert row["b"] == "dqn" and row["pairs"] == 400
    u = np.random.default_rng(0).random(400)
    expected = sum(
        w * (np.mean(u < a) - np.mean(u < b))
        for w, a, b in zip(area_weights(3), [0.9, 0.8, 0.7, 0.6], [0.9, 0.6, 0.3, 0.1], strict=True)
    )
    assert row["area"] == pytest.approx(expected) and row["area_low"] > 0
    # random never succeeds: it cannot degrade, so it is not the least degraded
    leader, second, (point, low, _, _) = least_degraded(data, FAMILY, resamples=500) or (
        "",
        "",
        (0, 0, 0, 0),
    )
    assert (leader, second) == ("cedqn", "dqn") and point > 0 and low > 0


def test_a_warm_started_policy_is_compared_with_dqn_at_its_budget_when_there() -> None:
    """CE-DQN trains 1.5x as long as DQN: with a ``dqn_long`` in the campaign, its
    communication row is against it, not against the shorter-trained DQN."""
    curves = {"dqn": [0.9, 0.2, 0.1, 0.0], "dqn_long": [0.9, 0.8, 0.7, 0.6]}
    data = frame({**curves, "cedqn": [0.9, 0.8, 0.7, 0.6], "dqn_robust": [1, 1, 1, 1]})
    compared = comparisons(data, [FAMILY], resamples=200).set_index("a")
    assert compared.loc["cedqn", "b"] == "dqn_long" and compared.loc["cedqn", "area"] == 0.0
    assert compared.loc["cedqn", "comparison"] == "communication (cedqn - dqn_long)"
    assert compared.loc["dqn_robust", "b"] == "dqn_long"
    assert "cedqn_robust" not in compared.index  # absent: no row, and no error


def test_curve_table_pairs_each_level_with_the_base() -> None:
    data = frame({"step": [1, 1, 0, 0]}, episodes=40)
    table = curve_table(data, FAMILY, resamples=200).set_index("position")
    assert table.loc[0, "success"] == 1.0 and np.isnan(table.loc[0].get("success_vs_base", np.nan))
    assert table.loc[1, "success_vs_base"] == 0.0
    assert table.loc[2, "success_vs_base"] == -1.0 == table.loc[2, "success_vs_base_high"]
    assert table.loc[1, "time_vs_base"] == pytest.approx(0.2)  # 40 against 20, of 100
    assert list(table["label"]) == FAMILY.tick_labels()


def test_every_share_of_episodes_gets_an_interval_that_leaves_the_boundary() -> None:
    """A policy that always succeeds at the base and never at the harshest level: its
    success and base success are 100 % and 0 % of 20 episodes, and the intervals are
    Wilson's (about [84, 100] and [0, 16] %), not a bootstrap's [100, 100] and [0, 0];
    the paired differences keep their bootstrap."""
    from reports.stats.tables import proportion_ci

    data = frame({"step": [1, 1, 1, 0]}, episodes=20)
    table = curve_table(data, FAMILY, resamples=200).set_index("position")
    assert (table.loc[0, "success_low"], table.loc[0, "success_high"]) == proportion_ci(20, 20)[1:]
    assert (table.loc[3, "success_low"], table.loc[3, "success_high"]) == proportion_ci(0, 20)[1:]
    assert table.loc[3, "success_high"] == pytest.approx(0.161, abs=1e-3)
    base = summary(data, [FAMILY], resamples=200).iloc[0]
    assert base["base"] == 1.0 and base["base_low"] == pytest.approx(0.839, abs=1e-3)
    assert table.loc[3, "success_vs_base_low"] == -1.0 == table.loc[3, "success_vs_base_high"]


def test_a_family_is_called_harmless_only_when_no_level_loses_five_points() -> None:
    """The report's sentence "no policy loses as much as 5 points" needs every policy's
    drop and every level's paired difference from the base to show it: a curve that gains
    at two levels and loses 30 points at the last has a small drop (the old rule called it
    harmless), and is not harmless."""
    from reports.document.family_section import _family_reading

    for curve, harmless in (([0.9, 1.0, 1.0, 0.6], False), ([0.9, 0.9, 0.92, 0.9], True)):
        data = frame({"p": curve, "q": [0.8, 0.8, 0.8, 0.8]})
        pooled = summary(data, [FAMILY], resamples=200)
        curves = curve_table(data, FAMILY, resamples=200)
        assert (pooled["drop_high"] < 0.05).all()  # the average over levels hides the loss
        lines = _family_reading(data, [FAMILY], pd.DataFrame(), pooled, curves, 0, 200)
        assert ("no policy loses as much as 5 points" in lines[0]) == harmless, lines[0]


def test_sweep_points_whose_episodes_share_seeds_are_never_paired_together() -> None:
    """Two points of a swept axis that leaves the world as it is (an env's ``between``)
    play the same episode seeds. Point "a" loses every episode at the last level, point
    "b" none: each point's paired difference is its own (-1 and 0, exactly), never a
    mixture, and the areas keep one row per episode and point."""
    a = frame({"p": [1, 1, 1, 0]}).assign(**{"env.between": "a"})
    b = frame({"p": [1, 1, 1, 1]}).assign(**{"env.between": "b"})
    both = pd.concat([a, b], ignore_index=True)
    table = curve_table(both, FAMILY, resamples=200).set_index(["env.between", "position"])
    assert table.loc[("a", 3), "success_vs_base"] == -1.0
    assert table.loc[("b", 3), "success_vs_base"] == 0.0
    areas = episode_areas(family_rows(both, FAMILY), FAMILY.n_levels)
    assert len(areas) == 2 * 400

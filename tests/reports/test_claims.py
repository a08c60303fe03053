"""The source-claims checks give the verdicts their synthetic data were built to give."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports.stats.claims import completion_claims, gap_trend, learning_claims


def synthetic(
    gap_per_k: float,
    k_values: tuple[int, ...] = (20, 40, 60),
    episode_seeds: bool = False,
    shared_sd: float = 0.0,
) -> pd.DataFrame:
    """CE-DQN finishes in 10*K, DQN in (10 + gap_per_k)*K, small noise, 3 seeds x 20 episodes.

    ``episode_seeds``: give the rows episode seeds shared by both policies (common random
    numbers: episode ``e`` of seed ``s`` of one K is the same episode for both), so they
    pair; ``shared_sd``: a per-episode component of that sd which both policies share."""
    rng = np.random.default_rng(0)
    rows = []
    for k in k_values:
        shared = rng.normal(0.0, shared_sd, size=(3, 20)) if shared_sd else np.zeros((3, 20))
        for policy, per_box in (("cedqn", 10.0), ("dqn", 10.0 + gap_per_k)):
            for seed in range(3):
                times = rng.normal(per_box * k, 5.0, size=20) + shared[seed]
                for e, t in enumerate(times):
                    row = {
                        "team": 1,
                        "scenario.task_size": k,
                        "policy": policy,
                        "cell_seed": seed,
                        "completed": True,
                        "completion_time": t,
                        "horizon": 10_000.0,
                    }
                    if episode_seeds:
                        row["episode_seed"] = 1_000_000 * k + 1000 * seed + e
                    rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize("paired", [False, True])
def test_claim_4_and_5_hold_when_built_in(paired: bool) -> None:
    table = completion_claims(synthetic(gap_per_k=2.0, episode_seeds=paired), resamples=500)
    assert (table["paired"] == paired).all()
    assert (table["pairs"] == (60 if paired else 0)).all()
    assert (table["verdict"] == "holds").all()
    assert "grows" in gap_trend(table, "scenario.task_size")


@pytest.mark.parametrize("paired", [False, True])
def test_claim_4_fails_when_dqn_is_faster(paired: bool) -> None:
    table = completion_claims(synthetic(gap_per_k=-2.0, episode_seeds=paired), resamples=500)
    assert table["verdict"].str.startswith("fails").all()


@pytest.mark.parametrize("paired", [False, True])
def test_claim_4_not_shown_without_a_difference(paired: bool) -> None:
    table = completion_claims(synthetic(gap_per_k=0.0, episode_seeds=paired), resamples=500)
    assert table["verdict"].str.startswith("not shown").all()


def test_claim_4_verdict_uses_the_paired_interval() -> None:
    """A gap of 0.5*K under a shared per-episode component of sd 300: the unpaired interval
    is about 2 * 1.96 * sqrt(2) * 300 / sqrt(60) ~ 215 wide, the paired one (per-pair noise
    sd 5 * sqrt(2)) about 3.6 wide, so the paired verdict holds everywhere and the width
    ratio is far below 0.1. Without episode seeds the same rows fall back to unpaired."""
    frame = synthetic(gap_per_k=0.5, episode_seeds=True, shared_sd=300.0)
    table = completion_claims(frame, resamples=500)
    assert table["paired"].all() and (table["pairs"] == 60).all()
    assert (table["verdict"] == "holds").all()
    assert (table["width ratio"] < 0.1).all()
    # the success difference is paired too: every run completes, so exactly 0
    assert (table["CE-DQN - DQN success"] == "0.00% [0.00, 0.00]").all()
    fallback = completion_claims(frame.drop(columns="episode_seed"), resamples=500)
    assert not fallback["paired"].any() and (fallback["pairs"] == 0).all()
    assert (fallback["DQN - CE-DQN"] == fallback["DQN - CE-DQN unpaired"]).all()
    assert fallback["width ratio"].isna().all()
    np.testing.assert_allclose(fallback["gap"], table["gap"])  # same rows, same point


def test_learning_claims_compare_seed_by_seed() -> None:
    rng = np.random.default_rng(1)
    rows = []
    for policy, offset in (("cedqn", 1.0), ("dqn", 0.0)):
        for seed in range(4):
            for episode in range(2000):
                rows.append(
                    {
                        "policy": policy,
                        "team": 2,
                        "seed": seed,
                        "episode": episode,
                        "return": offset + episode / 1000 + rng.normal(0, 0.1),
                    }
                )
    table = learning_claims(pd.DataFrame(rows)).set_index("claim")
    assert table.filter(like="1.", axis=0)["verdict"].iloc[0] == "holds"
    assert table.filter(like="3.", axis=0)["verdict"].iloc[0] == "holds"
    assert table.filter(like="2.", axis=0)["verdict"].iloc[0].startswith("not shown")
    # warm-started, CE-DQN's first phase is the DQN itself: claims 1-2 are not tested,
    # claim 3 (the ends of training) still is
    frame = pd.DataFrame(rows)
    frame["phase"] = np.where(frame["episode"] < 1200, 0, 1)
    warm = learning_claims(frame).set_index("claim")
    assert warm.filter(like="1.", axis=0)["verdict"].iloc[0].startswith("not tested")
    assert warm.filter(like="2.", axis=0)["verdict"].iloc[0].startswith("not tested")
    assert warm.filter(like="3.", axis=0)["verdict"].iloc[0] == "holds"


def test_each_profile_gets_its_own_claims_side_by_side(tmp_path: Path) -> None:
    """The default profile's CE-DQN is faster (claim 4 holds), the source profile's is
    slower (it fails): the report checks each pair on its own rows, under its own title."""
    from reports.document.blocks import Report, TableBlock
    from reports.document.comparison_section import CLAIM_PAIRS, add_source_claims, as_pair

    default = synthetic(gap_per_k=2.0, episode_seeds=True)
    source = synthetic(gap_per_k=-2.0, episode_seeds=True)
    source["policy"] = source["policy"] + "_source"
    episodes = pd.concat([default, source], ignore_index=True)
    report = Report(tmp_path)
    for cedqn, dqn, label, suffix in CLAIM_PAIRS:
        picked, curves = as_pair(episodes, pd.DataFrame(), cedqn, dqn)
        add_source_claims(report, picked, curves, ["team", "scenario.task_size"], label, suffix)
    sections = dict(report.sections)
    assert set(sections) == {"Source claims", "Source claims (source profile)"}
    for title, verdict in (("Source claims", "holds"), ("Source claims (source profile)", "fails")):
        table = next(i for i in sections[title] if isinstance(i, TableBlock)).frame
        assert table["verdict"].str.startswith(verdict).all()


def test_claim_4_reports_success_with_wilson_intervals() -> None:
    """Every episode completes: each policy's success is 100 % of 60 with Wilson's
    interval (60 of 60: [93.98, 100] %), not the bootstrap's [100, 100]."""
    table = completion_claims(synthetic(2.0, k_values=(20,)), seed=0, resamples=200)
    assert table["CE-DQN success"].iloc[0] == "100.00% [93.98, 100.00]"
    assert table["DQN success"].iloc[0] == "100.00% [93.98, 100.00]"

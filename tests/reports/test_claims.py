"""The source-claims checks give the verdicts their synthetic data were built to give."""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.claims import completion_claims, gap_trend, learning_claims


def synthetic(gap_per_k: float, k_values: tuple[int, ...] = (20, 40, 60)) -> pd.DataFrame:
    """CE-DQN finishes in 10*K, DQN in (10 + gap_per_k)*K, small noise, 3 seeds x 20 episodes."""
    rng = np.random.default_rng(0)
    rows = []
    for k in k_values:
        for policy, per_box in (("cedqn", 10.0), ("dqn", 10.0 + gap_per_k)):
            for seed in range(3):
                for t in rng.normal(per_box * k, 5.0, size=20):
                    rows.append(
                        {
                            "team": 1,
                            "scenario.task_size": k,
                            "policy": policy,
                            "cell_seed": seed,
                            "completed": True,
                            "completion_time": t,
                            "horizon": 10_000.0,
                        }
                    )
    return pd.DataFrame(rows)


def test_claim_4_and_5_hold_when_built_in() -> None:
    table = completion_claims(synthetic(gap_per_k=2.0))
    assert (table["verdict"] == "holds").all()
    assert "grows" in gap_trend(table, "scenario.task_size")


def test_claim_4_fails_when_dqn_is_faster() -> None:
    table = completion_claims(synthetic(gap_per_k=-2.0))
    assert table["verdict"].str.startswith("fails").all()


def test_claim_4_not_shown_without_a_difference() -> None:
    table = completion_claims(synthetic(gap_per_k=0.0))
    assert table["verdict"].str.startswith("not shown").all()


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

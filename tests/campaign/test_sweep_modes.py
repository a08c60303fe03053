"""Sweep expansion: products, zips, ranges and one-at-a-time designs."""

from __future__ import annotations

from testbed.campaign.schema import CampaignSpec
from testbed.campaign.sweep import expand


def spec(sweep: dict[str, object], mode: str = "product") -> CampaignSpec:
    return CampaignSpec.model_validate(
        {
            "name": "t",
            "seeds": [0],
            "scenario": {"task_size": 4},
            "runtime": {"network": {"loss": {"kind": "bernoulli", "p": 0.0}}},
            "sweep": sweep,
            "sweep_mode": mode,
            "policies": [{"name": "random", "kind": "random"}],
        }
    )


def points(s: CampaignSpec) -> list[dict[str, object]]:
    return [c.params for c in expand(s)]


def test_product_zip_and_range() -> None:
    s = spec(
        {
            "team": [1, 4],
            "runtime.network.loss.p": {"start": 0.0, "stop": 0.5, "num": 3},
            "zip": [{"scenario.task_size": [4, 8], "scenario.horizon": [40, 80]}],
        }
    )
    got = points(s)
    assert len(got) == 2 * 3 * 2
    assert {p["runtime.network.loss.p"] for p in got} == {0.0, 0.25, 0.5}
    assert all(p["scenario.horizon"] == 10 * p["scenario.task_size"] for p in got)
    cells = expand(s)
    assert {(c.scenario.team.standard, c.scenario.team.disturbance) for c in cells} == {
        (6, 0),
        (3, 3),
    }


def test_one_at_a_time_varies_each_axis_alone() -> None:
    s = spec(
        {"runtime.network.loss.p": [0.0, 0.2, 0.4], "scenario.horizon": [50, 100]},
        mode="one_at_a_time",
    )
    got = points(s)
    assert got == [
        {"runtime.network.loss.p": 0.0, "scenario.horizon": 50},
        {"runtime.network.loss.p": 0.2, "scenario.horizon": 50},
        {"runtime.network.loss.p": 0.4, "scenario.horizon": 50},
        {"runtime.network.loss.p": 0.0, "scenario.horizon": 100},
    ]
    # stable keys: the same file expands to the same keys
    assert [c.key for c in expand(s)] == [c.key for c in expand(s)]

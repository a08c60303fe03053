"""A campaign's CE-DQN gate override: "always" broadcasts at every decision, "never" at
none, "learned" is the checkpoint's own gate; only CE-DQN takes it; it re-keys no cell."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from policies.cedqn import CEDQNPolicy
from policies.checkpoint import save
from policies.train.config import TrainConfig
from policies.train.loop import train
from testbed.campaign.policies import build_policy
from testbed.campaign.schema import PolicySpec
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Scenario

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)


def test_the_gate_override_forces_the_send_decision(tmp_path: Path) -> None:
    config = TrainConfig(
        total_steps=400, n_worlds=8, learning_starts=16, batch_size=16, buffer_size=500
    )
    result = train("cedqn", TINY, config, seed=0, progress=False)
    path = save(tmp_path / "pol", result.policy, TINY, result.config)
    world = BatchedWorld(TINY, 16)
    obs = world.reset(3).reshape(16 * TINY.n_robots, -1)
    robots = np.tile(np.arange(TINY.n_robots), 16)
    sends = {}
    for gate in ("learned", "always", "never"):
        spec = PolicySpec(name="c", kind="cedqn", checkpoint=str(path), gate=gate)  # type: ignore[arg-type]
        policy = build_policy(spec, TINY, None)
        assert isinstance(policy, CEDQNPolicy)
        decision = policy.act(obs, robots, None, np.random.default_rng(0))
        assert decision.send is not None
        sends[gate] = decision.send
    assert sends["always"].all() and not sends["never"].any()
    own = result.policy.act(obs, robots, None, np.random.default_rng(0)).send
    assert own is not None and np.array_equal(sends["learned"], own)


def test_the_gate_override_is_for_cedqn_only_and_keeps_keys() -> None:
    with pytest.raises(ValueError, match="only for kind 'cedqn'"):
        PolicySpec(name="d", kind="dqn", train={}, gate="always")
    learned = PolicySpec(name="c", kind="cedqn", train={})
    assert "gate" not in learned.key_fields()
    assert PolicySpec(name="c", kind="cedqn", train={}, gate="never").key_fields()["gate"] == (
        "never"
    )


def test_report_only_and_neutral_fields_keep_the_campaign_hash() -> None:
    from testbed.campaign.keys import spec_hash
    from testbed.campaign.schema import CampaignSpec

    base = {
        "name": "h",
        "seeds": [0],
        "sweep": {"team": [1, 4]},
        "policies": [{"name": "c", "kind": "cedqn", "train": {}}, {"name": "g", "kind": "greedy"}],
    }
    factor = {"name": "f", "base": {"a": "c", "b": "g"}, "level": {"a": "g", "b": "c"}}
    spelled = [{"name": "c", "kind": "cedqn", "train": {}, "gate": "learned"}, base["policies"][1]]
    digest = spec_hash(CampaignSpec.model_validate(base))
    assert spec_hash(CampaignSpec.model_validate({**base, "factors": [factor]})) == digest
    assert spec_hash(CampaignSpec.model_validate({**base, "policies": spelled})) == digest
    forced = [{**spelled[0], "gate": "always"}, spelled[1]]
    assert spec_hash(CampaignSpec.model_validate({**base, "policies": forced})) != digest

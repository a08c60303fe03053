"""CE-DQN warm-started from DQN (``TrainConfig.warm_start``): the copy acts as the DQN
whatever the messages say, its DQN phase is the DQN trained alone with the same seed, and
the config round-trips and keys as it should."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from policies.cedqn import CEDQNPolicy, initialise_from_dqn
from policies.checkpoint import load, save
from policies.checkpoint_files import read_metadata
from policies.dqn import DQNPolicy
from policies.train.config import TrainConfig, WarmStart
from policies.train.loop import train
from testbed.campaign.schema import PolicySpec
from testbed.campaign.training import train_config
from testbed.world.observe import observation_size
from testbed.world.scenario import Scenario

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)
SMALL = {"n_worlds": 8, "learning_starts": 16, "batch_size": 16, "buffer_size": 500}


@pytest.mark.parametrize("shared", [False, True])
def test_a_warm_started_q_ignores_messages_and_equals_the_dqn(shared: bool) -> None:
    config = TrainConfig(shared=shared)
    dqn = DQNPolicy(TINY, config, torch.Generator().manual_seed(1))
    ce = CEDQNPolicy(TINY, config, torch.Generator().manual_seed(2))
    initialise_from_dqn(ce, dqn)
    rng = np.random.default_rng(0)
    b, n = 7, TINY.n_robots
    obs = rng.random((b, n, observation_size(TINY))).astype(np.float32)
    mem = rng.random((b, n, dqn.mem_size)).astype(np.float32)
    messages = rng.random((b, n, ce.b_size)).astype(np.float32)
    want = dqn.q.numpy_forward(dqn.features(obs, None, mem))
    got = ce.q.numpy_forward(ce.features(obs, messages, mem))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    # before the copy, messages change CE-DQN's values: the test can see a wrong copy
    fresh = CEDQNPolicy(TINY, config, torch.Generator().manual_seed(2))
    assert not np.allclose(fresh.q.numpy_forward(fresh.features(obs, messages, mem)), want)


def test_a_layout_mismatch_is_refused() -> None:
    dqn = DQNPolicy(TINY, TrainConfig(shared=True), torch.Generator().manual_seed(1))
    ce = CEDQNPolicy(TINY, TrainConfig(shared=False), torch.Generator().manual_seed(2))
    with pytest.raises(ValueError, match="warm start"):
        initialise_from_dqn(ce, dqn)


def test_with_no_message_phase_update_the_copy_is_the_dqn() -> None:
    """learning_starts larger than the message phase's rows: its Q is never updated, so the
    CE-DQN's Q must equal the separately trained DQN on every input with b = 0."""
    config = TrainConfig(total_steps=400, **SMALL)
    alone = train("dqn", TINY, config, seed=3, progress=False).policy
    assert isinstance(alone, DQNPolicy)
    # the DQN phase needs updates (learning_starts 16), the message phase none: it adds its
    # 8 worlds' rows to a fresh buffer, far fewer than learning_starts
    warm = config.model_copy(update={"warm_start": WarmStart(steps=8, eps_start=0.1)})
    result = train("cedqn", TINY, warm, seed=3, progress=False)
    ce = result.policy
    assert isinstance(ce, CEDQNPolicy)
    assert result.curve["step"].is_monotonic_increasing
    assert list(result.curve["episode"]) == list(range(len(result.curve)))
    rng = np.random.default_rng(1)
    obs = rng.random((5, TINY.n_robots, observation_size(TINY))).astype(np.float32)
    mem = rng.random((5, TINY.n_robots, alone.mem_size)).astype(np.float32)
    messages = rng.random((5, TINY.n_robots, ce.b_size)).astype(np.float32)
    np.testing.assert_allclose(
        ce.q.numpy_forward(ce.features(obs, messages, mem)),
        alone.q.numpy_forward(alone.features(obs, None, mem)),
        rtol=1e-5,
        atol=1e-5,
    )


def test_warm_start_round_trips_and_keys(tmp_path: Path) -> None:
    config = TrainConfig(total_steps=200, warm_start={"steps": 16}, **SMALL)
    result = train("cedqn", TINY, config, seed=0, progress=False)
    path = save(tmp_path / "w", result.policy, TINY, result.config, result.summary, seed=0)
    assert read_metadata(path)["config"]["warm_start"] == {"steps": 16, "eps_start": 0.2}
    assert isinstance(load(path, TINY), CEDQNPolicy)
    # absent, the field stays out of training keys (cached policies keep their keys)
    assert "warm_start" not in TrainConfig().key_fields()
    assert TrainConfig(warm_start={"steps": 5}).key_fields()["warm_start"]["steps"] == 5
    spec = PolicySpec(name="w", kind="cedqn", train={"warm_start": {"steps": 7}})
    assert train_config(spec).warm_start == WarmStart(steps=7)
    with pytest.raises(ValueError):
        TrainConfig(warm_start={"steps": 0})
    # on DQN it is the control: the same DQN trained on, its curve one run longer
    longer = train("dqn", TINY, config, seed=0, progress=False)
    assert isinstance(longer.policy, DQNPolicy) and longer.config.warm_start is not None


def test_a_campaign_refuses_warm_start_on_other_kinds() -> None:
    PolicySpec(name="d", kind="dqn", train={"warm_start": {}})  # the control
    with pytest.raises(ValueError, match="warm_start: only for dqn and cedqn"):
        PolicySpec(name="d", kind="dqn_shared", train={"warm_start": {}})


@pytest.mark.parametrize(("lr", "phases"), [(None, [5e-4, 5e-4]), (1e-4, [5e-4, 1e-4])])
def test_the_second_phase_learns_at_its_own_rate(
    lr: float | None, phases: list[float], monkeypatch: pytest.MonkeyPatch
) -> None:
    import policies.train.loop as trainer

    seen: list[float] = []
    real = trainer.QLearner

    def recording(q: object, config: TrainConfig) -> object:
        seen.append(config.lr)
        return real(q, config)  # type: ignore[arg-type]

    monkeypatch.setattr(trainer, "QLearner", recording)
    warm = {"steps": 16} if lr is None else {"steps": 16, "lr": lr}
    config = TrainConfig(total_steps=64, warm_start=warm, **SMALL)
    train("dqn", TINY, config, seed=0, progress=False)
    assert seen == phases
    # stored only when given: warm starts saved before the field keep their keys
    assert ("lr" in config.key_fields()["warm_start"]) == (lr is not None)
    assert TrainConfig.model_validate(config.model_dump()).warm_start == config.warm_start


def test_cedqn_defaults_to_the_warm_start_and_false_trains_from_scratch() -> None:
    from policies.train.config import default_config

    default = default_config("cedqn")
    assert default.warm_start == WarmStart(steps=100_000, eps_start=0.2, lr=1e-4)
    assert default.message_cost is None  # the scenario's (0): docs/experiments/cedqn.md
    # half the first phase's budget, whatever it is; given fields and profiles win
    assert default_config("cedqn", {"total_steps": 800}).warm_start == WarmStart(
        steps=400, eps_start=0.2, lr=1e-4
    )
    assert default_config("cedqn", {"message_cost": 0.0}).message_cost == 0.0
    # a warm start spelled out is used as given
    spelled = default_config("cedqn", {"warm_start": {"steps": 50, "lr": 1e-4}})
    assert spelled.warm_start == WarmStart(steps=50, lr=1e-4)
    # from scratch: asked for, or the source profile
    for scratch in ({"warm_start": False}, {"warm_start": None}, {"profile": "source"}):
        assert default_config("cedqn", scratch).warm_start is None
    assert default_config("dqn") == TrainConfig()
    # a campaign's `cedqn` with `train = {}` is that CE-DQN; `warm_start = false` keys as
    # the from-scratch CE-DQN always has (committed from-scratch policies keep their keys)
    assert train_config(PolicySpec(name="c", kind="cedqn", train={})) == default_config("cedqn")
    scratch = train_config(PolicySpec(name="c", kind="cedqn", train={"warm_start": False}))
    assert scratch.key_fields() == TrainConfig().key_fields()


def _weights(policy: DQNPolicy) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in policy.q.parameters()]


def test_a_dqn_trains_the_same_whatever_its_messaging_fields() -> None:
    """The warm start's DQN phase resets the fields only CE-DQN reads (MESSAGING_FIELDS),
    so one DQN serves every message cost: that holds only while DQN ignores them."""
    from policies.train.config import MESSAGING_FIELDS

    base = TrainConfig(total_steps=160, **SMALL)
    changed = base.model_copy(
        update={
            "message_cost": 0.05,
            "message_dropout": 0.7,
            "message_delay": 3,
            "message_model": "legacy",
            "message_frame": "receiver",
            "gate_lr": 0.1,
            "gate_batch": 4,
            "gate_threshold": 0.2,
            "gate_hidden": (8,),
            "network_period": 2.0,
        }
    )
    assert {k for k in MESSAGING_FIELDS if getattr(changed, k) != getattr(base, k)} >= set(
        MESSAGING_FIELDS
    ) - {"network"}
    a = train("dqn", TINY, base, seed=4, progress=False).policy
    b = train("dqn", TINY, changed, seed=4, progress=False).policy
    assert isinstance(a, DQNPolicy) and isinstance(b, DQNPolicy)
    for wa, wb in zip(_weights(a), _weights(b), strict=True):
        np.testing.assert_array_equal(wa, wb)
    assert changed.model_copy(update={"warm_start": WarmStart()}).dqn_phase() == base


def test_a_given_first_phase_gives_the_policy_trained_in_one_go() -> None:
    config = TrainConfig(
        total_steps=160, message_cost=0.01, warm_start=WarmStart(steps=64, lr=1e-4), **SMALL
    )
    first = train("dqn", TINY, config.dqn_phase(), seed=2, progress=False)
    reused = train("cedqn", TINY, config, seed=2, progress=False, first_phase=first)
    alone = train("cedqn", TINY, config, seed=2, progress=False)
    assert isinstance(reused.policy, CEDQNPolicy) and isinstance(alone.policy, CEDQNPolicy)
    for wa, wb in zip(_weights(reused.policy), _weights(alone.policy), strict=True):
        np.testing.assert_array_equal(wa, wb)
    pd_testing = pytest.importorskip("pandas.testing")
    pd_testing.assert_frame_equal(
        reused.curve.drop(columns="wall_s"), alone.curve.drop(columns="wall_s")
    )
    with pytest.raises(ValueError, match="not the DQN phase"):
        train("cedqn", TINY, config, seed=3, progress=False, first_phase=first)

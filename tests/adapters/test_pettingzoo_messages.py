"""The PettingZoo env's optional message channel: the shared communication model over
the runtime's network model."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from testbed.adapters.pettingzoo import parallel_env

M = 3


def _actions(env: Any, senders: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Everyone stays; the robots in ``senders`` broadcast their message."""
    senders = senders or {}
    return {
        a: {
            "action": 0,
            "send": int(a in senders),
            "message": senders.get(a, np.zeros(M, dtype=np.float32)),
        }
        for a in env.agents
    }


def test_a_message_is_read_from_the_next_step_and_ages_by_periods() -> None:
    env = parallel_env(team=1, task_size=3, horizon=40, message_size=M)
    obs, _ = env.reset(seed=0)
    assert np.isinf(obs["robot_1"]["ages"]).all()  # nothing held yet
    hello = np.array([1.0, 2.0, 3.0], dtype=np.float32)
    obs, *_ = env.step(_actions(env, {"robot_0": hello}))
    for receiver in ("robot_1", "robot_5"):
        np.testing.assert_array_equal(obs[receiver]["messages"][0], hello)
        assert obs[receiver]["ages"][0] == 1.0
        assert np.isinf(np.delete(obs[receiver]["ages"], 0)).all()
    assert np.isinf(obs["robot_0"]["ages"][0])  # no copy to oneself
    obs, *_ = env.step(_actions(env))
    assert obs["robot_1"]["ages"][0] == 2.0  # held, one period older
    assert env.observation_space("robot_1").contains(obs["robot_1"])


def test_delays_and_losses_come_from_the_network_model() -> None:
    """A constant delay of 2.5 periods: readable from the third step after sending, at
    age 3 (the communication model's rule); loss 1: never."""
    late = parallel_env(
        team=1, task_size=3, message_size=M, network={"delay": {"kind": "constant", "mean": 2.5}}
    )
    late.reset(seed=0)
    seen = []
    for k in range(5):
        sent = {"robot_0": np.ones(M, dtype=np.float32)} if k == 0 else None
        obs, *_ = late.step(_actions(late, sent))
        seen.append(float(obs["robot_2"]["ages"][0]))
    assert seen[:2] == [np.inf, np.inf] and seen[2:] == [3.0, 4.0, 5.0]
    lost = parallel_env(
        team=1, task_size=3, message_size=M, network={"loss": {"kind": "bernoulli", "p": 1.0}}
    )
    lost.reset(seed=0)
    for _ in range(5):
        obs, *_ = lost.step(_actions(lost, {"robot_0": np.ones(M, dtype=np.float32)}))
    assert all(np.isinf(obs[a]["ages"]).all() for a in lost.agents)


def test_messages_cost_the_sender_and_a_crashed_robot_gets_nothing() -> None:
    env = parallel_env(
        team=1,
        task_size=3,
        message_size=M,
        crash_schedule={"robot_3": 1},
        rewards__message_cost=0.5,
    )
    env.reset(seed=0)
    _, rewards, *_ = env.step(_actions(env, {"robot_0": np.ones(M, dtype=np.float32)}))
    assert rewards["robot_0"] == pytest.approx(rewards["robot_1"] - 0.5)
    obs, *_ = env.step(_actions(env, {"robot_0": np.ones(M, dtype=np.float32)}))
    assert "robot_3" not in env.agents and "robot_3" not in obs
    stats = env._channel.network.stats  # type: ignore[union-attr]
    assert stats.dropped_by_reason["receiver_down"] >= 1


def test_pettingzoos_parallel_api_test_passes_with_messages() -> None:
    parallel_api_test(parallel_env(team=3, task_size=3, horizon=30, message_size=M), 50)


def test_bad_message_options_are_refused() -> None:
    with pytest.raises(ValueError, match="message_size must be >= 1"):
        parallel_env(message_size=0)
    with pytest.raises(ValueError, match="give message_size too"):
        parallel_env(network={"loss": {"kind": "bernoulli", "p": 0.1}})

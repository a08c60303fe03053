"""The TD update converges to the known optimal Q-values of a tiny chain MDP.

Chain of 5 states (one-hot), actions 0 = left, 1 = right. Right in the last
state pays 1 and terminates; everything else pays 0 and left in state 0
stays put. So Q*(s, right) = gamma**(4 - s) and
Q*(s, left) = gamma * V*(max(s - 1, 0)) = gamma**(6 - max(s, 1)).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.dqn import QLearner
from policies.nets import EnsembleMLP
from policies.train.config import TrainConfig

N_STATES, GAMMA = 5, 0.9


def chain_transitions() -> tuple[np.ndarray, ...]:
    eye = np.eye(N_STATES, dtype=np.float32)
    s, a, r, s2, done = [], [], [], [], []
    for state in range(N_STATES):
        for action in (0, 1):
            nxt = max(state - 1, 0) if action == 0 else min(state + 1, N_STATES - 1)
            end = action == 1 and state == N_STATES - 1
            s.append(eye[state])
            a.append(action)
            r.append(1.0 if end else 0.0)
            s2.append(eye[nxt])
            done.append(1.0 if end else 0.0)
    return tuple(np.array(v) for v in (s, a, r, s2, done))


def optimal_q() -> np.ndarray:
    q = np.zeros((N_STATES, 2))
    for state in range(N_STATES):
        q[state, 1] = GAMMA ** (N_STATES - 1 - state)
        q[state, 0] = GAMMA ** (N_STATES + 1 - max(state, 1))
    return q


@pytest.mark.parametrize(("double", "huber"), [(True, True), (False, False)])
def test_dqn_update_converges_to_optimal_q(double: bool, huber: bool) -> None:
    torch.manual_seed(0)
    net = EnsembleMLP(1, N_STATES, (32,), 2, torch.Generator().manual_seed(0))
    config = TrainConfig(lr=3e-3, gamma=GAMMA, target_update=25, double=double, huber=huber)
    learner = QLearner(net, config)
    s, a, r, s2, done = (torch.from_numpy(v)[None] for v in chain_transitions())
    mask = torch.ones_like(r)
    for _ in range(3000):
        learner.update(s, a.long(), r.float(), s2, done.float(), mask)
    with torch.no_grad():
        learned = net(torch.eye(N_STATES)[None]).numpy()[0]
    np.testing.assert_allclose(learned, optimal_q(), atol=0.03)


def test_dead_robot_transitions_are_masked() -> None:
    net = EnsembleMLP(2, 3, (8,), 2, torch.Generator().manual_seed(0))
    learner = QLearner(net, TrainConfig(lr=0.1))
    x = torch.ones(2, 4, 3)
    before = [p.detach().clone() for p in net.parameters()]
    mask = torch.zeros(2, 4)
    mask[0] = 1.0  # robot 1 is dead: its network must not move
    learner.update(
        x, torch.zeros(2, 4, dtype=torch.long), torch.ones(2, 4), x, torch.zeros(2, 4), mask
    )
    after = list(net.parameters())
    assert not torch.equal(before[0][0], after[0][0])
    assert torch.equal(before[0][1], after[0][1])

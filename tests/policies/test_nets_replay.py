"""The numpy forward pass equals torch's; the replay ring buffer keeps the newest rows."""

from __future__ import annotations

import numpy as np
import torch

from policies.nets import EnsembleMLP
from policies.replay_buffer import ReplayBuffer


def test_numpy_forward_matches_torch() -> None:
    net = EnsembleMLP(6, 78, (64, 32), 6, torch.Generator().manual_seed(1))
    x = np.random.default_rng(0).standard_normal((6, 17, 78)).astype(np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(net.numpy_forward(x), expected, rtol=1e-5, atol=1e-5)
    member = np.array([3, 0, 5, 3, 1])
    flat = x[member, np.arange(5)]
    np.testing.assert_allclose(
        net.numpy_forward_members(flat, member),
        expected[member, np.arange(5)],
        rtol=1e-5,
        atol=1e-5,
    )


def test_numpy_view_follows_optimizer_updates() -> None:
    net = EnsembleMLP(2, 4, (8,), 3, torch.Generator().manual_seed(0))
    x = np.ones((2, 1, 4), dtype=np.float32)
    before = net.numpy_forward(x).copy()
    opt = torch.optim.Adam(net.parameters(), lr=0.1)
    net(torch.from_numpy(x)).sum().backward()
    opt.step()
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    assert not np.allclose(before, expected)
    np.testing.assert_allclose(net.numpy_forward(x), expected, rtol=1e-5, atol=1e-5)


def test_shared_member_broadcasts() -> None:
    net = EnsembleMLP(1, 5, (8,), 2, torch.Generator().manual_seed(0))
    x = np.random.default_rng(1).standard_normal((4, 3, 5)).astype(np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    assert expected.shape == (4, 3, 2)
    np.testing.assert_allclose(net.numpy_forward(x), expected, rtol=1e-5, atol=1e-5)


def test_replay_ring_overwrites_oldest() -> None:
    buf = ReplayBuffer(5, {"x": ((2,), np.float32)})
    for start in range(0, 8, 2):
        buf.add(x=np.arange(start, start + 2, dtype=np.float32)[:, None].repeat(2, 1))
    assert len(buf) == 5
    assert sorted(buf.data["x"][:, 0].tolist()) == [3, 4, 5, 6, 7]
    sample = buf.sample(100, np.random.default_rng(0))
    assert set(sample["x"][:, 0].tolist()) <= {3.0, 4.0, 5.0, 6.0, 7.0}

"""The runtime's batch-of-one shortcuts act exactly as the general batched code.

The asynchronous runtime asks a policy for one robot's decision at a time, so
``explore`` and ``EnsembleMLP.numpy_forward_members`` take shortcuts at batch 1
(scalar draws; no grouping of rows by member). ``explore`` must draw the same
random numbers as the array form, or a campaign's results would change with the
code path: that is held bit for bit. The one-row forward goes through BLAS's
vector kernel, which sums in another order than the matrix kernel of a larger
batch (as it did before the shortcut), so it is held to the right member and
layers within float32 rounding.
"""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.dqn import explore
from policies.nets import EnsembleMLP
from testbed.world.scenario import N_ACTIONS


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    epsilon=st.sampled_from([0.05, 0.3, 0.9, 1.0]),
    greedy=st.integers(0, N_ACTIONS - 1),
    calls=st.integers(1, 50),
)
def test_explore_at_batch_one_draws_as_the_array_form(
    seed: int, epsilon: float, greedy: int, calls: int
) -> None:
    rng, twin = np.random.default_rng(seed), np.random.default_rng(seed)
    for _ in range(calls):
        got = explore(np.array([greedy]), epsilon, rng)
        random, coin = twin.integers(0, N_ACTIONS, size=(1,)), twin.random((1,))
        expected = np.where(coin < epsilon, random, greedy)
        assert got.dtype == np.int64 and got.shape == (1,)
        assert int(got[0]) == int(expected[0])
    # both generators are left in the same state: later draws agree too
    assert rng.random() == twin.random()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), members=st.integers(2, 8), rows=st.integers(2, 12))
def test_one_row_forward_equals_the_grouped_batch(seed: int, members: int, rows: int) -> None:
    net = EnsembleMLP(members, 23, (16, 16), 5, torch.Generator().manual_seed(seed % 1000))
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((rows, 23)).astype(np.float32)
    member = rng.integers(0, members, rows)
    together = net.numpy_forward_members(x, member)
    with torch.no_grad():
        exact = net(torch.from_numpy(np.broadcast_to(x, (members, rows, 23)).copy())).numpy()
    for k in range(rows):
        alone = net.numpy_forward_members(x[k : k + 1], member[k : k + 1])
        assert alone.shape == (1, 5)
        np.testing.assert_allclose(alone[0], together[k], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(alone[0], exact[member[k], k], rtol=1e-5, atol=1e-6)

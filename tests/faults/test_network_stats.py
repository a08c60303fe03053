"""Statistical checks of the network model, with fixed seeds and stated tolerances.

Seeds are fixed, so every check is deterministic; the tolerances say how far a
correct model could plausibly stray. Unless said otherwise a tolerance is
``Z = 5`` standard errors of the estimate: a correct model fails one check with
probability about 6e-7 over the choice of seed, while a wrong rate (say 0.11
instead of 0.10 at n = 1e5 copies, about 10 standard errors) still fails.
"""

from __future__ import annotations

import math
from collections.abc import Generator

import numpy as np
import pytest
import simpy
from scipy import stats as sps

from faults.network import DelayModel, LossModel, Network, NetworkConfig, Partition

Z = 5.0  # standard errors of tolerance, see the module docstring


def run(
    config: NetworkConfig,
    n_robots: int = 6,
    rounds: int = 2000,
    seed: int = 0,
    period: float = 1.0,
    senders: list[int] | None = None,
) -> tuple[Network, list[dict[str, object]]]:
    """Every robot in ``senders`` broadcasts once per ``period`` for ``rounds``."""
    env = simpy.Environment()
    events: list[dict[str, object]] = []
    net = Network(env, n_robots, config, np.random.SeedSequence(seed), events.append)
    who = list(range(n_robots)) if senders is None else senders
    payload = np.zeros(2)

    def talk() -> Generator[simpy.Event, object, None]:
        for _ in range(rounds):
            for r in who:
                net.broadcast(r, payload)
            yield env.timeout(period)

    env.process(talk())
    env.run()
    return net, events


def delivery_delays(events: list[dict[str, object]], duplicates: bool = True) -> np.ndarray:
    """Delivery time minus send time of every delivered copy."""
    return np.array(
        [
            float(e["t"]) - float(e["send_time"])  # type: ignore[arg-type]
            for e in events
            if e["event"] == "deliver" and (duplicates or not e["duplicate"])
        ]
    )


@pytest.mark.parametrize("p", [0.1, 0.35])
def test_bernoulli_loss_rate(p: float) -> None:
    net, _ = run(NetworkConfig(loss=LossModel(kind="bernoulli", p=p)), rounds=4000)
    s = net.stats
    n = s.copies  # 6 * 5 * 4000 = 120_000 independent Bernoulli trials
    rate = s.dropped_by_reason["loss"] / n
    se = math.sqrt(p * (1 - p) / n)
    assert abs(rate - p) < Z * se, (rate, p, se)
    assert s.copies == s.delivered + s.dropped and s.in_flight == 0


@pytest.mark.parametrize(
    ("p_gb", "p_bg", "l_good", "l_bad"),
    [(0.05, 0.3, 0.01, 0.8), (0.2, 0.2, 0.0, 1.0), (0.01, 0.1, 0.05, 0.5)],
)
def test_gilbert_elliott_against_stationary(
    p_gb: float, p_bg: float, l_good: float, l_bad: float
) -> None:
    loss = LossModel(
        kind="gilbert_elliott",
        p_good_to_bad=p_gb,
        p_bad_to_good=p_bg,
        loss_good=l_good,
        loss_bad=l_bad,
    )
    net, _ = run(NetworkConfig(loss=loss), rounds=4000)
    n = net.stats.copies
    rate = net.stats.dropped_by_reason["loss"] / n
    target = loss.stationary_loss()
    # Losses on a link are correlated through the chain, so the plain binomial
    # standard error is too small. For a two-state chain with second eigenvalue
    # lam = 1 - p_gb - p_bg, the asymptotic variance per copy of the loss
    # indicator is target (1 - target) + 2 Var(loss prob of the state) lam / (1 - lam).
    # Every link starts good: that bias is at most
    # pi_bad |l_bad - l_good| / (1 - lam) losses per link (30 links), far below
    # the tolerance, and is added to it.
    pi_bad = p_gb / (p_gb + p_bg)
    lam = 1 - p_gb - p_bg
    var_state = pi_bad * (1 - pi_bad) * (l_bad - l_good) ** 2
    var = target * (1 - target) + 2 * var_state * lam / (1 - lam)
    se = math.sqrt(var / n)
    bias = 30 * pi_bad * abs(l_bad - l_good) / (1 - lam) / n
    assert abs(rate - target) < Z * se + bias, (rate, target, se)


def test_stationary_loss_analytic() -> None:
    assert LossModel().stationary_loss() == 0.0
    assert LossModel(kind="bernoulli", p=0.25).stationary_loss() == 0.25
    ge = LossModel(
        kind="gilbert_elliott", p_good_to_bad=0.1, p_bad_to_good=0.3, loss_good=0.0, loss_bad=1.0
    )
    assert ge.stationary_loss() == pytest.approx(0.25)
    stuck = LossModel(kind="gilbert_elliott", p_good_to_bad=0.0, p_bad_to_good=0.0, loss_good=0.2)
    assert stuck.stationary_loss() == 0.2


DELAYS = [
    (DelayModel(kind="uniform", low=0.5, high=2.0), sps.uniform(loc=0.5, scale=1.5)),
    (DelayModel(kind="exponential", mean=0.7), sps.expon(scale=0.7)),
    (
        DelayModel(kind="lognormal", mean=1.2, sigma=0.6),
        sps.lognorm(s=0.6, scale=1.2 * math.exp(-0.5 * 0.6**2)),
    ),
    (
        DelayModel(kind="exponential", mean=0.3, minimum=0.2),
        sps.expon(loc=0.2, scale=0.3),
    ),
]


@pytest.mark.parametrize(("model", "dist"), DELAYS, ids=lambda x: getattr(x, "kind", ""))
def test_delay_distribution(model: DelayModel, dist: object) -> None:
    net, events = run(NetworkConfig(delay=model), rounds=500)  # 15_000 delays
    delays = delivery_delays(events)
    assert delays.min() >= model.minimum
    # Mean: Z standard errors, with the sample standard deviation.
    se = delays.std() / math.sqrt(len(delays))
    assert abs(delays.mean() - model.expected()) < Z * se
    assert net.stats.mean_delay == pytest.approx(delays.mean())
    # Shape: a KS test at level 1e-4 (the seed is fixed; a real shape error
    # at n = 15_000 gives p-values many orders of magnitude smaller).
    assert sps.kstest(delays, dist.cdf).pvalue > 1e-4  # type: ignore[attr-defined]


def test_constant_delay_and_jitter() -> None:
    model = DelayModel(kind="constant", mean=0.5, jitter=0.4, minimum=0.1)
    n = 30
    net, events = run(NetworkConfig(delay=model), n_robots=n, rounds=3)
    per_link: dict[tuple[int, int], set[float]] = {}
    for e in events:
        if e["event"] == "deliver":
            key = (int(e["sender"]), int(e["receiver"]))  # type: ignore[call-overload]
            per_link.setdefault(key, set()).add(round(float(e["t"]) - float(e["send_time"]), 9))  # type: ignore[arg-type]
    # The jitter offset is constant per link ...
    assert len(per_link) == n * (n - 1) and all(len(v) == 1 for v in per_link.values())
    offsets = np.array([next(iter(v)) for v in per_link.values()]) - 0.6
    # ... and uniform on [0, jitter] across links (KS at level 1e-4, 870 links).
    assert offsets.min() >= -1e-9 and offsets.max() <= 0.4 + 1e-9
    assert sps.kstest(offsets, sps.uniform(scale=0.4).cdf).pvalue > 1e-4
    assert net.stats.delivered == 3 * n * (n - 1)


def test_duplication_rate() -> None:
    d = 0.2
    net, events = run(NetworkConfig(duplication=d, delay=DelayModel(kind="exponential", mean=1.0)))
    s = net.stats
    originals = s.copies - s.duplicated  # 60_000 copies, each duplicated with prob d
    rate = s.duplicated / originals
    assert abs(rate - d) < Z * math.sqrt(d * (1 - d) / originals)
    assert sum(1 for e in events if e.get("duplicate")) == s.duplicated
    # A duplicate has its own delay: its delay differs from its original's.
    assert len(set(delivery_delays(events).round(12))) > 0.99 * s.delivered


@pytest.mark.parametrize("bandwidth", [0.5, 2.0, 7.0])
def test_bandwidth_cap(bandwidth: float) -> None:
    """Senders offer 10 messages per time unit; at most `bandwidth` may leave."""
    env = simpy.Environment()
    config = NetworkConfig(bandwidth=bandwidth, queue_limit=8)
    net = Network(env, 3, config, np.random.SeedSequence(1))
    rng = np.random.default_rng(0)

    def offer(sender: int) -> Generator[simpy.Event, object, None]:
        for _ in range(2000):
            net.broadcast(sender, np.zeros(1))
            yield env.timeout(float(rng.exponential(0.1)))

    for r in range(3):
        env.process(offer(r))
    env.run()
    horizon = env.now
    departures: dict[int, list[float]] = {0: [], 1: [], 2: []}
    for r in range(3):
        for msg in net.take(r):
            departures[msg.sender].append(msg.depart_time)
    for times in departures.values():
        t = np.unique(np.array(times))  # two receivers per message
        # Hard cap: consecutive departures at least 1 / bandwidth apart, so no
        # window of length w holds more than w * bandwidth + 1 departures.
        assert np.all(np.diff(t) >= 1.0 / bandwidth - 1e-9)
        # Saturated: the sender runs close to its cap (within 5%).
        assert len(t) / horizon > 0.95 * bandwidth
        # Throughput in every unit window [t_i, t_i + 1) stays within the cap.
        in_window = np.searchsorted(t, t + 1.0, side="left") - np.arange(len(t))
        assert in_window.max() <= math.floor(bandwidth + 1e-6) + 1
    assert net.stats.dropped_by_reason["queue_full"] > 0
    assert net.stats.copies == net.stats.delivered + net.stats.dropped


def test_partition_window_blocks_only_across_groups() -> None:
    part = Partition(start=10.0, end=20.0, groups=[[0, 1], [2]])
    net, events = run(NetworkConfig(partitions=[part]), n_robots=4, rounds=30)
    for e in events:
        if e["event"] == "drop":
            assert e["reason"] == "partition"
            assert 10.0 <= float(e["t"]) < 20.0  # type: ignore[arg-type]
            pair = {int(e["sender"]), int(e["receiver"])}  # type: ignore[call-overload]
            assert 2 in pair and pair & {0, 1}
    # 10 rounds x (0->2, 1->2, 2->0, 2->1); robot 3 is unlisted and talks to all.
    assert net.stats.dropped_by_reason["partition"] == 40


def test_comm_range_chebyshev() -> None:
    env = simpy.Environment()
    net = Network(env, 4, NetworkConfig(comm_range=2.0), np.random.SeedSequence(0))
    positions = np.array([[0, 0], [2, 2], [3, 0], [0, 5]])
    net.broadcast(0, np.zeros(1), positions)
    env.run()
    assert [len(net.inbox(r)) for r in range(4)] == [0, 1, 0, 0]
    assert net.stats.dropped_by_reason["out_of_range"] == 2


def test_same_seed_same_trace_and_links_independent() -> None:
    config = NetworkConfig(
        delay=DelayModel(kind="lognormal", mean=0.5, jitter=0.1),
        loss=LossModel(kind="gilbert_elliott", p_good_to_bad=0.1, p_bad_to_good=0.4),
        duplication=0.1,
    )
    _, a = run(config, rounds=200, seed=7, senders=[0])
    _, b = run(config, rounds=200, seed=7, senders=[0])
    assert a == b
    # Robot 2 talking too must not change anything on robot 0's links.
    _, c = run(config, rounds=200, seed=7, senders=[0, 2])
    assert [e for e in c if e["sender"] == 0] == a
    _, d = run(config, rounds=200, seed=8, senders=[0])
    assert d != a


def test_seed_sequence_not_mutated() -> None:
    seed = np.random.SeedSequence(3)
    config = NetworkConfig(delay=DelayModel(kind="exponential", mean=1.0))
    traces = []
    for _ in range(2):
        env = simpy.Environment()
        events: list[dict[str, object]] = []
        net = Network(env, 3, config, seed, events.append)
        net.broadcast(0, np.zeros(1))
        env.run()
        traces.append(events)
    assert traces[0] == traces[1]
    assert seed.n_children_spawned == 0

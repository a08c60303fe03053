"""The one communication model: late delivery and ages in periods, in training and the runtime."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faults.network import DelayModel, NetworkConfig
from policies.messages import MessageFormat
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.comms import IidChannel, LatestMessages, Mailbox, arrival_tick
from testbed.world.protocol import Decision
from testbed.world.scenario import Scenario

SCENARIO = Scenario(grid_size=6, task_size=50, horizon=12)


def constant(delay: float):
    return lambda rng, shape: np.full(shape, delay)


def training_view(delay_periods: float, ticks: int, sender_every: int = 100) -> list[float]:
    """Robot 1's age of robot 0's message at each tick of the trainer's mailbox, when
    robot 0 sends once at tick 0 (inf: not arrived)."""
    channel = IidChannel(1, 2, 1, np.random.default_rng(0), delay=constant(delay_periods))
    box = Mailbox(1, 2, 1, channel)
    ages = []
    for tick in range(ticks):
        box.deliver()
        ages.append(float(box.ages()[0, 1, 0]))
        send = np.array([[tick % sender_every == 0, False]])
        box.send(send, np.ones((1, 2, 1), np.float32))
    return ages


class Talker(MessageFormat):
    """Robot 0 broadcasts at its first decision only; every robot stays. Records the ages
    each robot saw at each decision."""

    name = "talker"
    communicates = True

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        self.calls = np.zeros(scenario.n_robots, dtype=int)
        self.seen: list[tuple[int, int, float]] = []  # (robot, decision, age of robot 0's)

    def integrate(self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray) -> np.ndarray:
        r = int(receiver[0])
        self.seen.append((r, int(self.calls[r]), float(ages[0, 0])))
        return super().integrate(messages, ages, receiver)

    def act(self, obs, robot, integrated=None, rng=None) -> Decision:
        r = int(robot[0])
        first = self.calls[r] == 0 and r == 0
        self.calls[r] += 1
        return Decision(np.zeros(1, np.int64), np.array([first]), self.encode(obs))


def runtime_view(delay_time: float, period: float, ticks: int) -> list[float]:
    """Robot 1's age of robot 0's message at each of its lock-step decisions."""
    scenario = SCENARIO.with_(horizon=ticks, **{"team.standard": 2})
    policy = Talker(scenario)
    config = RuntimeConfig(
        lockstep=True,
        phase="zero",
        period=period,
        network=NetworkConfig(delay=DelayModel(kind="constant", mean=delay_time)),
    )
    Runtime(scenario, policy, config, seed=0).run()
    return [age for robot, _, age in sorted(policy.seen) if robot == 1][:ticks]


@pytest.mark.parametrize("period", [1.0, 2.0, 0.1, 0.3])
def test_a_message_delayed_2_5_periods_is_read_from_the_third_tick(period: float) -> None:
    """Sent at tick 0 with delay 2.5 periods: absent at ticks 1 and 2, present from tick 3
    with age 3, in the trainer's mailbox and in the lock-step runtime alike."""
    trained = training_view(2.5, 6)
    assert trained == [np.inf, np.inf, np.inf, 3.0, 4.0, 5.0]
    assert runtime_view(2.5 * period, period, 6) == trained


@pytest.mark.parametrize("period", [1.0, 2.0, 0.1, 0.3])
def test_ages_count_the_receivers_periods(period: float) -> None:
    """Sent one period earlier (no delay): age 1 at the next decision, in both."""
    assert training_view(0.0, 3) == [np.inf, 1.0, 2.0]
    assert runtime_view(0.0, period, 3) == [np.inf, 1.0, 2.0]


def test_asynchronous_ages_are_in_the_receivers_periods() -> None:
    """In continuous time too: with period 2, robot 1 (phase 1) reads robot 0's message of
    t = 0 at t = 1 with age 0.5 periods, at t = 3 with age 1.5."""
    scenario = SCENARIO.with_(horizon=3, **{"team.standard": 2})
    policy = Talker(scenario)
    config = RuntimeConfig(period=2.0, phase=(0.0, 1.0), network=NetworkConfig())
    Runtime(scenario, policy, config, seed=0).run()
    ages = [age for robot, _, age in sorted(policy.seen) if robot == 1]
    assert ages[:2] == [0.5, 1.5]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 50), st.floats(0.0, 20.0, allow_nan=False))
def test_arrival_tick_is_the_first_tick_after_sending_not_before_the_delay(
    tick: int, delay: float
) -> None:
    t = int(arrival_tick(np.array([tick]), np.array([delay]))[0])
    assert t > tick and t >= tick + delay - 1e-9
    assert t - 1 <= tick or t - 1 < tick + delay - 1e-9  # and no earlier tick qualifies


def test_a_reordered_older_copy_never_overwrites_a_newer_one() -> None:
    latest = LatestMessages(1, 2, 1)
    w, r, s = np.zeros(2, int), np.ones(2, int), np.zeros(2, int)
    latest.accept_many(w, r, s, np.array([5.0, 3.0]), np.array([[5.0], [3.0]], np.float32))
    assert latest.sent[0, 1, 0] == 5.0 and latest.payload[0, 1, 0, 0] == 5.0
    latest.accept(0, 1, [SimpleNamespace(sender=0, send_time=4.0, payload=np.float32([4.0]))])
    assert latest.payload[0, 1, 0, 0] == 5.0
    latest.accept(0, 1, [SimpleNamespace(sender=0, send_time=6.0, payload=np.float32([6.0]))])
    assert latest.payload[0, 1, 0, 0] == 6.0


def test_lost_copies_never_arrive_and_loss_rate_matches() -> None:
    """Every tick robot 0 sends; with loss 0.3, about 30% of the copies never arrive
    (fixed seed; tolerance 3 standard errors over 3 receivers x 2000 ticks)."""
    channel = IidChannel(1, 4, 1, np.random.default_rng(1), loss=0.3)
    arrived, ticks = 0, 2000
    for tick in range(ticks + 1):
        arrived += len(channel.arrivals(tick).world)
        if tick < ticks:
            channel.send(tick, np.array([[True, False, False, False]]), np.ones((1, 4, 1)))
    rate = 1.0 - arrived / (3 * ticks)
    assert abs(rate - 0.3) < 3 * np.sqrt(0.3 * 0.7 / (3 * ticks))


def test_only_the_newest_of_several_copies_in_flight_is_read() -> None:
    """Delays that shrink (3, then 1 period): the second copy overtakes the first, so the
    receiver reads the second at tick 2 and never regresses to the first."""
    draws = iter([3.0, 1.0])
    channel = IidChannel(
        1, 2, 1, np.random.default_rng(0), delay=lambda rng, shape: np.full(shape, next(draws, 1.0))
    )
    box = Mailbox(1, 2, 1, channel)
    seen = []
    for tick in range(5):
        box.deliver()
        seen.append(float(box.latest.payload[0, 1, 0, 0]))
        send = np.array([[tick < 2, False]])
        box.send(send, np.full((1, 2, 1), tick + 1.0, np.float32))
    assert seen == [0.0, 0.0, 2.0, 2.0, 2.0]


@pytest.mark.parametrize("period", [0.1, 0.3, 1.0])
def test_lockstep_ages_stay_whole_over_a_long_episode(period: float) -> None:
    """Ticks are exact multiples of the period (no drifting sum of timeouts): a copy
    delayed exactly 2 periods is read two ticks later, with age 2, all episode long."""
    scenario = SCENARIO.with_(horizon=200, **{"team.standard": 2})

    class EveryTick(Talker):
        def act(
            self,
            obs: np.ndarray,
            robot: np.ndarray,
            integrated: np.ndarray | None = None,
            rng: np.random.Generator | None = None,
        ) -> Decision:
            self.calls[int(robot[0])] += 1
            return Decision(np.zeros(1, np.int64), np.array([True]), self.encode(obs))

    policy = EveryTick(scenario)
    config = RuntimeConfig(
        lockstep=True,
        phase="zero",
        period=period,
        network=NetworkConfig(delay=DelayModel(kind="constant", mean=2 * period)),
    )
    Runtime(scenario, policy, config, seed=0).run()
    ages = [age for robot, k, age in policy.seen if robot == 1 and k >= 2]
    assert len(ages) == 198 and set(ages) == {2.0}


def test_trainer_phases_give_the_runtimes_ages() -> None:
    """The trainer's clocks out of phase (``message_model = "async"``,
    ``comms.phase_offsets``) against the asynchronous runtime: with fixed phases, no jitter,
    no latency and an instant lossless channel, robots that broadcast at every decision
    use their teammates' messages at the ages the trainer's Mailbox gives, on average over
    the episode (the runtime's ``mean_age_at_use``); in the runtime's lock-step mode the
    age is exactly 1, the trainer's default (``arrival``)."""
    from faults.network import NetworkConfig
    from policies.sharing import SharingGreedyPolicy
    from testbed.runtime import Runtime, RuntimeConfig
    from testbed.world.comms import phase_offsets
    from testbed.world.scenario import Scenario

    scenario = Scenario(grid_size=6, task_size=50, horizon=60, sight_radius=1).with_(
        **{"team.standard": 3, "team.disturbance": 0}
    )
    for phases in ((0.1, 0.45, 0.8), (0.7, 0.2, 0.05), (0.3, 0.31, 0.9)):
        config = RuntimeConfig(phase=phases, network=NetworkConfig())
        record = Runtime(scenario, SharingGreedyPolicy(scenario), config, seed=1).run()
        offsets = phase_offsets(np.array([phases]))[0]
        mates = ~np.eye(3, dtype=bool)
        expected = float((1.0 + offsets)[mates].mean())  # lock-step age 1, shifted
        assert record.mean_age_at_use is not None
        assert record.mean_age_at_use == pytest.approx(expected, abs=0.02)
    lockstep = RuntimeConfig(lockstep=True, phase="zero", network=NetworkConfig())
    record = Runtime(scenario, SharingGreedyPolicy(scenario), lockstep, seed=1).run()
    assert record.mean_age_at_use == pytest.approx(1.0)

"""Benchmark: robot decisions per second of the asynchronous runtime vs bare SimPy.

The reference is the bare SimPy pattern the runtime cannot avoid: 6 robot
processes with period 1.0 and a random phase; every decision drains the
robot's ``simpy.Store`` and broadcasts to the 5 others, each copy delivered
into the receiver's store by a timeout callback after an exponential delay
(mean 0.3) and lost with probability 0.1. No world, no policy. The network
figure is the same pattern through ``faults.network.Network`` (exponential
delay, 10% Bernoulli loss, per-link generators, stats). The last line is one
JSON object.

    python bench/runtime.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, cast

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import simpy

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

N_ROBOTS = 6
PERIOD = 1.0
MEAN_DELAY = 0.3
LOSS = 0.1
CHUNK = 200.0

if TYPE_CHECKING:
    from testbed.world.protocol import Policy
    from testbed.world.scenario import Scenario  # simulated time between wall-clock checks


class _Draws:
    """Block-buffered uniforms from one numpy Generator (cheap per draw)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.buf: list[float] = []

    def __call__(self) -> float:
        if not self.buf:
            self.buf = self.rng.random(4096).tolist()
        return self.buf.pop()


def _timed(env: simpy.Environment, seconds: float, decisions: Callable[[], int]) -> float:
    """Run ``env`` in chunks until ``seconds`` of wall time; return decisions/s."""
    env.run(until=10.0)  # warm-up
    start_decisions, start = decisions(), time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.run(until=env.now + CHUNK)
    return (decisions() - start_decisions) / (time.perf_counter() - start)


def reference_rate(seconds: float) -> float:
    """Bare SimPy: timeouts, a Store per robot, timeout-callback delivery."""
    env = simpy.Environment()
    rng = np.random.default_rng(0)
    draw = _Draws(rng)
    stores = [simpy.Store(env) for _ in range(N_ROBOTS)]
    count = [0]
    payload = np.zeros(4)

    def deliver(ev: simpy.Event) -> None:
        receiver, msg = cast(tuple[int, object], ev.value)
        stores[receiver].put(msg)

    def robot(i: int, phase: float) -> Generator[simpy.Event, object, None]:
        yield env.timeout(phase)
        store = stores[i]
        while True:
            store.items.clear()  # sense: take every delivered message
            count[0] += 1
            for j in range(N_ROBOTS):
                if j == i or draw() < LOSS:
                    continue
                ev = env.timeout(-MEAN_DELAY * math.log1p(-draw()), (j, (i, env.now, payload)))
                ev.callbacks.append(deliver)
            yield env.timeout(PERIOD)

    for i, phase in enumerate(rng.random(N_ROBOTS) * PERIOD):
        env.process(robot(i, float(phase)))
    return _timed(env, seconds, lambda: count[0])


def network_rate(seconds: float) -> float:
    """The same pattern through the network model."""
    from faults.network import DelayModel, LossModel, Network, NetworkConfig

    env = simpy.Environment()
    config = NetworkConfig(
        delay=DelayModel(kind="exponential", mean=MEAN_DELAY),
        loss=LossModel(kind="bernoulli", p=LOSS),
    )
    net = Network(env, N_ROBOTS, config, np.random.SeedSequence(0))
    rng = np.random.default_rng(0)
    count = [0]
    payload = np.zeros(4)

    def robot(i: int, phase: float) -> Generator[simpy.Event, object, None]:
        yield env.timeout(phase)
        while True:
            net.take(i)
            count[0] += 1
            net.broadcast(i, payload)
            yield env.timeout(PERIOD)

    for i, phase in enumerate(rng.random(N_ROBOTS) * PERIOD):
        env.process(robot(i, float(phase)))
    return _timed(env, seconds, lambda: count[0])


def linear_talker(scenario: Scenario) -> Policy:
    """A cheap numpy policy: argmax of a fixed random linear map; always broadcasts, with
    CE-DQN's message format (``policies.messages.MessageFormat``)."""
    from policies.messages import MessageFormat
    from testbed.world.observe import observation_size
    from testbed.world.protocol import Decision

    class LinearTalker(MessageFormat):
        name = "linear-talker"
        communicates = True

        def __init__(self) -> None:
            super().__init__(scenario)
            rng = np.random.default_rng(0)
            size = observation_size(scenario) + self.integrated_size
            self.w = rng.normal(size=(size, 6)).astype(np.float32)

        def act(
            self,
            obs: np.ndarray,
            robot: np.ndarray,
            integrated: np.ndarray | None = None,
            rng: np.random.Generator | None = None,
        ) -> Decision:
            x = obs if integrated is None else np.concatenate([obs, integrated], axis=1)
            return Decision(
                actions=(x @ self.w).argmax(axis=1),
                send=np.ones(len(obs), dtype=bool),
                message=self.encode(obs),
            )

    return LinearTalker()


def runtime_rate(seconds: float) -> float:
    """The full runtime: world, observation, policy, messages through the network model."""
    from faults.network import DelayModel, LossModel, NetworkConfig
    from testbed.runtime import Runtime, RuntimeConfig
    from testbed.world.scenario import paper_team

    scenario = paper_team(1, task_size=10_000, horizon=10_000)
    config = RuntimeConfig(
        period=PERIOD,
        horizon=500.0,
        network=NetworkConfig(
            delay=DelayModel(kind="exponential", mean=MEAN_DELAY),
            loss=LossModel(kind="bernoulli", p=LOSS),
        ),
    )
    policy = linear_talker(scenario)
    decisions, elapsed, seed = 0, 0.0, 0
    Runtime(scenario, policy, config, seed=10_000).run()  # warm-up
    while elapsed < seconds:
        runtime = Runtime(scenario, policy, config, seed=seed)
        start = time.perf_counter()
        record = runtime.run()
        elapsed += time.perf_counter() - start
        decisions += record.decisions
        seed += 1
    return decisions / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (under 60 s in all)")
    args = parser.parse_args()
    rounds, seconds = (7, 0.8) if args.quick else (11, 2.0)
    # interleaved rounds (reference, network, runtime, reference, ...): machine drift hits
    # all three alike, and the ratio is the median of the per-round ratios
    reference, network, runtime = [], [], []
    for _ in range(rounds):
        reference.append(reference_rate(seconds))
        network.append(network_rate(seconds))
        runtime.append(runtime_rate(seconds))
    ref, net, run = (np.array(x) for x in (reference, network, runtime))
    ratios, net_ratios = run / ref, net / ref
    print(f"bare SimPy reference (store per robot): {np.median(ref):12,.0f} decisions/s")
    print(f"through faults.network.Network:         {np.median(net):12,.0f} decisions/s")
    print(f"full runtime (world, policy, network):  {np.median(run):12,.0f} decisions/s")
    print(
        f"ratio runtime / reference over {rounds} interleaved rounds: median "
        f"{np.median(ratios):.3f} (min {ratios.min():.3f}, max {ratios.max():.3f})"
    )
    result = {
        "reference": float(np.median(ref)),
        "network": float(np.median(net)),
        "runtime": float(np.median(run)),
        "network_over_reference": float(np.median(net_ratios)),
        "ratio": float(np.median(ratios)),
        "ratio_min": float(ratios.min()),
        "ratio_max": float(ratios.max()),
        "rounds": rounds,
        "target": 0.6,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

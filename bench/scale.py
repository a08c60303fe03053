"""Benchmark: how the cost per decision and per agent-step grows with the world.

Four sizes, (grid side, robots): (10, 6), (20, 24), (40, 64), (64, 64). For each:

* runtime, quiet: decisions/s of the asynchronous runtime with a random policy and no
  network;
* runtime, broadcasting: ``bench/runtime.py``'s linear talker (a cheap policy with
  CE-DQN's message format) broadcasting at every decision over a network (exponential
  delay 0.3): its cost may grow with the receivers (that is the work), not the grid;
* batched: agent-steps/s of ``BatchedWorld`` at B = 256 worlds of random actions.

Every size is measured in interleaved rounds (each round measures every size once, in
order), and each ratio to the smallest size is the median of its per-round ratios, with
min and max. Targets: runtime quiet at (64, 64) >= 0.8x of (10, 6); batched >= 0.5x.
The last line is one JSON object.

    python bench/scale.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.runtime import linear_talker
from faults.network_config import DelayModel, NetworkConfig
from policies.base import RandomPolicy
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Scenario

SIZES = ((10, 6), (20, 24), (40, 64), (64, 64))


def scenario(grid: int, robots: int, horizon: int) -> Scenario:
    """A world that never ends early: more boxes to lift than any run lifts."""
    return Scenario.model_validate(
        {
            "grid_size": grid,
            "team": {"standard": robots, "disturbance": 0},
            "task_size": 10_000,
            "horizon": horizon,
            "boxes": {"on_grid": 3},
        }
    )


def runtime_rate(grid: int, robots: int, broadcast: bool, horizon: int) -> float:
    network = NetworkConfig(delay=DelayModel(kind="exponential", mean=0.3)) if broadcast else None
    config = RuntimeConfig(jitter=0.1, network=network)
    world = scenario(grid, robots, horizon)
    policy = linear_talker(world) if broadcast else RandomPolicy()
    start = time.perf_counter()
    record = Runtime(world, policy, config, seed=1).run()
    return record.decisions / (time.perf_counter() - start)


def batched_rate(grid: int, robots: int, steps: int, batch: int = 256) -> float:
    world = BatchedWorld(scenario(grid, robots, 10**6), batch)
    world.reset(0)
    actions = np.random.default_rng(0).integers(0, 6, size=(steps + 1, batch, robots))
    world.step(actions[0])  # compiled code warm
    start = time.perf_counter()
    for a in actions[1:]:
        world.step(a)
    return steps * batch * robots / (time.perf_counter() - start)


def measure(name: str, rate: Callable[[int, int], float], rounds: int) -> dict[str, object]:
    """Interleaved rounds over the sizes; ratios to the smallest size per round."""
    for grid, robots in SIZES:
        rate(grid, robots)  # warm-up (compilation, caches)
    rates = np.array([[rate(g, n) for g, n in SIZES] for _ in range(rounds)])
    ratios = rates / rates[:, :1]
    out: dict[str, object] = {}
    for k, (grid, robots) in enumerate(SIZES):
        label = f"{grid}x{grid}/{robots}"
        r = ratios[:, k]
        out[label] = {
            "rate": float(np.median(rates[:, k])),
            "ratio": float(np.median(r)),
            "ratio_min": float(r.min()),
            "ratio_max": float(r.max()),
        }
        print(
            f"{name:22s} {label:10s} {np.median(rates[:, k]):12,.0f}/s   ratio to 10x10/6: "
            f"median {np.median(r):.2f} (min {r.min():.2f}, max {r.max():.2f})"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds of shorter runs")
    args = parser.parse_args()
    rounds, horizon, steps = (3, 60, 40) if args.quick else (5, 200, 150)
    quiet = measure("runtime quiet", lambda g, n: runtime_rate(g, n, False, horizon), rounds)
    loud = measure("runtime broadcasting", lambda g, n: runtime_rate(g, n, True, horizon), rounds)
    batched = measure("batched (B = 256)", lambda g, n: batched_rate(g, n, steps), rounds)
    largest = f"{SIZES[-1][0]}x{SIZES[-1][0]}/{SIZES[-1][1]}"
    result = {
        "bench": "scale",
        "rounds": rounds,
        "runtime_quiet": quiet,
        "runtime_broadcasting": loud,
        "batched": batched,
        "ratio": quiet[largest]["ratio"],  # type: ignore[index]
        "batched_ratio": batched[largest]["ratio"],  # type: ignore[index]
        "targets": {"ratio": 0.8, "batched_ratio": 0.5},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

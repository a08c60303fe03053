"""Benchmark: runtime decisions per second of the zoo's DQN and CE-DQN against the random
policy, on the same episodes.

Team 1 of the paper (K = 20, horizon 400) in the paper campaign's runtime (clock jitter
0.05, messages delayed 0.1). Each round plays the same episode seeds with the random
policy, DQN and CE-DQN (one policy object per policy, reset between episodes, as the
campaign runner does), and, for the learned two, once more on the numpy path the compiled
decision replaced (``policies.acting`` off, the memory's numpy code). A ratio is the
median over interleaved rounds of the per-round ratio. Targets: DQN at least 0.6x and
CE-DQN at least 0.4x the random policy's rate. The last line is one JSON object.

    python bench/policy.py [--quick]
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

from policies import acting
from policies.base import RandomPolicy
from policies.checkpoint import load
from testbed.evaluation import BASE_RUNTIME
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.world.perf import limit_threads
from testbed.world.protocol import Policy
from testbed.world.scenario import paper_team

SCENARIO = paper_team(1, task_size=20, horizon=400)
CONFIG = RuntimeConfig.model_validate(BASE_RUNTIME)
TARGETS = {"dqn": 0.6, "cedqn": 0.4}


def decisions_per_second(policy: Policy, seeds: range) -> float:
    """Whole episodes of ``policy`` on ``seeds``: decisions per wall second."""
    decisions, start = 0, time.perf_counter()
    for seed in seeds:
        decisions += Runtime(SCENARIO, policy, CONFIG, seed=seed).run().decisions
    return decisions / (time.perf_counter() - start)


def numpy_path(policy: Policy) -> Callable[[range], float]:
    """The rate of ``policy`` with the compiled decision and the memory kernels off."""
    memory = policy.memory  # type: ignore[attr-defined]

    def rate(seeds: range) -> float:
        applies = acting.CompiledActing.applies
        acting.CompiledActing.applies = staticmethod(lambda memory, obs: False)  # type: ignore[method-assign]
        memory.compiled = False
        try:
            return decisions_per_second(policy, seeds)
        finally:
            acting.CompiledActing.applies = applies  # type: ignore[method-assign]
            memory.compiled = True

    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="3 rounds of 2 episodes")
    args = parser.parse_args()
    limit_threads(1)
    rounds, episodes = (3, 2) if args.quick else (7, 4)
    learned = {name: load(f"zoo:{name}-team1", SCENARIO) for name in TARGETS}
    arms: dict[str, Callable[[range], float]] = {
        "random": lambda seeds: decisions_per_second(RandomPolicy(), seeds)
    }
    for name, policy in learned.items():
        arms[name] = lambda seeds, p=policy: decisions_per_second(p, seeds)
        arms[f"{name}_numpy_path"] = numpy_path(policy)
    for rate in arms.values():  # compile and warm up once
        rate(range(1000, 1001))
    rates: dict[str, list[float]] = {arm: [] for arm in arms}
    for r in range(rounds):
        seeds = range(r * episodes, (r + 1) * episodes)
        for arm, rate in arms.items():
            rates[arm].append(rate(seeds))
    result: dict[str, float | str] = {"reference": "random"}
    random = np.array(rates["random"])
    print(f"random: {np.median(random):8,.0f} decisions/s")
    for name, target in TARGETS.items():
        rate, slow = np.array(rates[name]), np.array(rates[f"{name}_numpy_path"])
        ratio, speedup = rate / random, rate / slow
        print(
            f"{name}: {np.median(rate):8,.0f} decisions/s, {np.median(ratio):.2f}x random "
            f"(min {ratio.min():.2f}, max {ratio.max():.2f}; target {target}); numpy path "
            f"{np.median(slow):8,.0f}, compiled {np.median(speedup):.2f}x it"
        )
        result |= {
            f"{name}_rate": float(np.median(rate)),
            f"{name}_ratio": float(np.median(ratio)),
            f"{name}_ratio_min": float(ratio.min()),
            f"{name}_ratio_max": float(ratio.max()),
            f"target_{name}_ratio": target,
            f"{name}_numpy_path_rate": float(np.median(slow)),
            f"{name}_compiled_over_numpy_path": float(np.median(speedup)),
        }
    result["random_rate"] = float(np.median(random))
    result["rounds"] = rounds
    print(json.dumps(result))


if __name__ == "__main__":
    main()

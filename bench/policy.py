"""Benchmark: runtime decisions per second of a learned policy, compiled search memory
against the numpy reference it is held equal to.

The zoo's DQN and CE-DQN for team 1 play whole episodes (K = 20) in the asynchronous
runtime, once with ``policies.memory``'s compiled kernels and once with the numpy code
(``Memory.compiled = False``), in interleaved rounds (numpy, compiled, numpy, ...) on
the same episode seeds; the ratio is the median of the per-round ratios. Target: the
compiled memory at least 1.5x the numpy one for DQN. The last line is one JSON object.

    python bench/policy.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from policies.checkpoint import load
from testbed.evaluate import BASE_RUNTIME
from testbed.perf import limit_threads
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.scenario import paper_team

SCENARIO = paper_team(1, task_size=20, horizon=400)
CONFIG = RuntimeConfig.model_validate(BASE_RUNTIME)


def decisions_per_second(name: str, compiled: bool, seeds: range) -> float:
    """Whole episodes of ``name`` on ``seeds``: decisions per wall second."""
    decisions, start = 0, time.perf_counter()
    for seed in seeds:
        policy = load(name, SCENARIO)
        policy.memory.compiled = compiled
        decisions += Runtime(SCENARIO, policy, CONFIG, seed=seed).run().decisions
    return decisions / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="3 rounds of 2 episodes")
    args = parser.parse_args()
    limit_threads(1)
    rounds, episodes = (3, 2) if args.quick else (7, 4)
    result: dict[str, float] = {}
    for name in ("zoo:dqn-team1", "zoo:cedqn-team1"):
        decisions_per_second(name, True, range(1))  # compile and load once
        pairs = []
        for r in range(rounds):
            seeds = range(r * episodes, (r + 1) * episodes)
            pairs.append(
                (decisions_per_second(name, False, seeds), decisions_per_second(name, True, seeds))
            )
        numpy_rate, compiled_rate = (np.array(x) for x in zip(*pairs, strict=True))
        ratios = compiled_rate / numpy_rate
        short = name.removeprefix("zoo:").split("-")[0]
        print(
            f"{short}: numpy memory {np.median(numpy_rate):8,.0f} decisions/s, compiled "
            f"{np.median(compiled_rate):8,.0f}; ratio over {rounds} interleaved rounds: median "
            f"{np.median(ratios):.2f} (min {ratios.min():.2f}, max {ratios.max():.2f})"
        )
        result |= {
            f"{short}_numpy": float(np.median(numpy_rate)),
            f"{short}_compiled": float(np.median(compiled_rate)),
            f"{short}_ratio": float(np.median(ratios)),
            f"{short}_ratio_min": float(ratios.min()),
            f"{short}_ratio_max": float(ratios.max()),
        }
    result["target_dqn_ratio"] = 1.5
    print(json.dumps(result))


if __name__ == "__main__":
    main()

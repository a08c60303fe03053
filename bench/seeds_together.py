"""Benchmark: would training several seeds as one stacked ensemble be cheaper?

A campaign trains the seeds of one (team, policy) one after another, each an
``EnsembleMLP`` of N = 6 members. Stacking S seeds into one ensemble of S x N
members would pay the per-call overhead of the TD update once instead of S
times; whether that saves anything depends on whether the update is overhead-
or arithmetic-bound. This bench times, in interleaved rounds, S separate updates
of 6-member networks (the reference: today's cost of S seeds) against one
update of an S x 6-member network (the subject), with the default training
shapes (batch 128 world-step rows, hidden (128, 128), the DQN input size of
team 1), torch on one thread. It also prints the arithmetic rate of one update.

The last line is one JSON object; ``ratio`` = separate time / stacked time, so
above 1 means stacking is faster (the median of the rounds, with min and max).

    python bench/seeds_together.py [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

from policies.dqn import DQNPolicy, QLearner
from policies.nets import EnsembleMLP
from policies.train.config import TrainConfig
from testbed.world.scenario import N_ACTIONS, paper_team


class Learner:
    """The trainer's own ``QLearner`` on one Q ensemble, with a fixed replay batch."""

    def __init__(self, members: int, in_size: int, config: TrainConfig, seed: int) -> None:
        generator = torch.Generator().manual_seed(seed)
        q = EnsembleMLP(members, in_size, config.hidden, N_ACTIONS, generator)
        self.learner = QLearner(q, config)
        b = config.batch_size
        self.x = torch.randn(members, b, in_size, generator=generator)
        self.next_x = torch.randn(members, b, in_size, generator=generator)
        self.actions = torch.randint(0, N_ACTIONS, (members, b), generator=generator)
        self.rewards = torch.randn(members, b, generator=generator)
        self.done = torch.zeros(members, b)
        self.mask = torch.ones(members, b)

    def update(self) -> None:
        self.learner.update(self.x, self.actions, self.rewards, self.next_x, self.done, self.mask)


def flops_per_update(members: int, in_size: int, config: TrainConfig) -> float:
    """Multiply-adds x 2 of one update: three forward passes (Q(x), Q(x'), target(x'))
    and a backward pass of about twice a forward (weights and hidden inputs)."""
    sizes = [in_size, *config.hidden, N_ACTIONS]
    forward = sum(a * b for a, b in itertools.pairwise(sizes))
    return 2.0 * members * config.batch_size * forward * (3 + 2)


def timed(fn: Callable[[], None], repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer updates per round")
    parser.add_argument("--seeds", type=int, default=5, help="seeds stacked (S)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = TrainConfig()
    scenario = paper_team(1, task_size=20)
    n = scenario.n_robots
    in_size = DQNPolicy(scenario, config, torch.Generator().manual_seed(0)).input_size()
    separate = [Learner(n, in_size, config, seed) for seed in range(args.seeds)]
    stacked = Learner(args.seeds * n, in_size, config, 99)
    repeats, rounds = (20, 5) if args.quick else (60, 7)

    def one_at_a_time() -> None:
        for learner in separate:
            learner.update()

    one_at_a_time()  # warm-up
    stacked.update()
    ref, sub = [], []
    for _ in range(rounds):  # interleaved: machine drift hits both alike
        ref.append(timed(one_at_a_time, repeats))
        sub.append(timed(stacked.update, repeats))
    ratio = np.array(ref) / np.array(sub)
    per_update = float(np.median(ref)) / args.seeds
    gflops = flops_per_update(n, in_size, config) / per_update / 1e9
    print(
        f"{args.seeds} seeds one at a time: {np.median(ref) * 1e3:.2f} ms per round of "
        f"updates ({per_update * 1e3:.2f} ms per 6-member update, ~{gflops:.0f} GFLOP/s); "
        f"stacked ({args.seeds * n} members): {np.median(sub) * 1e3:.2f} ms"
    )
    print(
        f"separate / stacked over {rounds} interleaved rounds: median {np.median(ratio):.2f} "
        f"(min {ratio.min():.2f}, max {ratio.max():.2f})"
    )
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "rounds": rounds,
                "separate_ms": float(np.median(ref)) * 1e3,
                "stacked_ms": float(np.median(sub)) * 1e3,
                "update_gflops": gflops,
                "ratio": float(np.median(ratio)),
                "ratio_min": float(ratio.min()),
                "ratio_max": float(ratio.max()),
            }
        )
    )


if __name__ == "__main__":
    main()

"""Benchmark: the arithmetic rate of one TD update against what the core can do.

One TD update of the default DQN (the trainer's own ``QLearner``: batch 128 world-step
rows per robot, hidden (128, 128), 6 members, the input size of paper team 1) in GFLOP/s,
against a large ``torch.mm`` (1024 x 1024 float32) on the same core in the same rounds,
torch on one thread. Rounds interleave the two; the ratio is the median of the per-round
ratios. A ratio well under 1 says where an update's time goes besides its matmuls: small
batched products, the optimizer, clipping, the loss and Python around them, which the
profile at the end breaks down. The last line is one JSON object.

    python bench/td_update.py [--quick]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.seeds_together import Learner, flops_per_update, timed
from policies.dqn import DQNPolicy
from policies.train.config import TrainConfig
from testbed.world.scenario import paper_team

SIDE = 1024


def mm_rate(repeats: int) -> float:
    """GFLOP/s of ``torch.mm`` on two SIDE x SIDE float32 matrices."""
    a, b = torch.randn(SIDE, SIDE), torch.randn(SIDE, SIDE)
    seconds = timed(lambda: torch.mm(a, b), repeats)
    return 2.0 * SIDE**3 / seconds / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds, fewer updates")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rounds, updates, mms = (3, 40, 10) if args.quick else (9, 120, 30)
    config = TrainConfig()
    scenario = paper_team(1, task_size=20)
    in_size = DQNPolicy(scenario, config, torch.Generator().manual_seed(0)).input_size()
    members = scenario.n_robots
    learner = Learner(members, in_size, config, seed=0)
    flops = flops_per_update(members, in_size, config)
    update: Callable[[], None] = learner.update
    for _ in range(10):  # warm up
        update()
    mm_rate(3)
    td, mm = [], []
    for _ in range(rounds):
        td.append(flops / timed(update, updates) / 1e9)
        mm.append(mm_rate(mms))
    ratios = np.array(td) / np.array(mm)
    profile = cProfile.Profile()
    profile.runcall(lambda: [update() for _ in range(updates)])
    stats = pstats.Stats(profile)
    total = stats.total_tt  # type: ignore[attr-defined]
    shares = sorted(
        ((tt / total, f"{fn[2]}") for fn, (_, _, tt, _, _) in stats.stats.items()),  # type: ignore[attr-defined]
        reverse=True,
    )[:6]
    print(
        f"TD update: {flops / 1e6:.0f} MFLOP, {np.median(td):.1f} GFLOP/s "
        f"({1e3 * flops / np.median(td) / 1e9:.2f} ms); torch.mm {SIDE}^3: "
        f"{np.median(mm):.1f} GFLOP/s; ratio {np.median(ratios):.2f} "
        f"(min {ratios.min():.2f}, max {ratios.max():.2f}) over {rounds} interleaved rounds"
    )
    print(
        "where an update's time goes (profile, own time): "
        + "; ".join(f"{name} {share:.0%}" for share, name in shares)
    )
    print(
        json.dumps(
            {
                "reference": f"torch.mm {SIDE}x{SIDE} float32, one thread",
                "td_gflops": float(np.median(td)),
                "mm_gflops": float(np.median(mm)),
                "ratio": float(np.median(ratios)),
                "ratio_min": float(ratios.min()),
                "ratio_max": float(ratios.max()),
                "mflop_per_update": flops / 1e6,
                "rounds": rounds,
            }
        )
    )


if __name__ == "__main__":
    main()

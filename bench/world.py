"""Benchmark: agent-steps per second of the batched world against lbforaging.

Full rules, observation encoding and auto-resets (horizon 100), random
actions drawn ahead of time, one core. The anchor, measured in the same run,
is lbforaging's Foraging 10x10 with 6 players, 3 food, sight 2 and random
actions. The last line is one JSON object; ``ratio`` is the batched world at
B=1024 (with the allocator tuning the CLI and trainer use) over lbforaging.

    python bench/world.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np


def batched_rate(batch: int, seconds: float) -> float:
    from testbed.scenario import Scenario
    from testbed.world import BatchedWorld

    scenario = Scenario(horizon=100)
    world = BatchedWorld(scenario, batch)
    world.reset(0)
    actions = np.random.default_rng(0).integers(0, 6, size=(64, batch, scenario.n_robots))
    for i in range(5):
        world.step(actions[i])
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions:
            world.step(a)
        steps += len(actions)
    return steps * batch * scenario.n_robots / (time.perf_counter() - start)


def lbforaging_rate(seconds: float) -> float:
    from lbforaging.foraging.environment import ForagingEnv

    env = ForagingEnv(
        players=6,
        min_player_level=1,
        max_player_level=3,
        min_food_level=1,
        max_food_level=None,
        field_size=(10, 10),
        max_num_food=3,
        sight=2,
        max_episode_steps=100,
        force_coop=False,
    )
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 6, size=(1024, 6))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        out = env.step(tuple(int(a) for a in actions[steps % len(actions)]))
        steps += 1
        terminated, truncated = out[2], out[3]
        if np.all(terminated) or np.all(truncated):
            env.reset()
    return steps * 6 / (time.perf_counter() - start)


def measure(tuned: bool, seconds: float) -> dict[str, float]:
    """One measurement in a fresh process, so the allocator setting cannot leak between them."""
    code = (
        "import json, sys; sys.path.insert(0, '.');"
        "from bench.world import batched_rate; from testbed.perf import tune_allocator;"
        f"tuned = tune_allocator() if {tuned} else False;"
        f"print(json.dumps({{b: batched_rate(b, {seconds}) for b in (1, 64, 1024)}}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=_ROOT
    )
    return {f"B{k}": v for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (under 60 s in all)")
    args = parser.parse_args()
    rounds, seconds = (3, 2.0) if args.quick else (5, 4.0)
    # interleaved rounds (anchor, tuned, default allocator, anchor, ...): machine drift
    # hits both sides alike; the ratio is the median of the per-round ratios
    anchors, tuned_rounds, plain_rounds = [], [], []
    for _ in range(rounds):
        anchors.append(lbforaging_rate(seconds))
        tuned_rounds.append(measure(True, seconds))
        plain_rounds.append(measure(False, seconds))
    anchor = float(np.median(anchors))
    tuned = {k: float(np.median([r[k] for r in tuned_rounds])) for k in tuned_rounds[0]}
    plain = {k: float(np.median([r[k] for r in plain_rounds])) for k in plain_rounds[0]}
    ratios = np.array([t["B1024"] / a for t, a in zip(tuned_rounds, anchors, strict=True)])
    plain_ratios = np.array([p["B1024"] / a for p, a in zip(plain_rounds, anchors, strict=True)])
    for name, rates in (("tuned allocator", tuned), ("default allocator", plain)):
        for key, rate in rates.items():
            print(f"batched world {key:>5} ({name}): {rate:14,.0f} agent-steps/s")
    print(f"lbforaging (10x10, 6 players, 3 food, sight 2): {anchor:,.0f} agent-steps/s")
    print(
        f"ratio B1024 / lbforaging over {rounds} interleaved rounds: median "
        f"{np.median(ratios):.0f} (min {ratios.min():.0f}, max {ratios.max():.0f})"
    )
    result = {
        "lbforaging": anchor,
        **{f"batched_{k}": v for k, v in tuned.items()},
        **{f"batched_{k}_default_allocator": v for k, v in plain.items()},
        "ratio": float(np.median(ratios)),
        "ratio_min": float(ratios.min()),
        "ratio_max": float(ratios.max()),
        "ratio_default_allocator": float(np.median(plain_ratios)),
        "rounds": rounds,
        "target": 200,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

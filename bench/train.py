"""Benchmark: DQN training throughput (world transitions/s) against a plain loop.

Ours: ``policies.train.loop.train("dqn", ...)`` at the default config (32 worlds,
one update per loop iteration, numpy acting). Reference, measured in the same
run on the same scenario, network and batch size: one world, a torch forward
per step to act, one gradient update per step. Both start updating almost
immediately so the timed loop is the steady state. Torch on one thread.
The last line is one JSON object; ``ratio`` = ours / reference.

    python bench/train.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

from policies.dqn import DQNPolicy, QLearner
from policies.replay_buffer import ReplayBuffer
from policies.train.config import TrainConfig
from policies.train.loop import replay_fields, train
from testbed.world.observe import observation_size
from testbed.world.perf import tune_allocator
from testbed.world.scenario import paper_team


def ours(steps: int, config: TrainConfig) -> float:
    scenario = paper_team(1, task_size=20)
    result = train(
        "dqn", scenario, config.model_copy(update={"total_steps": steps}), 0, progress=False
    )
    return steps / result.wall_time


def reference(seconds: float, config: TrainConfig) -> float:
    """One world, torch forward per step, one update per step."""
    from testbed.world.batched import BatchedWorld

    scenario = paper_team(1, task_size=20)
    n = scenario.n_robots
    rng = np.random.default_rng(0)
    policy = DQNPolicy(scenario, config, torch.Generator().manual_seed(0))
    learner = QLearner(policy.q, config)
    buffer = ReplayBuffer(config.buffer_size, replay_fields(observation_size(scenario), n, None))
    world = BatchedWorld(scenario, 1)
    obs = world.reset(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        with torch.no_grad():
            q = policy.q(torch.from_numpy(policy.features(obs)))
        actions = q.argmax(-1).T.numpy()
        actions = np.where(rng.random((1, n)) < 0.1, rng.integers(0, 6, (1, n)), actions)
        result = world.step(actions)
        buffer.add(
            obs=obs,
            next_obs=result.info["final_obs"],
            action=actions,
            reward=result.rewards.astype(np.float32),
            done=result.terminated.astype(np.float32),
            alive=np.ones((1, n), np.float32),
        )
        obs = result.obs
        steps += 1
        if len(buffer) >= 16:
            batch = buffer.sample(config.batch_size, rng)
            x = torch.from_numpy(policy.features(batch["obs"]))
            nx = torch.from_numpy(policy.features(batch["next_obs"]))
            t = lambda a: torch.from_numpy(np.ascontiguousarray(np.swapaxes(a, 0, 1)))  # noqa: E731
            done = np.broadcast_to(batch["done"][:, None], batch["action"].shape)
            learner.update(
                x, t(batch["action"]), t(batch["reward"]), nx, t(done), t(batch["alive"])
            )
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="finish in under a minute")
    args = parser.parse_args()
    tune_allocator()
    torch.set_num_threads(1)
    config = TrainConfig(learning_starts=64)
    rounds, steps, ref_seconds = (3, 8_000, 3.0) if args.quick else (5, 40_000, 8.0)
    # interleaved rounds (reference, ours, reference, ...); the ratio is the median of
    # the per-round ratios
    refs, ours_rates = [], []
    for _ in range(rounds):
        refs.append(reference(ref_seconds, config))
        ours_rates.append(ours(steps, config))
    ratios = np.array(ours_rates) / np.array(refs)
    ref, ours_rate = float(np.median(refs)), float(np.median(ours_rates))
    print(f"reference (1 world, torch act, 1 update/step): {ref:,.0f} transitions/s")
    print(
        f"ours ({config.n_worlds} worlds, {config.updates_per_step} update/iteration): "
        f"{ours_rate:,.0f} transitions/s"
    )
    print(
        f"ratio over {rounds} interleaved rounds: median {np.median(ratios):.1f} "
        f"(min {ratios.min():.1f}, max {ratios.max():.1f})"
    )
    print(
        json.dumps(
            {
                "ours": round(ours_rate, 1),
                "reference": round(ref, 1),
                "ratio": round(float(np.median(ratios)), 2),
                "ratio_min": round(float(ratios.min()), 2),
                "ratio_max": round(float(ratios.max()), 2),
                "rounds": rounds,
                "n_worlds": config.n_worlds,
                "batch_size": config.batch_size,
                "quick": args.quick,
                "target": 10,
            }
        )
    )


if __name__ == "__main__":
    main()

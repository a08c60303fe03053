"""Benchmark: do DQN and CE-DQN learn? Team 1 and team 4, K = 20, over seeds.

For each team, trains DQN and CE-DQN on ``--seeds`` seeds and evaluates each
trained policy on ``--episodes`` episodes (greedy, ``epsilon = --eval-epsilon``,
default 0), beside the random, greedy-heuristic and oracle baselines on the
same evaluation seeds. Reports success rate and mean completion time (over
completed episodes) with 95% bootstrap CIs, and training wall time. The last
line is one JSON object.

    python bench/learning.py [--quick] [--steps N] [--eval-epsilon E]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pandas as pd

from policies.base import RandomPolicy
from policies.baselines import GreedyPolicy, evaluate_oracle
from policies.config import TrainConfig
from policies.train import evaluate, train
from testbed.perf import tune_allocator
from testbed.scenario import paper_team


def ci95(values: np.ndarray, seed: int = 0) -> list[float]:
    """Mean and 95% bootstrap percentile interval; NaNs when empty."""
    values = values[~np.isnan(values)]
    if len(values) == 0:
        return [float("nan")] * 3
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(2000, len(values))).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return [round(float(values.mean()), 3), round(float(lo), 3), round(float(hi), 3)]


def report(df: pd.DataFrame) -> dict[str, object]:
    return {
        "success": ci95(df["success"].to_numpy(float)),
        "completion_time": ci95(df["completion_time"].to_numpy(float)),
        "episodes": len(df),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--teams", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--eval-epsilon", type=float, default=0.0)
    args = parser.parse_args()
    tune_allocator()
    steps = args.steps or (20_000 if args.quick else 200_000)
    seeds = 1 if args.quick else args.seeds
    episodes = 20 if args.quick else args.episodes
    results: dict[str, object] = {}
    for team in args.teams:
        scenario = paper_team(team, task_size=20)
        rows: dict[str, object] = {
            "random": report(evaluate(RandomPolicy(), scenario, episodes, seed=10_000)),
            "greedy": report(evaluate(GreedyPolicy(scenario), scenario, episodes, seed=10_000)),
            "oracle": report(pd.DataFrame(evaluate_oracle(scenario, episodes, seed=10_000))),
        }
        for kind in ("dqn", "cedqn"):
            evals, walls = [], []
            for seed in range(seeds):
                start = time.perf_counter()
                result = train(kind, scenario, TrainConfig(total_steps=steps), seed, progress=True)
                walls.append(time.perf_counter() - start)
                result.policy.epsilon = args.eval_epsilon
                evals.append(evaluate(result.policy, scenario, episodes, seed=10_000 + seed))
            df = pd.concat(evals, ignore_index=True)
            rows[kind] = {
                **report(df),
                "train_wall_s": round(float(np.mean(walls)), 1),
                "messages_per_step": round(float(df["messages_per_step"].mean()), 3),
            }
        results[f"team{team}"] = rows
        for name, row in rows.items():
            print(f"team {team} {name:7s} {row}")
    print(
        json.dumps(
            {"steps": steps, "seeds": seeds, "eval_epsilon": args.eval_epsilon, "results": results}
        )
    )


if __name__ == "__main__":
    main()

"""Benchmark: do DQN and CE-DQN learn? Team 1 and team 4, K = 20, over seeds.

For each team, trains DQN and CE-DQN on ``--seeds`` seeds with the
``TrainConfig`` defaults (policy-side memory ``search``, see
``policies.memory``; team-shared lift reward ``team_reward = 1``) and one
parameter-shared network per policy (``shared = True``; ``--no-shared``
trains one network per robot, the config default and the paper's setting)
for ``BENCH_STEPS`` world transitions (team 1: the config default 200k;
team 4: 400k; ``--steps`` sets all; docs/policies.md, "Policies and training", has
the measurements behind both choices). Evaluates each trained policy on
``--episodes`` episodes at the config's ``eval_epsilon`` (default 0.05, as
Mnih et al. 2015 evaluate DQN; override with ``--eval-epsilon``) and, for
transparency, fully greedy (epsilon 0, rows ``dqn@eps0``), beside the
random, greedy-heuristic and oracle baselines on the same evaluation seeds.
Reports success rate and mean completion time (over completed episodes)
with 95% bootstrap CIs, and training wall time per policy. Prints a
Markdown table; the last line is one JSON object.

    python bench/learning.py [--quick] [--steps N] [--eval-epsilon E] [--memory KIND]
                             [--no-shared] [--team-reward W]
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
from policies.lockstep import lockstep_episodes
from policies.memory_layout import MEMORY_KINDS
from policies.train.config import TrainConfig
from policies.train.loop import train
from testbed.world.perf import tune_allocator
from testbed.world.scenario import paper_team

# World transitions per training run, per team (both kinds get the same budget, so they
# compare fairly). Team 4 trains twice the TrainConfig default: its joint lifts are learned
# later, and CE-DQN (3 seeds) evaluated 86 % after 200k steps and 95 % after 400k. Team 1
# keeps the default: there 400k destabilised shared CE-DQN (seed 1: 84 % success at the end
# of training, 58 % evaluated; 200k, seed 0: 100 %). Other teams get the default.
BENCH_STEPS = {1: 200_000, 4: 400_000}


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
    parser.add_argument("--eval-epsilon", type=float, default=None)
    parser.add_argument("--memory", choices=MEMORY_KINDS, default=None)
    parser.add_argument("--shared", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--team-reward", type=float, default=None)
    args = parser.parse_args()
    overrides: dict[str, object] = {"shared": args.shared}
    if args.team_reward is not None:
        overrides["team_reward"] = args.team_reward
    if args.memory is not None:
        overrides["memory"] = args.memory
    if args.eval_epsilon is not None:
        overrides["eval_epsilon"] = args.eval_epsilon
    tune_allocator()
    default_steps = TrainConfig().total_steps
    seeds = 1 if args.quick else args.seeds
    episodes = 20 if args.quick else args.episodes
    results: dict[str, object] = {}
    steps_by_team: dict[str, int] = {}
    for team in args.teams:
        scenario = paper_team(team, task_size=20)
        steps = args.steps or (20_000 if args.quick else BENCH_STEPS.get(team, default_steps))
        steps_by_team[f"team{team}"] = steps
        config = TrainConfig.model_validate({"total_steps": steps, **overrides})
        rows: dict[str, object] = {
            "random": report(lockstep_episodes(RandomPolicy(), scenario, episodes, seed=10_000)),
            "greedy": report(
                lockstep_episodes(GreedyPolicy(scenario), scenario, episodes, seed=10_000)
            ),
            "oracle": report(pd.DataFrame(evaluate_oracle(scenario, episodes, seed=10_000))),
        }
        for kind in ("dqn", "cedqn"):
            evals, greedy_evals, walls = [], [], []
            for seed in range(seeds):
                start = time.perf_counter()
                result = train(kind, scenario, config, seed, progress=True)
                walls.append(time.perf_counter() - start)
                result.policy.epsilon = config.eval_epsilon
                evals.append(
                    lockstep_episodes(result.policy, scenario, episodes, seed=10_000 + seed)
                )
                result.policy.epsilon = 0.0
                greedy_evals.append(
                    lockstep_episodes(result.policy, scenario, episodes, seed=10_000 + seed)
                )
            for name, frames in ((kind, evals), (f"{kind}@eps0", greedy_evals)):
                df = pd.concat(frames, ignore_index=True)
                rows[name] = {
                    **report(df),
                    "train_wall_s": round(float(np.mean(walls)), 1),
                    "train_wall_s_each": [round(w, 1) for w in walls],
                    "messages_per_step": round(float(df["messages_per_step"].mean()), 3),
                }
        results[f"team{team}"] = rows
        for name, row in rows.items():
            print(f"team {team} {name:10s} {row}", flush=True)
    print(markdown(results, config, steps_by_team))
    print(
        json.dumps(
            {
                "steps": steps_by_team,  # world transitions per training run, per team
                "seeds": seeds,
                "episodes": episodes,
                "eval_epsilon": config.eval_epsilon,
                "memory": config.memory,
                "shared": config.shared,
                "team_reward": config.team_reward,
                "results": results,
            }
        )
    )


def markdown(results: dict[str, object], config: TrainConfig, steps: dict[str, int]) -> str:
    """The results as a Markdown table: success and completion time with 95% CIs, wall time."""

    def fmt(v: list[float], pct: bool = False) -> str:
        if np.isnan(v[0]):
            return "-"
        if pct:
            return f"{v[0]:.0%} [{v[1]:.0%}, {v[2]:.0%}]"
        return f"{v[0]:.1f} [{v[1]:.1f}, {v[2]:.1f}]"

    lines = [
        f"memory = {config.memory}, shared = {config.shared}, team_reward = "
        f"{config.team_reward}, eval epsilon = {config.eval_epsilon}, training steps "
        + ", ".join(f"{team}: {n:,}" for team, n in steps.items()),
        "",
        "| team | policy | success [95% CI] | completion time [95% CI] | train wall s (per seed) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for team, rows in results.items():
        assert isinstance(rows, dict)
        for name, row in rows.items():
            wall = row.get("train_wall_s_each")
            lines.append(
                f"| {team[4:]} | {name} | {fmt(row['success'], pct=True)} | "
                f"{fmt(row['completion_time'])} | {', '.join(map(str, wall)) if wall else '-'} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    main()

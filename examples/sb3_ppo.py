"""Stable-Baselines3 on the testbed: train parameter-shared PPO, then evaluate it under faults.

The VecEnv view and the policy live in the package (``testbed.adapters.sb3``, the ``sb3`` extra:
``pip install '.[sb3]'``); this script only trains and saves:

    python -m examples.sb3_ppo --steps 200000 --out runs/ppo.zip

and a campaign file evaluates the saved model like any policy, under its faults:

    [[policies]]
    name = "ppo"
    kind = "sb3"
    path = "../runs/ppo.zip"     # relative to the campaign file's folder, or absolute
"""

from __future__ import annotations

import argparse
from pathlib import Path

from stable_baselines3 import PPO

from testbed.adapters.sb3 import make_vec_env


def train(
    steps: int,
    seed: int = 0,
    num_worlds: int = 16,
    crash_rate: float = 0.0,
    **scenario: int | float | str,
) -> PPO:
    """Parameter-shared PPO: one network acting for every robot row of ``num_worlds``."""
    env = make_vec_env(num_worlds, crash_rate, **scenario)
    env.seed(seed)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=256, seed=seed, verbose=0, device="cpu")
    return model.learn(total_timesteps=steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200_000, help="row-steps to train for")
    parser.add_argument("--team", type=int, default=1)
    parser.add_argument("--task-size", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/ppo.zip"))
    args = parser.parse_args()
    model = train(args.steps, args.seed, team=args.team, task_size=args.task_size)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()

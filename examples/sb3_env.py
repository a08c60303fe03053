"""Train parameter-shared PPO on the env an ``[env]`` campaign file names, and save it.

The env is built exactly as the campaign builds it (its ``[env]`` factory and kwargs);
one network acts for every agent (``testbed.foreign.sb3.ParallelVecEnv``, the ``sb3``
extra). Nothing of the testbed's runtime is in the loop: training is plain SB3 on the env
as its package ships it, and the campaign then evaluates the saved model under faults:

    python -m examples.sb3_env campaigns/lbf.toml --steps 300000 --out docs/results/lbf/ppo.zip

    [[policies]]
    name = "ppo"
    kind = "sb3"
    path = "../docs/results/lbf/ppo.zip"   # relative to the campaign file's folder

Next to the model it writes ``<out>.json``: the command's settings, the SB3 and env
package versions, the wall time, and the learning curve (mean agent return of the last
100 episodes every ``--every`` steps).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
import tomllib
from functools import partial
from importlib import metadata
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from testbed.foreign import EnvSpec
from testbed.foreign.sb3 import ParallelVecEnv


class Curve(BaseCallback):
    """The mean agent return of SB3's last 100 episodes, every ``every`` steps."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every
        self.points: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > len(self.points):
            returns = [info["r"] for info in self.model.ep_info_buffer or ()]
            if returns:
                self.points.append((self.num_timesteps, round(float(np.mean(returns)), 4)))
                print(
                    f"{self.num_timesteps} steps: mean agent return {self.points[-1][1]}",
                    flush=True,
                )
        return True


def env_spec(campaign: Path) -> EnvSpec:
    table = tomllib.loads(campaign.read_text(encoding="utf-8"))
    if "env" not in table:
        raise SystemExit(f"{campaign}: no [env] table")
    env = table["env"]
    return EnvSpec(factory=env["factory"], kwargs=env.get("kwargs", {}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("campaign", type=Path, help="a campaign file with an [env] table")
    parser.add_argument("--steps", type=int, default=300_000, help="agent-steps to train for")
    parser.add_argument("--copies", type=int, default=8, help="env copies side by side")
    parser.add_argument("--n-steps", type=int, default=128, help="PPO rollout length")
    parser.add_argument("--ent-coef", type=float, default=0.01)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=10_000, help="curve point every N steps")
    parser.add_argument("--out", type=Path, required=True, help="the model's .zip")
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = env_spec(args.campaign)
    env = ParallelVecEnv(partial(spec.resolve(), **spec.kwargs), args.copies)
    env.seed(args.seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=args.n_steps,
        batch_size=256,
        ent_coef=args.ent_coef,
        seed=args.seed,
        verbose=0,
        device="cpu",
    )
    curve = Curve(args.every)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=curve)
    wall = time.perf_counter() - start
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    package = spec.factory.split(":")[0].split(".")[0]
    versions = {}
    for name in ("stable-baselines3", "torch", "lbforaging", "mpe2", "rware", package):
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions[name] = metadata.version(name)
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    info = {
        "settings": settings,
        "env": spec.model_dump(mode="json"),
        "versions": versions,
        "wall_seconds": round(wall, 1),
        "curve": curve.points,
    }
    args.out.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
    last = curve.points[-1][1] if curve.points else float("nan")
    print(f"saved {args.out} ({args.steps} steps in {wall:.0f} s; last mean return {last})")


if __name__ == "__main__":
    main()

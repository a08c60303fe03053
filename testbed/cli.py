"""The ``testbed`` command line."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import typer
from rich.console import Console

from policies.config import TrainConfig
from policies.memory import MEMORY_KINDS
from testbed.perf import limit_threads
from testbed.render import ascii_grid
from testbed.scenario import PAPER_TEAMS, paper_team
from testbed.world import BatchedWorld

_THREAD_LIMIT: object = None
app = typer.Typer(
    help="Fault-injection testbed for decentralized multi-robot control.", no_args_is_help=True
)
console = Console()
err_console = Console(stderr=True)


@app.callback()
def main() -> None:
    """Fault-injection testbed for decentralized multi-robot control."""
    global _THREAD_LIMIT
    _THREAD_LIMIT = limit_threads(1)


@app.command()
def demo(
    team: int = typer.Option(
        1, help=f"Paper team: {', '.join(f'{k}={s}/{d}' for k, (s, d) in PAPER_TEAMS.items())}."
    ),
    task_size: int = typer.Option(20, min=1, help="Boxes to lift for the main task (K)."),
    horizon: int = typer.Option(500, min=1, help="Steps before the episode is censored."),
    seed: int = typer.Option(0, help="Root seed."),
) -> None:
    """Run one random-policy episode on the batched world and print its outcome."""
    if team not in PAPER_TEAMS:
        console.print(f"[red]error:[/] --team must be one of {sorted(PAPER_TEAMS)}, got {team}")
        raise typer.Exit(2)
    scenario = paper_team(team, task_size=task_size, horizon=horizon)
    world = BatchedWorld(scenario, 1)
    world.reset(seed)
    rng = np.random.default_rng(seed)
    total = np.zeros(scenario.n_robots)
    lifted = 0
    while True:
        before = world.state
        result = world.step(rng.integers(0, 6, size=(1, scenario.n_robots)))
        total += result.rewards[0]
        lifted = int(result.info["lifted"][0])
        if result.info["done"][0]:
            break
    status = "completed" if result.terminated[0] else "censored (horizon reached)"
    console.print(ascii_grid(before, scenario))
    console.print(
        f"random policy, team {team}, K={task_size}: {status} "
        f"after {int(result.info['t'][0])} steps; "
        f"{lifted} boxes lifted; team return {total.sum():.2f}"
    )


@app.command()
def report(folder: Path = typer.Argument(..., help="Campaign output folder.")) -> None:
    """Write report.md, report.html, tables and figures for a (finished or partial) campaign."""
    from reports.document import write_report
    from testbed.campaign.cli import require_store

    require_store(folder)
    path = write_report(folder)
    console.print(f"wrote {path} and {path.with_suffix('.html')}")


def _unwritable(target: Path) -> str | None:
    """Why a file could not be written at ``target`` (None if it can)."""
    if target.is_dir():
        return "is a folder"
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is a file, not a folder"
    if not os.access(parent, os.W_OK):
        return f"{parent} is not writable"
    return None


def _train_config(**fields: object) -> TrainConfig:
    """A validated TrainConfig; a bad value becomes a one-line ValueError naming the field."""
    from pydantic import ValidationError

    from testbed.campaign.spec import one_line

    try:
        return TrainConfig.model_validate(fields)
    except ValidationError as err:
        raise ValueError(one_line(err)) from None


def _register_subcommands() -> None:
    from testbed.campaign.cli import app as campaign_app

    app.add_typer(campaign_app, name="campaign")


_register_subcommands()


if __name__ == "__main__":
    app()


_TRAIN = TrainConfig()  # the CLI's training defaults are the library's


@app.command()
def train(
    kind: str = typer.Option("dqn", help="Policy kind: dqn or cedqn."),
    team: int = typer.Option(1, help="Paper team (1..4)."),
    task_size: int = typer.Option(20, min=1, help="Boxes to lift (K)."),
    horizon: int = typer.Option(500, min=1, help="Steps before an episode is censored."),
    profile: str = typer.Option(
        "default",
        help="Training profile: default, or source (the source paper's: no memory, "
        "individual rewards, 6000 episodes). Options given below override it.",
    ),
    steps: int | None = typer.Option(
        None, min=1, help=f"World transitions to train for [default: {_TRAIN.total_steps:,}]."
    ),
    episodes: int | None = typer.Option(
        None, min=1, help="Stop after this many training episodes (an episode budget)."
    ),
    worlds: int = typer.Option(_TRAIN.n_worlds, min=1, help="Worlds stepped together."),
    shared: bool = typer.Option(
        _TRAIN.shared, help="One shared network (robot one-hot in the input) instead of one each."
    ),
    message_cost: float | None = typer.Option(None, help="CE-DQN: cost per sent message."),
    message_dropout: float = typer.Option(
        _TRAIN.message_dropout, help="CE-DQN: training message drop rate."
    ),
    robot_dropout: float = typer.Option(
        _TRAIN.robot_dropout, help="Per-robot per-step death hazard."
    ),
    memory: str | None = typer.Option(
        None, help=f"Policy-side memory: {', '.join(MEMORY_KINDS)} [default: {_TRAIN.memory}]."
    ),
    team_reward: float | None = typer.Option(
        None,
        help="Share of the team's lift reward paid to every robot (0..1) "
        f"[default: {_TRAIN.team_reward}].",
    ),
    eval_epsilon: float = typer.Option(
        _TRAIN.eval_epsilon, help="Acting epsilon of the trained policy."
    ),
    seed: int = typer.Option(0, help="Root seed."),
    out: str = typer.Option("runs/policy", help="Checkpoint stem (.safetensors/.json)."),
    curve: str | None = typer.Option(None, help="Learning curve file (.csv or .parquet)."),
) -> None:
    """Train DQN or CE-DQN on the batched world; save a checkpoint and the learning curve."""
    from policies.checkpoint import save
    from policies.train import KINDS
    from policies.train import train as run_training
    from testbed.perf import tune_allocator

    if kind not in KINDS or team not in PAPER_TEAMS:
        console.print(f"[red]error:[/] --kind in {KINDS}, --team in {sorted(PAPER_TEAMS)}")
        raise typer.Exit(2)
    tune_allocator()
    scenario = paper_team(team, task_size=task_size, horizon=horizon)
    try:
        given: dict[str, object] = {
            "total_steps": steps,
            "total_episodes": episodes,
            "memory": memory,
            "team_reward": team_reward,
        }
        config = _train_config(
            profile=profile,
            **{k: v for k, v in given.items() if v is not None},
            n_worlds=worlds,
            shared=shared,
            message_cost=message_cost,
            message_dropout=message_dropout,
            robot_dropout=robot_dropout,
            eval_epsilon=eval_epsilon,
        )
    except ValueError as err:
        console.print(f"error: {err}", highlight=False)
        raise typer.Exit(2) from None
    curve_path = Path(curve or f"{out}.curve.csv")
    for target in (Path(out), curve_path):  # refuse before training, not after
        problem = _unwritable(target)
        if problem:
            err_console.print(f"error: {target}: {problem}", highlight=False, soft_wrap=True)
            raise typer.Exit(2)
    if curve_path.suffix == ".parquet" and importlib.util.find_spec("pyarrow") is None:
        err_console.print(
            f"error: {curve_path}: writing .parquet needs pyarrow; use .csv", soft_wrap=True
        )
        raise typer.Exit(2)
    result = run_training(kind, scenario, config, seed)
    # the checkpoint first: whatever happens to the curve, the trained policy is kept
    path = save(out, result.policy, scenario, config, result.summary, seed)
    from policies.train import write_curve

    write_curve(result.curve, curve_path)
    s = result.summary
    console.print(
        f"{kind} team {team}: {int(s['episodes'])} episodes in {s['wall_time_s']:.0f} s; "
        f"final success {s.get('final_success', float('nan')):.0%}; saved {path}"
    )

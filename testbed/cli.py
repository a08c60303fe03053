"""The ``testbed`` command line."""

from __future__ import annotations

import numpy as np
import typer
from rich.console import Console

from testbed.render import ascii_grid
from testbed.scenario import PAPER_TEAMS, paper_team
from testbed.world import BatchedWorld

app = typer.Typer(
    help="Fault-injection testbed for decentralized multi-robot control.", no_args_is_help=True
)
console = Console()


@app.callback()
def main() -> None:
    """Fault-injection testbed for decentralized multi-robot control."""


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


def _register_subcommands() -> None:
    from testbed.campaign.cli import app as campaign_app

    app.add_typer(campaign_app, name="campaign")


_register_subcommands()

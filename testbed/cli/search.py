"""``testbed break FILE --out DIR``: search for the smallest fault schedule that breaks a
policy. Bad input ends with exit 2 and one line; Ctrl-C or SIGTERM with exit 130, and
the folder keeps every finished batch, so a rerun resumes where it stopped."""

from __future__ import annotations

import shlex
import shutil
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from testbed.campaign.folders import check_folder
from testbed.campaign.schema import CampaignError
from testbed.cli.campaign import (
    check_executor_option,
    fail,
    interrupted,
    output_console,
    sigterm_as_interrupt,
    unwritable,
)
from testbed.world.protocol import PolicyError

if TYPE_CHECKING:  # the search imports optuna: only when a search runs
    from rich.progress import TaskID

    from testbed.search.run import SearchResult
    from testbed.search.space import Schedule
    from testbed.search.spec import BreakSpec

console = output_console()

PHASES = {
    "training": "training policies",
    "search": "search",
    "shrink": "shrinking",
    "check": "fresh-episode check",
}


def break_command(
    file: Path = typer.Argument(..., help="Break file (TOML: a one-policy campaign + [break])."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (resumed if it exists)."),
    evaluations: int = typer.Option(None, min=1, help="Schedules to try (default: the file's)."),
    sampler: str = typer.Option(None, help="tpe or random (default: the file's)."),
    seed: int = typer.Option(None, min=0, max=2**63 - 1, help="Search seed (default: the file's)."),
    compare_random: bool = typer.Option(
        False, help="Also run random search with the same evaluations (into OUT/random)."
    ),
    evaluate: list[Path] = typer.Option(
        [],
        help="A schedule (campaign [[faults]] TOML, e.g. another search's minimal.toml) to "
        "play on the same fresh episodes; repeatable.",
    ),
    executor: str = typer.Option(None, help="serial, process or dask (default: the file's)."),
    workers: int = typer.Option(None, min=1, help="Worker processes (default: all cores)."),
    address: str = typer.Option(None, help="Dask scheduler address."),
) -> None:
    """Find a fault schedule that breaks a policy, shrink it to a minimal one, check it on
    fresh episodes and trace one; writes history, schedules, figures and a report."""
    from testbed.campaign.executors import Executor, job_runner
    from testbed.campaign.folders import folder_lock
    from testbed.search.report import write_outputs
    from testbed.search.run import Search
    from testbed.search.spec import load_break

    overrides = {
        k: v
        for k, v in (("evaluations", evaluations), ("sampler", sampler), ("seed", seed))
        if v is not None
    }
    if sampler is not None and sampler not in ("tpe", "random"):
        raise fail(f"--sampler: must be tpe or random, got {sampler!r}")
    check_executor_option(executor)
    try:
        spec = load_break(file, **overrides)
    except CampaignError as err:
        raise fail(str(err)) from None
    problem = unwritable(out, folder=True)
    if problem:
        raise fail(f"--out: {problem}")
    try:
        check_folder(out, "search")
        if compare_random:  # the rival search writes below, into OUT/random
            check_folder(out / "random", "search")
    except CampaignError as err:
        raise fail(str(err)) from None
    schedules = {path: _read_schedule(path, spec) for path in evaluate}
    where = Executor.choose(
        spec.campaign.executor, executor, workers, address, spec.campaign.policies
    )
    made = not out.exists()
    command = "testbed break " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[best]}"),
        TimeElapsedColumn(),
    )
    previous = signal.signal(signal.SIGTERM, sigterm_as_interrupt)
    try:
        with Progress(*columns, console=console) as progress, folder_lock(out):
            tasks: dict[str, TaskID] = {}

            def on_progress(phase: str, done: int, total: int, label: str = "") -> None:
                name = f"{label}{PHASES[phase]}"
                if name not in tasks:
                    tasks[name] = progress.add_task(name, total=total, best="")
                progress.update(tasks[name], completed=done, total=total)

            with job_runner(where) as run:
                search = Search(spec, out, run, on_progress)
                result = search.run_all()
                episode = search.trace_episode(result.minimal) if result.minimal else None
                compare = None
                if compare_random and spec.settings.sampler != "random":
                    other = spec.model_copy(
                        update={"settings": spec.settings.model_copy(update={"sampler": "random"})}
                    )
                    rival = Search(
                        other,
                        out / "random",
                        run,
                        lambda p, d, t: on_progress(p, d, t, "random: "),
                    )
                    rival.checkpoints = search.checkpoints  # the same trained policies
                    compare = rival.compared()
                others = {
                    str(path): search.damage_of(schedule, search.check_episodes)
                    for path, schedule in schedules.items()
                }
            report = write_outputs(out, spec, result, episode, command, compare, others)
    except (CampaignError, PolicyError, ValueError) as err:
        if made and not _holds_something(out):
            shutil.rmtree(out, ignore_errors=True)  # a refused first run leaves nothing behind
        raise fail(str(err)) from None
    except KeyboardInterrupt:
        raise interrupted(out, "batch") from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    console.print(_summary(result, spec))
    console.print(f"report: {report}")


def _read_schedule(path: Path, spec: BreakSpec) -> Schedule:
    """A schedule file (``[[faults]]`` and ``[[runtime.network.partitions]]`` tables) as a
    schedule this search can play, or exit 2 with one line."""
    from pydantic import ValidationError

    from testbed.campaign.envs import check_env_faults
    from testbed.campaign.load import read_toml
    from testbed.campaign.sweep import check_setting
    from testbed.search.harm import with_schedule
    from testbed.search.space import canonical, from_faults
    from testbed.world.errors import one_line

    try:
        tables = read_toml(path, "schedule file")
        cuts = tables.get("runtime", {}).get("network", {}).get("partitions", [])
        schedule = canonical(from_faults(tables.get("faults", []), cuts))
        cell = spec.cells()[0]
        played = with_schedule(cell, schedule, 1)  # refused if it contradicts the base faults
        if played.env is not None:  # what a foreign env can have (byzantine, messages: not)
            check_env_faults(played.env, played.faults)
        else:
            check_setting(played.scenario, played.runtime, played.faults)  # the campaigns' rule
    except CampaignError as err:
        raise fail(f"--evaluate: {err}") from None
    except ValidationError as err:
        raise fail(f"--evaluate: {path}: {one_line(err)}") from None
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as err:
        raise fail(f"--evaluate: {path}: not a schedule this setting can play ({err})") from None
    return schedule


def _holds_something(out: Path) -> bool:
    """Whether ``out`` holds a stored evaluation, a trained policy or a file not ours."""
    from testbed.search.store import SearchStore

    if not out.is_dir():
        return False
    ours = {"search.sqlite", "search.sqlite-wal", "search.sqlite-shm", ".lock"}
    if any(p.is_file() and p.name not in ours for p in out.iterdir()):
        return True
    if any((out / "policies").glob("*.safetensors")):
        return True
    store = out / "search.sqlite"
    if not store.exists():
        return False
    return SearchStore.holds_evaluations(store)


def _summary(result: SearchResult, spec: BreakSpec) -> str:
    from testbed.search.report import fmt

    if result.minimal is None:
        return "no schedule within the budget broke the policy"
    events = "; ".join(e.label(spec.who()) for e in result.minimal)
    return (
        f"minimal breaking schedule: {events}\non fresh episodes: {fmt(result.check_minimal, spec)}"
    )

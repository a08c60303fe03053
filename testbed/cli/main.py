"""The ``testbed`` command line."""

from __future__ import annotations

import os

# The CLI computes on one thread (``limit_threads(1)`` in ``main``). Said before numpy
# loads, OpenBLAS starts no thread pool it would not use: a tenth of every start. The
# CLI uses no pydantic plugin, so pydantic does not scan the installed packages for one.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "1")

import codecs
import dataclasses
import importlib.util
import io
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperGroup

from policies.memory_layout import MEMORY_KINDS
from policies.train.config import TrainConfig
from testbed.campaign.schema import MAX_CELLS, MAX_SEED
from testbed.cli.campaign import fail, output_console, unwritable
from testbed.world.perf import limit_threads
from testbed.world.presets import DEFAULT as DEFAULT_PRESET
from testbed.world.presets import PRESETS, preset
from testbed.world.scenario import PAPER_TEAMS, Scenario

_THREAD_LIMIT: object = None


class OneLineErrors(TyperGroup):
    """The command group with the CLI's error contract: a usage error (unknown option, bad
    value, missing argument) is one line on stderr, ``error: ...``, and exit code 2, like
    every other user error; help and the commands' own exits are unchanged."""

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        _never_unprintable()
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except Exception as err:  # click's exception classes: typer >= 0.20 vendors click
            kinds = {c.__name__ for c in type(err).__mro__}
            if "NoArgsIsHelpError" in kinds:
                err.show()  # type: ignore[attr-defined]
                code = 2
            elif "ClickException" in kinds:
                message = " ".join(err.format_message().split())  # type: ignore[attr-defined]
                ctx = getattr(err, "ctx", None)
                command = ctx.command_path if ctx is not None else "testbed"
                typer.echo(f"error: {command}: {message}", err=True)
                code = 2
            elif "Abort" in kinds:
                typer.echo("error: aborted", err=True)
                code = 1
            else:
                raise
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)


def _never_unprintable() -> None:
    """Text the terminal's encoding cannot show (a campaign's "é" or "→" under ``LC_ALL=C``,
    whose encoding is ASCII) is printed escaped (``\\xe9``), never a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        utf = codecs.lookup(getattr(stream, "encoding", None) or "ascii").name.startswith("utf")
        if isinstance(stream, io.TextIOWrapper) and not utf:
            stream.reconfigure(errors="backslashreplace")


app = typer.Typer(
    rich_markup_mode=None,
    help="Fault-injection testbed for decentralized multi-robot control.",
    no_args_is_help=True,
    cls=OneLineErrors,
)
console = output_console()


def _print_version(asked: bool) -> None:
    if asked:
        from importlib.metadata import version

        typer.echo(f"testbed {version('robot-fault-testbed')}")
        raise typer.Exit()


@app.callback()
def main(
    show_version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        help="Print the package version and exit.",
    ),
) -> None:
    """Fault-injection testbed for decentralized multi-robot control."""
    global _THREAD_LIMIT
    _THREAD_LIMIT = limit_threads(1)


def _scenario(
    team: int,
    task_size: int | None,
    horizon: int | None,
    name: str = DEFAULT_PRESET,
    paper: tuple[int, int] = (20, 500),
) -> Scenario:
    """The preset's scenario with the paper team's counts; ``task_size`` and ``horizon``
    None take the preset's own (for the paper's world, the command's ``paper`` defaults).
    A bad name or a value out of its range exits 2 in one line."""
    from pydantic import ValidationError

    from testbed.world.errors import one_line

    if team not in PAPER_TEAMS:
        raise fail(f"--team: must be one of {sorted(PAPER_TEAMS)}, got {team}")
    try:
        world = preset(name)
    except ValueError as err:
        raise fail(f"--scenario: {err}") from None
    changes: dict[str, object] = {}
    if name == DEFAULT_PRESET:
        task_size = paper[0] if task_size is None else task_size
        horizon = paper[1] if horizon is None else horizon
    if task_size is not None:
        changes["task_size"] = task_size
    if horizon is not None:
        changes["horizon"] = horizon
    try:
        return world.scenario(team, **changes)
    except ValidationError as err:
        raise fail(f"--{one_line(err).replace('_', '-')}") from None


SEED = typer.Option(0, min=0, max=MAX_SEED, help="Root seed (0 to 2^63 - 1).")
TEAM = typer.Option(
    1, help=f"Paper team: {', '.join(f'{k}={s}/{d}' for k, (s, d) in PAPER_TEAMS.items())}."
)
SCENARIO = typer.Option(
    DEFAULT_PRESET,
    "--scenario",
    help="Scenario preset (testbed scenarios lists them); --task-size and --horizon "
    "default to the preset's.",
)


def _needs_pyarrow(option: str, path: Path) -> None:
    """Refuse a .parquet output when pyarrow is not installed (before any work is done)."""
    if path.suffix == ".parquet" and importlib.util.find_spec("pyarrow") is None:
        raise fail(f"{option}: {path}: writing .parquet needs pyarrow; use .csv")


@app.command()
def demo(
    team: int = TEAM,
    scenario_name: str = SCENARIO,
    task_size: int | None = typer.Option(
        None, min=1, help="Boxes to lift for the main task (K) [paper: 20]."
    ),
    horizon: int | None = typer.Option(
        None, min=1, help="Steps before the episode is censored [paper: 500]."
    ),
    seed: int = SEED,
    policy: str | None = typer.Option(
        None,
        help="Play this policy (zoo:<name>, a checkpoint, greedy or module:attr) in the "
        "asynchronous runtime instead of random moves on the lock-step world.",
    ),
) -> None:
    """Run one episode and print the final grid and its outcome: random moves on the
    batched world, or with --policy that policy in the asynchronous runtime."""
    import numpy as np

    from testbed.world.batched import BatchedWorld
    from testbed.world.render import ascii_grid

    scenario = _scenario(team, task_size, horizon, scenario_name)
    if policy is not None:
        _demo_policy(policy, scenario, team, seed)
        return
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
        f"random policy, team {team}, K={scenario.task_size}: {status} "
        f"after {int(result.info['t'][0])} steps; "
        f"{lifted} boxes lifted; team return {total.sum():.2f}"
    )


def _demo_policy(policy: str, scenario: Scenario, team: int, seed: int) -> None:
    """One episode of ``policy`` in the asynchronous runtime (the paper's clock jitter and
    message delay), printed as the final grid and a line of outcome."""
    import numpy as np
    from pydantic import ValidationError

    from testbed.campaign.policies import build_policy
    from testbed.campaign.schema import CampaignError, PolicySpec
    from testbed.evaluation import BASE_RUNTIME, policy_table
    from testbed.runtime.config import RuntimeConfig
    from testbed.runtime.kernel import Runtime
    from testbed.world.errors import one_line
    from testbed.world.render import ascii_grid

    try:
        spec = PolicySpec.model_validate(policy_table(policy))
        actor = build_policy(spec, scenario, spec.checkpoint)
    except ValidationError as err:
        raise fail(f"--policy: {one_line(err)}") from None
    except (CampaignError, ValueError) as err:
        raise fail(f"--policy: {err}") from None
    runtime = Runtime(scenario, actor, RuntimeConfig.model_validate(BASE_RUNTIME), seed=seed)
    record = runtime.run()
    # the runtime keeps time in the event scheduler, not in the state's step counter
    end = record.completion_time if record.completed else scenario.horizon
    final = dataclasses.replace(runtime.state, t=np.array([int(end or 0)]))
    console.print(ascii_grid(final, scenario))
    status = (
        f"completed at t = {record.completion_time:.1f}"
        if record.completed
        else "censored (horizon reached)"
    )
    console.print(
        f"{spec.name}, team {team}, K={scenario.task_size}, asynchronous runtime: {status}; "
        f"{record.boxes_lifted} boxes lifted, {record.messages_sent} messages sent"
    )


@app.command()
def scenarios() -> None:
    """List the scenario presets (--scenario NAME; [scenario] preset = "NAME" in campaigns)."""
    for name, world in PRESETS.items():
        default = " (default)" if name == DEFAULT_PRESET else ""
        teams = ", ".join(str(t) for t in world.teams)
        typer.echo(f"{name}{default}: {world.summary}; teams {teams}")


@app.command()
def report(
    folder: Path = typer.Argument(..., help="Campaign output folder."),
    self_contained: bool = typer.Option(
        False,
        "--self-contained",
        help="Embed the figures in report.html (a page to send on its own); by default it "
        "links them from figures/.",
    ),
) -> None:
    """Write report.md, report.html, tables and figures for a (finished or partial) campaign."""
    from reports.document.report import write_report
    from testbed.campaign.schema import CampaignError
    from testbed.cli.campaign import require_store

    require_store(folder)
    try:
        path = write_report(folder, self_contained)
    except CampaignError as err:
        raise fail(str(err)) from None
    console.print(f"wrote {path} and {path.with_suffix('.html')}")


@app.command()
def evaluate(
    policy: str = typer.Argument(
        ...,
        help="zoo:<name> (e.g. zoo:dqn, zoo:cedqn-team4), a checkpoint (.safetensors), "
        "greedy, random, or an import target module:attr.",
    ),
    kind: str | None = typer.Option(None, help="Check the policy's kind (dqn, cedqn, ...)."),
    team: int = TEAM,
    scenario_name: str = SCENARIO,
    task_size: int | None = typer.Option(None, min=1, help="Boxes to lift (K) [paper: 20]."),
    horizon: int | None = typer.Option(
        None, min=1, help="Time before an episode is censored [paper: 400]."
    ),
    faults: Path | None = typer.Option(
        None,
        help="TOML with [runtime], [runtime.network] and [[faults]] tables, merged over the "
        "paper runtime (a break search's minimal.toml is one).",
    ),
    episodes: int = typer.Option(20, min=1, help="Episodes per seed."),
    seeds: int = typer.Option(1, min=1, max=MAX_CELLS, help="Seeds 0 .. N-1 (episode streams)."),
    executor: str = typer.Option("process", help="serial, process or dask."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes."),
    address: str | None = typer.Option(
        None, help="Dask scheduler address, with --executor dask (default: a local cluster)."
    ),
    worker_timeout: float | None = typer.Option(
        None,
        min=0.001,
        max=86_400.0,
        help="Dask: seconds to wait for the scheduler to answer and a first worker to join "
        "(a campaign's executor.worker_timeout) [default: 60].",
    ),
    fmt: str = typer.Option(
        "table", "--format", help="table, or csv: the summary table as CSV on stdout."
    ),
    out: Path | None = typer.Option(
        None, help="Keep the evaluation as a campaign folder (resumable; testbed report reads it)."
    ),
    records: Path | None = typer.Option(
        None, help="Write every episode's record: .csv, .json or .parquet (needs pyarrow)."
    ),
    trace: Path | None = typer.Option(
        None, help="Folder for one event-trace JSON per episode (replayed with its seeds)."
    ),
) -> None:
    """Evaluate one policy on one team, under an optional fault file, with 95 % intervals."""
    import shutil
    import tempfile

    from testbed.campaign.schema import CampaignError
    from testbed.campaign.store import Store
    from testbed.cli.campaign import (
        check_executor_option,
        check_format,
        print_table,
        run_with_progress,
        unwritable,
    )
    from testbed.evaluation import (
        RECORD_FORMATS,
        evaluation_spec,
        policy_table,
        summary,
        write_records,
        write_traces,
    )

    world = _scenario(team, task_size, horizon, scenario_name, paper=(20, 400))
    task_size, horizon = world.task_size, world.horizon
    check_executor_option(executor)
    check_format(fmt)
    for option, given in (("--address", address), ("--worker-timeout", worker_timeout)):
        if given is not None and executor != "dask":
            raise fail(f"{option}: a Dask setting, for --executor dask (got {executor})")
    if records is not None:
        if records.suffix not in RECORD_FORMATS:
            raise fail(f"--records: {records}: the format is .csv, .json or .parquet")
        _needs_pyarrow("--records", records)
    # the records are written last, by pandas, which makes no folder
    outputs = (("--out", out, True), ("--records", records, False), ("--trace", trace, True))
    for option, target, is_folder in outputs:
        made = option != "--records"
        problem = unwritable(target, folder=is_folder, parents=made) if target else None
        if problem:
            raise fail(f"{option}: {problem}")
    try:
        table = policy_table(policy, kind)
        spec = evaluation_spec(
            table,
            team,
            task_size,
            horizon,
            faults,
            episodes,
            seeds,
            executor,
            workers,
            scenario_name,
        )
    except CampaignError as err:
        raise fail(str(err)) from None
    if worker_timeout is not None:  # the spec is frozen; the timeout is no cell's identity
        dask = spec.executor.model_copy(update={"worker_timeout": worker_timeout})
        spec = spec.model_copy(update={"executor": dask})
    # with --format csv stdout carries the CSV alone: bars and notes go to stderr
    notes = console if fmt == "table" else output_console(stderr=True)
    folder = out if out is not None else Path(tempfile.mkdtemp(prefix="testbed-evaluate-"))
    command = ["testbed", "evaluate", policy, "--team", str(team), "--task-size", str(task_size)]
    command += ["--scenario", scenario_name] if scenario_name != DEFAULT_PRESET else []
    command += ["--horizon", str(horizon), "--episodes", str(episodes), "--seeds", str(seeds)]
    command += ["--faults", str(faults)] if faults is not None else []
    command += ["--out", str(folder)]
    try:
        run_with_progress(spec, folder, address=address, command=shlex.join(command), bars=notes)
        with Store(folder) as store:
            frame = store.episodes_frame()
        shown = summary(frame)
        rows = ([str(v) for v in row] for row in shown.itertuples(index=False))
        print_table(spec.description, [str(c) for c in shown.columns], rows, fmt)
        if records is not None:
            write_records(frame, records)
            notes.print(f"records: {records} ({len(frame)} episodes)")
        if trace is not None:
            notes.print(f"traces: {write_traces(spec, trace)} episodes in {trace}")
    finally:
        if out is None:
            shutil.rmtree(folder, ignore_errors=True)


@app.command()
def replay(
    folder: Path = typer.Argument(..., help="A campaign folder (or a testbed evaluate --out)."),
    cell: str | None = typer.Option(None, help="The cell's key (a unique prefix will do)."),
    policy: str | None = typer.Option(None, help="The first cell of this policy."),
    team: int | None = typer.Option(None, help="The first cell of this paper team."),
    episode: int = typer.Option(0, min=0, help="Episode of the cell."),
    out: Path = typer.Option(Path("replay.gif"), help="Animation file: .gif, or .mp4 (ffmpeg)."),
    every: float = typer.Option(1.0, min=0.05, help="Time units between frames."),
    fps: int = typer.Option(8, min=1, max=60, help="Frames per second."),
) -> None:
    """Re-run one stored episode from its seeds and render it: robots, boxes, lifts,
    crashes and delivered messages, one frame every ``--every`` time units."""
    from reports.animation import animate, can_write
    from testbed.campaign.replay import replay_runtime
    from testbed.campaign.schema import CampaignError
    from testbed.campaign.store import Store
    from testbed.cli.campaign import require_store

    require_store(folder)
    problem = can_write(out) or unwritable(out, folder=False)
    if problem:
        raise fail(f"--out: {problem}")
    with Store.open(folder) as store:
        rows, stored = store.cell_listing(), store.episode_counts()

    def team_of(key: str, params: str) -> object:
        try:
            return json.loads(params).get("team")
        except (ValueError, AttributeError):  # not JSON, or not an object
            raise fail(
                f"{folder}: the store's cell {key[:12]} has params that are not JSON"
            ) from None

    picked = [
        (key, name)
        for key, name, params in rows
        if (cell is None or key.startswith(cell))
        and (policy is None or name == policy)
        and (team is None or team_of(key, params) == team)
    ]
    if not picked:
        raise fail(f"{folder}: no cell matches the --cell, --policy and --team given")
    if cell is not None and len({k for k, _ in picked}) > 1:
        raise fail(f"--cell: {cell!r} matches {len(picked)} cells; give more of the key")
    key, name = picked[0]
    if episode >= stored.get(key, 0):
        raise fail(f"--episode: cell {key[:12]} has {stored.get(key, 0)} stored episodes")
    try:
        runtime, record = replay_runtime(folder, key, episode, trace=True, snapshot_every=every)
    except CampaignError as err:
        raise fail(str(err)) from None
    assert runtime.trace is not None
    status = f"completed at {record.completion_time:.1f}" if record.completed else "censored"
    title = f"{name}, cell {key[:8]}, episode {episode}: {status}"
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    columns = ("drawing frames", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("frames", total=len(runtime.snapshots))
        animate(
            runtime.snapshots,
            runtime.trace.events,
            runtime.scenario,
            out,
            fps,
            title,
            on_frame=lambda done, _: progress.update(task, completed=done),
        )
    console.print(f"wrote {out} ({len(runtime.snapshots)} frames): {title}")


def _train_config(kind: str, **fields: object) -> TrainConfig:
    """The ``kind``'s validated TrainConfig (``default_config``); a bad value becomes a
    one-line ValueError naming the field."""
    from pydantic import ValidationError

    from policies.train.config import default_config
    from testbed.world.errors import one_line

    try:
        return default_config(kind, fields)
    except ValidationError as err:
        raise ValueError(one_line(err)) from None


def _register_subcommands() -> None:
    from testbed.cli.campaign import app as campaign_app
    from testbed.cli.search import break_command

    app.add_typer(campaign_app, name="campaign")
    app.command(name="break")(break_command)


_register_subcommands()


_TRAIN = TrainConfig()  # the CLI's training defaults are the library's


@app.command()
def train(
    kind: str = typer.Option("dqn", help="Policy kind: dqn or cedqn."),
    team: int = typer.Option(1, help="Paper team (1..4)."),
    scenario_name: str = SCENARIO,
    task_size: int | None = typer.Option(None, min=1, help="Boxes to lift (K) [paper: 20]."),
    horizon: int | None = typer.Option(
        None, min=1, help="Steps before an episode is censored [paper: 500]."
    ),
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
    from_scratch: bool = typer.Option(
        False,
        "--from-scratch",
        help="CE-DQN: train from scratch instead of warm-starting from the DQN of the same "
        "config and seed (the default: DQN's budget, then half of it on with messages).",
    ),
    warm_steps: int | None = typer.Option(
        None,
        min=1,
        help="Train the DQN of the same config and seed first, then this many transitions "
        "on (CE-DQN with messages; DQN as it is, the equal-budget control) "
        "[CE-DQN's default: half of --steps].",
    ),
    warm_lr: float | None = typer.Option(
        None,
        help="The second phase's learning rate (with --warm-steps) [default: the first phase's].",
    ),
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
    message_frame: str | None = typer.Option(
        None,
        help="CE-DQN: how Q reads reported cells, absolute or receiver (offsets from its own "
        f"cell) [default: {_TRAIN.message_frame}].",
    ),
    message_model: str | None = typer.Option(
        None,
        help="CE-DQN: message ages in training, arrival, legacy or async (clocks out of "
        f"phase, as in the asynchronous runtime) [default: {_TRAIN.message_model}].",
    ),
    seed: int = SEED,
    out: str = typer.Option("runs/policy", help="Checkpoint stem (.safetensors/.json)."),
    curve: str | None = typer.Option(None, help="Learning curve file (.csv, .csv.gz or .parquet)."),
) -> None:
    """Train DQN or CE-DQN on the batched world; save a checkpoint and the learning curve."""
    from policies.checkpoint import save
    from policies.train.loop import KINDS
    from policies.train.loop import train as run_training
    from testbed.world.perf import tune_allocator

    if kind not in KINDS:
        raise fail(f"--kind: must be one of {', '.join(KINDS)}, got {kind!r}")
    scenario = _scenario(team, task_size, horizon, scenario_name)
    try:
        given: dict[str, object] = {
            "total_steps": steps,
            "total_episodes": episodes,
            "memory": memory,
            "team_reward": team_reward,
            "message_cost": message_cost,
            "message_frame": message_frame,
            "message_model": message_model,
        }
        if from_scratch and warm_steps is not None:
            raise ValueError("--from-scratch and --warm-steps: give one or the other")
        if warm_lr is not None and warm_steps is None:
            raise ValueError("--warm-lr: needs --warm-steps (the second phase it sets)")
        if from_scratch:
            given["warm_start"] = False
        elif warm_steps is not None:
            given["warm_start"] = {"steps": warm_steps, "lr": warm_lr}
        config = _train_config(
            kind,
            profile=profile,
            **{k: v for k, v in given.items() if v is not None},
            n_worlds=worlds,
            shared=shared,
            message_dropout=message_dropout,
            robot_dropout=robot_dropout,
            eval_epsilon=eval_epsilon,
        )
    except ValueError as err:
        raise fail(f"training config: {err}") from None
    stem = Path(out).with_suffix("") if Path(out).suffix in (".safetensors", ".json") else Path(out)
    curve_path = Path(curve or f"{stem}.curve.csv")
    if not curve_path.name.endswith((".csv", ".csv.gz", ".parquet")):
        raise fail(f"--curve: {curve_path}: the format is .csv, .csv.gz or .parquet")
    _needs_pyarrow("--curve", curve_path)
    if os.path.isdir(stem):  # not Path.is_dir: it raises on a name too long
        raise fail(f"--out: {stem} is a folder; give a checkpoint stem such as {stem / 'policy'}")
    # refuse before training, not after
    for option, target in (
        ("--out", stem.with_suffix(".safetensors")),
        ("--out", stem.with_suffix(".json")),
        ("--curve", curve_path),
    ):
        problem = unwritable(target, folder=False)
        if problem:
            raise fail(f"{option}: {problem}")
    tune_allocator()
    result = run_training(kind, scenario, config, seed)
    # the checkpoint first: whatever happens to the curve, the trained policy is kept
    path = save(out, result.policy, scenario, config, result.summary, seed)
    from policies.train.curves import write_curve

    write_curve(result.curve, curve_path)
    s = result.summary
    console.print(
        f"{kind} team {team}: {int(s['episodes'])} episodes in {s['wall_time_s']:.0f} s; "
        f"final success {s.get('final_success', float('nan')):.0%}; saved {path}"
    )


if __name__ == "__main__":
    app()

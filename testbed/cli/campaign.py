"""``testbed campaign ...``: plan, run, status and export of campaigns.

User errors (bad TOML, unknown field, wrong type, out-of-range value, missing
checkpoint, a folder holding another campaign) end with exit code 2 and one
line naming the problem, never a traceback.
"""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import sys
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.table import Table

from testbed.campaign.load import load_campaign
from testbed.campaign.schema import CampaignError, CampaignSpec
from testbed.campaign.store import STORE_NAME, Store
from testbed.campaign.sweep import expand
from testbed.world.protocol import PolicyError

if TYPE_CHECKING:
    from rich.progress import TaskID

    from testbed.campaign.run import RunSummary

app = typer.Typer(
    rich_markup_mode=None,
    help="Plan, run, inspect and export robustness campaigns.",
    no_args_is_help=True,
)


def output_console(stderr: bool = False) -> Console:
    """A console for the CLI's output: the terminal's width on a terminal (80 columns when
    it says fewer than 20, as ``COLUMNS=0`` does, where rich would print nothing); piped
    or redirected, wide enough that tables print whole (no 80-column cut, no "…")."""
    stream = sys.stderr if stderr else sys.stdout
    if not stream.isatty():
        return Console(stderr=stderr, width=10_000)
    console = Console(stderr=stderr)
    if console.width < 20:
        console.width = 80
    return console


console = output_console()


def unwritable(target: Path, *, folder: bool, parents: bool = True) -> str | None:
    """Why ``target`` (a file, or a ``folder``) could not be written there, or None: every
    command checks its outputs with it before writing anything. ``parents``: the command
    makes the missing folders on the way (else a missing one is the reason).

    Checked by making a nameless temporary file in the nearest existing folder, so it
    holds for root too (who ignores permission bits but not read-only or virtual file
    systems) and leaves nothing behind; a name, or the whole path, longer than that file
    system allows is refused too.
    """
    # os.path's tests, not Path's: a name too long makes Path.exists raise
    if os.path.exists(target) and folder != os.path.isdir(target):
        return f"{target} is a file, not a folder" if folder else f"{target} is a folder"
    parent = target if folder and os.path.isdir(target) else target.parent
    while not os.path.exists(parent):
        parent = parent.parent
    if not os.path.isdir(parent):
        return f"{parent} is a file, not a folder"
    if not parents and parent not in (target, target.parent):
        return f"{target.parent}: no such folder"
    too_long = _too_long(target, parent)
    if too_long:
        return too_long
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as err:
        return f"{parent} is not writable ({err.strerror})"
    return None


def _too_long(target: Path, existing: Path) -> str | None:
    """Why ``target``'s names below the folder ``existing`` (or its whole path) are longer
    than the file system there allows, or None."""

    def limit(name: str, default: int) -> int:
        try:
            return os.pathconf(existing, name)
        except (OSError, ValueError):
            return default

    longest = limit("PC_NAME_MAX", 255)
    for name in target.parts[len(existing.parts) :]:
        if len(os.fsencode(name)) > longest:
            return f"{target}: a name of {len(os.fsencode(name))} bytes, over the {longest} allowed"
    path = len(os.fsencode(os.path.abspath(target)))
    if path >= limit("PC_PATH_MAX", 4096):
        return f"{target}: a path of {path} bytes, too long for the file system"
    return None


def interrupted(out: Path, unit: str) -> typer.Exit:
    """Ctrl-C or SIGTERM: one line saying what is kept, exit code 130."""
    error_line(f"interrupted; every finished {unit} is stored in {out}: rerun resumes")
    return typer.Exit(130)


def check_executor_option(executor: str | None) -> None:
    """Exit 2 with one line unless ``--executor`` is unset or one the runner knows."""
    if executor is not None and executor not in ("serial", "process", "dask"):
        raise fail(f"--executor: must be serial, process or dask, got {executor!r}")


FORMATS = ("table", "csv")  # how evaluate and campaign status print their table


def check_format(fmt: str) -> None:
    """Exit 2 with one line unless ``--format`` is one the tables print as."""
    if fmt not in FORMATS:
        raise fail(f"--format: must be table or csv, got {fmt!r}")


def print_table(
    title: str, columns: Sequence[str], rows: Iterable[Sequence[str]], fmt: str = "table"
) -> None:
    """The rows under their column headers on stdout: a rich table, or with ``fmt`` "csv"
    the same cells as CSV (one header row, no title) for a script or a spreadsheet."""
    if fmt == "csv":
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows(rows)
        sys.stdout.flush()
        return
    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*row)
    console.print(table)


def fail(message: str) -> typer.Exit:
    """The CLI's exit for a user error: ``error: message`` on stderr, exit code 2."""
    error_line(message)
    return typer.Exit(2)


def error_line(message: str) -> None:
    """``error: message`` on stderr as one plain line, written as it is: no markup (the
    messages name TOML tables such as [runtime.network], which rich would eat) and no
    console, whose terminal settings (``COLUMNS=0``) could silence it."""
    sys.stderr.write(f"error: {' '.join(message.splitlines())}\n")
    sys.stderr.flush()


@app.command()
def plan(file: Path = typer.Argument(..., help="Campaign TOML file.")) -> None:
    """Print the expanded cells of a campaign and their count, running nothing (imported
    policies' modules are located, not imported)."""
    try:
        spec = load_campaign(file, import_targets=False)
    except CampaignError as err:
        raise fail(str(err)) from None
    cells = expand(spec)
    table = Table(title=f"{spec.name}: {len(cells)} cells x {spec.episodes} episodes")
    for column in ("key", "policy", "seed", "params"):
        table.add_column(column)
    for cell in cells[:200]:
        table.add_row(cell.key, cell.policy.name, str(cell.seed), json.dumps(cell.params))
    console.print(table)
    if len(cells) > 200:
        console.print(f"... and {len(cells) - 200} more cells")
    console.print(f"{len(cells)} cells, {len(cells) * spec.episodes} episodes")


@app.command()
def run(
    file: Path = typer.Argument(..., help="Campaign TOML file."),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Output folder (created; resumed if it exists)."
    ),
    executor: str = typer.Option(
        None, help="serial, process or dask (default: the file's executor)."
    ),
    workers: int = typer.Option(
        None, min=1, help="Worker processes (default: the file's, else all cores)."
    ),
    address: str = typer.Option(
        None, help="Dask scheduler address (default: start a local cluster)."
    ),
    extend: bool = typer.Option(
        False, help="Allow adding this file's cells to a folder made by another file."
    ),
) -> None:
    """Run a campaign into a folder; a rerun runs only what is missing."""
    from testbed.world.perf import tune_allocator

    tune_allocator()
    try:
        spec = load_campaign(file)
    except CampaignError as err:
        raise fail(str(err)) from None
    check_executor_option(executor)
    problem = unwritable(out, folder=True)
    if problem:
        raise fail(f"--out: {problem}")
    command = shlex.join(
        ["testbed", "campaign", "run", str(file), "--out", str(out)]
        + (["--extend"] if extend else [])
    )
    summary = run_with_progress(spec, out, executor, workers, address, extend, command)
    console.print(
        f"{spec.name}: {summary.ran} cells run, {summary.skipped} already done, "
        f"{summary.episodes} episodes in {summary.seconds:.1f} s "
        f"({summary.episodes_per_second:.1f} episodes/s; the last policy trained at "
        f"{summary.training_seconds:.1f} s; workers busy {summary.training_busy:.0f} s training, "
        f"{summary.episodes_busy:.0f} s playing, idle {summary.idle_share:.0%} of their time)"
    )
    _print_status(out)


def run_with_progress(
    spec: CampaignSpec,
    out: Path,
    executor: str | None = None,
    workers: int | None = None,
    address: str | None = None,
    extend: bool = False,
    command: str | None = None,
    bars: Console | None = None,
) -> RunSummary:
    """``run_campaign`` with progress bars (training, then episodes with their rate) on
    ``bars`` (default: stdout; stderr when stdout carries CSV), user errors as one line
    with exit 2, and Ctrl-C / SIGTERM as a clean stop that says how to resume."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from testbed.campaign.run import run_campaign

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=bars or console, transient=False) as progress:
        tasks: dict[str, TaskID] = {}

        def on_phase(phase: str, count: int) -> None:
            if phase == "training":
                tasks["train"] = progress.add_task("training policies", total=count, rate="")
            elif phase == "trained":
                progress.advance(tasks["train"])
            elif phase == "episodes":
                tasks["episodes"] = progress.add_task("episodes", total=count, rate="")

        def on_progress(new: int, total: int) -> None:
            task = progress.tasks[tasks["episodes"]]
            elapsed = task.elapsed or 0.0
            rate = f"{total / elapsed:.1f} ep/s" if elapsed > 0 else ""
            progress.update(tasks["episodes"], advance=new, rate=rate)

        previous = signal.signal(signal.SIGTERM, sigterm_as_interrupt)
        try:
            summary = run_campaign(
                spec,
                out,
                executor,
                workers,
                address,
                extend,
                on_progress=on_progress,
                on_phase=on_phase,
                command=command,
            )
        except (CampaignError, PolicyError) as err:
            raise fail(str(err)) from None
        except FileNotFoundError as err:
            raise fail(f"missing file: {err.filename}") from None
        except KeyboardInterrupt:
            progress.stop()
            raise interrupted(out, "cell") from None
        finally:
            signal.signal(signal.SIGTERM, previous)
    return summary


def sigterm_as_interrupt(signum: int, frame: object) -> None:
    """SIGTERM as Ctrl-C: the run stops its workers and exits with one line."""
    raise KeyboardInterrupt


def require_store(folder: Path) -> None:
    """Exit 2 with one line unless ``folder`` holds a readable campaign store of this
    schema version."""
    _open(folder).close()


def _open(folder: Path) -> Store:
    """The folder's store, opened and every cell checked against its digest; exit 2 with
    one line otherwise."""
    try:
        store = Store.open(folder)
    except CampaignError as err:
        raise fail(str(err)) from None
    try:
        store.check_cells()
    except CampaignError as err:
        store.close()
        raise fail(str(err)) from None
    return store


def _print_status(folder: Path, fmt: str = "table") -> None:
    """The folder's cell and episode counts, then a per-policy table; with ``fmt`` "csv"
    the table alone on stdout (the counts go to stderr, so stdout parses as CSV)."""
    with _open(folder) as store:
        counts = store.counts()
        frame = store.episodes_frame()
    (console if fmt == "table" else output_console(stderr=True)).print(
        f"cells: {counts.get('done', 0)} done, {counts.get('pending', 0)} pending; "
        f"episodes: {counts['episodes']}"
    )
    if frame.empty and fmt == "table":
        return
    rows = []
    for policy, group in frame.groupby("policy", sort=False):
        done = group[group["completed"]]
        mean = f"{done['completion_time'].mean():.1f}" if len(done) else "-"
        rows.append(
            (
                str(policy),
                str(len(group)),
                f"{group['completed'].mean():.0%}",
                str(int(group["censored"].sum())),
                mean,
            )
        )
    columns = ("policy", "episodes", "success", "censored", "mean completion (completed only)")
    print_table("by policy", columns, rows, fmt)


@app.command()
def status(
    folder: Path = typer.Argument(..., help="Campaign output folder."),
    fmt: str = typer.Option(
        "table", "--format", help="table, or csv: the per-policy table as CSV on stdout."
    ),
) -> None:
    """Show how much of a campaign is done, with a per-policy summary."""
    check_format(fmt)
    _print_status(folder, fmt)


@app.command()
def upgrade(folder: Path = typer.Argument(..., help="Campaign output folder.")) -> None:
    """Bring a campaign folder written by an earlier testbed to this one's layout, nothing
    recomputed: a store of schema version 2 or 3 is rewritten (the same rows,
    configurations stored once per part with a digest per cell, episodes under their
    cell's integer id) and plain-CSV learning curves are compressed."""
    from testbed.campaign.policies import lighten_curves
    from testbed.campaign.store import upgrade_store

    try:
        cells = upgrade_store(folder)
        with Store(folder, create=False) as store:
            curves = lighten_curves(store)
    except CampaignError as err:
        raise fail(str(err)) from None
    done = f"{cells} cells rewritten" if cells is not None else "store already current"
    console.print(f"upgraded {folder / STORE_NAME}: {done}, {curves} learning curves compressed")


@app.command()
def export(
    folder: Path = typer.Argument(..., help="Campaign output folder."),
    fmt: str = typer.Option("csv", "--format", help="csv or parquet."),
    out: Path = typer.Option(None, help="Output file (default: FOLDER/episodes.<format>)."),
) -> None:
    """Export every episode row (with its cell's policy, seed and swept values)."""
    if fmt not in ("csv", "parquet"):
        raise fail(f"--format: must be csv or parquet, got {fmt!r}")
    with _open(folder) as store:
        frame = store.episodes_frame()
    target = out or folder / f"episodes.{fmt}"
    problem = unwritable(target, folder=False, parents=False) or _a_campaign_file(target, folder)
    if problem:
        raise fail(f"--out: {problem}")
    if fmt == "csv":
        frame.to_csv(target, index=False)
    else:
        try:
            frame.to_parquet(target, index=False)
        except ImportError:
            raise fail("--format parquet needs pyarrow (pip install pyarrow)") from None
    console.print(f"wrote {len(frame)} episodes to {target}")


EXPORTS = ("episodes.csv", "episodes.parquet")  # export's own files in a campaign folder


def _a_campaign_file(target: Path, folder: Path) -> str | None:
    """Why an export must not write ``target``, one of the campaign ``folder``'s own files
    (its store, report, replays, trained policies: any file already there but a previous
    export), or None."""
    where, home = target.resolve(), folder.resolve()
    if home not in where.parents or (where.parent == home and where.name in EXPORTS):
        return None
    if where.exists() or where.name.startswith(STORE_NAME):
        return f"{target} is a file of the campaign folder {folder}; export to another file"
    return None

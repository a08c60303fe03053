"""The CLI follows the conventions a new user expects.

* Every help text (each command's docstring, each option's and argument's help) reaches
  ``--help`` as written: Rich markup swallowed ``[runtime]``, ``[break]`` and
  ``[default: ...]``.
* ``testbed --version`` prints the package's version.
* ``evaluate --address`` reaches a Dask scheduler as ``campaign run --address`` does, and
  an unreachable one fails in one line within ``--worker-timeout``.
* Piped, tables print whole (no 80-column cut, no "…"), and ``--format csv`` prints
  ``evaluate``'s and ``campaign status``'s tables as CSV on stdout.
"""

from __future__ import annotations

import csv
import io
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from testbed.cli.main import app

ROOT = Path(__file__).parents[2]
# a name far wider than the 80 columns a piped table was once cut to
# (the longest a policy's name may be)
LONG = ("PPOPolicyWithARatherLongDescriptiveName_" * 2)[:64]


def _commands(command: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """Every command of the tree under ``command`` with its argv path, groups included."""
    yield path, command
    # typer >= 0.20 vendors click: a group is what has subcommands, not a click.Group
    for name, sub in getattr(command, "commands", {}).items():
        if not sub.hidden:
            yield from _commands(sub, (*path, name))


def _flat(text: str) -> str:
    """``text`` with its layout gone: box drawing (a rich panel's borders) removed, runs of
    whitespace made one space, and a word wrapped at its hyphen (``--warm-\\n steps``)
    joined again."""
    text = re.sub("[\u2500-\u257f]", " ", text)
    return re.sub(r"(?<=\w-) (?=\w)", "", " ".join(text.split()))


COMMANDS = list(_commands(typer.main.get_command(app)))


@pytest.mark.parametrize(
    "path,command", COMMANDS, ids=[" ".join(p) or "testbed" for p, _ in COMMANDS]
)
def test_every_help_text_is_printed_as_written(path: tuple[str, ...], command: Any) -> None:
    """``testbed ... --help`` holds the command's docstring and every option's and
    argument's help word for word, square brackets included (``[runtime.network]``,
    ``[break]``, ``[default: 200,000]``), whatever the wrapping."""
    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=100)
    assert result.exit_code == 0, result.output
    shown = _flat(result.output)
    declared = [(command.help or "").split("\f")[0]]
    declared += [getattr(p, "help", None) or "" for p in command.params if not p.hidden]
    missing = [_flat(text) for text in declared if _flat(text) not in shown]
    assert not missing, f"not in `{' '.join(('testbed', *path))} --help`: {missing}"


def test_version_prints_the_package_version() -> None:
    import testbed

    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"testbed {testbed.__version__}"


def _cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """``python -m testbed.cli.main argv`` with stdout piped (not a terminal); ``tests`` and
    the folder of ``long_names.py`` importable."""
    path = os.pathsep.join([str(ROOT), os.environ.get("TESTBED_TEST_PATH", "")])
    env = {**os.environ, "PYTHONPATH": path, "PYTHONHASHSEED": "0"}
    return subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def test_evaluate_on_an_unreachable_scheduler_fails_in_one_line_within_the_timeout() -> None:
    """``evaluate --executor dask --address`` goes to that scheduler (``Executor.choose``,
    as ``campaign run --address``); nothing listens there, so after ``--worker-timeout``
    seconds one line names the address, exit 2."""
    pytest.importorskip("distributed")
    start = time.monotonic()
    argv = ["evaluate", "greedy", "--task-size", "4", "--horizon", "60", "--episodes", "1"]
    result = _cli(
        *argv, "--executor", "dask", "--address", "tcp://127.0.0.1:1", "--worker-timeout", "3"
    )
    assert result.returncode == 2, result.stderr
    assert time.monotonic() - start < 60
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1 within 3 s" in lines[0]


def test_worker_timeout_is_for_dask_only() -> None:
    result = CliRunner().invoke(app, ["evaluate", "greedy", "--worker-timeout", "3"])
    assert result.exit_code == 2
    assert result.stderr.strip().startswith("error: --worker-timeout:")


@pytest.fixture(scope="module")
def long_named(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """An import target whose name (the tables' policy column) is 64 characters long,
    the most a policy name may be."""
    folder = tmp_path_factory.mktemp("long")
    (folder / "long_names.py").write_text(
        f"from tests.support.counting_policy import Counting as {LONG}\n", encoding="utf-8"
    )
    os.environ["TESTBED_TEST_PATH"] = str(folder)
    yield f"long_names:{LONG}"
    del os.environ["TESTBED_TEST_PATH"]


@pytest.fixture(scope="module")
def evaluated(long_named: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """An evaluation of the long-named policy kept in a folder, and its piped stdout."""
    out = tmp_path_factory.mktemp("evaluated") / "ev"
    argv = ["--task-size", "4", "--horizon", "60", "--episodes", "2", "--seeds", "2"]
    done = _cli("evaluate", long_named, *argv, "--executor", "serial", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out, done.stdout


def test_piped_tables_print_whole(evaluated: tuple[Path, str]) -> None:
    """Piped, ``evaluate``'s and ``campaign status``'s tables keep a 64-character policy
    name and every header whole ("PPOPoli…" was a table cut to 80 columns)."""
    out, shown = evaluated
    status = _cli("campaign", "status", str(out))
    assert status.returncode == 0, status.stderr
    for text, header in ((shown, "completion (restricted mean)"), (status.stdout, "censored")):
        assert "…" not in text
        assert LONG in text and header in text


def _rows(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def test_evaluate_prints_its_table_as_csv(evaluated: tuple[Path, str], long_named: str) -> None:
    """``evaluate --format csv``: stdout is the summary table as CSV, a header row and one
    row per policy, the values the table shows (the rerun reads the kept folder)."""
    from testbed.campaign.store import Store
    from testbed.evaluation import summary

    out, shown = evaluated
    argv = ["--task-size", "4", "--horizon", "60", "--episodes", "2", "--seeds", "2"]
    done = _cli(
        "evaluate", long_named, *argv, "--executor", "serial", "--out", str(out), "--format", "csv"
    )
    assert done.returncode == 0, done.stderr
    with Store(out, create=False) as store:
        table = summary(store.episodes_frame())
    rows = _rows(done.stdout)
    assert rows[0] == [str(c) for c in table.columns]
    assert rows[1:] == [[str(v) for v in row] for row in table.itertuples(index=False)]
    assert rows[1][0] == LONG and rows[1][1] == "4"
    for value in rows[1]:
        assert value in shown  # the same cells as the table


def test_campaign_status_prints_its_table_as_csv(evaluated: tuple[Path, str]) -> None:
    """``campaign status --format csv``: stdout is the per-policy table as CSV (the counts
    line on stderr); a bad format is refused in one line."""
    out, _ = evaluated
    done = _cli("campaign", "status", str(out), "--format", "csv")
    assert done.returncode == 0, done.stderr
    table = _cli("campaign", "status", str(out)).stdout
    rows = _rows(done.stdout)
    assert rows[0] == [
        "policy",
        "episodes",
        "success",
        "censored",
        "mean completion (completed only)",
    ]
    assert len(rows) == 2 and rows[1][:2] == [LONG, "4"]
    for value in rows[1]:
        assert value in table
    assert "cells: 2 done, 0 pending; episodes: 4" in done.stderr
    refused = CliRunner().invoke(app, ["campaign", "status", str(out), "--format", "xml"])
    assert refused.exit_code == 2 and refused.stderr.strip().startswith("error: --format:")

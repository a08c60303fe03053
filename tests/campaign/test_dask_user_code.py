"""A campaign with the user's own policy module on a real Dask cluster.

The scheduler and the worker are separate ``dask`` processes started in a folder of
their own, with the testbed importable (as if installed) but not the user's code: a
preload hides the user's folder from the worker's imports, as on another machine. The
user's campaign file sits in another folder beside a module file and a package of its
own, and the run starts from a third folder. The worker can only import the policies
because the run ships them; the rows must equal a serial run's. A module that imports
on the coordinator but fails on the workers ends in one line, exit 2.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from tests.campaign.test_interrupts_and_clusters import _dask, _wait_for
from tests.campaign.test_resume_and_executors import rows
from tests.support.toml_writer import dumps

ROOT = Path(__file__).parents[2]
ENV = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONPATH": str(ROOT)}

MODULE = '''
def act(obs):
    """One observation to one action: up, or lift where a box is in the window's centre."""
    return 5 if obs[len(obs) // 2] > 0 else 1
'''

PACKAGE_INIT = ""
PACKAGE_MODULE = """
import os
from .helpers import LIFT

if os.environ.get("ON_WORKER") == "refuse":
    raise RuntimeError("this module will not import on the workers")

def act(obs):
    return LIFT
"""
PACKAGE_HELPERS = "LIFT = 5\n"

# A worker preload: no module is found under HIDDEN_FOLDER, as if that folder were on
# another machine (what the campaign ships is found where the worker keeps it).
HIDE = """
import importlib.machinery
import os
import sys

HIDDEN = os.environ["HIDDEN_FOLDER"]


def _hidden(spec):
    places = [spec.origin or "", *(spec.submodule_search_locations or [])]
    return any(str(p).startswith(HIDDEN) for p in places)


class Elsewhere:
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        found = importlib.machinery.PathFinder.find_spec(name, path, target)
        if found is None or not _hidden(found):
            return None  # not the user's folder: the usual finders decide
        search = [p for p in (path or sys.path) if not str(p).startswith(HIDDEN)]
        shipped = importlib.machinery.PathFinder.find_spec(name, search, target)
        if shipped is None:
            raise ModuleNotFoundError(f"No module named {name!r} (on this worker)")
        return shipped


sys.meta_path.insert(0, Elsewhere)
"""


@pytest.fixture
def cluster(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[str]:
    """A scheduler and one worker, run from a folder without the user's code."""
    pytest.importorskip("distributed")
    where = tmp_path / "cluster"
    where.mkdir()
    info = where / "scheduler.json"
    (where / "hide_user_code.py").write_text(HIDE)
    user = tmp_path / "user"
    env = {**ENV, "ON_WORKER": getattr(request, "param", ""), "HIDDEN_FOLDER": str(user)}
    logs = [open(where / n, "wb") for n in ("scheduler.log", "worker.log")]  # noqa: SIM115
    scheduler = subprocess.Popen(
        [
            _dask("scheduler"),
            "scheduler",
            "--scheduler-file",
            str(info),
            "--port",
            "0",
            "--no-dashboard",
            "--no-show",
        ],
        cwd=where,
        env=env,
        stdout=logs[0],
        stderr=subprocess.STDOUT,
    )
    procs = [scheduler]
    try:
        _wait_for(lambda: info.exists() and "address" in info.read_text(), 60, "the scheduler")
        worker = subprocess.Popen(
            [
                _dask("worker"),
                "worker",
                "--scheduler-file",
                str(info),
                "--nworkers",
                "1",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--no-nanny",
                "--preload",
                str(where / "hide_user_code.py"),
            ],
            cwd=where,
            env=env,
            stdout=logs[1],
            stderr=subprocess.STDOUT,
        )
        procs.append(worker)
        yield json.loads(info.read_text())["address"]
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
        for log in logs:
            log.close()


def _user_folder(tmp_path: Path) -> Path:
    """The user's folder: a campaign file, a module file and a package beside it."""
    user = tmp_path / "user"
    (user / "mypolicies").mkdir(parents=True)
    (user / "mover.py").write_text(textwrap.dedent(MODULE))
    (user / "mypolicies" / "__init__.py").write_text(PACKAGE_INIT)
    (user / "mypolicies" / "lifter.py").write_text(textwrap.dedent(PACKAGE_MODULE))
    (user / "mypolicies" / "helpers.py").write_text(PACKAGE_HELPERS)
    campaign = {
        "name": "user_code",
        "seeds": [0, 1],
        "episodes": 2,
        "scenario": {"task_size": 3, "horizon": 30},
        "sweep": {"team": [1]},
        "policies": [
            {"name": "mover", "kind": "import", "target": "mover:act"},
            {"name": "lifter", "kind": "import", "target": "mypolicies.lifter:act"},
        ],
        "executor": {"kind": "dask", "worker_timeout": 60.0},
    }
    (user / "campaign.toml").write_text(dumps(campaign))
    return user


def _run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    return subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", "campaign", "run", *args],
        cwd=elsewhere,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=240,
    )


def test_the_users_modules_reach_real_workers(cluster: str, tmp_path: Path) -> None:
    user = _user_folder(tmp_path)
    serial = _run(
        tmp_path,
        str(user / "campaign.toml"),
        "--out",
        str(tmp_path / "serial"),
        "--executor",
        "serial",
    )
    assert serial.returncode == 0, serial.stderr
    done = _run(
        tmp_path, str(user / "campaign.toml"), "--out", str(tmp_path / "dask"), "--address", cluster
    )
    assert done.returncode == 0, done.stderr
    pd.testing.assert_frame_equal(rows(tmp_path / "dask"), rows(tmp_path / "serial"))
    assert set(rows(tmp_path / "dask")["policy"]) == {"mover", "lifter"}


@pytest.mark.parametrize("cluster", ["refuse"], indirect=True)
def test_a_module_the_workers_cannot_import_is_one_line(cluster: str, tmp_path: Path) -> None:
    user = _user_folder(tmp_path)
    failed = _run(
        tmp_path, str(user / "campaign.toml"), "--out", str(tmp_path / "dask"), "--address", cluster
    )
    assert failed.returncode == 2, failed.stderr
    lines = failed.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "policies.lifter" in lines[0] and "will not import on the workers" in lines[0]


def test_evaluate_runs_on_a_given_cluster(cluster: str, tmp_path: Path) -> None:
    """``testbed evaluate --executor dask --address`` plays its episodes on that
    scheduler's workers, the same episodes as serially; ``--address`` without the Dask
    executor is refused in one line."""

    def evaluate(*extra: str) -> subprocess.CompletedProcess[str]:
        out = tmp_path / extra[1]
        return subprocess.run(
            [
                sys.executable, "-m", "testbed.cli.main", "evaluate", "greedy", "--team", "1",
                "--task-size", "2", "--horizon", "30", "--episodes", "3", "--out", str(out),
                *extra,
            ],
            capture_output=True, text=True, env=ENV,
        )  # fmt: skip

    serial = evaluate("--executor", "serial")
    assert serial.returncode == 0, serial.stderr
    remote = evaluate("--executor", "dask", "--address", cluster)
    assert remote.returncode == 0, remote.stderr
    pd.testing.assert_frame_equal(rows(tmp_path / "dask"), rows(tmp_path / "serial"))
    refused = evaluate("--executor", "process", "--address", cluster)
    assert refused.returncode == 2
    assert refused.stderr.strip().count("\n") == 0 and "--address" in refused.stderr

"""The bad-input corpus: malformed input to every subcommand ends with exit 2, one line on
stderr starting with ``error:``, no traceback, and nothing written.

Each case builds its inputs in a fresh folder, runs the command in-process (typer's
runner: milliseconds a case, the whole corpus in seconds), and checks:

* the exit code is 2 and the exception is the CLI's own exit (a traceback is a failure);
* stderr is exactly one line and says ``error: ...``; stdout holds no error;
* the folder's files are exactly what they were before (nothing created, changed or
  removed), so a refused command never leaves a half-made store or checkpoint behind.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import sqlite3
import tempfile
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from testbed.cli.main import app
from tests.support.toml_writer import dumps

ROOT = Path(__file__).parents[2]
SMOKE: dict[str, Any] = tomllib.loads((ROOT / "campaigns" / "smoke.toml").read_text())
runner = CliRunner()

Setup = Callable[[Path], list[str]]


@dataclass(frozen=True)
class Case:
    name: str
    setup: Setup
    # why the case still fails (a fix due in a file being rewritten by someone else): an
    # expected failure until then (not strict: it passes once that file is fixed, and the
    # mark is to be removed)
    xfail: str = ""


CASES: list[Case] = []


def case(name: str) -> Callable[[Setup], Setup]:
    def register(setup: Setup) -> Setup:
        CASES.append(Case(name, setup))
        return setup

    return register


def args(name: str, *argv: str) -> None:
    """A case whose argv needs no files (``{tmp}`` becomes the case's folder)."""
    CASES.append(Case(name, lambda tmp: [a.replace("{tmp}", str(tmp)) for a in argv]))


# ---------------------------------------------------------------- demo
for flag, values in {
    "--team": ["0", "5", "-1", "x", "1.5"],
    "--task-size": ["0", "-5", "10000000000"],
    "--horizon": ["0", "-1", "100000000000"],
    "--seed": ["-1", "18446744073709551616", "abc"],
}.items():
    for value in values:
        args(f"demo {flag} {value}", "demo", flag, value)
args("demo unknown option", "demo", "--no-such-option")
args("demo --policy unknown", "demo", "--policy", "ppo")
args("demo --policy unknown zoo name", "demo", "--policy", "zoo:dqn-team7")

# ---------------------------------------------------------------- train
for flag, values in {
    "--kind": ["foo", ""],
    "--team": ["0", "9"],
    "--task-size": ["0", "100000000"],
    "--horizon": ["0", "100000000000"],
    "--steps": ["0", "-5", "x"],
    "--episodes": ["0"],
    "--worlds": ["0", "1000000000"],
    "--message-dropout": ["2", "-0.1"],
    "--message-cost": ["-1", "nan"],
    "--robot-dropout": ["1.5"],
    "--memory": ["bogus"],
    "--team-reward": ["3"],
    "--eval-epsilon": ["-1"],
    "--profile": ["paper"],
    "--seed": ["-1", "1180591620717411303424"],
}.items():
    for value in values:
        args(f"train {flag} {value}", "train", flag, value, "--out", "{tmp}/pol")
args("train --curve with an unknown suffix", "train", "--out", "{tmp}/p", "--curve", "{tmp}/c.xls")


@case("train --out is a folder")
def _(tmp: Path) -> list[str]:
    (tmp / "here.safetensors").mkdir()
    return ["train", "--out", str(tmp / "here")]


@case("train --out below a file")
def _(tmp: Path) -> list[str]:
    (tmp / "file").write_text("x")
    return ["train", "--out", str(tmp / "file" / "pol")]


# an unwritable place even for root (CI runs as root, which ignores permission bits)
UNWRITABLE = "/proc/testbed-corpus"
args("train --out where nothing can be written", "train", "--out", f"{UNWRITABLE}/pol")
args("train --curve where nothing can be written", "train", "--curve", f"{UNWRITABLE}/c.csv")


@case("train --curve below a file")
def _(tmp: Path) -> list[str]:
    (tmp / "file").write_text("x")
    return ["train", "--out", str(tmp / "pol"), "--curve", str(tmp / "file" / "c.csv")]


# ---------------------------------------------------------------- damaged stores
def store_case(name: str, make: Callable[[Path], None]) -> None:
    """One damaged store, read by report, status and export."""
    for command in (["report"], ["campaign", "status"], ["campaign", "export"]):

        def setup(tmp: Path, make: Callable[[Path], None] = make, command: list[str] = command):
            folder = tmp / "camp"
            folder.mkdir()
            make(folder)
            return [*command, str(folder)]

        CASES.append(Case(f"{' '.join(command)}: {name}", setup))


store_case("no folder", lambda f: f.rmdir())
store_case("no store", lambda f: None)
store_case("zero-byte store", lambda f: (f / "results.sqlite").write_bytes(b""))
store_case("text file as store", lambda f: (f / "results.sqlite").write_text("hello\n" * 50))
store_case("random bytes as store", lambda f: (f / "results.sqlite").write_bytes(os.urandom(4096)))
store_case("store is a folder", lambda f: (f / "results.sqlite").mkdir())


def _foreign_sqlite(folder: Path) -> None:
    db = sqlite3.connect(folder / "results.sqlite")
    db.execute("CREATE TABLE people (name TEXT)")
    db.commit()
    db.close()


def _old_schema(folder: Path) -> None:
    db = sqlite3.connect(folder / "results.sqlite")
    db.execute("CREATE TABLE cells (key TEXT)")
    db.commit()
    db.close()


def _truncated(folder: Path) -> None:
    _foreign_sqlite(folder)
    data = (folder / "results.sqlite").read_bytes()
    (folder / "results.sqlite").write_bytes(data[:100] + os.urandom(len(data) - 100))


store_case("a foreign SQLite database", _foreign_sqlite)
store_case("a schema-1 store", _old_schema)
store_case("a damaged SQLite file", _truncated)


@case("campaign export --format bogus")
def _(tmp: Path) -> list[str]:
    return ["campaign", "export", str(tmp), "--format", "xlsx"]


# ---------------------------------------------------------------- campaign files
def campaign(data: dict[str, Any]) -> Setup:
    def setup(tmp: Path) -> list[str]:
        (tmp / "c.toml").write_text(dumps(data))
        return [str(tmp / "c.toml")]

    return setup


def variant(**changes: Any) -> dict[str, Any]:
    """The smoke campaign with top-level or dotted-path changes (a value None deletes)."""
    data = copy.deepcopy(SMOKE)
    for path, value in changes.items():
        keys = path.split("__")
        parent = data
        for key in keys[:-1]:
            parent = parent.setdefault(key, {})
        if value is None:
            parent.pop(keys[-1], None)
        else:
            parent[keys[-1]] = value
    return data


def campaign_case(name: str, data: dict[str, Any], commands: tuple[str, ...] = ("plan", "run")):
    for command in commands:

        def setup(tmp: Path, data: dict[str, Any] = data, command: str = command) -> list[str]:
            file = campaign(data)(tmp)
            extra = ["--out", str(tmp / "out")] if command == "run" else []
            return ["campaign", command, *file, *extra]

        CASES.append(Case(f"campaign {command}: {name}", setup))


def with_policy(**policy: Any) -> dict[str, Any]:
    data = copy.deepcopy(SMOKE)
    data["policies"] = [{"name": "p", **policy}]
    return data


def with_fault(**fault: Any) -> dict[str, Any]:
    data = copy.deepcopy(SMOKE)
    data["faults"] = [fault]
    return data


campaign_case("no name", variant(name=None))
campaign_case("empty name", variant(name=""))
campaign_case("no seeds", variant(seeds=None))
campaign_case("empty seeds", variant(seeds=[]))
campaign_case("negative seed", variant(seeds=[-1]))
campaign_case("seed beyond 64 bits", variant(seeds=[2**64]))
campaign_case("duplicate seeds", variant(seeds=[1, 1]))
campaign_case("zero episodes", variant(episodes=0))
campaign_case("a million episodes", variant(episodes=10**9))
campaign_case("unknown top-level key", variant(colour="red"))
campaign_case("scenario task_size 0", variant(scenario__task_size=0))
campaign_case("scenario horizon negative", variant(scenario__horizon=-3))
campaign_case("scenario unknown key", variant(scenario__gravity=9.8))
campaign_case("runtime jitter 1", variant(runtime__jitter=1.0))
campaign_case("runtime latency negative", variant(runtime__latency=-0.1))
campaign_case("runtime unknown key", variant(runtime__warp=2))
campaign_case("network delay kind bogus", variant(runtime__network__delay={"kind": "warp"}))
campaign_case("network delay mean negative", variant(runtime__network__delay={"mean": -1.0}))
campaign_case("network unknown key", variant(runtime__network__wormholes=True))
campaign_case("no policies", variant(policies=[]))
campaign_case("policy without kind", with_policy())
campaign_case("policy kind bogus", with_policy(kind="alphago"))
campaign_case("two policies one name", variant(policies=[SMOKE["policies"][0]] * 2))
campaign_case("dqn with neither train nor checkpoint", with_policy(kind="dqn"))
campaign_case("dqn with both", with_policy(kind="dqn", train={}, checkpoint="x.safetensors"))
campaign_case("train total_steps -5", with_policy(kind="dqn", train={"total_steps": -5}))
campaign_case("train unknown key", with_policy(kind="dqn", train={"learning_rate": 1}))
campaign_case("train lr a string", with_policy(kind="dqn", train={"lr": "fast"}))
campaign_case("train hidden empty", with_policy(kind="dqn", train={"hidden": "wide"}))
campaign_case("warm_start on dqn_shared", with_policy(kind="dqn_shared", train={"warm_start": {}}))
campaign_case("train profile bogus", with_policy(kind="dqn", train={"profile": "paper"}))
campaign_case(
    "train_on a path that does not exist",
    with_policy(kind="dqn", train={}, train_on={"scenario.no_such": 1}),
)
campaign_case("train_on a bad team", with_policy(kind="dqn", train={}, train_on={"team": 9}))
campaign_case("checkpoint that does not exist", with_policy(kind="dqn", checkpoint="nope.st"))
campaign_case("import without target", with_policy(kind="import"))
campaign_case("import target without colon", with_policy(kind="import", target="examples"))
campaign_case("import target module missing", with_policy(kind="import", target="no_such_mod:f"))
campaign_case(
    "import target attribute missing",
    with_policy(kind="import", target="tests.support.hostile_policies:nothing_here"),
    ("run",),
)
campaign_case(
    "import target not callable",
    with_policy(kind="import", target="tests.support.hostile_policies:not_callable"),
    ("run",),
)
campaign_case(
    "import target raising on import",
    with_policy(kind="import", target="tests.support.hostile_import_bomb:f"),
    ("run",),
)
campaign_case("gate on a dqn", with_policy(kind="dqn", train={}, gate="always"))


# ------------------------------------------------------------ campaigns over a foreign env
COUNTER: dict[str, Any] = tomllib.loads((ROOT / "campaigns" / "counter_env.toml").read_text())


def with_env(**changes: Any) -> dict[str, Any]:
    """The counter-env campaign with changes to its top level (``env=...`` replaces the
    [env] table) or, as ``env__<field>``, to one [env] field (None deletes it)."""
    data = copy.deepcopy(COUNTER)
    for name, value in changes.items():
        parent, key = (data["env"], name[5:]) if name.startswith("env__") else (data, name)
        if value is None:
            parent.pop(key, None)
        else:
            parent[key] = value
    return data


campaign_case("env factory module missing", with_env(env__factory="no_such_env:make"))
campaign_case(
    "env factory attribute missing", with_env(env__factory="examples.counter_env:nope"), ("run",)
)
campaign_case("env factory without colon", with_env(env__factory="examples.counter_env"))
campaign_case("env success missing", with_env(env__success="no_such_env:ok"))
campaign_case("env and scenario", with_env(scenario={"task_size": 4}))
campaign_case("env noop not an integer", with_env(env__noop="idle"))
campaign_case("env noop outside the action space", with_env(env__noop=7), ("run",))
campaign_case("env without a horizon", with_env(env__horizon=None))
campaign_case("env between bogus", with_env(env__between="sometimes"))
campaign_case("env unknown key", with_env(env__gravity=9.8))
campaign_case("env clocks given in env", with_env(env__clocks={"period": 2.0}))
campaign_case("env n_agents not the env's", with_env(env__n_agents=4), ("run",))
campaign_case(
    "env fault beyond n_agents",
    with_env(faults=[{"kind": "outage", "robots": {"ids": [5]}, "start": 1.0, "end": 2.0}]),
)
campaign_case(
    "env byzantine fault", with_env(faults=[{"kind": "byzantine", "robots": {"count": 1}}])
)
campaign_case(
    "env network fault",
    with_env(faults=[{"kind": "message_loss", "loss": {"kind": "bernoulli", "p": 0.5}}]),
)
campaign_case("env runtime comm_range", with_env(runtime={"network": {"comm_range": 2.0}}))
campaign_case("env fractional latency", with_env(runtime={"latency": 0.5}))
campaign_case("env box-only policy kind", with_env(policies=[{"name": "g", "kind": "greedy"}]))
campaign_case("env sweeps a scenario path", with_env(sweep={"scenario.task_size": [4, 8]}))
campaign_case("env sweeps team", with_env(sweep={"team": [1, 4]}))
campaign_case(
    "env import policy gives no policy",
    with_env(
        policies=[
            {
                "name": "p",
                "kind": "import",
                "target": "examples.counter_env:all_counted",
                "args": [1, 2],
            }
        ]
    ),
    ("run",),
)
campaign_case("eval_epsilon 2", with_policy(kind="dqn", train={}, eval_epsilon=2.0))
campaign_case("fault kind bogus", with_fault(kind="meteor"))
campaign_case(
    "crash robots count 100", with_fault(kind="crash_stop", robots={"count": 100}, at=5.0)
)
campaign_case("crash robot id 9", with_fault(kind="crash_stop", robots={"ids": [9]}, at=5.0))
campaign_case("crash robot id -1", with_fault(kind="crash_stop", robots={"ids": [-1]}, at=5.0))
campaign_case(
    "crash robots ids and count", with_fault(kind="crash_stop", robots={"ids": [0], "count": 1})
)
campaign_case(
    "crash_recover mtbf 0", with_fault(kind="crash_recover", robots={"count": 1}, mtbf=0.0)
)
campaign_case(
    "sensor noise negative", with_fault(kind="sensor_noise", robots={"count": 1}, sigma=-1.0)
)
campaign_case(
    "fault unknown key", with_fault(kind="crash_stop", robots={"count": 1}, at=1.0, why=1)
)
campaign_case("sweep unknown path", variant(sweep={"scenario.no_such": [1, 2]}))
campaign_case("sweep team 7", variant(sweep={"team": [1, 7]}))
campaign_case("sweep empty axis", variant(sweep={"team": []}))
campaign_case("sweep a scalar", variant(sweep={"team": 1}))
campaign_case(
    "sweep of 10^8 cells",
    variant(
        sweep={"scenario.task_size": {"start": 1, "stop": 10_001}, "seeds_x": None}
        | {"runtime.jitter": {"start": 0.0, "stop": 0.9, "num": 10_000}}
    ),
)
campaign_case(
    "sweep range with a zero step",
    variant(sweep={"scenario.task_size": {"start": 1, "stop": 5, "step": 0}}),
)
campaign_case(
    "sweep zip of unequal lengths",
    variant(sweep={"zip": [{"scenario.task_size": [1, 2], "scenario.horizon": [100]}]}),
)
campaign_case("executor kind bogus", variant(executor={"kind": "gpu"}))
campaign_case("executor workers 0", variant(executor={"kind": "process", "workers": 0}))
campaign_case("pairing bogus", variant(pairing="sometimes"))


def test_plan_locates_imported_policies_without_running_them(tmp_path: Path) -> None:
    """``campaign plan`` runs nothing: a target module that raises on import is found on
    the path but never executed (``run`` would import it, and refuse it)."""
    import sys

    data = with_policy(kind="import", target="tests.support.hostile_import_bomb:f")
    (tmp_path / "c.toml").write_text(dumps(data))
    result = runner.invoke(app, ["campaign", "plan", str(tmp_path / "c.toml")])
    assert result.exit_code == 0, result.stderr
    assert "tests.support.hostile_import_bomb" not in sys.modules
    refused = runner.invoke(
        app, ["campaign", "run", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")]
    )
    assert refused.exit_code == 2 and "refuses to be imported" in refused.stderr


def deep(depth: int) -> dict[str, Any]:
    value: dict[str, Any] = {"x": 1}
    for _ in range(depth):
        value = {"x": value}
    return value


campaign_case("a deeply nested scenario", variant(scenario__team=deep(200)))


def text_case(name: str, text: str) -> None:
    for command in ("plan", "run"):

        def setup(tmp: Path, text: str = text, command: str = command) -> list[str]:
            (tmp / "c.toml").write_text(text)
            extra = ["--out", str(tmp / "out")] if command == "run" else []
            return ["campaign", command, str(tmp / "c.toml"), *extra]

        CASES.append(Case(f"campaign {command}: {name}", setup))


text_case("empty file", "")
text_case("TOML syntax error", 'name = "x"\nseeds = [1,\n')
text_case("binary file", "\x00\x01\x02garbage\xff")
text_case("a JSON file", json.dumps(SMOKE))
text_case("duplicate key", 'name = "a"\nname = "b"\n')

for command in ("plan", "run"):
    CASES.append(
        Case(
            f"campaign {command}: no such file",
            lambda tmp, command=command: (
                ["campaign", command, str(tmp / "missing.toml")]
                + (["--out", str(tmp / "out")] if command == "run" else [])
            ),
        )
    )
    CASES.append(
        Case(
            f"campaign {command}: the file is a folder",
            lambda tmp, command=command: (
                ["campaign", command, str(tmp)]
                + (["--out", str(tmp / "out")] if command == "run" else [])
            ),
        )
    )


# ---------------------------------------------------------------- hostile imported policies
HOSTILE = {
    "action_99": "99",
    "action_minus_1": "-1",
    "action_up": "'up'",
    "action_none": "None",
    "action_float": "2.7",
    "action_17": "17",
    "action_list": "[1, 2]",
    "action_nan": "nan",
    "raises_in_act": "RuntimeError",
    "RaisesInConstructor": "RuntimeError",
    "RaisesLater": "ValueError",
    "WrongShape": "[0, 0]",
}


def hostile(attr: str) -> dict[str, Any]:
    data = with_policy(kind="import", target=f"tests.support.hostile_policies:{attr}")
    data["executor"] = {"kind": "serial"}
    data["seeds"], data["episodes"], data["sweep"] = [0], 1, {"team": [1]}
    return data


for attr in HOSTILE:

    def setup(tmp: Path, attr: str = attr) -> list[str]:
        (tmp / "c.toml").write_text(dumps(hostile(attr)))
        return ["campaign", "run", str(tmp / "c.toml"), "--out", str(tmp / "out")]

    CASES.append(Case(f"campaign run: policy {attr}", setup))


def test_a_bad_action_names_the_policy_the_robot_and_the_value(tmp_path: Path) -> None:
    for attr, shown in HOSTILE.items():
        (tmp_path / "c.toml").write_text(dumps(hostile(attr)))
        argv = ["campaign", "run", str(tmp_path / "c.toml"), "--out", str(tmp_path / attr)]
        message = runner.invoke(app, argv).stderr
        assert shown in message, (attr, message)
        if attr.startswith("action_") or attr == "WrongShape":
            assert "robot " in message and "policy " in message, message


# ---------------------------------------------------------------- campaign run options
def run_case(name: str, extra: Callable[[Path], list[str]]) -> None:
    def setup(tmp: Path) -> list[str]:
        (tmp / "c.toml").write_text(dumps(SMOKE))
        return ["campaign", "run", str(tmp / "c.toml"), *extra(tmp)]

    CASES.append(Case(f"campaign run: {name}", setup))


def _file(tmp: Path) -> Path:
    (tmp / "file").write_text("x")
    return tmp / "file"


run_case("--executor bogus", lambda t: ["--out", str(t / "o"), "--executor", "gpu"])
run_case("--workers 0", lambda t: ["--out", str(t / "o"), "--workers", "0"])
run_case("--out is a file", lambda t: ["--out", str(_file(t))])
run_case("--out below a file", lambda t: ["--out", str(_file(t) / "o")])
run_case("--out where nothing can be written", lambda t: ["--out", f"{UNWRITABLE}/o"])
run_case("--out a read-only system folder", lambda t: ["--out", "/proc/self"])
run_case("no --out", lambda t: [])


# ---------------------------------------------------------------- damaged checkpoints
def checkpoint_case(name: str, damage: Callable[[Path], None]) -> None:
    for command in ("plan", "run"):

        def setup(tmp: Path, damage: Callable[[Path], None] = damage, command: str = command):
            stem = tmp / "pol"
            _tiny_checkpoint(stem)
            damage(stem)
            data = with_policy(kind="dqn", checkpoint="pol.safetensors")
            (tmp / "c.toml").write_text(dumps(data))
            extra = ["--out", str(tmp / "out")] if command == "run" else []
            return ["campaign", command, str(tmp / "c.toml"), *extra]

        CASES.append(Case(f"campaign {command}: checkpoint {name}", setup))


_CHECKPOINTS: dict[str, tuple[bytes, bytes]] = {}


def _tiny_checkpoint(stem: Path, kind: str = "dqn", team: int = 1) -> None:
    """A real (untrained) checkpoint for the smoke campaign's team 1, made once."""
    key = f"{kind}-{team}"
    if key not in _CHECKPOINTS:
        import torch

        from policies.checkpoint import save
        from policies.train.config import TrainConfig
        from policies.train.loop import make_policy
        from testbed.world.scenario import paper_team

        scenario = paper_team(team, task_size=4, horizon=120)
        policy = make_policy(kind, scenario, TrainConfig(), torch.Generator().manual_seed(0))
        made = save(stem.parent / f"_{key}", policy, scenario, TrainConfig())
        _CHECKPOINTS[key] = (made.read_bytes(), made.with_suffix(".json").read_bytes())
        made.unlink()
        made.with_suffix(".json").unlink()
    weights, meta = _CHECKPOINTS[key]
    stem.with_suffix(".safetensors").write_bytes(weights)
    stem.with_suffix(".json").write_bytes(meta)


def _flip(stem: Path) -> None:
    path = stem.with_suffix(".safetensors")
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit_meta(**changes: Any) -> Callable[[Path], None]:
    def edit(stem: Path) -> None:
        path = stem.with_suffix(".json")
        meta = json.loads(path.read_text())
        meta.update(changes)
        path.write_text(json.dumps(meta))

    return edit


checkpoint_case("with a flipped byte", _flip)
checkpoint_case("weights missing", lambda s: s.with_suffix(".safetensors").unlink())
checkpoint_case("metadata missing", lambda s: s.with_suffix(".json").unlink())
checkpoint_case("metadata not JSON", lambda s: s.with_suffix(".json").write_text("{oops"))
checkpoint_case("metadata a list", lambda s: s.with_suffix(".json").write_text("[]"))
checkpoint_case("format 99", _edit_meta(format=99))
checkpoint_case("kind bogus", _edit_meta(kind="ppo"))
checkpoint_case("trained for 3 robots", _edit_meta(n_robots=3))
checkpoint_case("of the other kind", _edit_meta(kind="cedqn"))
checkpoint_case("config damaged", _edit_meta(config={"lr": "x"}))
checkpoint_case(
    "weights truncated",
    lambda s: s.with_suffix(".safetensors").write_bytes(b"\x08\x00\x00\x00"),
)


# ---------------------------------------------------------------- testbed break
PLANTED: dict[str, Any] = tomllib.loads((ROOT / "tests" / "search" / "planted.toml").read_text())


def break_case(name: str, edit: Callable[[dict[str, Any]], None], *extra: str) -> None:
    """A break file made from the planted one by ``edit`` (a deep copy), run with ``extra``."""

    def setup(tmp: Path) -> list[str]:
        data = json.loads(json.dumps(PLANTED))
        edit(data)
        (tmp / "b.toml").write_text(dumps(data))
        return ["break", str(tmp / "b.toml"), "--out", str(tmp / "o"), *extra]

    CASES.append(Case(f"break: {name}", setup))


def _budget(**changes: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        for path, value in changes.items():
            where = data["break"]["budget"]
            *parents, last = path.split("__")
            for key in parents:
                where = where.setdefault(key, {})
            where[last] = value

    return edit


for name, changes in {
    "a noise level beyond the fault's own limit": {
        "sensor_noise__events": 1,
        "sensor_noise__total": 50,
        "sensor_noise__level": [150, 200],
    },
    "a shortest window below 0.001": {"outage__duration": [1e-7, 10]},
    "negative event count": {"outage__events": -1},
    "too many events": {"outage__events": 1000},
    "zero total": {"outage__total": 0},
    "negative total": {"loss__total": -5},
    "duration low above high": {"outage__duration": [30, 10]},
    "negative duration": {"outage__duration": [-1, 10]},
    "a zero-length longest window": {"outage__duration": [0, 0]},
    "a loss probability above 1": {"loss__level": [0.5, 1.5]},
    "a level for outages, which have none": {"outage__level": [0.1, 0.2]},
    "window start after its end": {"window": [100, 50]},
    "window beyond the horizon": {"window": [700, 800]},
    "robots that do not exist": {"robots": [2, 7]},
    "a negative robot": {"robots": [-1]},
    "no robot": {"robots": []},
    "the cheapest event over the total": {"outage__duration": [50, 60], "outage__total": 10},
    "an unknown family": {"meteor__events": 1},
    "an unknown field": {"outage__robot": 3},
}.items():
    break_case(f"budget: {name}", _budget(**changes))


def _no_network(data: dict[str, Any]) -> None:
    del data["runtime"]["network"]


def _only_window(data: dict[str, Any]) -> None:
    data["break"]["budget"] = {"window": [0, 100]}


def _partition_of_one(data: dict[str, Any]) -> None:
    data["scenario"]["team"] = {"standard": 1, "disturbance": 0}
    data["break"]["budget"] = {"partition": {"events": 1, "total": 10}}


def _setting(**changes: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        data["break"].update(changes)

    return edit


break_case("budget: message loss without a network", _no_network)
break_case("an [env] table and a [scenario]", lambda data: data.update(env=COUNTER["env"]))
BREAK_COUNTER: dict[str, Any] = tomllib.loads(
    (ROOT / "campaigns" / "break_counter_env.toml").read_text()
)


def env_break_case(name: str, edit: Callable[[dict[str, Any]], None]) -> None:
    """A break file over the counter env (campaigns/break_counter_env.toml) changed by ``edit``."""

    def setup(tmp: Path) -> list[str]:
        data = copy.deepcopy(BREAK_COUNTER)
        edit(data)
        (tmp / "b.toml").write_text(dumps(data))
        return ["break", str(tmp / "b.toml"), "--out", str(tmp / "o")]

    CASES.append(Case(f"break: {name}", setup))


env_break_case(
    "env: byzantine budget",
    lambda d: d["break"]["budget"].update(byzantine={"events": 1, "total": 10}),
)
break_case("budget: allows no fault", _only_window)
break_case("budget: partition of a one-robot team", _partition_of_one)
break_case("no [break] table", lambda d: d.pop("break"))
break_case("a sweep", lambda d: d.update(sweep={"team": [1, 2]}))
break_case("two policies", lambda d: d.update(policies=[d["policy"], d["policy"]]))
break_case("objective bogus", _setting(objective="speed"))
break_case("threshold negative", _setting(threshold=-0.1))
break_case("sampler bogus", _setting(sampler="cma"))
break_case("zero evaluations", _setting(evaluations=0))
break_case("zero batch", _setting(batch=0))
break_case("one check episode", _setting(check_episodes=1))
break_case("an unknown [break] field", _setting(budgett={}))
break_case("--sampler bogus", lambda d: None, "--sampler", "annealing")
break_case("--evaluations 0", lambda d: None, "--evaluations", "0")
break_case("--seed -1", lambda d: None, "--seed", "-1")
break_case("--executor gpu", lambda d: None, "--executor", "gpu")
for attr in ("action_99", "raises_in_act", "RaisesInConstructor", "WrongShape"):
    break_case(
        f"hostile policy {attr}",
        lambda d, attr=attr: d["policy"].update(target=f"tests.support.hostile_policies:{attr}"),
    )
break_case(
    "base faults the searched outages may contradict",
    lambda d: d.update(
        faults=[{"kind": "crash_recover", "robots": {"ids": [1]}, "mtbf": 50, "mttr": 5}]
    ),
)


def _schedule_file(text: str) -> Callable[[Path], list[str]]:
    def setup(tmp: Path) -> list[str]:
        (tmp / "s.toml").write_text(text)
        return [
            "break",
            str(PLANTED_FILE),
            "--out",
            str(tmp / "o"),
            "--evaluate",
            str(tmp / "s.toml"),
        ]

    return setup


OUTAGE = '[[faults]]\nkind = "outage"\nrobots = {{ ids = [{r}] }}\nstart = 1.0\nend = 9.0\n'
for name, text in {
    "not TOML": "[[faults]\n",
    "a robot beyond the team": OUTAGE.format(r=9),
    "a fault kind no search writes": (
        '[[faults]]\nkind = "crash_stop"\nrobots = { ids = [1] }\nat = 3.0\n'
    ),
    "a window ending before it starts": OUTAGE.format(r=1).replace("end = 9.0", "end = 0.5"),
    "no robot id": OUTAGE.replace("[{r}]", "[]").format(),
    "two robots in one fault": OUTAGE.replace("[{r}]", "[0, 1]").format(),
    "a uniform delay": (
        '[[faults]]\nkind = "message_delay"\nstart = 1.0\nend = 5.0\n'
        'delay = { kind = "uniform", low = 0.1, high = 2.0 }\n'
    ),
    "faults that are not tables": "faults = [1]\n",
    "runtime that is not a table": 'runtime = "x"\n',
    "an unknown key": OUTAGE.format(r=1) + "colour = 3\n",
    "a partition of the whole team": (
        "[[runtime.network.partitions]]\nstart = 1.0\nend = 5.0\n"
        "groups = [[0, 1, 2, 3, 4, 5], []]\n"
    ),
}.items():
    CASES.append(Case(f"break --evaluate: {name}", _schedule_file(text)))
CASES.append(
    Case(
        "break --evaluate: no such file",
        lambda t: ["break", str(PLANTED_FILE), "-o", str(t / "o"), "--evaluate", str(t / "x.toml")],
    )
)
CASES.append(Case("break: no such file", lambda t: ["break", str(t / "nope.toml"), "-o", str(t)]))
CASES.append(
    Case("break: --out is a file", lambda t: ["break", str(PLANTED_FILE), "--out", str(_file(t))])
)
PLANTED_FILE = ROOT / "tests" / "search" / "planted.toml"


# ---------------------------------------------------------------- evaluate
for name, argv in {
    "an unknown policy": ["evaluate", "ppo"],
    "an unknown zoo name": ["evaluate", "zoo:dqn-team9"],
    "a kind that is not the policy's": ["evaluate", "zoo:dqn", "--kind", "cedqn"],
    "a team out of range": ["evaluate", "greedy", "--team", "5"],
    "zero episodes": ["evaluate", "greedy", "--episodes", "0"],
    "an unknown executor": ["evaluate", "greedy", "--executor", "cloud"],
    "records in an unknown format": ["evaluate", "greedy", "--records", "{tmp}/r.xls"],
    "a missing fault file": ["evaluate", "greedy", "--faults", "{tmp}/none.toml"],
    "a missing checkpoint": ["evaluate", "{tmp}/none.safetensors"],
}.items():
    args(f"evaluate: {name}", *argv)
for name, text in {
    "a table a fault file does not hold": "[scenario]\ntask_size = 5\n",
    "a fault of an unknown kind": '[[faults]]\nkind = "meteor"\n',
    "a robot outside the team": (
        '[[faults]]\nkind = "outage"\nrobots = { ids = [9] }\nstart = 1.0\nend = 2.0\n'
    ),
    "runtime that is not a table": "runtime = 3\n",
    "not TOML": "[[faults\n",
}.items():

    def _fault_file(tmp: Path, text: str = text) -> list[str]:
        (tmp / "f.toml").write_text(text)
        return ["evaluate", "greedy", "--faults", str(tmp / "f.toml")]

    CASES.append(Case(f"evaluate --faults: {name}", _fault_file))


# ---------------------------------------------------------------- folders, stores and outputs
args("evaluate: --seeds beyond 64 bits", "evaluate", "greedy", "--seeds", str(2**64))

# an output name longer than the file system allows (255 bytes on most)
LONG = "x" * 300
args("train --out a name too long", "train", "--out", f"{{tmp}}/{LONG}")
args("train --curve a name too long", "train", "--out", "{tmp}/p", "--curve", f"{{tmp}}/{LONG}.csv")
args("evaluate --out a name too long", "evaluate", "greedy", "--out", f"{{tmp}}/{LONG}")
args("evaluate --records a name too long", "evaluate", "greedy", "--records", f"{{tmp}}/{LONG}.csv")
args("evaluate --trace a name too long", "evaluate", "greedy", "--trace", f"{{tmp}}/{LONG}")
args(
    "evaluate --records below a missing folder", "evaluate", "greedy", "--records", "{tmp}/no/r.csv"
)
run_case("--out a name too long", lambda t: ["--out", str(t / LONG)])
CASES.append(
    Case(
        "break: --out a name too long", lambda t: ["break", str(PLANTED_FILE), "-o", str(t / LONG)]
    )
)

_STORED: list[Path] = []


def _stored(tmp: Path) -> Path:
    """``tmp/camp``: a small finished campaign folder (one greedy cell, its store and its
    replay), made once by ``testbed evaluate --out`` and copied."""
    if not _STORED:
        made = Path(tempfile.mkdtemp(prefix="corpus-store-")) / "camp"
        argv = ["evaluate", "greedy", "--task-size", "4", "--horizon", "60", "--episodes", "1"]
        result = runner.invoke(app, [*argv, "--executor", "serial", "--out", str(made)])
        assert result.exit_code == 0, result.output
        _STORED.append(made)
    return Path(shutil.copytree(_STORED[0], tmp / "camp"))


def stored_case(name: str, make: Callable[[Path], list[str]], xfail: str = "") -> None:
    """A command on a copy of a finished campaign folder; ``make`` damages the folder (or
    not) and returns the command line."""
    CASES.append(Case(name, lambda tmp: make(_stored(tmp)), xfail))


def _export(out: Callable[[Path], Path | str]) -> Callable[[Path], list[str]]:
    return lambda folder: ["campaign", "export", str(folder), "--out", str(out(folder))]


def _made(path: Path, text: str = "# a report\n") -> Path:
    path.write_text(text)
    return path


def _folder(path: Path) -> Path:
    path.mkdir()
    return path


stored_case(
    "replay --out a name too long", lambda f: ["replay", str(f), "--out", str(f / f"{LONG}.gif")]
)
stored_case("campaign export --out a name too long", _export(lambda f: f.parent / f"{LONG}.csv"))
stored_case("campaign export --out an existing folder", _export(lambda f: _folder(f.parent / "d")))
stored_case(
    "campaign export --out below a missing folder", _export(lambda f: f.parent / "no" / "e.csv")
)
stored_case(
    "campaign export --out where nothing can be written", _export(lambda f: f"{UNWRITABLE}/e.csv")
)
stored_case("campaign export --out the campaign's store", _export(lambda f: f / "results.sqlite"))
stored_case(
    "campaign export --out the campaign's report", _export(lambda f: _made(f / "report.md"))
)
stored_case(
    "campaign export --out a file of the campaign's replays",
    _export(lambda f: next((f / "replays").iterdir())),
)
stored_case("campaign export --out the campaign folder", _export(lambda f: f))


def _sql(statement: str) -> Callable[[Path], None]:
    def damage(folder: Path) -> None:
        db = sqlite3.connect(folder / "results.sqlite")
        db.execute(statement)
        db.commit()
        db.close()

    return damage


for what, damage in {
    "params not JSON": _sql("UPDATE cells SET params = '{oops'"),
    "a schema_version not a number": _sql(
        "UPDATE meta SET value = 'two' WHERE key = 'schema_version'"
    ),
}.items():
    for command in (["report"], ["campaign", "status"], ["campaign", "export"], ["replay"]):

        def _damaged(folder: Path, damage=damage, command=command) -> list[str]:
            damage(folder)
            extra = ["--out", str(folder.parent / "r.gif")] if command == ["replay"] else []
            return [*command, str(folder), *extra]

        stored_case(f"{' '.join(command)}: a store with {what}", _damaged)


def _replay_team_params(folder: Path) -> list[str]:
    _sql("UPDATE cells SET params = '{oops'")(folder)
    return ["replay", str(folder), "--team", "1", "--out", str(folder.parent / "r.gif")]


stored_case("replay --team: a store with params not JSON", _replay_team_params)


def _replay_file(data: bytes | None) -> Callable[[Path], list[str]]:
    def damage(folder: Path) -> list[str]:
        replay = next((folder / "replays").iterdir())
        if data is None:
            replay.unlink()
            replay.mkdir()
        else:
            replay.write_bytes(data)
        return ["report", str(folder)]

    return damage


for what, data in {
    "not JSON": b"garbage{\n",
    "not text": bytes(range(256)) * 4,
    "not snapshots": b'{"t": 1}\n',
    "a folder": None,
}.items():
    stored_case(f"report: a replay {what}", _replay_file(data))

campaign_case(
    "import target exiting on import",
    with_policy(kind="import", target="tests.support.hostile_import_exit:f"),
    ("run",),
)


def with_family(severity: list[float], **extra: Any) -> dict[str, Any]:
    data = copy.deepcopy(SMOKE)
    mtbf = [100.0] * len(severity)
    data["families"] = [{"name": "crash", "severity": severity, "set": {"faults.0.mtbf": mtbf}}]
    data["families"][0].update(extra)
    return data


for what, severity in {
    "repeated": [0.1, 0.1],
    "nan": [float("nan")],
    "inf": [1.0, float("inf")],
}.items():
    campaign_case(f"family severity {what}", with_family(severity), ("plan",))
campaign_case("family base_severity nan", with_family([1.0], base_severity=float("nan")), ("plan",))


@pytest.mark.parametrize(
    "bad",
    [pytest.param(c, marks=pytest.mark.xfail(reason=c.xfail)) if c.xfail else c for c in CASES],
    ids=[c.name for c in CASES],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(bad: Case, tmp_path: Path) -> None:
    argv = bad.setup(tmp_path)
    before = _snapshot(tmp_path)
    result = runner.invoke(app, argv)
    assert isinstance(result.exception, SystemExit) or result.exception is None, (
        f"traceback: {result.exception!r}"
    )
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2, f"exit {result.exit_code}: {result.stdout[-300:]} {lines}"
    assert len(lines) == 1, lines
    assert lines[0].startswith("error:") or "Error" in lines[0] or "Usage" in lines[0], lines
    assert _snapshot(tmp_path) == before, "the command wrote or changed files"


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    } | {str(p.relative_to(folder)) + "/": (0, 0) for p in folder.rglob("*") if p.is_dir()}

"""Malformed campaign files: every one ends with exit code 2, one line, and no store written."""

from __future__ import annotations

import copy
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from testbed.campaign.load import load_campaign
from testbed.campaign.sweep import expand
from testbed.cli.main import app
from tests.support.toml_writer import dumps

SMOKE = Path(__file__).parents[2] / "campaigns" / "smoke.toml"
BASE: dict[str, Any] = tomllib.loads(SMOKE.read_text())
runner = CliRunner()


def test_writer_round_trips_the_smoke_campaign() -> None:
    assert tomllib.loads(dumps(BASE)) == BASE


def _paths(tree: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            if isinstance(v, dict):
                out += _paths(v, (*prefix, i))
    return out


PATHS = _paths(BASE)
BAD_VALUES = st.sampled_from(["text", -1, -0.5, 10**9, 1.5, [], {"x": 1}, True, "bernoulli"])


@st.composite
def malformed(draw: st.DrawFn) -> str:
    data = copy.deepcopy(BASE)
    how = draw(st.sampled_from(["unknown", "wrong", "missing", "syntax"]))
    if how == "syntax":
        text = dumps(data)
        cut = draw(st.integers(1, len(text) - 1))
        return text[:cut] + draw(st.sampled_from(["= =", "[[", '"unterminated', "]x", "= [1,"]))
    if how == "missing":
        key = draw(st.sampled_from(["name", "seeds", "policies"]))
        del data[key]
        return dumps(data)
    path = draw(
        st.sampled_from(
            [p for p in PATHS if how == "wrong" or isinstance(_get(data, p[:-1]), dict)]
        )
    )
    parent = _get(data, path[:-1])
    if how == "unknown":
        parent["no_such_field_" + str(draw(st.integers(0, 99)))] = 1
    else:
        parent[path[-1]] = draw(BAD_VALUES)
    return dumps(data)


def _get(tree: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        tree = tree[key]
    return tree


@settings(max_examples=120, deadline=None)
@given(text=malformed())
def test_malformed_campaigns_exit_2_with_one_line(text: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        file = Path(folder) / "bad.toml"
        file.write_text(text)
        try:
            expand(load_campaign(file))
            return  # some mutations are still valid campaigns (e.g. another seed list)
        except ValueError:
            pass
        out = Path(folder) / "out"
        result = runner.invoke(
            app, ["campaign", "run", str(file), "--out", str(out), "--executor", "serial"]
        )
        assert result.exit_code == 2, result.output
        lines = [line for line in result.output.strip().splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), result.output
        assert "Traceback" not in result.output
        assert not (out / "results.sqlite").exists()


def test_missing_file_and_bad_executor(tmp_path: Path) -> None:
    result = runner.invoke(app, ["campaign", "plan", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2 and "no such file" in result.output
    result = runner.invoke(
        app, ["campaign", "run", str(SMOKE), "--out", str(tmp_path / "o"), "--executor", "gpu"]
    )
    assert result.exit_code == 2 and "--executor" in result.output


def test_missing_checkpoint_is_a_user_error(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["policies"] = [
        {"name": "dqn", "kind": "dqn", "checkpoint": str(tmp_path / "none.safetensors")}
    ]
    file = tmp_path / "c.toml"
    file.write_text(dumps(data))
    result = runner.invoke(
        app, ["campaign", "run", str(file), "--out", str(tmp_path / "o"), "--executor", "serial"]
    )
    assert result.exit_code == 2, result.output
    assert "none.safetensors" in result.output


def test_bad_import_target_is_a_user_error(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["policies"] = [{"name": "mine", "kind": "import", "target": "no_such_module:policy"}]
    file = tmp_path / "c.toml"
    file.write_text(dumps(data))
    result = runner.invoke(app, ["campaign", "plan", str(file)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "no_such_module" in lines[0]


def test_a_store_of_an_older_schema_is_refused_in_one_line(tmp_path: Path) -> None:
    """A version-1 store (episodes drawn without common random numbers) is refused by
    run, status and report, with one line saying how to regenerate, and left untouched."""
    import sqlite3

    old = tmp_path / "old"
    old.mkdir()
    db = sqlite3.connect(old / "results.sqlite")
    db.executescript(
        "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
        "CREATE TABLE cells (key TEXT PRIMARY KEY, params TEXT NOT NULL);"
        "INSERT INTO meta VALUES ('name', 'paper');"
    )
    db.close()
    before = (old / "results.sqlite").read_bytes()
    for args in (
        ["campaign", "run", str(SMOKE), "--out", str(old)],
        ["campaign", "status", str(old)],
        ["report", str(old)],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and "schema version 1" in lines[0] and "regenerate" in lines[0]
    assert (old / "results.sqlite").read_bytes() == before


def test_an_empty_store_file_is_not_an_empty_campaign(tmp_path: Path) -> None:
    (tmp_path / "results.sqlite").write_bytes(b"")
    for args in (["campaign", "status", str(tmp_path)], ["report", str(tmp_path)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and "0 bytes" in lines[0]
    assert (tmp_path / "results.sqlite").stat().st_size == 0

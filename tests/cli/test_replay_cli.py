"""`testbed replay`: a stored episode re-run from its seeds and rendered frame by frame."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from PIL import Image
from typer.testing import CliRunner

from testbed.campaign.store import Store
from testbed.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "ev"
    argv = ["evaluate", "zoo:cedqn", "--team", "4", "--task-size", "4", "--horizon", "80"]
    result = runner.invoke(
        app, [*argv, "--episodes", "2", "--executor", "serial", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    return out


def test_replay_renders_the_stored_episode(folder: Path, tmp_path: Path) -> None:
    store = Store.open(folder)
    try:
        stored = store.episodes_frame().set_index("episode")
    finally:
        store.close()
    gif = tmp_path / "ep1.gif"
    result = runner.invoke(
        app, ["replay", str(folder), "--episode", "1", "--out", str(gif), "--every", "2"]
    )
    assert result.exit_code == 0, result.output
    # the re-run is the stored episode: the same completion time, one frame per 2 time units
    time = stored.loc[1, "completion_time"]
    said = " ".join(result.output.split())
    assert f"completed at {time:.1f}" in said
    frames = int(re.search(r"\((\d+) frames\)", said).group(1))  # type: ignore[union-attr]
    assert frames == int(time // 2) + 2  # t = 0, 2, ... and the end
    with Image.open(gif) as image:
        assert image.n_frames == frames
        image.seek(0)
        first = image.convert("RGB").tobytes()
        image.seek(frames - 1)
        assert image.convert("RGB").tobytes() != first  # the robots moved


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "x.avi"], "the format is .gif or .mp4"),
        (["--episode", "7"], "has 2 stored episodes"),
        (["--policy", "ppo"], "no cell matches"),
        (["--team", "1"], "no cell matches"),
    ],
)
def test_replay_refuses_in_one_line(folder: Path, extra: list[str], message: str) -> None:
    result = runner.invoke(app, ["replay", str(folder), *extra])
    assert result.exit_code == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1

"""Hostile files where the testbed reads a user's file: each is refused in one line, at
once, without reading without limit (a FIFO would block forever, a link to /dev/zero
would fill the memory, deep nesting would overflow the parser's stack), and weights that
are not numbers are refused though their checksum matches."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from safetensors.numpy import load_file, save_file

from policies import zoo
from policies.checkpoint import load
from policies.checkpoint_files import read_metadata, sha256
from testbed.campaign.load import load_campaign
from testbed.campaign.schema import CampaignError
from testbed.world.errors import UnreadableFile, read_bounded

pytestmark = pytest.mark.timeout(30)  # a blocking read fails the test instead of hanging it


def zoo_copy(tmp_path: Path, name: str = "dqn-team1") -> Path:
    entry = zoo.entries()[name]
    for suffix in (".safetensors", ".json"):
        shutil.copy(entry.path.with_suffix(suffix), tmp_path / f"policy{suffix}")
    return tmp_path / "policy.safetensors"


def test_a_fifo_is_refused_not_waited_on(tmp_path: Path) -> None:
    fifo = tmp_path / "policy.json"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        read_metadata(fifo)
    with pytest.raises(CampaignError, match="not a regular file"):
        load_campaign(fifo)


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_a_link_to_a_device_is_refused(tmp_path: Path) -> None:
    link = tmp_path / "campaign.toml"
    link.symlink_to("/dev/zero")
    with pytest.raises(CampaignError, match="not a regular file"):
        load_campaign(link)
    weights = zoo_copy(tmp_path)
    weights.unlink()
    weights.symlink_to("/dev/zero")
    with pytest.raises(ValueError, match="not a regular file"):
        load(weights)


def test_a_file_over_the_limit_is_refused_unread(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    with open(big, "wb") as handle:
        handle.truncate(5000)  # sparse: the size is what is checked, nothing is read
    with pytest.raises(UnreadableFile, match="5,000 bytes, over the 4,096"):
        read_bounded(big, limit=4096)
    assert read_bounded(big, limit=5000) == bytes(5000)


def test_deep_nesting_is_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n", encoding="utf-8")
    with pytest.raises(CampaignError, match=r"nested too deeply|not valid TOML"):
        load_campaign(deep)
    meta = tmp_path / "policy.json"
    meta.write_text("[" * 100_000 + "]" * 100_000, encoding="utf-8")
    with pytest.raises(ValueError, match=r"nested too deeply|not JSON"):
        read_metadata(meta)


def test_weights_that_are_not_numbers_are_refused_though_the_checksum_matches(
    tmp_path: Path,
) -> None:
    weights = zoo_copy(tmp_path)
    assert load(weights).q.members == 6  # the copy loads as it is
    tensors = load_file(str(weights))
    tensors["q.weights.1"][:] = float("nan")
    save_file(tensors, str(weights))
    meta = json.loads(weights.with_suffix(".json").read_text(encoding="utf-8"))
    meta["weights_sha256"] = sha256(weights)
    weights.with_suffix(".json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(ValueError, match=r"q\.weights\.1 hold NaN or infinite weights"):
        load(weights)


def test_a_config_asking_for_huge_layers_is_refused_before_any_is_built(tmp_path: Path) -> None:
    """The config is checked against the tensors the weights file declares before a
    network is built, so a hand-edited config cannot make the loader allocate gigabytes."""
    weights = zoo_copy(tmp_path)
    meta = json.loads(weights.with_suffix(".json").read_text(encoding="utf-8"))
    meta["config"]["hidden"] = [1 << 20, 1 << 20]
    weights.with_suffix(".json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(
        ValueError, match=r"q\.biases\.0 has shape \(6, 1, 128\), expected \(6, 1, 1048576\)"
    ):
        load(weights)


def test_non_ascii_names_plan_under_an_ascii_locale(tmp_path: Path) -> None:
    """A valid UTF-8 campaign file whose policy name and comments are not ASCII ("é",
    "→") plans under the C locale (ASCII output, neither coerced to UTF-8 nor in UTF-8
    mode): the file is read as UTF-8, and what the terminal cannot show is printed
    escaped (printing the name raised UnicodeEncodeError)."""
    import subprocess
    import sys

    file = tmp_path / "c.toml"
    file.write_text(
        '# aléatoire → glouton\nname = "c"\nseeds = [0]\nepisodes = 1\n'
        "[scenario]\ntask_size = 4\nhorizon = 60\n[sweep]\nteam = [1]\n"
        '[[policies]]\nname = "aléatoire→"  # é\nkind = "random"\n',
        encoding="utf-8",
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LC_", "PYTHONIO"))}
    env |= {"LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}
    done = subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", "campaign", "plan", str(file)],
        capture_output=True,
        env=env,
    )
    assert done.returncode == 0, done.stderr.decode("ascii", "replace")[-2000:]
    assert b"1 cells" in done.stdout and b"al\\xe9atoire\\u2192" in done.stdout

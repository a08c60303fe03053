"""Learning curves on disk: every episode kept, floats to 8 significant digits, the same
bytes for the same curve; a campaign folder's plain-CSV curves lighten in place."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.train.curves import CURVE_DIGITS, read_curve, write_curve
from testbed.campaign.policies import lighten_curves
from testbed.campaign.store import Store


def _curve(returns: list[float], seed: int = 0) -> pd.DataFrame:
    """A curve as training makes one: float columns, episode counts included."""
    rng = np.random.default_rng(seed)
    n = len(returns)
    return pd.DataFrame(
        {
            "episode": np.arange(n, dtype=float),
            "step": np.arange(n) * 400.0,
            "wall_s": np.cumsum(rng.exponential(0.3, n)),
            "return": returns,
            "success": rng.integers(0, 2, n).astype(float),
            "completion_time": np.where(rng.random(n) < 0.5, np.nan, rng.uniform(10, 400, n)),
            "loss": rng.lognormal(-6, 2, n),
        }
    )


finite = st.floats(-1e6, 1e6, allow_nan=False, width=64)


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=1, max_size=200))
def test_a_light_curve_keeps_every_episode_to_its_digits(returns: list[float]) -> None:
    curve = _curve(returns)
    path = Path(f"/tmp/test-curve-{len(returns)}.curve.csv.gz")
    write_curve(curve, path)
    back = read_curve(path)
    assert list(back.columns) == list(curve.columns) and len(back) == len(curve)
    assert (back["episode"] == curve["episode"]).all() and (back["step"] == curve["step"]).all()
    assert back["completion_time"].isna().equals(curve["completion_time"].isna())
    tolerance = 10.0 ** (1 - CURVE_DIGITS)  # half a unit in the last of 8 digits, and slack
    for column in ("wall_s", "return", "loss", "completion_time"):
        np.testing.assert_allclose(back[column], curve[column], rtol=tolerance, atol=0)
    path.unlink()


def test_returns_made_of_cents_come_back_exactly(tmp_path: Path) -> None:
    """Rewards of a few decimals summed in float64 (-20.999999999999936) are written as
    the decimal they are (-21), so a report's means over them are unchanged."""
    rng = np.random.default_rng(3)
    cents = rng.integers(-3000, 5000, 500) / 100
    noisy = [float(sum([c / 7] * 7)) for c in cents]  # the float error of a sum
    assert any(n != c for n, c in zip(noisy, cents, strict=True))
    write_curve(_curve(noisy), tmp_path / "c.curve.csv.gz")
    assert (read_curve(tmp_path / "c.curve.csv.gz")["return"].to_numpy() == cents).all()


def test_the_same_curve_gives_the_same_bytes(tmp_path: Path) -> None:
    curve = _curve(list(np.linspace(-20, 30, 300)))
    write_curve(curve, tmp_path / "a.curve.csv.gz")
    write_curve(curve, tmp_path / "b.curve.csv.gz")
    first = (tmp_path / "a.curve.csv.gz").read_bytes()
    assert first == (tmp_path / "b.curve.csv.gz").read_bytes()
    assert first[:2] == b"\x1f\x8b"  # gzip


def test_a_folder_of_plain_curves_lightens_in_place(tmp_path: Path) -> None:
    folder = tmp_path / "camp"
    curve = _curve(list(np.linspace(-20, 30, 300)))
    (folder / "policies").mkdir(parents=True)
    curve.to_csv(folder / "policies" / "k1.curve.csv", index=False)
    row = {
        "key": "k1",
        "policy": "dqn",
        "kind": "dqn",
        "seed": 0,
        "scenario": json.dumps({}),
        "checkpoint": "policies/k1.safetensors",
        "curve": "policies/k1.curve.csv",
        "summary": json.dumps({}),
    }
    with Store(folder) as store:
        store.write_training(row)
        assert lighten_curves(store) == 1
        assert lighten_curves(store) == 0  # nothing left to do
        stored = store.training_row("k1")
    assert stored is not None and stored["curve"] == "policies/k1.curve.csv.gz"
    assert not (folder / "policies" / "k1.curve.csv").exists()
    back = read_curve(folder / stored["curve"])
    pd.testing.assert_frame_equal(back, curve, rtol=10.0 ** (1 - CURVE_DIGITS))


@pytest.mark.parametrize("name", ["c.csv", "c.parquet"])
def test_other_names_keep_their_format(name: str, tmp_path: Path) -> None:
    if name.endswith(".parquet"):
        pytest.importorskip("pyarrow")
    curve = _curve([1.0, 2.0, 3.0])
    write_curve(curve, tmp_path / name)
    assert (tmp_path / name).read_bytes()[:2] != b"\x1f\x8b"
    pd.testing.assert_frame_equal(read_curve(tmp_path / name), curve, rtol=1e-7)


def test_writing_where_a_link_stands_replaces_the_link_not_its_target(tmp_path: Path) -> None:
    """Results folders share curves by links: rewriting one folder's curve (or figure)
    must leave the other folder's file as it was."""
    import matplotlib.pyplot as plt

    from reports.figures import _save

    original = tmp_path / "a.curve.csv.gz"
    write_curve(_curve([1.0, 2.0]), original)
    before = original.read_bytes()
    for name, write in (
        ("b.curve.csv.gz", lambda p: write_curve(_curve([5.0, 6.0, 7.0]), p)),
        ("b.png", lambda p: _save(plt.figure(), p)),
    ):
        link = tmp_path / name
        link.symlink_to(original.name)
        write(link)
        assert not link.is_symlink() and link.read_bytes() != before
        assert original.read_bytes() == before

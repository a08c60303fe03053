"""Learning curves on disk: one row per training episode, every column, every episode.

Every episode is kept because the reports' learning claims read each episode's return
(the roughness claim is the spread of its episode-to-episode change), so a thinned curve
would change their tables. What makes a curve light instead is its text: floats are
written to ``CURVE_DIGITS`` significant digits (returns are sums of rewards with few
decimals, so they are kept exactly; a float64's last digits of wall time or loss carry
nothing) and a name ending in ``.gz`` is gzip-compressed. A campaign writes
``<key>.curve.csv.gz``; ``testbed train --curve`` writes what its name says (``.csv``,
``.csv.gz`` or ``.parquet``).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pandas as pd

CURVE_DIGITS = 8
CURVE_SUFFIX = ".curve.csv.gz"  # a campaign's curves
LEGACY_SUFFIX = ".curve.csv"  # what campaigns wrote before, still read


def write_curve(curve: pd.DataFrame, path: str | Path) -> Path:
    """Write a learning curve as CSV (gzip-compressed when the name ends in ``.gz``), or
    as Parquet when the suffix is ``.parquet``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_symlink():  # a file of this folder, never one a link points into
        path.unlink()
    if path.suffix == ".parquet":
        curve.to_parquet(path)
    else:
        text = curve.to_csv(index=False, float_format=f"%.{CURVE_DIGITS}g").encode()
        # no name or time stamp in the gzip header: the same curve gives the same bytes
        path.write_bytes(gzip.compress(text, mtime=0) if path.suffix == ".gz" else text)
    return path


def read_curve(path: str | Path) -> pd.DataFrame:
    """A learning curve written by ``write_curve`` (or a campaign's earlier plain CSV)."""
    path = Path(path)
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    # every column is a float in training's frame; the text writes 3.0 as 3
    return pd.read_csv(path).astype(float)


def curve_file(folder: Path, key: str) -> Path:
    """Where the curve of training key ``key`` lives under ``folder``: the light file, or
    the plain CSV of a folder written before it."""
    light = folder / f"{key}{CURVE_SUFFIX}"
    legacy = folder / f"{key}{LEGACY_SUFFIX}"
    return legacy if legacy.exists() and not light.exists() else light

"""Learning curves: recorded while training (:class:`Curve`, the loop's curve hook) and
kept on disk, one row per training episode, every column, every episode.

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
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from testbed.world.batched import StepResult

CURVE_DIGITS = 8
CURVE_SUFFIX = ".curve.csv.gz"  # a campaign's curves
LEGACY_SUFFIX = ".curve.csv"  # what campaigns wrote before, still read
#: A curve's columns; training under faults adds one ``fault_<name>`` column per fault.
CURVE_COLUMNS = [
    "episode",
    "world",
    "step",
    "wall_s",
    "return",
    "success",
    "completion_time",
    "length",
    "lifted",
    "messages_per_step",
    "send_rate",
    "epsilon",
    "loss",
]


class Curve:
    """A learning curve as training records it: each world's running episode totals, and
    a row when its episode ends."""

    def __init__(self, worlds: int, columns: Sequence[str] = (), start: float | None = None):
        """``start``: the ``time.perf_counter()`` that ``wall_s`` counts from (now)."""
        self.start = time.perf_counter() if start is None else start
        self.columns = [*CURVE_COLUMNS, *columns]
        self.rows: list[dict[str, float]] = []
        self.returns, self.sent, self.alive_steps = np.zeros((3, worlds))

    def __len__(self) -> int:
        return len(self.rows)

    def step(
        self,
        result: StepResult,
        rewards: np.ndarray,
        send: np.ndarray,
        alive: np.ndarray,
        steps: int,
        eps: float,
        losses: Sequence[float],
        levels: Callable[[int], dict[str, float]],
    ) -> None:
        """Add a step's ``rewards``, messages ``send`` and live robots ``alive`` [B, N];
        a row for each world whose episode ended, after ``steps`` world transitions, with
        the recent TD ``losses`` and the episode's fault ``levels``."""
        self.returns += rewards.sum(axis=1)
        self.sent += send.sum(axis=1)
        self.alive_steps += alive.sum(axis=1)
        done = result.info["done"]
        for w in np.nonzero(done)[0]:
            length = int(result.info["t"][w])
            self.rows.append(
                {
                    "episode": float(len(self.rows)),
                    "world": float(w),
                    "step": float(steps),
                    "wall_s": time.perf_counter() - self.start,
                    "return": float(self.returns[w]),
                    "success": float(result.terminated[w]),
                    "completion_time": float(length) if result.terminated[w] else np.nan,
                    "length": float(length),
                    "lifted": float(result.info["lifted"][w]),
                    "messages_per_step": float(self.sent[w] / max(length, 1)),
                    "send_rate": float(self.sent[w] / max(self.alive_steps[w], 1.0)),
                    "epsilon": eps,
                    "loss": float(np.mean(losses[-100:])) if losses else np.nan,
                    **levels(int(w)),
                }
            )
        self.returns[done], self.sent[done], self.alive_steps[done] = 0.0, 0.0, 0.0

    def status(self, eps: float, last: int = 50) -> str:
        """The progress bar's line: epsilon, and the last ``last`` episodes' success and
        return."""
        recent = self.rows[-last:]
        if not recent:
            return ""
        ok = np.mean([r["success"] for r in recent])
        ret = np.mean([r["return"] for r in recent])
        return f"eps {eps:.2f} success {ok:.0%} return {ret:.2f}"

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=self.columns)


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

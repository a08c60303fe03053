"""Benchmark: the campaign coordinator's memory against the number of cells.

A campaign of one-episode greedy cells (K = 1; one seed, a sweep of horizons from 30
up, so every cell is its seed's first and stores its episode-0 replay, as a sweep's
cells do) runs on the process pool at two sizes, each in a fresh interpreter so each
peak is its own. The coordinator's peak resident memory (``ru_maxrss`` of that process;
the pool's workers are separate processes) and its episodes/s are printed per size.
Target: at most 300 MB at 5,000 cells, and flat beyond: the peak at 20,000 cells at
most 1.25x the peak at 5,000. The last line is one JSON object.

    python bench/coordinator.py [--quick]       # --quick: 500 and 2,000 cells
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Run in a child interpreter: expand, store, pool, one peak.
CHILD = """
import json, resource, sys, time
from pathlib import Path
from testbed.campaign.run import run_campaign
from testbed.campaign.schema import CampaignSpec

cells, out = int(sys.argv[1]), Path(sys.argv[2])
spec = CampaignSpec.model_validate({
    "name": "coordinator",
    "seeds": [0],
    "episodes": 1,
    "scenario": {"task_size": 1},
    "sweep": {"scenario.horizon": list(range(30, 30 + cells))},
    "policies": [{"name": "greedy", "kind": "greedy"}],
    "executor": {"kind": "process", "workers": 2},
})
start = time.perf_counter()
summary = run_campaign(spec, out)
wall = time.perf_counter() - start
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"cells": cells, "peak_mb": peak_mb, "episodes_per_s": summary.episodes / wall}))
"""


def measure(cells: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        result = subprocess.run(
            [sys.executable, "-c", CHILD, str(cells), str(Path(tmp) / "out")],
            check=True,
            capture_output=True,
            text=True,
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
    row: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="500 and 2,000 cells")
    args = parser.parse_args()
    small, large = (500, 2_000) if args.quick else (5_000, 20_000)
    rows = [measure(small), measure(large)]
    for row in rows:
        print(
            f"{int(row['cells']):>6} cells: coordinator peak {row['peak_mb']:.0f} MB, "
            f"{row['episodes_per_s']:.0f} episodes/s"
        )
    ratio = rows[1]["peak_mb"] / rows[0]["peak_mb"]
    print(
        json.dumps(
            {
                "bench": "coordinator",
                "cells": [small, large],
                "peak_mb": [round(r["peak_mb"], 1) for r in rows],
                "episodes_per_s": [round(r["episodes_per_s"], 1) for r in rows],
                "ratio": round(ratio, 3),
                "target": {"peak_mb_at_5000": 300, "ratio": 1.25},
            }
        )
    )


if __name__ == "__main__":
    main()

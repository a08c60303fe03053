"""Benchmark: episodes per second of one small campaign on each executor, in one run.

The same baseline campaign (``campaigns/smoke.toml`` with more episodes, so
each executor has enough work to amortise its start-up) runs serially, on a
local process pool of 2 and on a 2-worker local Dask cluster, each into a
fresh folder; rows are checked equal. Wall time includes each executor's
start-up (spawning workers, starting the cluster), as a user would see it.
The last line is one JSON object; ``ratio`` is process pool over serial
(target >= 1.7 on 2 cores), ``dask_over_process`` Dask over the pool
(target >= 0.85).

    python bench/campaign.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smaller campaign (under 60 s)")
    args = parser.parse_args()

    from testbed.campaign.runner import run_campaign
    from testbed.campaign.spec import expand, load_campaign
    from testbed.campaign.store import Store

    spec = load_campaign(ROOT / "campaigns" / "smoke.toml")
    # The compiled world made an episode ~5x cheaper (session 2): 40 episodes per cell
    # keep each executor's start-up (~1 s for the pool, ~3 s for Dask) a small share.
    spec = spec.model_copy(update={"episodes": 40 if args.quick else 120, "seeds": [0, 1, 2, 3]})
    n_episodes = sum(c.episodes for c in expand(spec))
    rates: dict[str, float] = {}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for executor in ("serial", "process", "dask"):
            out = Path(tmp) / executor
            start = time.perf_counter()
            run_campaign(spec, out, executor=executor, workers=2)
            rates[executor] = n_episodes / (time.perf_counter() - start)
            store = Store(out)
            frame = store.episodes_frame().sort_values(["cell", "episode"]).reset_index(drop=True)
            store.close()
            rows[executor] = frame
            print(f"{executor:>8}: {rates[executor]:8.2f} episodes/s ({n_episodes} episodes)")
    same = all(rows["serial"].equals(rows[k]) for k in ("process", "dask"))
    print(f"identical rows on all executors: {same}")
    print(
        json.dumps(
            {
                "episodes": n_episodes,
                "serial_eps": rates["serial"],
                "process_eps": rates["process"],
                "dask_eps": rates["dask"],
                "ratio": rates["process"] / rates["serial"],
                "dask_over_process": rates["dask"] / rates["process"],
                "identical_rows": same,
                "targets": {"ratio": 1.7, "dask_over_process": 0.85},
            }
        )
    )


if __name__ == "__main__":
    main()

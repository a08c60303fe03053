"""Benchmark: episodes per second of one small campaign on each executor, in one run.

The same baseline campaign (``campaigns/smoke.toml`` with more episodes, so
each executor has enough work to amortise its start-up) runs serially, on a
local process pool of 2 and on a 2-worker local Dask cluster, each into a
fresh folder; rows are checked equal. Wall time includes each executor's
start-up (forking workers, starting the cluster), as a user would see it; the
forkserver they fork from starts once per process, with the imports of both.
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
    parser.add_argument(
        "--quick", action="store_true", help="a smaller campaign (about 5 minutes in all)"
    )
    args = parser.parse_args()

    import numpy as np

    from testbed.campaign.executors import start_worker_server
    from testbed.campaign.load import load_campaign
    from testbed.campaign.run import run_campaign
    from testbed.campaign.store import Store
    from testbed.campaign.sweep import expand

    spec = load_campaign(ROOT / "campaigns" / "smoke.toml")
    # The compiled world made an episode ~5x cheaper: 40 episodes per cell keep each
    # executor's start-up (a local cluster's ~0.15 s once the forkserver runs) a small share.
    spec = spec.model_copy(update={"episodes": 40 if args.quick else 120, "seeds": [0, 1, 2, 3]})
    n_episodes = sum(c.episodes for c in expand(spec))
    rounds = 5  # pairs of every executor with serial, interleaved
    executors = ("serial", "process", "dask")
    # One forkserver forks every worker of this process and holds what it imported when
    # it started: it starts here with Dask's imports too, as a coordinator that uses both
    # executors should, or each Dask worker would import distributed every round. Its
    # start (imports and warm-up, once per process) is timed on its own.
    start = time.perf_counter()
    start_worker_server(preload=("distributed",))
    server_seconds = time.perf_counter() - start
    print(f"worker forkserver: started in {server_seconds:.2f} s (once per process)")
    # interleaved rounds (serial, process, dask, serial, ...): machine drift hits every
    # executor alike; each ratio is the median of its per-round ratios
    rates: dict[str, list[float]] = {k: [] for k in executors}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for executor in executors:
                out = Path(tmp) / f"{executor}-{r}"
                start = time.perf_counter()
                run_campaign(spec, out, executor=executor, workers=2)
                rates[executor].append(n_episodes / (time.perf_counter() - start))
                store = Store(out)
                frame = store.episodes_frame().drop(columns=["cell"])
                store.close()
                rows[executor] = frame.reset_index(drop=True)
                print(f"round {r} {executor:>8}: {rates[executor][-1]:8.2f} episodes/s")
    same = all(rows["serial"].equals(rows[k]) for k in ("process", "dask"))
    serial, process, dask = (np.array(rates[k]) for k in executors)
    ratio, dask_ratio = process / serial, dask / process
    print(f"identical rows on all executors: {same}")
    print(
        f"process / serial over {rounds} rounds: median {np.median(ratio):.2f} "
        f"(min {ratio.min():.2f}, max {ratio.max():.2f}); dask / process: median "
        f"{np.median(dask_ratio):.2f} (min {dask_ratio.min():.2f}, max {dask_ratio.max():.2f})"
    )
    print(
        json.dumps(
            {
                "episodes": n_episodes,
                "rounds": rounds,
                "serial_eps": float(np.median(serial)),
                "process_eps": float(np.median(process)),
                "dask_eps": float(np.median(dask)),
                "ratio": float(np.median(ratio)),
                "ratio_min": float(ratio.min()),
                "ratio_max": float(ratio.max()),
                "dask_over_process": float(np.median(dask_ratio)),
                "dask_over_process_min": float(dask_ratio.min()),
                "dask_over_process_max": float(dask_ratio.max()),
                "identical_rows": same,
                "server_seconds": server_seconds,
                "targets": {"ratio": 1.7, "dask_over_process": 0.85},
            }
        )
    )


if __name__ == "__main__":
    main()

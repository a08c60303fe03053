"""Benchmark helper: time ``run_cell`` on a fixed sample of a campaign folder's cells with
the code of a given checkout, to compare two versions of the code on the same trained
policies and the same episodes.

The sample: the cells of seed 0 for DQN, CE-DQN (teams 1 and 4), CE-DQN from scratch
(team 4) and greedy (team 1) at K = 20 and 100, of a folder that ran
``campaigns/paper.toml``. Each cell plays all its episodes as a campaign worker does; the
last line is one JSON object: decisions, seconds, the rate and a hash of every record (the
two versions must agree on it). Run the two versions side by side, one core each:

    git worktree add /tmp/before <commit>
    python bench/cells.py --code /tmp/before --folder runs/paper &
    python bench/cells.py --code . --folder runs/paper
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SAMPLE = {("dqn", 1), ("cedqn", 1), ("dqn", 4), ("cedqn", 4), ("greedy", 1), ("cedqn_scratch", 4)}
TASK_SIZES = (20, 100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--code", type=Path, required=True, help="the checkout to time")
    parser.add_argument("--folder", type=Path, required=True, help="a paper campaign's folder")
    args = parser.parse_args()
    sys.path.insert(0, str(args.code.resolve()))
    from testbed.campaign.replay import stored_cell
    from testbed.campaign.run import run_cell
    from testbed.campaign.store import Store
    from testbed.world.perf import limit_threads

    limit_threads(1)
    store = Store(args.folder)
    rows = store.db.execute(
        "SELECT key, policy, params FROM cells WHERE seed = 0 ORDER BY key"
    ).fetchall()
    jobs, seen = [], set()
    for key, policy, params in rows:
        p = json.loads(params)
        tag = (policy, p.get("team"), p.get("scenario.task_size"))
        if (policy, p.get("team")) in SAMPLE and tag[2] in TASK_SIZES and tag not in seen:
            seen.add(tag)
            cell, training = stored_cell(store, key)
            checkpoint = None
            if training is not None:
                checkpoint = str(args.folder / store.training_row(training)["checkpoint"])
            jobs.append((cell, checkpoint))
    store.close()
    run_cell(dataclasses.replace(jobs[0][0], episodes=1), jobs[0][1])  # load and compile
    decisions, digest, start = 0, hashlib.sha256(), time.perf_counter()
    for cell, checkpoint in jobs:
        _, records, _ = run_cell(cell, checkpoint)
        for episode, seed, record in records:
            decisions += record.decisions
            digest.update(repr((episode, seed, record)).encode())
    seconds = time.perf_counter() - start
    result = {"cells": len(jobs), "decisions": decisions, "seconds": seconds}
    print(json.dumps(result | {"rate": decisions / seconds, "hash": digest.hexdigest()[:16]}))


if __name__ == "__main__":
    main()

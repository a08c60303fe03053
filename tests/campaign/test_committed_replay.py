"""The committed results reproduce under the code as it is: stored campaign episodes are
replayed, stored fault-search evaluations are played again, and both give what is stored.

Only policies that can be rebuilt without training are played. Checkpoints trained inside
a campaign or a search are not committed (only their ``.curve.csv``), so a campaign cell or
a search seed is played when its policy is a baseline (random, greedy, sharing_greedy) or a
``zoo:`` reference (the zoo ships with the package) or a committed SB3 model (a foreign
env's, beside the store, found by its SHA-256), and also

* a campaign cell whose trained policy's weights the zoo ships: its ``training`` row's
  ``weights_sha256`` is a zoo entry's, so that entry's files are the very checkpoint the
  cell was evaluated with, and replay takes them when the folder has none (the loader
  checks the weights against the checksum). A training key is not enough: the same key, trained
  twice, has given different weights (``dqn_long`` seed 0 in ``paper`` and ``robustness``);
* a search seed whose trained checkpoint is in the search folder's ``policies/`` (a search
  store records no checksum of its policies, so the zoo cannot stand in for them).

Every other cell or seed is counted and left out; a store with nothing to play is skipped,
with the reason. The sample is deterministic (a fixed generator seed; a few cells per
policy, sorted by key, each at its first and last episode; a few evaluations per search,
the shortest episode ranges first) and small enough for a few minutes in all.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from policies import zoo
from testbed.campaign.executors import Executor, job_runner
from testbed.campaign.replay import replay_episode
from testbed.campaign.schema import CampaignError, Cell
from testbed.campaign.store import Store
from testbed.campaign.training import training_key
from testbed.search.harm import EpisodeResult, play
from testbed.search.run import Search
from testbed.search.spec import BreakSpec, load_break
from testbed.search.store import schedule_from_json

pytestmark = pytest.mark.slow

ROOT = Path(__file__).parents[2]
RESULTS = ROOT / "docs" / "results"
CAMPAIGN_STORES = sorted(RESULTS.glob("*/results.sqlite"))
SEARCH_STORES = sorted(
    [*RESULTS.glob("break/*/search.sqlite"), *RESULTS.glob("break/*/random/search.sqlite")]
)
BREAK_FILES = sorted((ROOT / "campaigns").glob("break_*.toml"))
PLANTED = ROOT / "tests" / "search" / "planted.toml"

BASELINES = ("random", "greedy", "sharing_greedy")
SEED = 20_240_601  # the sample's generator seed
CELLS_PER_POLICY = 10  # replayed cells per policy name and store
EVALUATIONS_PER_STORE = 3  # re-played evaluations per search store
SERIAL = Executor("serial", 1, None, 60.0)


def _read(db: Path, query: str, args: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute(query, args).fetchall()
    finally:
        con.close()


# -- campaign stores --------------------------------------------------------------------------
@dataclass(frozen=True)
class Playable:
    key: str
    policy: str  # the campaign's name for it
    kind: str
    how: str  # baseline, zoo:<name>, or the zoo entry holding its trained weights
    episodes: int
    checkpoint: str | None = None  # where the store's training row puts its checkpoint


def playable_cells(folder: Path) -> tuple[list[Playable], Counter[str]]:
    """The cells of the store in ``folder`` whose policy can be rebuilt without training,
    and how many cells of each policy cannot, with why."""
    by_sha = {e.sha256: e.name for e in zoo.entries().values()}
    with Store.open(folder) as store:
        trained = {
            row.key: (row.checkpoint, json.loads(row.summary).get("weights_sha256"))
            for row in store.training_frame().itertuples()
        }
        cells = sorted(store.stored_cells(), key=lambda c: c.key)
    playable, skipped = [], Counter[str]()
    for cell in cells:
        key, name, episodes = cell.key, cell.policy, cell.episodes
        policy, train = cell.config["policy"], cell.config.get("training")
        kind, checkpoint = policy["kind"], policy.get("checkpoint")
        if kind in BASELINES:
            playable.append(Playable(key, name, kind, "baseline", episodes))
        elif train is None and checkpoint is not None and zoo.is_zoo(checkpoint):
            playable.append(Playable(key, name, kind, checkpoint, episodes))
        elif train in trained and trained[train][1] in by_sha:
            path, sha = trained[train]
            playable.append(Playable(key, name, kind, f"zoo weights {by_sha[sha]}", episodes, path))
        elif kind == "sb3" and policy.get("model_sha256"):
            playable.append(Playable(key, name, kind, "committed SB3 model", episodes))
        elif train is not None:
            skipped[f"{name} (trained in the campaign, weights in no zoo entry)"] += 1
        else:
            skipped[f"{name} ({kind}, checkpoint {checkpoint!r})"] += 1
    return playable, skipped


def sample(cells: list[Playable], per_policy: int = CELLS_PER_POLICY) -> list[Playable]:
    """A few cells per policy name, drawn from the cells sorted by key."""
    rng = np.random.default_rng(SEED)
    chosen = []
    for name in sorted({c.policy for c in cells}):
        group = sorted((c for c in cells if c.policy == name), key=lambda c: c.key)
        picks = rng.choice(len(group), size=min(per_policy, len(group)), replace=False)
        chosen += [group[i] for i in sorted(picks)]
    return chosen


@pytest.mark.parametrize("db", CAMPAIGN_STORES, ids=[p.parent.name for p in CAMPAIGN_STORES])
def test_stored_episodes_replay_exactly(db: Path, tmp_path: Path) -> None:
    """Episode 0 and the last episode of a sample of the store's playable cells, replayed
    by ``replay_episode`` from a copy of the committed store, equal their stored rows."""
    folder = tmp_path / db.parent.name  # the committed file only (no -wal), never written
    folder.mkdir()
    shutil.copyfile(db, folder / db.name)
    for model in db.parent.glob("*.zip"):  # a foreign env's SB3 models, found by SHA-256
        shutil.copyfile(model, folder / model.name)
    cells, skipped = playable_cells(folder)
    total = len(cells) + sum(skipped.values())
    if not cells:
        pytest.skip(
            f"{db.parent.name}: none of its {total} cells can be replayed without training "
            "(checkpoints trained in a campaign are not committed, only their .curve.csv): "
            + ", ".join(f"{n} cells of {why}" for why, n in sorted(skipped.items()))
        )
    chosen = sample(cells)
    # a trained cell's checkpoint is not in the copy: replay takes the zoo's files, found
    # by the weights' SHA-256 the store recorded
    assert not any((folder / c.checkpoint).exists() for c in chosen if c.checkpoint)
    mismatches = []
    for cell in chosen:
        for episode in sorted({0, cell.episodes - 1}):
            try:  # replay refuses a record that does not reproduce, naming the field
                replay_episode(folder, cell.key, episode)
            except CampaignError as err:
                mismatches.append(f"policy {cell.policy} ({cell.kind}, {cell.how}): {err}")
    hows = Counter(
        "zoo weights" if c.checkpoint else "zoo:" if zoo.is_zoo(c.how) else c.how for c in cells
    )
    print(
        f"{db.parent.name}: replayed {len(chosen)} of {len(cells)} playable cells "
        f"({dict(hows)}), {sum(skipped.values())} of {total} not playable"
    )
    assert not mismatches, f"{db.parent.name}: replays differ from the store:\n" + "\n".join(
        mismatches
    )


# -- fault-search stores ----------------------------------------------------------------------
def break_file_of(db: Path) -> BreakSpec:
    """The search a store holds: the break file (or its ``--compare-random`` rival) whose
    digest is the stored one."""
    (stored,) = _read(db, "SELECT value FROM meta WHERE key = 'digest'")[0]
    for path in BREAK_FILES:
        spec = load_break(path)
        rival = spec.model_copy(
            update={"settings": spec.settings.model_copy(update={"sampler": "random"})}
        )
        for candidate in (spec, rival):
            if stored in candidate.digests():
                return candidate
    raise AssertionError(f"{db}: no campaigns/break_*.toml has its digest {stored}")


def seed_checkpoints(cells: list[Cell], folder: Path) -> tuple[dict[int, str | None], list[str]]:
    """Each seed's checkpoint as ``Search.prepare`` finds it (trained policies in
    ``folder/policies``, which the ``--compare-random`` rival shares), for the seeds that
    can be played; and why the others cannot."""
    found: dict[int, str | None] = {}
    missing = []
    for cell in cells:
        key = training_key(cell)
        if key is None:
            found[cell.seed] = cell.policy.checkpoint  # a baseline, zoo: or a given file
            continue
        files = [folder / "policies" / f"{key}{suffix}" for suffix in (".safetensors", ".json")]
        if all(f.exists() for f in files):
            found[cell.seed] = str(files[0])
        else:
            missing.append(f"seed {cell.seed} ({cell.policy.kind}, training key {key})")
    return found, missing


def sample_evaluations(db: Path, n: int = EVALUATIONS_PER_STORE) -> list[tuple[Any, ...]]:
    """The fault-free run and a few other evaluations on the shortest episode range."""
    rows = _read(
        db,
        "SELECT schedule, first, last, outcomes FROM evaluations "
        "ORDER BY last - first, first, schedule",
    )
    span = rows[0][2] - rows[0][1]
    shortest = [r for r in rows if r[2] - r[1] == span]
    base = [r for r in shortest if json.loads(r[0]) == []]
    others = [r for r in shortest if json.loads(r[0]) != []]
    picks = np.random.default_rng(SEED).choice(
        len(others), size=min(n - len(base[:1]), len(others)), replace=False
    )
    return base[:1] + [others[i] for i in sorted(picks)]


def outcome_differences(got: list[EpisodeResult], stored: list[EpisodeResult]) -> list[str]:
    if [(o.seed, o.episode) for o in got] != [(o.seed, o.episode) for o in stored]:
        return [f"episodes: stored {len(stored)}, played {len(got)} (or other ones)"]
    return [
        f"seed {s.seed} episode {s.episode}: stored ({s.completed}, {s.time!r}), "
        f"played ({g.completed}, {g.time!r})"
        for g, s in zip(got, stored, strict=True)
        if g.completed != s.completed or g.time != pytest.approx(s.time)
    ]


def evaluation_mismatches(
    db: Path, spec: BreakSpec, checkpoints: dict[int, str | None]
) -> tuple[int, list[str]]:
    """Play a sample of the store's evaluations again, as ``Search.outcomes`` does, for the
    seeds in ``checkpoints``; returns how many were played and what differs."""
    cells = [c for c in spec.cells() if c.seed in checkpoints]
    rows = sample_evaluations(db)
    mismatches = []
    with job_runner(SERIAL) as run:
        for schedule, first, last, outcomes in rows:
            stored = [EpisodeResult(**o) for o in json.loads(outcomes) if o["seed"] in checkpoints]
            stored.sort(key=lambda o: (o.seed, o.episode))
            (got,) = play([schedule_from_json(schedule)], cells, checkpoints, (first, last), run)
            differences = outcome_differences(got, stored)
            if differences:
                mismatches.append(
                    f"schedule {schedule} on episodes [{first}, {last}): " + "; ".join(differences)
                )
    return len(rows), mismatches


@pytest.mark.parametrize(
    "db",
    SEARCH_STORES,
    ids=[p.parent.relative_to(RESULTS / "break").as_posix() for p in SEARCH_STORES],
)
def test_stored_evaluations_play_again_exactly(db: Path) -> None:
    """A sample of the search's stored evaluations, played again on the seeds whose policy
    is at hand, gives the stored outcomes."""
    spec = break_file_of(db)
    search_folder = db.parent.parent if db.parent.name == "random" else db.parent
    checkpoints, missing = seed_checkpoints(spec.cells(), search_folder)
    name = db.parent.relative_to(RESULTS / "break").as_posix()
    if not checkpoints:
        pytest.skip(
            f"{name}: every seed's policy was trained into the search's policies/ folder, "
            f"which is not committed: {', '.join(missing)}; no zoo entry is known to hold "
            "those weights (a search folder records no checksum of them)"
        )
    played, mismatches = evaluation_mismatches(db, spec, checkpoints)
    print(f"{name}: {played} evaluations played again on seeds {sorted(checkpoints)}")
    assert not mismatches, f"{name}: evaluations differ from the store:\n" + "\n".join(mismatches)


def test_the_evaluation_check_holds_on_a_fresh_search_and_catches_a_changed_outcome(
    tmp_path: Path,
) -> None:
    """The checker above, on a search run here (the planted greedy policy of
    tests/search/planted.toml, a few evaluations): it plays every sampled evaluation back
    as stored, and reports a stored outcome that was altered."""
    spec = load_break(PLANTED, evaluations=4)
    with job_runner(SERIAL) as run:
        search = Search(spec, tmp_path, run)
        search.prepare()
        search.search()
        search.store.close()
    db = tmp_path / "search.sqlite"
    checkpoints, missing = seed_checkpoints(spec.cells(), tmp_path)
    assert missing == [] and sorted(checkpoints) == [c.seed for c in spec.cells()]
    played, mismatches = evaluation_mismatches(db, spec, checkpoints)
    assert played == EVALUATIONS_PER_STORE and mismatches == []

    schedule, first, last, outcomes = sample_evaluations(db)[-1]
    changed = json.loads(outcomes)
    changed[0]["time"] += 1.0
    con = sqlite3.connect(db)
    with con:
        con.execute(
            "UPDATE evaluations SET outcomes = ? WHERE schedule = ? AND first = ? AND last = ?",
            (json.dumps(changed), schedule, first, last),
        )
    con.close()
    _, mismatches = evaluation_mismatches(db, spec, checkpoints)
    assert len(mismatches) == 1 and f"episode {changed[0]['episode']}:" in mismatches[0]

"""What an output folder is to the testbed's commands, told by the store it holds: a
campaign's (``results.sqlite``: ``testbed campaign run``, ``testbed evaluate --out``), a
fault search's (``search.sqlite``: ``testbed break``), new (absent or empty) or other.

A folder belongs to one command: each refuses the other's folder before writing anything
there (``check_folder``), so a search never overwrites a campaign's report, nor a
campaign mixes its store into a search; and one run at a time writes into a folder
(``folder_lock``).
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

from testbed.campaign.schema import CampaignError
from testbed.campaign.store import STORE_NAME

FolderKind = Literal["campaign", "search", "new", "other"]
Owner = Literal["campaign", "search"]

SEARCH_STORE_NAME = "search.sqlite"  # testbed.search.store's file (named here, below it)
STORES: dict[Owner, str] = {"campaign": STORE_NAME, "search": SEARCH_STORE_NAME}
HOLDS: dict[Owner, str] = {
    "campaign": "a campaign's results",
    "search": "a fault search of testbed break",
}


def folder_kind(path: Path) -> FolderKind:
    """Which command's folder ``path`` is, by the store it holds (a campaign's first), or
    "new" (it does not exist, or is an empty folder) or "other" (anything else)."""
    if not path.exists():
        return "new"
    if not path.is_dir():
        return "other"
    for kind, name in STORES.items():
        if (path / name).exists():
            return kind
    return "other" if any(path.iterdir()) else "new"


def check_folder(path: Path, owner: Owner) -> None:
    """Refuse (CampaignError, one line) an ``--out`` folder that another command's store
    makes its own; ``owner`` is the kind of folder the caller writes."""
    kind = folder_kind(path)
    for other, name in STORES.items():
        if kind == other != owner:
            raise CampaignError(
                f"--out: {path} holds {HOLDS[other]} ({name}), not {HOLDS[owner]}; "
                "choose another --out"
            )


@contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` (an advisory ``fcntl`` lock) while a campaign runs into ``out``:
    a second run into the same folder stops at once, naming the holder, instead of
    computing everything a second time. The lock dies with its process (a crash or a
    kill never leaves the folder locked)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / ".lock"
    with open(path, "a+", encoding="utf-8") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise CampaignError(
                f"{out}: a campaign is already running into this folder ({holder}); "
                "wait for it, or choose another --out"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}")
        handle.flush()
        try:
            yield
        finally:
            handle.seek(0)
            handle.truncate()
            fcntl.flock(handle, fcntl.LOCK_UN)

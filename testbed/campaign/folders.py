"""What an output folder is to the testbed's commands, told by the store it holds: a
campaign's (``results.sqlite``: ``testbed campaign run``, ``testbed evaluate --out``), a
fault search's (``search.sqlite``: ``testbed break``), new (absent or empty) or other.

A folder belongs to one command: each refuses the other's folder before writing anything
there (``check_folder``), so a search never overwrites a campaign's report, nor a
campaign mixes its store into a search.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from testbed.campaign.spec import CampaignError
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

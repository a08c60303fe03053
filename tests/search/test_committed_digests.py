"""Every committed search folder resumes from its break file: the digest its store holds
is one the file's search accepts (``BreakSpec.digests``), though fields were added to
campaigns since it was searched."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from testbed.search.spec import BreakSpec, load_break

ROOT = Path(__file__).parents[2]
STORES = sorted((ROOT / "docs" / "results" / "break").glob("**/search.sqlite"))
FILES = sorted((ROOT / "campaigns").glob("break_*.toml"))


def searches() -> list[BreakSpec]:
    """Each break file's search and its ``--compare-random`` rival."""
    found = []
    for path in FILES:
        spec = load_break(path)
        rival = spec.settings.model_copy(update={"sampler": "random"})
        found += [spec, spec.model_copy(update={"settings": rival})]
    return found


@pytest.mark.parametrize(
    "db", STORES, ids=[p.parent.relative_to(ROOT / "docs" / "results").as_posix() for p in STORES]
)
def test_a_committed_search_is_accepted_by_its_break_file(db: Path) -> None:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        (stored,) = con.execute("SELECT value FROM meta WHERE key = 'digest'").fetchone()
    finally:
        con.close()
    matching = [s for s in searches() if stored in s.digests()]
    assert len(matching) == 1, f"{db}: {len(matching)} break files accept its digest"
    # and the file's current digest is what a new search of it stores
    assert matching[0].digests()[0] == matching[0].digest()


def test_the_digest_ignores_later_fields_at_their_defaults() -> None:
    spec = searches()[0]
    spelled = spec.campaign.model_copy(update={"families": []})
    assert spec.model_copy(update={"campaign": spelled}).digest() == spec.digest()
    changed = spec.settings.model_copy(update={"sampler": "random"})
    assert spec.model_copy(update={"settings": changed}).digest() != spec.digest()

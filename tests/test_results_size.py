"""The committed results stay light: ``docs/results`` holds at most 50 MB, no file over
5 MB, each learning curve once (a copy is a link to the first, see
``scripts/dedupe_results.py``), every link lands on a file of ``docs/results``, and
every figure is one its report shows."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).parents[1]
RESULTS = ROOT / "docs" / "results"
BUDGET = 50_000_000
LARGEST = 5_000_000


def _dedupe() -> ModuleType:
    spec = importlib.util.spec_from_file_location("dedupe", ROOT / "scripts" / "dedupe_results.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


DEDUPE = _dedupe()
FILES = DEDUPE.committed(RESULTS)


def test_the_results_fit_their_budget() -> None:
    sizes = {p: p.lstat().st_size for p in FILES}
    total = sum(sizes.values())
    assert total <= BUDGET, f"docs/results holds {total / 1e6:.1f} MB, over {BUDGET / 1e6:.0f}"
    large = {str(p.relative_to(RESULTS)): s for p, s in sizes.items() if s > LARGEST}
    assert not large, f"files over {LARGEST / 1e6:.0f} MB: {large}"


def test_each_file_is_stored_once() -> None:
    found = DEDUPE.copies(RESULTS)
    assert not found, f"{len(found)} copies (run scripts/dedupe_results.py): " + ", ".join(
        str(c.relative_to(RESULTS)) for c, _ in found[:5]
    )


def test_every_link_lands_on_a_results_file() -> None:
    for path in (p for p in FILES if p.is_symlink()):
        target = path.resolve()
        assert target.is_file() and not target.is_symlink(), f"{path}: dangling link"
        assert target.is_relative_to(RESULTS.resolve()), f"{path}: links out of docs/results"


def test_every_committed_figure_is_in_its_report() -> None:
    """A figure no report shows is weight for nothing (a report regenerated without a
    section leaves its old figure behind)."""
    orphans = [
        str(p.relative_to(RESULTS))
        for p in FILES
        if p.suffix == ".png"
        and p.parent.name == "figures"
        and (p.parent.parent / "report.md").is_file()
        and f"figures/{p.name}" not in (p.parent.parent / "report.md").read_text()
    ]
    assert not orphans, f"figures no report shows: {orphans}"

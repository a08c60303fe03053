"""Keep each learning curve of ``docs/results`` once: a curve byte-identical to an earlier
one (in sorted path order) becomes a relative symbolic link to it.

Only the curves under ``*/policies/`` are linked: training writes each once and nothing
rewrites it. A report rewrites its figures and tables, and a write through a link would
change the other folder's file, so those stay files (the copies test of
``tests/test_results_size.py`` covers the curves).

Results folders share files: a campaign that warm-starts from another's DQN copies its
learning curves in, and a search's random-sampler rival shares its figures' inputs. Git
stores identical content once in its history, but a clone's work tree would hold every
copy. Links keep every folder readable where it is (reports follow them); copy a folder
out of the repository with ``cp -rL`` so the copy holds the files themselves.

Run after adding or regenerating a results folder:
``.venv/bin/python scripts/dedupe_results.py`` (``--check`` only reports copies, exit 1
when there are some).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def committed(root: Path) -> list[Path]:
    """The files under ``root`` that git tracks or would track (not those it ignores,
    such as an SQLite store's ``-wal`` and ``-shm`` files)."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard", "."],
        cwd=root,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    paths = (root / os.fsdecode(name) for name in listed if name)
    return sorted(p for p in paths if os.path.lexists(p))  # not those deleted, uncommitted


def copies(root: Path) -> list[tuple[Path, Path]]:
    """Each learning curve under ``root`` that repeats an earlier one, with that one."""
    first: dict[tuple[int, str], Path] = {}
    found = []
    curves = (p for p in committed(root) if p.parent.name == "policies")
    for path in (p for p in curves if p.is_file() and not p.is_symlink()):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        key = (path.stat().st_size, digest)
        if key in first:
            found.append((path, first[key]))
        else:
            first[key] = path
    return found


def link(copy: Path, original: Path) -> None:
    """Replace ``copy`` by a relative link to ``original`` (through a temporary name, so
    the file is never missing)."""
    temporary = copy.with_name(copy.name + ".link")
    temporary.symlink_to(os.path.relpath(original, copy.parent))
    temporary.replace(copy)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="Only list the copies.")
    parser.add_argument("root", nargs="?", type=Path, default=RESULTS)
    args = parser.parse_args()
    found = copies(args.root)
    saved = sum(copy.stat().st_size for copy, _ in found)
    for copy, original in found:
        print(f"{copy.relative_to(args.root)} = {original.relative_to(args.root)}")
        if not args.check:
            link(copy, original)
    verb = "found" if args.check else "linked"
    print(f"{verb} {len(found)} copies, {saved / 1e6:.1f} MB")
    return 1 if args.check and found else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The README's main command needs no extra: everything ``testbed``'s command line imports
at start, and everything a campaign run imports, comes from the package's core
dependencies (or the standard library). The test machine has every extra installed, so
an import of an extra's package would pass unnoticed everywhere but on a fresh machine;
this test reads which distributions the imports came from instead, in a fresh
interpreter, and checks each against the closure of the core requirements."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

PACKAGE = "robot-fault-testbed"
# what the main job imports: the command line, a campaign's loading, running and report
ENTRY = (
    "import testbed.cli.main, testbed.campaign.load, testbed.campaign.sweep, "
    "testbed.campaign.run, "
    "reports.document.report, policies.checkpoint"
)


def core_closure() -> set[str]:
    """The distributions the package's requirements without an extra pull in, recursively."""
    seen: set[str] = set()
    todo = [PACKAGE]
    while todo:
        name = todo.pop()
        for line in metadata.requires(name) or []:
            requirement = Requirement(line)
            marker = requirement.marker
            if marker is not None and not marker.evaluate({"extra": ""}):
                continue
            dist = canonicalize_name(requirement.name)
            if dist not in seen:
                seen.add(dist)
                todo.append(dist)
    return seen


def imported_distributions() -> dict[str, str]:
    """The top-level modules a fresh interpreter has after ``ENTRY``, by the distribution
    each comes from (modules of no distribution, the standard library's and the
    project's own, left out)."""
    script = (
        f"{ENTRY}\nimport sys, json\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    modules = json.loads(out.stdout.strip().splitlines()[-1])
    owners = metadata.packages_distributions()
    found = {}
    for module in modules:
        for dist in owners.get(module, []):
            if canonicalize_name(dist) != PACKAGE:
                found[module] = canonicalize_name(dist)
    return found


def test_the_main_job_imports_only_core_dependencies() -> None:
    allowed = core_closure()
    assert {"numpy", "torch", "simpy", "pettingzoo", "gymnasium"} <= allowed
    outside = {m: d for m, d in imported_distributions().items() if d not in allowed}
    assert not outside, f"imported from distributions no core requirement pulls in: {outside}"

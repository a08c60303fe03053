"""The layer contract of pyproject.toml ``[tool.importlinter]``, held by import-linter.

Three checks: the real tree keeps every contract (``lint-imports`` passes); the
contract covers the whole tree (every module sits in a layer, and the world
contract lists the world layer plus the ``testbed`` package's ``__init__``);
and the contract can fail: on throwaway trees in ``tmp_path`` that mirror the
layer names, one added upward import breaks exactly the contracts it should.

import-linter runs in a subprocess: its entry point reconfigures logging and
edits ``sys.path``, and it finds the packages through the import system, where
this process already holds the real ones.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"
CONFIG: dict[str, Any] = tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]
CONTRACTS = {c["id"]: c for c in CONFIG["contracts"]}
LAYERS = CONTRACTS["layers"]
WORLD_CONTRACT = CONTRACTS["world"]


def _layer_modules(layer: str) -> list[str]:
    return [m.strip().strip("()") for m in layer.replace("|", ":").split(":")]


LAYER_MODULES = [m for layer in LAYERS["layers"] for m in _layer_modules(layer)]
WORLD = _layer_modules(LAYERS["layers"][-1])  # the bottom layer


def _matches(module: str, expression: str) -> bool:
    if expression.endswith(".**"):
        return module.startswith(expression[:-2])
    assert "*" not in expression, f"teach _matches {expression!r}"
    return module == expression


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=120
    )


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(*CONFIG["root_packages"], cache_dir=None)


def test_the_real_tree_keeps_every_contract() -> None:
    done = _run(
        [
            "-c",
            "import sys; from importlinter.cli import lint_imports_command; "
            "sys.argv = ['lint-imports', '--no-logo', '--no-cache']; lint_imports_command()",
        ],
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"Contracts: {len(CONTRACTS)} kept, 0 broken." in done.stdout


def test_the_contract_covers_the_whole_tree(graph: grimp.ImportGraph) -> None:
    modules = graph.modules
    assert {"testbed.world.rules", "testbed.runtime.kernel", "reports.document.report"} <= modules
    unlisted = sorted(
        m
        for m in modules
        if m != "testbed" and not any(m == x or m.startswith(x + ".") for x in LAYER_MODULES)
    )
    assert not unlisted, f"modules in no layer (add them to a layer in pyproject.toml): {unlisted}"
    # The world contract holds the world layer and the package __init__, no more, no less ...
    assert WORLD == ["testbed.world"]
    assert sorted(WORLD_CONTRACT["source_modules"]) == [
        "testbed",
        "testbed.world",
        "testbed.world.**",
    ]
    assert WORLD_CONTRACT["as_packages"] is False
    # ... and forbids every module above the world.
    above = [
        m
        for m in modules
        if m not in WORLD_CONTRACT["source_modules"] and not _matches(m, "testbed.world.**")
    ]
    forbidden = WORLD_CONTRACT["forbidden_modules"]
    free = sorted(m for m in above if not any(_matches(m, e) for e in forbidden))
    assert not free, f"modules above the world that the world may import: {free}"


# -- the contract can fail: a mirror of the layer names, with one upward import --------------
def _mirror(root: Path, graph: grimp.ImportGraph) -> None:
    """Empty modules named as the contract's, packages where the real tree has packages."""
    names = set(CONFIG["root_packages"]) | set(LAYER_MODULES)
    names |= set(WORLD_CONTRACT["source_modules"]) | set(WORLD_CONTRACT["forbidden_modules"])
    for name in sorted(n.removesuffix(".**") for n in names):
        path = root.joinpath(*name.split("."))
        path.parent.mkdir(parents=True, exist_ok=True)
        if graph.find_children(name):
            path.mkdir(exist_ok=True)
            (path / "__init__.py").touch()
        else:
            path.with_suffix(".py").touch()
    # A few of the real tree's legal imports, so that the baseline is not trivially kept.
    _add(root, "testbed/__init__.py", "import testbed.world.batched")
    _add(root, "testbed/world/batched.py", "import testbed.world.rules")
    _add(root, "testbed/cli/__init__.py", "import reports\nimport testbed.campaign")
    _add(root, "testbed/runtime/__init__.py", "import faults\nimport testbed.world.comms")
    _add(
        root,
        "testbed/adapters/gym_vector.py",
        "import testbed.adapters.pettingzoo\nimport policies",
    )


def _add(root: Path, file: str, line: str) -> None:
    """Append ``line`` to ``file`` of the mirror, made (empty) if the contract names only its
    package."""
    path = root / file
    path.write_text((path.read_text() if path.exists() else "") + line + "\n")


# For each tree (cwd, so it comes first on sys.path), the exit code of each contract alone.
_RUNNER = """
import json, os, sys
from importlinter.cli import lint_imports

config, ids, trees = sys.argv[1], sys.argv[2].split(","), sys.argv[3:]
codes = {}
for tree in trees:
    os.chdir(tree)
    codes[tree] = {
        i: lint_imports(config, limit_to_contracts=(i,), no_cache=True, no_logo=True)
        for i in ids
    }
print(json.dumps(codes))
"""

# case: ({file: added lines}, the contracts it breaks)
UPWARD: dict[str, tuple[dict[str, str], set[str]]] = {
    "rules_imports_campaign": (
        {"testbed/world/rules.py": "import testbed.campaign"},
        {"layers", "world"},
    ),
    "comms_imports_policies": (
        {"testbed/world/comms.py": "from policies import x"},
        {"layers", "world"},
    ),
    # indirect: the world's rules -> the (unlisted) package __init__ -> the cli
    "indirect_via_package_init": (
        {"testbed/world/rules.py": "import testbed", "testbed/__init__.py": "import testbed.cli"},
        {"layers", "world"},
    ),
    # testbed/__init__ is in no layer: only the world contract sees this one
    "package_init_imports_faults": ({"testbed/__init__.py": "import faults"}, {"world"}),
    "faults_imports_runtime": ({"faults/__init__.py": "import testbed.runtime"}, {"layers"}),
    "runtime_imports_policies": ({"testbed/runtime/__init__.py": "import policies"}, {"layers"}),
    "adapter_imports_campaign": (
        {"testbed/adapters/pettingzoo.py": "import testbed.campaign"},
        {"layers"},
    ),
}


def test_an_upward_import_breaks_the_contract(tmp_path: Path, graph: grimp.ImportGraph) -> None:
    additions = {"baseline": {}} | {case: added for case, (added, _) in UPWARD.items()}
    trees = {case: tmp_path / case for case in additions}
    for case, added in additions.items():
        _mirror(trees[case], graph)
        for file, line in added.items():
            _add(trees[case], file, line)
    done = _run(
        ["-c", _RUNNER, str(PYPROJECT), ",".join(CONTRACTS), *map(str, trees.values())],
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    codes = json.loads(done.stdout.strip().splitlines()[-1])
    broken = {
        case: {i for i, code in codes[str(tree)].items() if code} for case, tree in trees.items()
    }
    assert broken == {"baseline": set()} | {case: b for case, (_, b) in UPWARD.items()}, done.stdout

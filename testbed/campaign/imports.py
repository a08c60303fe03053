"""Outside policies named in campaigns as ``target = "package.module:attribute"``.

Kept below the campaign spec (which checks targets when a file is loaded) and
the policy builder (which builds them per episode), so neither imports the other.

Importing a target runs its module's code, which is the user's: whatever it raises
(on import, or when the policy is built; a ``sys.exit`` too) becomes a one-line
``ValueError`` naming the target, never a traceback. :func:`locate_target` finds a target's module
without running any of it, for commands that run nothing (``campaign plan``).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import sys
from pathlib import Path

from policies.base import Policy, wrap_callable
from testbed.scenario import Scenario


def _split(target: str) -> tuple[str, str]:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"target: {target!r} must look like 'package.module:attribute'")
    return module_name, attr


def _with_search_path(root: str | None = None) -> None:
    """The working directory (console scripts leave it off the path) and ``root`` (the
    campaign file's folder, first) on the import path."""
    for folder in (os.getcwd(), root):
        if folder and folder not in sys.path:
            sys.path.insert(0, folder)


def locate_target(target: str, root: str | None = None) -> None:
    """Find ``module``'s file on the import path (``root`` first), executing nothing (not
    even packages' ``__init__``); ValueError if it is not there. The attribute is not
    checked: that needs the module to run."""
    module_name, _ = _split(target)
    _with_search_path(root)
    search: list[str] | None = None
    parts = module_name.split(".")
    for depth in range(1, len(parts) + 1):
        name = ".".join(parts[:depth])
        if name in sys.modules:
            module = sys.modules[name]
            search = list(getattr(module, "__path__", []) or [])
            continue
        spec = importlib.machinery.PathFinder.find_spec(name, search)
        if spec is None:
            raise ValueError(f"target: cannot find module {name!r} of {target!r} on the path")
        search = list(spec.submodule_search_locations or [])


def user_code(target: str, root: str | None = None) -> Path | None:
    """The file or package folder of ``target``'s top-level module when it is the user's
    own code (found in ``root`` or the working directory, not installed): what a remote
    worker needs shipped to import it. None for installed modules; ValueError when the
    module is nowhere."""
    top = _split(target)[0].split(".")[0]
    folders = [f for f in (root, os.getcwd()) if f]
    spec = importlib.machinery.PathFinder.find_spec(top, folders)
    if spec is None:
        if importlib.machinery.PathFinder.find_spec(top) is None and top not in sys.modules:
            raise ValueError(f"target: cannot find module {top!r} of {target!r} on the path")
        return None
    if spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return Path(spec.origin) if spec.origin else None


def import_policy(target: str, scenario: Scenario, root: str | None = None) -> Policy:
    """``module:attr``: a Policy object, a factory ``f(scenario)``, or a callable obs -> action;
    ``root`` (the campaign file's folder) is searched first."""
    module_name, attr = _split(target)
    _with_search_path(root)
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"target: cannot import {target!r}: {err}") from None
    except SystemExit as err:  # a script's sys.exit() on import: no policy, and no exit
        raise ValueError(
            f"target: importing {module_name!r} called sys.exit({err.code!r})"
        ) from None
    except Exception as err:  # the user's module failed while importing
        raise ValueError(
            f"target: importing {module_name!r} raised {type(err).__name__}: {err}"
        ) from None
    if not hasattr(module, attr):
        raise ValueError(f"target: cannot import {target!r}: {module_name!r} has no {attr!r}")
    try:
        return wrap_callable(getattr(module, attr), scenario)
    except (Exception, SystemExit) as err:  # the user's factory or constructor, or no policy
        raise ValueError(
            f"target: {target!r} could not be built: {type(err).__name__}: {err}"
        ) from None

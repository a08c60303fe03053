"""Outside policies named in campaigns as ``target = "package.module:attribute"``.

Kept below the campaign spec (which checks targets when a file is loaded) and
the policy builder (which builds them per episode), so neither imports the other.

Importing a target runs its module's code, which is the user's: whatever it raises
(on import, or when the policy is built) becomes a one-line ``ValueError`` naming
the target, never a traceback. :func:`locate_target` finds a target's module
without running any of it, for commands that run nothing (``campaign plan``).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import sys

from policies.base import Policy, wrap_callable
from testbed.scenario import Scenario


def _split(target: str) -> tuple[str, str]:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"target: {target!r} must look like 'package.module:attribute'")
    return module_name, attr


def _with_working_directory() -> None:
    if os.getcwd() not in sys.path:  # console scripts do not put the working directory on the path
        sys.path.insert(0, os.getcwd())


def locate_target(target: str) -> None:
    """Find ``module``'s file on the import path, executing nothing (not even packages'
    ``__init__``); ValueError if it is not there. The attribute is not checked: that
    needs the module to run."""
    module_name, _ = _split(target)
    _with_working_directory()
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


def import_policy(target: str, scenario: Scenario) -> Policy:
    """``module:attr``: a Policy object, a factory ``f(scenario)``, or a callable obs -> action."""
    module_name, attr = _split(target)
    _with_working_directory()
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"target: cannot import {target!r}: {err}") from None
    except Exception as err:  # the user's module failed while importing
        raise ValueError(
            f"target: importing {module_name!r} raised {type(err).__name__}: {err}"
        ) from None
    if not hasattr(module, attr):
        raise ValueError(f"target: cannot import {target!r}: {module_name!r} has no {attr!r}")
    try:
        return wrap_callable(getattr(module, attr), scenario)
    except Exception as err:  # the user's factory or constructor failed, or not a policy
        raise ValueError(
            f"target: {target!r} could not be built: {type(err).__name__}: {err}"
        ) from None

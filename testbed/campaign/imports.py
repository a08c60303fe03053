"""Outside policies named in campaigns as ``target = "package.module:attribute"``.

Kept below the campaign spec (which checks targets when a file is loaded) and
the policy builder (which builds them per episode), so neither imports the other.
"""

from __future__ import annotations

import importlib
import os
import sys

from policies.base import Policy, wrap_callable
from testbed.scenario import Scenario


def import_policy(target: str, scenario: Scenario) -> Policy:
    """``module:attr``: a Policy object, a factory ``f(scenario)``, or a callable obs -> action."""
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"target: {target!r} must look like 'package.module:attribute'")
    if os.getcwd() not in sys.path:  # console scripts do not put the working directory on the path
        sys.path.insert(0, os.getcwd())
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"target: cannot import {target!r}: {err}") from None
    return wrap_callable(obj, scenario)

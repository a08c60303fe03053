"""Outside policies named in campaigns as ``target = "package.module:attribute"``.

Kept below the campaign file's loader (``testbed.campaign.load``, which checks targets) and
the policy builder (which builds them per episode), so neither imports the other.

Importing a target runs its module's code, which is the user's: whatever it raises
(on import, or when the policy is built; a ``sys.exit`` too) becomes a one-line
``ValueError`` naming the target, never a traceback. :func:`locate_target` finds a target's module
without running any of it, for commands that run nothing (``campaign plan``).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import inspect
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from pydantic import JsonValue

from policies.base import Policy, wrap_callable
from testbed.world.scenario import Scenario

if TYPE_CHECKING:
    from testbed.adapters.sb3 import SB3Policy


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


def import_root(target: str, root: str | None = None) -> str | None:
    """The folder ``target``'s top-level module is found in when it is the user's own code
    (``root``, the campaign file's folder, first; then the working directory), so a later
    process (``testbed replay`` run elsewhere, a worker) imports the same file; None for
    an installed module, or one found nowhere (reported when it is imported)."""
    try:
        found = user_code(target, root)
    except ValueError:
        return None
    return str(found.resolve().parent) if found is not None else None


def looked_for(target: str, root: str | None) -> str:
    """Where ``target``'s module was looked for, as an error message's tail."""
    module = target.partition(":")[0]
    where = f"looked for in {root}, then" if root else "no import root (installed?): looked in"
    return f" (module {module!r}: {where} {os.getcwd()} and the path)"


def load_target(target: str, root: str | None = None) -> object:
    """The attribute ``target`` names, its module imported with ``root`` searched first;
    whatever the module does on import becomes a one-line ValueError."""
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
    return getattr(module, attr)


def import_policy(
    target: str,
    scenario: Scenario,
    root: str | None = None,
    args: Sequence[JsonValue] | None = None,
    kwargs: Mapping[str, JsonValue] | None = None,
) -> Policy:
    """``module:attr``: a Policy object, a class (built with the scenario), or a callable
    obs -> action; ``root`` (the campaign file's folder) is searched first. With ``args``
    or ``kwargs`` (the campaign's TOML values) the target must be a class or a factory
    function returning a policy, called as ``target(scenario, *args, **kwargs)`` (a class
    whose signature takes no scenario: without it); a plain function given arguments, or
    arguments its signature cannot take, are a one-line ValueError."""
    found = load_target(target, root)
    if args is None and kwargs is None:
        return _user(target, lambda: wrap_callable(found, scenario))
    given = dict(kwargs or {})
    make, call = _maker(found, target, scenario, list(args or ()), given)
    built = _user(target, lambda: make(*call, **given))
    if not hasattr(built, "act"):
        raise ValueError(_plain(target))
    return _user(target, lambda: wrap_callable(built, scenario))


T = TypeVar("T")


def _user(target: str, run: Callable[[], T]) -> T:
    """``run()``, the user's code: whatever it raises becomes a one-line ValueError."""
    try:
        return run()
    except (Exception, SystemExit) as err:  # the user's factory or constructor, or no policy
        raise ValueError(
            f"target: {target!r} could not be built: {type(err).__name__}: {err}"
        ) from None


def _plain(target: str) -> str:
    return (
        f"target: {target!r} is not a class or a factory returning a policy "
        "(a plain function obs -> action takes no args or kwargs)"
    )


def _maker(
    found: object,
    target: str,
    scenario: Scenario,
    args: list[JsonValue],
    kwargs: dict[str, JsonValue],
) -> tuple[Callable[..., object], list[object]]:
    """What to call with the campaign's arguments, and the positional ones: the scenario
    first when the signature takes it that way (checked before calling anything)."""
    if not callable(found) or (not isinstance(found, type) and hasattr(found, "act")):
        raise ValueError(f"target: {target!r} is a policy object: it takes no args or kwargs")
    try:
        signature: inspect.Signature | None = inspect.signature(found)
    except (TypeError, ValueError):  # a builtin without one: the scenario goes first
        signature = None
    first: list[object] = [scenario, *args]
    if signature is None or _binds(signature, first, kwargs):
        return found, first
    if isinstance(found, type) and _binds(signature, list(args), kwargs):
        return found, list(args)
    name = getattr(found, "__name__", type(found).__name__)
    raise ValueError(
        f"target: {target!r}: {name}{signature} cannot be called with the scenario, "
        f"args {args!r} and kwargs {kwargs!r} (only a class or a factory takes arguments, "
        "not a plain function obs -> action)"
    )


def _binds(signature: inspect.Signature, args: list[object], kwargs: dict[str, JsonValue]) -> bool:
    try:
        signature.bind(*args, **kwargs)
    except TypeError:
        return False
    return True


def sb3_class() -> type[SB3Policy]:
    """``testbed.adapters.sb3.SB3Policy``, imported only here and only when a campaign names
    ``kind = "sb3"``: without the extra, a one-line ValueError naming it."""
    try:
        from testbed.adapters.sb3 import SB3Policy
    except ImportError as err:
        raise ValueError(f"kind 'sb3': {err}") from None
    return SB3Policy


def sb3_policy(
    path: str, scenario: Scenario | None, kwargs: Mapping[str, JsonValue] | None = None
) -> Policy:
    """``kind = "sb3"``: the Stable-Baselines3 model saved at ``path`` as a policy (its
    spaces checked against ``scenario``'s when given); ``kwargs`` may name the algorithm."""
    return sb3_class()(scenario, path, sb3_algorithm(kwargs))


def sb3_algorithm(kwargs: Mapping[str, JsonValue] | None) -> str:
    """The algorithm a box-world ``kind = "sb3"`` policy's ``kwargs`` name (default PPO),
    or a one-line ValueError for anything else in them."""
    algorithm, deterministic = sb3_options(kwargs)
    if not deterministic:
        raise ValueError("kwargs: deterministic = false samples on an [env] campaign only")
    return algorithm


def sb3_options(kwargs: Mapping[str, JsonValue] | None) -> tuple[str, bool]:
    """The algorithm (default PPO) and whether to act deterministically (default true) a
    ``kind = "sb3"`` policy's ``kwargs`` name, or a one-line ValueError."""
    options = dict(kwargs or {})
    algorithm = options.pop("algorithm", "PPO")
    deterministic = options.pop("deterministic", True)
    if options or not isinstance(algorithm, str) or not isinstance(deterministic, bool):
        raise ValueError(
            "kwargs: kind 'sb3' takes only algorithm = 'PPO' | 'A2C' | 'DQN' and "
            "deterministic = true | false"
        )
    return algorithm, deterministic

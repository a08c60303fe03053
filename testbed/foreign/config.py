"""What a foreign run is made of, as plain validated data: the env, the run's settings, the seeds.

:class:`EnvSpec` names an env factory as ``module:callable`` with keyword arguments
(TOML/JSON values), so that a campaign file can hold it; :class:`ForeignConfig` holds
everything else a run needs except the policy and the faults: the agents' clocks (a
:class:`~testbed.runtime.config.RuntimeConfig`, read with the runtime's meaning, a tick
being one time unit), the declared no-op, what happens between decisions, the dropout
fill, the horizon and the per-call time limit. :func:`foreign_seeds` splits a root seed
into the same named streams as the box world's runtime (``run_seeds``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Literal, TypeAlias

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, JsonValue, model_validator

from testbed.runtime.config import RuntimeConfig
from testbed.runtime.seeds import RunSeeds, run_seeds

#: An action as PettingZoo envs take it: an integer (``Discrete``) or an array.
Action: TypeAlias = int | np.integer | np.ndarray

#: A declared no-op: an integer (``Discrete``), a vector of numbers (``Box``,
#: ``MultiDiscrete``), or one of these per agent name.
NoopValue = int | tuple[float, ...]


class EnvSpec(BaseModel):
    """An env factory named as ``module:callable``, called with ``kwargs``; ``name`` (default:
    the factory string) is how errors and records name the env."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    factory: str = Field(pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
    kwargs: dict[str, JsonValue] = Field(default_factory=dict)
    name: str | None = None

    @property
    def label(self) -> str:
        return self.name or self.factory

    def resolve(self) -> Callable[..., object]:
        """The factory itself, or a one-line ``ValueError`` saying what could not be found."""
        return resolve_callable(self.factory, f"env factory {self.factory!r}")


def resolve_callable(target: str, what: str) -> Callable[..., object]:
    """The callable ``module:attribute`` names, or a one-line ``ValueError`` starting with
    ``what`` and saying what could not be found (the module, an attribute, or a call)."""
    module_name, _, attribute = target.partition(":")
    try:
        found: object = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(
            f"{what}: cannot import {module_name!r} ({type(err).__name__}: {err})"
        ) from None
    for part in attribute.split("."):
        if not hasattr(found, part):
            raise ValueError(f"{what}: {module_name!r} has no {part!r}")
        found = getattr(found, part)
    if not callable(found):
        raise ValueError(f"{what}: not callable")
    return found


class ForeignConfig(BaseModel):
    """How a foreign env is run (see the package docstring for the semantics).

    * ``clocks``: periods, phase and jitter, with the runtime's meaning (``RuntimeConfig``);
      a tick is one time unit. ``latency`` is a whole number of ticks. ``network`` is the
      network model of a communicating policy's messages (``testbed.foreign.messages``;
      no ``comm_range``); ``horizon`` must be unset (it is ``horizon`` here), and
      ``grip_window`` has no meaning for a foreign env.
    * ``noop``: the action that does nothing, one for all agents or one per agent name.
    * ``between``: between two decisions an agent repeats its last chosen action, or sends
      the no-op.
    * ``dropout_fill``: a dropped sense reads zeros (``empty``) or the last observation the
      agent received (``last``; zeros before the first).
    * ``noise_unit``: what one unit of ``sensor_noise``'s ``std`` is, in the observation's
      own units; unset, it is the ``Box``'s width ``high - low`` (finite bounds needed).
      Set it for an env whose observations are unbounded (MPE, RWARE).
    * ``horizon``: at most this many ticks (env steps); the env's own ends come first.
    * ``step_timeout``: seconds allowed to one ``reset`` or ``step`` call.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    clocks: RuntimeConfig = Field(default_factory=RuntimeConfig)
    noop: NoopValue | dict[str, NoopValue]
    between: Literal["repeat", "noop"] = "repeat"
    dropout_fill: Literal["empty", "last"] = "empty"
    noise_unit: float | None = Field(None, gt=0.0, le=1e12)
    horizon: int = Field(gt=0, le=10_000_000)
    step_timeout: float = Field(5.0, gt=0.0, le=86_400.0)
    trace: bool = False

    @model_validator(mode="after")
    def _clocks_fit(self) -> ForeignConfig:
        clocks = self.clocks
        if clocks.network is not None and clocks.network.comm_range is not None:
            raise ValueError(
                "clocks.network.comm_range: a foreign env declares no positions to measure "
                "a range on"
            )
        if clocks.horizon is not None:
            raise ValueError("clocks.horizon: give the horizon as horizon (in ticks)")
        if clocks.latency != int(clocks.latency):
            raise ValueError(f"clocks.latency: a whole number of ticks, got {clocks.latency}")
        return self

    @property
    def latency(self) -> int:
        return int(self.clocks.latency)


# a foreign episode's streams are the box runtime's (``testbed.runtime.seeds``): world
# (the env's reset seed), per agent its clock and policy stream, network (split per
# directed link by the network model), faults (split per fault, then per targeted agent)
ForeignSeeds = RunSeeds
foreign_seeds = run_seeds

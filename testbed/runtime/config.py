"""Runtime configuration: each robot's clock, decision latency, grips, and the lock-step mode."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from faults.network_config import NetworkConfig


class RuntimeConfig(BaseModel):
    """How robots keep time in the asynchronous runtime.

    Robot ``i`` decides first at its phase, then every ``periods[i]`` (or
    ``period``) time units, each interval stretched by a uniform draw in
    ``[-jitter, +jitter]`` (a fraction of the period). A decision takes
    ``latency`` time units: the robot senses at the start and acts at the end.
    A ``lift`` is a grip held for ``grip_window`` time units; a box is lifted
    at the instant the summed capacity of live robots gripping it reaches its
    weight. ``horizon`` defaults to ``scenario.horizon * period``.

    ``lockstep=True`` demands equal periods, zero phase, no jitter and no
    latency, and resolves each tick's actions together through the batched
    rulebook: the runtime then reproduces ``BatchedWorld`` exactly.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    period: float = Field(1.0, gt=0.0, le=1e6)
    periods: tuple[float, ...] | None = None
    phase: Literal["random", "zero"] | tuple[float, ...] = "random"
    jitter: float = Field(0.0, ge=0.0, lt=1.0)
    latency: float = Field(0.0, ge=0.0, le=1e6)
    grip_window: float = Field(0.5, ge=0.0, le=1e6)
    horizon: float | None = Field(None, gt=0.0)
    lockstep: bool = False
    network: NetworkConfig | None = None  # None: no communication
    trace: bool = False

    @model_validator(mode="after")
    def _lockstep_is_strict(self) -> RuntimeConfig:
        if self.periods is not None and any(p <= 0 for p in self.periods):
            raise ValueError("periods: every period must be greater than 0")
        if self.lockstep:
            problems = []
            if self.periods is not None and set(self.periods) != {self.period}:
                problems.append("periods must all equal period (one tick length)")
            if self.phase not in ("zero",) and not (
                isinstance(self.phase, tuple) and not any(self.phase)
            ):
                problems.append("phase must be 'zero'")
            if self.jitter:
                problems.append("jitter must be 0")
            if self.latency:
                problems.append("latency must be 0")
            if problems:
                raise ValueError("lockstep: " + "; ".join(problems))
        return self

    def period_of(self, robot: int) -> float:
        return self.periods[robot] if self.periods is not None else self.period

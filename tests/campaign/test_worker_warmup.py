"""Campaign workers start warm: forked from a server that has already imported the policy
modules and loaded the compiled world kernels, so no worker pays that on its first cell
(bench/campaign.py measures the effect on the pool and on Dask)."""

from __future__ import annotations

import sys

import pytest

from testbed.campaign.runner import Executor, job_runner


def worker_state(_: int) -> tuple[bool, int, int]:
    """What a worker holds before it has run anything: torch imported, and how many
    compiled signatures the observation and transition kernels have."""
    from testbed import observe, rules

    return (
        "torch" in sys.modules,
        len(observe._observe_kernel.signatures),
        len(rules.transition_scratch.signatures),
    )


@pytest.mark.parametrize("kind", ["process", "dask"])
def test_fresh_workers_hold_the_policy_modules_and_compiled_kernels(kind: str) -> None:
    if kind == "dask":
        pytest.importorskip("distributed")
    where = Executor(kind, 2, None, 60.0)
    with job_runner(where) as run:
        states = list(run(worker_state, [(i,) for i in range(4)]))
    for has_torch, observe_signatures, rules_signatures in states:
        assert has_torch
        assert observe_signatures >= 1
        assert rules_signatures >= 1

"""Campaign workers start warm: forked from a server that has already imported the policy
modules and loaded the compiled world kernels, so no worker pays that on its first cell
(bench/campaign.py measures the effect on the pool and on Dask)."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pytest

from testbed.campaign.executors import Executor, job_runner


def worker_state(_: int) -> tuple[bool, dict[str, int]]:
    """What a worker holds before it has run anything: torch imported, and how many
    compiled signatures each kernel of training and of a communicating cell has."""
    from policies import acting, memory_kernels, messages
    from testbed.world import comms, observe, rules

    kernels = {
        "observe": observe._observe_kernel,
        "transition (runtime)": rules.transition_scratch,
        "transition (batched world)": rules._transition_worlds,
        "memory features": memory_kernels.features_kernel,
        "memory push": memory_kernels.push_kernel,
        "message encode": messages.encode_kernel,
        "message integrate (runtime)": messages.integrate_row,
        "message integrate (training)": messages._integrate_kernel,
        "message ages (runtime)": comms.ages_at,
        "message ages (training)": comms._ages_kernel,
        "DQN decision (runtime)": acting.dqn_decide,
        "CE-DQN decision (runtime)": acting.cedqn_decide,
    }
    return "torch" in sys.modules, {name: len(k.signatures) for name, k in kernels.items()}


@pytest.mark.parametrize("kind", ["process", "dask"])
def test_fresh_workers_hold_the_policy_modules_and_compiled_kernels(kind: str) -> None:
    if kind == "dask":
        pytest.importorskip("distributed")
    where = Executor(kind, 2, None, 60.0)
    with job_runner(where) as run:
        states = list(run(worker_state, [(i,) for i in range(4)]))
    for has_torch, signatures in states:
        assert has_torch
        assert {name for name, n in signatures.items() if n == 0} == set()


SERVER_SCRIPT = """
import sys
from testbed.campaign.executors import Executor, job_runner, start_worker_server

def has_distributed(_):
    return "distributed" in sys.modules

if __name__ == "__main__":
    if sys.argv[1] == "started":
        start_worker_server(preload=("distributed",))
    with job_runner(Executor("process", 1, None, 60.0)) as run:
        print(all(run(has_distributed, [(0,), (1,)])))
"""


@pytest.mark.parametrize(("how", "expected"), [("started", "True"), ("by the pool", "False")])
def test_a_server_started_for_both_executors_gives_pool_workers_dask_imports(
    tmp_path: Path, how: str, expected: str
) -> None:
    """The one forkserver per coordinator holds what it imported at its start: started by
    ``start_worker_server`` with distributed, every worker has it; started by a pool
    (the control), none has, and each Dask worker would import it itself."""
    pytest.importorskip("distributed")
    if "forkserver" not in multiprocessing.get_all_start_methods():
        pytest.skip("no forkserver on this platform: workers are spawned")
    script = tmp_path / "server.py"
    script.write_text(SERVER_SCRIPT)
    root = Path(__file__).resolve().parents[2]
    path = os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path}
    out = subprocess.run(
        [sys.executable, str(script), how], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1:] == [expected], out.stderr


def worker_housekeeping(_: int) -> tuple[set[str], float]:
    """The periodic callbacks a Dask worker runs, and its memory monitor's interval."""
    from distributed import get_worker

    worker = get_worker()
    interval = dask_interval("distributed.worker.memory.monitor-interval")
    return set(worker.periodic_callbacks), interval


def dask_interval(key: str) -> float:
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get(key)))


def test_local_dask_workers_run_without_the_profiler_and_with_slower_monitors() -> None:
    """The local cluster's housekeeping took the cells' CPU (executors.LOCAL_CLUSTER_CONFIG):
    its workers must not sample stacks, and their monitors run at most once a second."""
    pytest.importorskip("distributed")
    with job_runner(Executor("dask", 2, None, 60.0)) as run:
        states = list(run(worker_housekeeping, [(i,) for i in range(2)]))
    for callbacks, interval in states:
        assert "heartbeat" in callbacks  # the worker is a real one, callbacks listed
        assert not {"profile", "profile-cycle"} & callbacks
        assert interval >= 1.0

"""Benchmark: agent-steps per second of the batched world against lbforaging and Jumanji.

The subject: full rules, observation encoding and auto-resets (horizon 100), random
actions drawn ahead of time, one core, with the allocator tuning the CLI and trainer
use (and, for comparison, without). At B = 1024 it is ``BatchedWorld.step``, a Python
call per step, as the trainer calls it; at B = 1 also ``BatchedWorld.rollout`` of 64
steps per call, the multi-step entry point.

Two references, measured in the same run:

* lbforaging's Foraging 10x10 with 6 players, 3 food, sight 2 and random actions
  (one ``step`` call per step); ``ratio`` is the world's ``step`` at B = 1024 over it.
* Jumanji's Level-Based Foraging (JAX, the optional ``bench-jax`` extra; skipped with a
  message when it is not installed): 10x10, 6 agents, 3 food, sight 2, levels up to 3,
  100-step episodes, ``AutoResetWrapper``, random actions. One jitted ``lax.scan`` of 64
  steps per call, returning the stacked observations, rewards and done flags as
  ``rollout`` does; ``vmap``-ed over the worlds at B = 1024, and at B = 1 not vmapped
  (its reset is then a real ``lax.cond``, its fastest form). It runs in a process of its
  own with JAX on the CPU and XLA's CPU threading off
  (``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``, set
  before jax is imported), so the comparison is one core against one core; the cores it
  used (process CPU time over wall time) are reported. Every call is waited for
  (``block_until_ready``): JAX dispatches asynchronously, and a loop that does not wait
  times the dispatch, not the work. ``ratio_jumanji_B1024`` is the world's ``step`` at
  B = 1024 over Jumanji at B = 1024; ``ratio_jumanji_B1`` is ``rollout`` at B = 1 over
  Jumanji at B = 1.

Rounds interleave the references and the subject (lbforaging, Jumanji, world with the
tuned allocator, world with the default one; repeated), so drift of a shared machine
hits both sides of each ratio alike; each ratio is the median of its per-round ratios,
with their min and max. The last line is one JSON object.

    python bench/world.py [--quick]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEPS_PER_CALL = 64  # actions drawn ahead; steps per rollout / scan call
JAX_ENV = {
    "JAX_PLATFORMS": "cpu",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
}


def batched_rate(batch: int, seconds: float) -> float:
    """Agent-steps/s of ``BatchedWorld.step`` at ``batch`` worlds."""
    from testbed.world.batched import BatchedWorld
    from testbed.world.scenario import Scenario

    scenario = Scenario(horizon=100)
    world = BatchedWorld(scenario, batch)
    world.reset(0)
    actions = np.random.default_rng(0).integers(
        0, 6, size=(STEPS_PER_CALL, batch, scenario.n_robots)
    )
    for i in range(5):
        world.step(actions[i])
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions:
            world.step(a)
        steps += len(actions)
    return steps * batch * scenario.n_robots / (time.perf_counter() - start)


def rollout_rate(batch: int, seconds: float) -> float:
    """Agent-steps/s of ``BatchedWorld.rollout``, ``STEPS_PER_CALL`` steps per call."""
    from testbed.world.batched import BatchedWorld
    from testbed.world.scenario import Scenario

    scenario = Scenario(horizon=100)
    world = BatchedWorld(scenario, batch)
    world.reset(0)
    actions = np.random.default_rng(0).integers(
        0, 6, size=(STEPS_PER_CALL, batch, scenario.n_robots)
    )
    world.rollout(actions[:5])
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        world.rollout(actions)
        steps += len(actions)
    return steps * batch * scenario.n_robots / (time.perf_counter() - start)


def lbforaging_rate(seconds: float) -> float:
    from lbforaging.foraging.environment import ForagingEnv

    env = ForagingEnv(
        players=6,
        min_player_level=1,
        max_player_level=3,
        min_food_level=1,
        max_food_level=None,
        field_size=(10, 10),
        max_num_food=3,
        sight=2,
        max_episode_steps=100,
        force_coop=False,
    )
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 6, size=(1024, 6))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        out = env.step(tuple(int(a) for a in actions[steps % len(actions)]))
        steps += 1
        terminated, truncated = out[2], out[3]
        if np.all(terminated) or np.all(truncated):
            env.reset()
    return steps * 6 / (time.perf_counter() - start)


def measure(tuned: bool, seconds: float) -> dict[str, float]:
    """One measurement in a fresh process, so the allocator setting cannot leak between them."""
    code = (
        "import json, sys; sys.path.insert(0, '.');"
        "from bench.world import batched_rate, rollout_rate;"
        "from testbed.world.perf import tune_allocator;"
        f"tuned = tune_allocator() if {tuned} else False;"
        f"rates = {{f'B{{b}}': batched_rate(b, {seconds}) for b in (1, 64, 1024)}};"
        f"rates['rollout_B1'] = rollout_rate(1, {seconds});"
        "print(json.dumps(rates))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=_ROOT
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


# ------------------------------------------------------------------ Jumanji reference


def _jumanji_rollouts() -> dict[int, Any]:
    """Per batch size (1, 1024): a function timing the jitted 64-step scan for some seconds.

    Runs in the worker process only (it imports jax).
    """
    import jax
    import jax.numpy as jnp
    from jumanji.environments import LevelBasedForaging
    from jumanji.environments.routing.lbf.generator import RandomGenerator
    from jumanji.wrappers import AutoResetWrapper

    generator = RandomGenerator(
        grid_size=10, num_agents=6, num_food=3, fov=2, max_agent_level=3, force_coop=False
    )
    env = AutoResetWrapper(LevelBasedForaging(generator=generator, time_limit=100))
    timers = {}
    for batch in (1, 1024):
        if batch == 1:  # one env, unbatched: its reset is a real branch
            state, _ = jax.jit(env.reset)(jax.random.PRNGKey(0))
            env_step, shape = env.step, (STEPS_PER_CALL, 6)
        else:
            state, _ = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
            env_step, shape = jax.vmap(env.step), (STEPS_PER_CALL, batch, 6)

        def body(s: Any, a: Any, env_step: Any = env_step) -> tuple[Any, Any]:
            s, ts = env_step(s, a)
            return s, (ts.observation.agents_view, ts.reward, ts.last())

        scan = jax.jit(lambda s, a, body=body: jax.lax.scan(body, s, a))
        actions = jnp.asarray(np.random.default_rng(0).integers(0, 6, size=shape), jnp.int32)
        state, out = scan(state, actions)  # compile
        jax.block_until_ready(out)
        timers[batch] = _scan_timer(scan, state, actions, batch)
    return timers


def _scan_timer(scan: Any, state: Any, actions: Any, batch: int) -> Any:
    """A closure: run ``scan`` for some seconds, waiting for each call; agent-steps/s and cores."""
    import jax

    box = [state]

    def timed(seconds: float) -> tuple[float, float]:
        steps, start, cpu = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - start < seconds:
            box[0], out = scan(box[0], actions)
            jax.block_until_ready(out)
            steps += STEPS_PER_CALL
        wall = time.perf_counter() - start
        return steps * batch * 6 / wall, (time.process_time() - cpu) / wall

    return timed


def jax_worker() -> None:
    """Serve Jumanji measurements: a line with the seconds in, a JSON line of rates out."""
    timers = _jumanji_rollouts()
    print("ready", flush=True)
    for line in sys.stdin:
        seconds = float(line)
        rates: dict[str, float] = {}
        for batch, timed in timers.items():
            rate, cores = timed(seconds)
            rates[f"B{batch}"], rates[f"cores_B{batch}"] = rate, cores
        print(json.dumps(rates), flush=True)


class Jumanji:
    """The Jumanji worker process: compiled once, measured once per round."""

    def __init__(self) -> None:
        env = {**os.environ, **JAX_ENV}  # before jax is imported, in the worker
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--jax-worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=_ROOT,
            env=env,
        )
        if self._line() != "ready":
            raise RuntimeError("the Jumanji worker did not start")

    def _line(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.readline().strip()

    def measure(self, seconds: float) -> dict[str, float]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{seconds}\n")
        self.proc.stdin.flush()
        return dict(json.loads(self._line()))

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def jumanji_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ("jax", "jumanji", "tree"))


# ------------------------------------------------------------------------------- main


def _spread(ratios: list[float]) -> dict[str, float]:
    return {
        "median": float(np.median(ratios)),
        "min": float(np.min(ratios)),
        "max": float(np.max(ratios)),
    }


def _medians(rounds: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.median([r[k] for r in rounds])) for k in rounds[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short rounds (about 2 minutes)")
    parser.add_argument("--jax-worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.jax_worker:
        jax_worker()
        return
    rounds, seconds = (5, 1.0) if args.quick else (5, 4.0)
    jumanji = Jumanji() if jumanji_available() else None
    if jumanji is None:
        print(
            "Jumanji not installed (pip install -e '.[bench-jax]'): its reference is skipped",
            flush=True,
        )
    # interleaved rounds (references, then the world tuned and untuned, ...): machine drift
    # hits both sides alike; each ratio is the median of the per-round ratios
    anchors, jax_rounds, tuned_rounds, plain_rounds = [], [], [], []
    try:
        for _ in range(rounds):
            anchors.append(lbforaging_rate(seconds))
            if jumanji is not None:
                jax_rounds.append(jumanji.measure(seconds))
            tuned_rounds.append(measure(True, seconds))
            plain_rounds.append(measure(False, seconds))
    finally:
        if jumanji is not None:
            jumanji.close()
    tuned, plain = _medians(tuned_rounds), _medians(plain_rounds)
    ratio = _spread([t["B1024"] / a for t, a in zip(tuned_rounds, anchors, strict=True)])
    plain_ratio = _spread([p["B1024"] / a for p, a in zip(plain_rounds, anchors, strict=True)])
    for name, rates in (("tuned allocator", tuned), ("default allocator", plain)):
        for key, rate in rates.items():
            print(f"batched world {key:>10} ({name}): {rate:14,.0f} agent-steps/s")
    anchor = float(np.median(anchors))
    print(f"lbforaging (10x10, 6 players, 3 food, sight 2): {anchor:,.0f} agent-steps/s")
    print(
        f"ratio B1024 / lbforaging over {rounds} interleaved rounds: median "
        f"{ratio['median']:.0f} (min {ratio['min']:.0f}, max {ratio['max']:.0f})"
    )
    result: dict[str, Any] = {
        "lbforaging": anchor,
        **{f"batched_{k}": v for k, v in tuned.items()},
        **{f"batched_{k}_default_allocator": v for k, v in plain.items()},
        "ratio": ratio["median"],
        "ratio_min": ratio["min"],
        "ratio_max": ratio["max"],
        "ratio_default_allocator": plain_ratio["median"],
        "rounds": rounds,
        "target": 200,
        "jumanji": None,
    }
    if jax_rounds:
        jax_rates = _medians(jax_rounds)
        pairs = list(zip(tuned_rounds, jax_rounds, strict=True))
        at_1024 = _spread([t["B1024"] / j["B1024"] for t, j in pairs])
        at_1 = _spread([t["rollout_B1"] / j["B1"] for t, j in pairs])
        for batch in (1024, 1):
            print(
                f"Jumanji LBF B{batch:<5} (jit + scan{' + vmap' if batch > 1 else ''}, one core): "
                f"{jax_rates[f'B{batch}']:14,.0f} agent-steps/s "
                f"({jax_rates[f'cores_B{batch}']:.2f} cores used)"
            )
        for name, spread in (("step B1024", at_1024), ("rollout B1", at_1)):
            print(
                f"ratio {name} / Jumanji over {rounds} interleaved rounds: median "
                f"{spread['median']:.2f} (min {spread['min']:.2f}, max {spread['max']:.2f})"
            )
        result.update(
            jumanji={f"B{b}": jax_rates[f"B{b}"] for b in (1, 1024)},
            jumanji_cores={f"B{b}": jax_rates[f"cores_B{b}"] for b in (1, 1024)},
            ratio_jumanji_B1024=at_1024["median"],
            ratio_jumanji_B1024_min=at_1024["min"],
            ratio_jumanji_B1024_max=at_1024["max"],
            ratio_jumanji_B1=at_1["median"],
            ratio_jumanji_B1_min=at_1["min"],
            ratio_jumanji_B1_max=at_1["max"],
            target_jumanji_B1024=2,
            target_jumanji_B1=1,
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()

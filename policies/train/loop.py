"""Training on many worlds at once: the DQN loop, read top to bottom.

``train(kind, scenario, config, seed)`` runs DQN (``kind = "dqn"``) or CE-DQN
(``"cedqn"``) on a :class:`BatchedWorld` of ``config.n_worlds`` worlds and returns the
trained policy with a per-episode learning curve. One iteration of the loop: act
epsilon-greedily for every robot of every world (numpy forward), step the worlds,
exchange messages, store the world step in replay, record ended episodes, then
``updates_per_step`` TD updates.

What differs between runs enters the loop as hooks whose defaults do nothing:

* messages (``policies.train.mailbox``): CE-DQN's gate decides who sends, the mailbox
  carries copies in the communication model the runtime shares (``testbed.world.comms``:
  late delivery, ages in ticks), and the gate learns once per iteration; DQN's
  ``NoMessages`` hears and sends nothing;
* faults (``policies.train.faults``): with ``fault_training``, each episode's sensor,
  actuator, hazard and message levels; ``NoFaults`` otherwise;
* the warm start (``start_from``): a DQN whose Q the run starts from;
* the learning curve (``policies.train.curves.Curve``), one row per ended episode.

Determinism: every random number comes from generators seeded by
``SeedSequence(seed)`` (worlds, exploration, replay sampling, faults,
network init via a torch Generator), and torch and numpy's BLAS run on one
thread, so a seed reproduces the run exactly on one machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from threadpoolctl import threadpool_limits

from policies.cedqn import CEDQNPolicy, initialise_from_dqn
from policies.checkpoint_files import KINDS
from policies.dqn import DQNPolicy, QLearner, explore
from policies.memory import Memory
from policies.message_layout import integrated_size
from policies.replay_buffer import ReplayBuffer
from policies.train.config import TrainConfig, default_config
from policies.train.curves import Curve, write_curve
from policies.train.faults import training_faults
from policies.train.mailbox import Messages, NoMessages
from testbed.world.batched import BatchedWorld
from testbed.world.hazard import crash_draws
from testbed.world.observe import observation_size
from testbed.world.rules import message_costs
from testbed.world.scenario import Scenario

LearnedPolicy = DQNPolicy | CEDQNPolicy


def make_policy(
    kind: str, scenario: Scenario, config: TrainConfig, generator: torch.Generator
) -> LearnedPolicy:
    if kind == "dqn":
        return DQNPolicy(scenario, config, generator)
    if kind == "cedqn":
        return CEDQNPolicy(scenario, config, generator)
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


def training_scenario(scenario: Scenario, config: TrainConfig) -> Scenario:
    """The scenario with the config's optional reward overrides (shaping, message cost)."""
    changes: dict[str, object] = {}
    if config.failed_lift is not None:
        changes["rewards.failed_lift"] = config.failed_lift
    if config.message_cost is not None:
        changes["rewards.message_cost"] = config.message_cost
    return scenario.with_(**changes) if changes else scenario


def share_lift_rewards(
    rewards: np.ndarray,
    env_rewards: np.ndarray,
    success: np.ndarray,
    alive: np.ndarray,
    step_cost: float,
    w: float,
) -> np.ndarray:
    """The rewards replay stores: with team-reward weight ``w > 0``, each live robot's
    lift share is mixed with the team's summed lift reward, ``(1 - w) * own + w * team``.

    ``env_rewards`` [B, N] are the world's (lift share minus step and failed-lift
    costs), ``rewards`` the same minus message costs, ``success`` [B, N] marks robots
    whose lift succeeded (they paid no failed-lift cost), ``alive`` [B, N] the robots
    alive during the step. Only the lift part is shared, with live robots only; costs
    stay with the robot that paid them, so each robot still learns what its own steps,
    failed lifts and messages cost.
    """
    if w <= 0.0:
        return rewards
    lift = np.where(success, env_rewards + step_cost, 0.0)
    team = lift.sum(axis=1, keepdims=True)
    return rewards + w * (np.where(alive, team, 0.0) - lift)


def epsilon_at(step: int, config: TrainConfig, episodes: int = 0) -> float:
    """Linear decay from ``eps_start`` to ``eps_end`` over ``eps_fraction`` of training:
    of ``total_steps`` world transitions, or with an episode budget of its ``episodes``."""
    if config.total_episodes is not None:
        frac = min(1.0, episodes / max(1.0, config.eps_fraction * config.total_episodes))
    else:
        frac = min(1.0, step / max(1.0, config.eps_fraction * config.total_steps))
    return config.eps_start + frac * (config.eps_end - config.eps_start)


@dataclass
class TrainResult:
    policy: LearnedPolicy
    kind: str
    scenario: Scenario
    config: TrainConfig
    seed: int
    curve: pd.DataFrame
    wall_time: float
    summary: dict[str, float] = field(default_factory=dict)


def summarize(curve: pd.DataFrame, wall_time: float, tail: float = 0.1) -> dict[str, float]:
    """Headline numbers of a curve: its last ``tail`` share of episodes."""
    out: dict[str, float] = {"episodes": float(len(curve)), "wall_time_s": wall_time}
    if len(curve):
        last = curve.tail(max(1, int(len(curve) * tail)))
        out["final_return"] = float(last["return"].mean())
        out["final_success"] = float(last["success"].mean())
        out["final_send_rate"] = float(last["send_rate"].mean())
    return out


def replay_fields(
    obs_size: int, n: int, b_size: int | None, mem_size: int = 0
) -> dict[str, tuple[tuple[int, ...], type]]:
    """The replay row of one world step: every robot's transition, its memory block
    (``mem_size``) and the messages it heard (``b_size``: CE-DQN) before and after."""
    fields: dict[str, tuple[tuple[int, ...], type]] = {
        "obs": ((n, obs_size), np.float32),
        "next_obs": ((n, obs_size), np.float32),
        "action": ((n,), np.int64),
        "reward": ((n,), np.float32),
        "done": ((), np.float32),
        "alive": ((n,), np.float32),
    }
    if mem_size:
        fields["mem"] = ((n, mem_size), np.float32)
        fields["next_mem"] = ((n, mem_size), np.float32)
    if b_size is not None:
        fields["b"] = ((n, b_size), np.float32)
        fields["next_b"] = ((n, b_size), np.float32)
    return fields


def _robot_major(a: np.ndarray) -> torch.Tensor:
    """[rows, N, ...] -> contiguous tensor [N, rows, ...]."""
    return torch.from_numpy(np.ascontiguousarray(np.swapaxes(a, 0, 1)))


def train(
    kind: str,
    scenario: Scenario,
    config: TrainConfig | None = None,
    seed: int = 0,
    *,
    progress: bool = True,
    curve_path: str | Path | None = None,
    first_phase: TrainResult | None = None,
) -> TrainResult:
    """Train a ``kind`` policy on ``scenario``; returns it with its learning curve.

    ``config`` defaults to the kind's (``default_config``). With a warm start,
    ``first_phase`` is its DQN phase already trained (``config.dqn_phase()``, same scenario
    and seed, e.g. a campaign's stored ``dqn``); it is trained here otherwise."""
    config = config or default_config(kind)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        # numpy's BLAS too: CE-DQN's gate labels are [N, N * rows] products that took
        # ~30 ms each with default OpenBLAS threads on a loaded 2-core machine, ~1 ms on one
        with threadpool_limits(limits=1):
            if config.warm_start is not None:
                result = _train_warm(kind, scenario, config, seed, progress, first_phase)
            else:
                result = _train(kind, scenario, config, seed, progress)
    finally:
        torch.set_num_threads(threads)
    if curve_path is not None:
        write_curve(result.curve, curve_path)
    return result


def _train_warm(
    kind: str,
    scenario: Scenario,
    config: TrainConfig,
    seed: int,
    progress: bool,
    first: TrainResult | None = None,
) -> TrainResult:
    """A policy warm-started from DQN (``TrainConfig.warm_start``): the DQN phase is the DQN
    a campaign trains with this config and seed; the second phase (CE-DQN with messages,
    or for ``kind = "dqn"`` the same DQN trained on: the control that tells a message
    effect from an effect of training longer) draws its worlds and exploration from a
    sixth stream of the seed. One curve holds both phases, in order, its ``phase`` column
    0 for the DQN phase and 1 for the second."""
    warm = config.warm_start
    assert warm is not None
    if first is None:
        first = _train("dqn", scenario, config.dqn_phase(), seed, progress)
    elif (first.kind, first.config, first.scenario, first.seed) != (
        "dqn",
        config.dqn_phase(),
        scenario,
        seed,
    ):
        raise ValueError("first_phase: not the DQN phase of this config, scenario and seed")
    fine = config.model_copy(
        update={
            "total_steps": warm.steps,
            "eps_start": warm.eps_start,
            "total_episodes": None,
            "lr": warm.lr or config.lr,
        }
    )
    dqn = first.policy
    assert isinstance(dqn, DQNPolicy)
    stream = np.random.SeedSequence(seed).spawn(6)[5]
    second = _train(kind, scenario, fine, seed, progress, start_from=dqn, root=stream)
    tail = second.curve.assign(phase=1)
    tail["episode"] += len(first.curve)
    tail["step"] += first.curve["step"].max() if len(first.curve) else 0.0
    tail["wall_s"] += first.wall_time
    curve = pd.concat([first.curve.assign(phase=0), tail], ignore_index=True)
    wall = first.wall_time + second.wall_time
    summary = summarize(second.curve, wall)
    summary["episodes"] = float(len(curve))
    return TrainResult(second.policy, kind, scenario, config, seed, curve, wall, summary)


def _train(
    kind: str,
    scenario: Scenario,
    config: TrainConfig,
    seed: int,
    progress: bool,
    start_from: DQNPolicy | None = None,
    root: np.random.SeedSequence | None = None,
) -> TrainResult:
    """One training run; ``start_from`` warm-starts the policy's Q from a DQN, ``root``
    replaces ``SeedSequence(seed)`` as the source of the run's streams."""
    start = time.perf_counter()
    root = root or np.random.SeedSequence(seed)
    world_seed, act_seed, replay_seed, torch_seed, message_seed = root.spawn(5)
    act_rng, replay_rng = np.random.default_rng(act_seed), np.random.default_rng(replay_seed)
    torch.manual_seed(int(torch_seed.generate_state(1)[0]))
    generator = torch.Generator().manual_seed(int(torch_seed.generate_state(2)[1]))

    # the policy, its learner, and the hooks
    train_scenario = training_scenario(scenario, config)
    policy = make_policy(kind, scenario, config, generator)
    if start_from is not None:  # warm start: CE-DQN reads b with zero weights, DQN goes on
        if isinstance(policy, CEDQNPolicy):
            initialise_from_dqn(policy, start_from)
        else:
            policy.q.copy_from(start_from.q)
    learner = QLearner(policy.q, config)
    worlds, n = config.n_worlds, scenario.n_robots
    faults = training_faults(config, scenario, worlds, root)
    messages = NoMessages()
    if isinstance(policy, CEDQNPolicy):
        cost = train_scenario.rewards.message_cost
        messages = Messages(
            policy, config, worlds, cost, np.random.default_rng(message_seed), faults
        )
    curve = Curve(worlds, faults.columns, start)

    world = BatchedWorld(train_scenario, worlds)
    obs = faults.sense(world.reset(world_seed.spawn(worlds)))
    b_size = integrated_size(scenario) if isinstance(policy, CEDQNPolicy) else None
    buffer = ReplayBuffer(
        config.buffer_size, replay_fields(observation_size(scenario), n, b_size, policy.mem_size)
    )
    memory = Memory(config.memory, scenario, config.memory_horizon, worlds * n)
    all_rows = np.arange(worlds * n)
    losses: list[float] = []
    iterations = -(-config.total_steps // worlds)
    bar = _progress_bar(kind, seed, progress)
    with bar:
        task = bar.add_task("train", total=iterations * worlds, status="")
        for it in range(iterations):
            steps = it * worlds
            if config.total_episodes is not None and len(curve) >= config.total_episodes:
                break
            eps = epsilon_at(steps, config, len(curve))

            # act: epsilon-greedy on Q(observation, heard messages, memory); who sends
            mem = memory.features(obs.reshape(worlds * n, -1), all_rows).reshape(worlds, n, -1)
            q = policy.q.numpy_forward(policy.features(obs, messages.heard, mem))
            actions = explore(q.argmax(axis=-1).T, eps, act_rng)
            alive = world.state.alive.copy()
            send = messages.decide(obs, alive, eps, act_rng)

            # step the worlds; what robots sense of the step's end; messages arrive
            result = world.step(faults.slip(actions))
            rewards = result.rewards - message_costs(send, train_scenario.rewards)
            learn_rewards = share_lift_rewards(
                rewards,
                result.rewards,
                result.info["lift_success"],
                alive,
                train_scenario.rewards.step_cost,
                config.team_reward,
            )
            next_obs = faults.sense(result.info["final_obs"])  # a new episode's first later
            memory.push(obs.reshape(worlds * n, -1), actions.reshape(-1), all_rows)
            next_mem = memory.features(next_obs.reshape(worlds * n, -1), all_rows)
            heard_next = messages.exchange(obs, send)

            # store the world step
            row = {
                "obs": obs,
                "next_obs": next_obs,
                "action": actions,
                "reward": learn_rewards.astype(np.float32),
                "done": result.terminated.astype(np.float32),
                "alive": alive.astype(np.float32),
            }
            if policy.mem_size:
                row["mem"], row["next_mem"] = mem, next_mem.reshape(worlds, n, -1)
            if messages.heard is not None and heard_next is not None:
                row["b"], row["next_b"] = messages.heard, heard_next
            buffer.add(**row)
            curve.step(result, rewards, send, alive, steps + worlds, eps, losses, faults.record)

            # new episodes where one ended; robots that die
            done = result.info["done"]
            obs = faults.new_episodes(result.obs, next_obs, done)
            finished = np.nonzero(done)[0]
            if len(finished):
                memory.reset((finished[:, None] * n + np.arange(n)).ravel())
            messages.new_episodes(finished)
            if config.robot_dropout > 0.0:
                world.kill(crash_draws(act_rng, (worlds, n), config.robot_dropout))
                obs = world.observe()
            obs = faults.hazard(world, obs)

            # learn
            if len(buffer) >= max(config.learning_starts, 1):
                for _ in range(config.updates_per_step):
                    losses.append(_update(policy, learner, buffer, replay_rng, config))
                messages.learn(buffer, replay_rng)

            if progress and (it % 50 == 0 or it == iterations - 1):
                bar.update(task, completed=(it + 1) * worlds, status=curve.status(eps))

    wall = time.perf_counter() - start
    frame = curve.frame()
    return TrainResult(policy, kind, scenario, config, seed, frame, wall, summarize(frame, wall))


def _progress_bar(kind: str, seed: int, progress: bool) -> Progress:
    return Progress(
        TextColumn(f"[bold]{kind}[/] seed {seed}"),
        BarColumn(),
        TextColumn("{task.completed:,}/{task.total:,} steps"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        disable=not progress,
        transient=True,
    )


def _update(
    policy: LearnedPolicy,
    learner: QLearner,
    buffer: ReplayBuffer,
    rng: np.random.Generator,
    config: TrainConfig,
) -> float:
    batch = buffer.sample(config.batch_size, rng)
    x = policy.features(batch["obs"], batch.get("b"), batch.get("mem"))
    next_x = policy.features(batch["next_obs"], batch.get("next_b"), batch.get("next_mem"))
    n = batch["action"].shape[1]
    done = np.broadcast_to(batch["done"][:, None], (len(batch["done"]), n))
    return learner.update(
        torch.from_numpy(x),
        _robot_major(batch["action"]),
        _robot_major(batch["reward"]),
        torch.from_numpy(next_x),
        _robot_major(done),
        _robot_major(batch["alive"]),
    )

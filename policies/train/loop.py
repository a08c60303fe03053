"""Training on many worlds at once, and greedy evaluation.

``train(kind, scenario, config, seed)`` runs DQN (``kind = "dqn"``) or CE-DQN
(``"cedqn"``) on a :class:`BatchedWorld` of ``config.n_worlds`` worlds and
returns the trained policy with a per-episode learning curve. One loop
iteration: act epsilon-greedily for every robot of every world (numpy
forward), step the worlds, (CE-DQN) put sent messages on the channel and
hand over what has arrived, in the communication model the runtime shares
(``testbed.world.comms``: late delivery, ages in ticks), store the world step in
replay, then ``updates_per_step`` TD updates (and, for CE-DQN, one gate
update).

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

from policies.base import Policy
from policies.cedqn import CEDQNPolicy, GateLearner, initialise_from_dqn
from policies.checkpoint_files import KINDS
from policies.dqn import DQNPolicy, QLearner, explore
from policies.memory import Memory
from policies.messages import integrated_size
from policies.replay_buffer import ReplayBuffer
from policies.train.config import TrainConfig, default_config
from policies.train.curves import write_curve
from policies.train.faults import FAULTS, EpisodeFaults
from testbed.world.batched import BatchedWorld
from testbed.world.comms import DelayDraw, IidChannel, Mailbox
from testbed.world.hazard import crash_draws
from testbed.world.observe import observation_size
from testbed.world.protocol import communicating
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


def training_mailbox(
    config: TrainConfig,
    batch: int,
    n_robots: int,
    message_size: int,
    rng: np.random.Generator,
    faults: EpisodeFaults | None = None,
) -> Mailbox:
    """The trainer's mailbox: the shared communication model on an independent channel.

    By default a copy sent at tick ``k`` is lost with ``message_dropout`` and otherwise
    arrives at ``k + 1 + U{0..message_delay}``; with ``config.network`` the channel draws
    that network's long-run loss rate and its delay law (in periods of
    ``network_period``) instead; with ``faults`` (training under faults) each world's
    episode loss and delay levels.
    """
    delay: DelayDraw | None = None
    network, period, extra = config.network, config.network_period, config.message_delay

    def network_delay(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        assert network is not None
        return network.delay.draw(rng, shape) / period

    def late(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return 1.0 + rng.integers(0, extra + 1, size=shape)

    loss: float | np.ndarray
    if faults is not None:
        loss, delay = faults.levels["message_loss"], faults.message_delay
    elif network is not None:
        loss, delay = network.loss.stationary_loss(), network_delay
    else:
        loss, delay = config.message_dropout, (late if extra else None)

    channel = IidChannel(batch, n_robots, message_size, rng, loss=loss, delay=delay)
    offset = -1.0 if config.message_model == "legacy" else 0.0
    phases = rng.spawn(1)[0] if config.message_model == "async" else None
    return Mailbox(batch, n_robots, message_size, channel, age_offset=offset, phase_rng=phases)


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


def _fields(
    obs_size: int, n: int, b_size: int | None, mem_size: int = 0
) -> dict[str, tuple[tuple[int, ...], type]]:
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
    second = _train(kind, scenario, fine, seed, progress, dqn, stream)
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
    init: DQNPolicy | None = None,
    root: np.random.SeedSequence | None = None,
) -> TrainResult:
    """One training run; ``init`` warm-starts the policy's Q from a DQN, ``root`` replaces
    ``SeedSequence(seed)`` as the source of the run's streams."""
    start = time.perf_counter()
    root = root or np.random.SeedSequence(seed)
    world_seed, act_seed, replay_seed, torch_seed, message_seed = root.spawn(5)
    act_rng, replay_rng = np.random.default_rng(act_seed), np.random.default_rng(replay_seed)
    torch.manual_seed(int(torch_seed.generate_state(1)[0]))
    generator = torch.Generator().manual_seed(int(torch_seed.generate_state(2)[1]))

    train_scenario = training_scenario(scenario, config)
    policy = make_policy(kind, scenario, config, generator)
    if init is not None:  # warm start: CE-DQN reads b with zero weights, DQN goes on
        if isinstance(policy, CEDQNPolicy):
            initialise_from_dqn(policy, init)
        else:
            policy.q.copy_from(init.q)
    learner = QLearner(policy.q, config)
    # the one question "is this CE-DQN?": its messages (talker) and its gate's learner
    talker = policy if isinstance(policy, CEDQNPolicy) else None
    cost = train_scenario.rewards.message_cost
    gate_learner = GateLearner(talker, config, cost) if talker is not None else None

    worlds, n = config.n_worlds, scenario.n_robots
    world = BatchedWorld(train_scenario, worlds)
    obs = world.reset(world_seed.spawn(worlds))
    faults = None
    if config.fault_training is not None:  # its own stream: the others draw as without it
        fault_seed = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, 6))
        window = (2 * scenario.sight_radius + 1) ** 2
        faults = EpisodeFaults(
            config.fault_training, worlds, window, np.random.default_rng(fault_seed)
        )
        obs = faults.sense(obs)
    mailbox = None
    if talker is not None:
        message_rng = np.random.default_rng(message_seed)
        mailbox = training_mailbox(config, worlds, n, talker.message_size, message_rng, faults)
    heard_now = mailbox.integrated(talker) if mailbox is not None and talker is not None else None
    buffer = ReplayBuffer(
        config.buffer_size,
        _fields(
            observation_size(scenario),
            n,
            integrated_size(scenario) if talker is not None else None,
            policy.mem_size,
        ),
    )
    memory = Memory(config.memory, scenario, config.memory_horizon, worlds * n)
    all_rows = np.arange(worlds * n)

    ep_return, ep_sent, ep_alive_steps = np.zeros(worlds), np.zeros(worlds), np.zeros(worlds)
    rows: list[dict[str, float]] = []
    losses: list[float] = []
    iterations = -(-config.total_steps // worlds)
    bar = Progress(
        TextColumn(f"[bold]{kind}[/] seed {seed}"),
        BarColumn(),
        TextColumn("{task.completed:,}/{task.total:,} steps"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        disable=not progress,
        transient=True,
    )
    with bar:
        task = bar.add_task("train", total=iterations * worlds, status="")
        for it in range(iterations):
            steps = it * worlds
            if config.total_episodes is not None and len(rows) >= config.total_episodes:
                break
            eps = epsilon_at(steps, config, len(rows))
            mem = memory.features(obs.reshape(worlds * n, -1), all_rows).reshape(worlds, n, -1)
            greedy = policy.q.numpy_forward(policy.features(obs, heard_now, mem)).argmax(axis=-1).T
            actions = explore(greedy, eps, act_rng)
            alive = world.state.alive.copy()
            send = np.zeros((worlds, n), dtype=bool)
            if isinstance(policy, CEDQNPolicy):
                send = policy.send_probability(obs) > policy.threshold
                coin = act_rng.random((worlds, n)) < eps
                send = np.where(coin, act_rng.random((worlds, n)) < 0.5, send) & alive

            result = world.step(faults.slip(actions) if faults is not None else actions)
            rewards = result.rewards - message_costs(send, train_scenario.rewards)
            learn_rewards = share_lift_rewards(
                rewards,
                result.rewards,
                result.info["lift_success"],
                alive,
                train_scenario.rewards.step_cost,
                config.team_reward,
            )
            next_obs = result.info["final_obs"]
            done = result.info["done"]
            if faults is not None:  # what the robots sense; a new episode's first view later
                next_obs = faults.sense(next_obs)
            memory.push(obs.reshape(worlds * n, -1), actions.reshape(-1), all_rows)
            next_mem = memory.features(next_obs.reshape(worlds * n, -1), all_rows).reshape(
                worlds, n, -1
            )
            heard_next = None
            if mailbox is not None and talker is not None:
                message = talker.encode(obs.reshape(worlds * n, -1)).reshape(worlds, n, -1)
                mailbox.send(send, message)
                mailbox.deliver()
                heard_next = mailbox.integrated(talker)
            row = {
                "obs": obs,
                "next_obs": next_obs,
                "action": actions,
                "reward": learn_rewards.astype(np.float32),
                "done": result.terminated.astype(np.float32),
                "alive": alive.astype(np.float32),
            }
            if policy.mem_size:
                row["mem"], row["next_mem"] = mem, next_mem
            if heard_now is not None and heard_next is not None:
                row["b"], row["next_b"] = heard_now, heard_next
            buffer.add(**row)

            ep_return += rewards.sum(axis=1)
            ep_sent += send.sum(axis=1)
            ep_alive_steps += alive.sum(axis=1)
            for w in np.nonzero(done)[0]:
                length = int(result.info["t"][w])
                rows.append(
                    {
                        "episode": float(len(rows)),
                        "world": float(w),
                        "step": float(steps + worlds),
                        "wall_s": time.perf_counter() - start,
                        "return": float(ep_return[w]),
                        "success": float(result.terminated[w]),
                        "completion_time": float(length) if result.terminated[w] else np.nan,
                        "length": float(length),
                        "lifted": float(result.info["lifted"][w]),
                        "messages_per_step": float(ep_sent[w] / max(length, 1)),
                        "send_rate": float(ep_sent[w] / max(ep_alive_steps[w], 1.0)),
                        "epsilon": eps,
                        "loss": float(np.mean(losses[-100:])) if losses else np.nan,
                        **(faults.record(int(w)) if faults is not None else {}),
                    }
                )
            ep_return[done], ep_sent[done], ep_alive_steps[done] = 0.0, 0.0, 0.0

            obs = result.obs
            finished = np.nonzero(done)[0]
            if faults is not None:
                faults.redraw(finished)
                obs = np.where(done[:, None, None], obs, next_obs)
                if len(finished):
                    obs[finished] = faults.sense(result.obs[finished], finished)
            if len(finished):
                memory.reset((finished[:, None] * n + np.arange(n)).ravel())
            if mailbox is not None and talker is not None:
                mailbox.clear(finished)
                heard_now = mailbox.integrated(talker)
            if config.robot_dropout > 0.0:
                world.kill(crash_draws(act_rng, (worlds, n), config.robot_dropout))
                obs = world.observe()
            if faults is not None and faults.spec.robot_dropout[1] > 0.0:
                dying = faults.deaths((worlds, n)) & world.state.alive
                if dying.any():
                    world.kill(dying)
                    obs = faults.sense(world.observe())

            if len(buffer) >= max(config.learning_starts, 1):
                for _ in range(config.updates_per_step):
                    losses.append(_update(policy, learner, buffer, replay_rng, config))
                if gate_learner is not None:
                    g = buffer.sample(config.gate_batch, replay_rng)
                    gate_learner.update(g["obs"], g["b"], g["alive"], g.get("mem"))

            if progress and (it % 50 == 0 or it == iterations - 1):
                recent = rows[-50:]
                status = ""
                if recent:
                    ok = np.mean([r["success"] for r in recent])
                    ret = np.mean([r["return"] for r in recent])
                    status = f"eps {eps:.2f} success {ok:.0%} return {ret:.2f}"
                bar.update(task, completed=(it + 1) * worlds, status=status)

    wall = time.perf_counter() - start
    fault_columns = [f"fault_{name}" for name in FAULTS] if faults is not None else []
    curve = pd.DataFrame(rows, columns=CURVE_COLUMNS + fault_columns)
    return TrainResult(policy, kind, scenario, config, seed, curve, wall, summarize(curve, wall))


CURVE_COLUMNS = [
    "episode",
    "world",
    "step",
    "wall_s",
    "return",
    "success",
    "completion_time",
    "length",
    "lifted",
    "messages_per_step",
    "send_rate",
    "epsilon",
    "loss",
]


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


def evaluate(
    policy: Policy,
    scenario: Scenario,
    episodes: int = 100,
    seed: int = 0,
    n_worlds: int | None = None,
    message_dropout: float = 0.0,
) -> pd.DataFrame:
    """Run ``episodes`` full episodes through the protocol's ``act``; one row per episode.

    Worlds are batched; each finished world is replaced until ``episodes``
    have ended. Communicating policies get a ``testbed.world.comms.Mailbox`` whose
    copies are lost with ``message_dropout`` and otherwise arrive at the next
    tick. Columns: success, completion_time (NaN when censored), length,
    return, messages_per_step.
    """
    worlds = min(episodes, n_worlds or 50)
    n = scenario.n_robots
    world_seed, act_seed, message_seed = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(act_seed)
    world = BatchedWorld(scenario, worlds)
    obs = world.reset(world_seed.spawn(worlds))
    robots = np.tile(np.arange(n), worlds)
    talker = communicating(policy)
    mailbox = None
    if talker is not None:
        channel_rng = np.random.default_rng(message_seed)
        channel = IidChannel(worlds, n, talker.message_size, channel_rng, loss=message_dropout)
        mailbox = Mailbox(worlds, n, talker.message_size, channel)
    reset_fn = getattr(policy, "reset", None)
    if callable(reset_fn):
        reset_fn()
    ep_return, ep_sent = np.zeros(worlds), np.zeros(worlds)
    started = worlds
    active = np.ones(worlds, dtype=bool)
    rows: list[dict[str, float]] = []
    while active.any():
        integrated = None
        if mailbox is not None and talker is not None:
            mailbox.deliver()
            integrated = mailbox.integrated(talker).reshape(worlds * n, -1)
        decision = policy.act(obs.reshape(worlds * n, -1), robots, integrated, rng)
        result = world.step(decision.actions.reshape(worlds, n))
        sent = np.zeros((worlds, n))
        if mailbox is not None and talker is not None:  # every tick, so the clock advances
            send = np.zeros((worlds, n), dtype=bool)
            message = np.zeros((worlds, n, talker.message_size), dtype=np.float32)
            if decision.send is not None and decision.message is not None:
                send, message = (
                    decision.send.reshape(worlds, n),
                    decision.message.reshape(worlds, n, -1),
                )
            sent = send.astype(float)
            mailbox.send(send, message)
        ep_return += result.rewards.sum(axis=1) - message_costs(sent, scenario.rewards).sum(1)
        ep_sent += sent.sum(axis=1)
        done = result.info["done"] & active
        for w in np.nonzero(done)[0]:
            length = int(result.info["t"][w])
            rows.append(
                {
                    "success": float(result.terminated[w]),
                    "completion_time": float(length) if result.terminated[w] else np.nan,
                    "length": float(length),
                    "return": float(ep_return[w]),
                    "messages_per_step": float(ep_sent[w] / max(length, 1)),
                }
            )
            if started < episodes:
                started += 1
            else:
                active[w] = False
        ep_return[done], ep_sent[done] = 0.0, 0.0
        ended = np.nonzero(result.info["done"])[0]
        if mailbox is not None:
            mailbox.clear(ended)
        if len(ended) and isinstance(policy, DQNPolicy | CEDQNPolicy):
            # a new episode starts in these worlds: forget their robots' memory
            policy.reset((ended[:, None] * n + np.arange(n)).ravel())
        obs = result.obs
    return pd.DataFrame(rows[:episodes])

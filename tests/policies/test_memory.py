"""Policy-side memory: features, per-robot state at batch 1, resets, training, checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from policies.checkpoint import load, save
from policies.checkpoint_files import metadata_sha256, read_metadata
from policies.dqn import DQNPolicy
from policies.lockstep import lockstep_episodes
from policies.memory import Memory
from policies.memory_layout import memory_layout, memory_size
from policies.train.config import TrainConfig
from policies.train.loop import train
from testbed.world.batched import BatchedWorld
from testbed.world.observe import observation_size
from testbed.world.scenario import Scenario

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)
BUDGET = TrainConfig(
    total_steps=400, n_worlds=8, learning_starts=16, batch_size=16, buffer_size=500
)


def _obs_at(cells: list[tuple[int, int]], scenario: Scenario = TINY) -> np.ndarray:
    """Observations whose only content is the own position (row, col) of each entry."""
    obs = np.zeros((len(cells), observation_size(scenario)), dtype=np.float32)
    scale = scenario.grid_size - 1
    for k, (r, c) in enumerate(cells):
        obs[k, -3], obs[k, -2], obs[k, -1] = r / scale, c / scale, 1.0
    return obs


def test_memory_sizes_and_layout() -> None:
    assert memory_size("none") == 0
    assert memory_size("last_action") == 6
    assert memory_size("last_action_visits") == 7
    blocks = memory_layout("last_action_visits", 8)["blocks"]
    assert isinstance(blocks, list)
    assert blocks[1] == {
        "name": "visits",
        "size": 1,
        "horizon": 8,
    }
    with pytest.raises(ValueError, match="memory must be one of"):
        memory_size("lstm")


def test_last_action_and_visit_count() -> None:
    mem = Memory("last_action_visits", TINY, horizon=4, rows=2)
    rows = np.array([0, 1])
    first = mem.features(_obs_at([(1, 1), (2, 2)]), rows)
    assert np.all(first == 0.0)  # nothing remembered at an episode start
    # robot row 0 oscillates between (1, 1) and (1, 2); row 1 walks away
    for cell0, cell1, a in [((1, 1), (2, 2), 4), ((1, 2), (2, 3), 3), ((1, 1), (3, 3), 4)]:
        mem.push(_obs_at([cell0, cell1]), np.array([a, 2]), rows)
    f = mem.features(_obs_at([(1, 2), (4, 3)]), rows)
    assert np.array_equal(f[:, :6].argmax(axis=1), [4, 2])
    assert f[:, :6].sum(axis=1).tolist() == [1.0, 1.0]
    assert f[0, 6] == pytest.approx(1 / 4)  # (1, 2) seen once among the last 4 cells
    assert f[1, 6] == 0.0
    mem.push(_obs_at([(1, 2), (4, 3)]), np.array([3, 2]), rows)
    mem.push(_obs_at([(1, 1), (4, 4)]), np.array([4, 2]), rows)
    f = mem.features(_obs_at([(1, 2), (4, 4)]), rows)
    assert f[0, 6] == pytest.approx(2 / 4)  # ring of 4: (1,2) (1,1) (1,2) (1,1)
    assert f[1, 6] == pytest.approx(1 / 4)
    mem.reset(np.array([0]))
    f = mem.features(_obs_at([(1, 2), (4, 4)]), rows)
    assert np.all(f[0] == 0.0) and f[1].sum() > 0.0


def test_batch1_state_is_keyed_by_robot_and_reset() -> None:
    config = TrainConfig(memory="last_action", eval_epsilon=0.0)
    policy = DQNPolicy(TINY, config, __import__("torch").Generator().manual_seed(0))
    world = BatchedWorld(TINY, 1)
    obs = world.reset(0)[0]
    a0 = policy.act(obs[0][None], np.array([0])).actions[0]
    a2 = policy.act(obs[2][None], np.array([2])).actions[0]
    assert policy.memory.last[0] == a0 and policy.memory.last[2] == a2
    assert policy.memory.last[1] == -1  # robot 1 has not acted
    policy.reset()
    assert np.all(policy.memory.last == -1)


@pytest.mark.parametrize(
    ("kind", "memory", "shared"),
    [
        ("dqn", "last_action_visits", False),
        ("cedqn", "last_action_visits", False),
        ("dqn", "search", True),
        ("cedqn", "search", True),
    ],
)
def test_batch1_acting_matches_batched_acting(kind: str, memory: str, shared: bool) -> None:
    """One robot at a time (the SimPy runtime's pattern) gives the batched actions and memory."""
    config = BUDGET.model_copy(update={"memory": memory, "memory_horizon": 4, "shared": shared})
    result = train(kind, TINY, config, seed=2, progress=False)
    batched, single = result.policy, load_copy(result)
    batched.epsilon = single.epsilon = 0.0
    world = BatchedWorld(TINY, 1)
    obs = world.reset(3)
    n = TINY.n_robots
    batched.reset()
    single.reset()
    for _ in range(12):
        flat = obs.reshape(n, -1)
        together = batched.act(flat, np.arange(n)).actions
        alone = [single.act(flat[i][None], np.array([i])).actions[0] for i in range(n)]
        assert together.tolist() == alone
        obs = world.step(together.reshape(1, n)).obs
    # batched row k acts for robot k: memory row k * N + k; batch-1 row is the robot index
    rows = np.arange(n) * n + np.arange(n)
    assert np.array_equal(batched.memory.last[rows], single.memory.last[:n])
    assert np.array_equal(batched.memory.cells[rows], single.memory.cells[:n])
    assert np.array_equal(batched.memory.seen[rows], single.memory.seen[:n])
    assert np.array_equal(batched.memory.boxes[rows], single.memory.boxes[:n])


def load_copy(result: object) -> DQNPolicy:
    import tempfile

    from policies.train.loop import TrainResult

    assert isinstance(result, TrainResult)
    with tempfile.TemporaryDirectory() as tmp:
        path = save(Path(tmp) / "p", result.policy, TINY, result.config)
        return load(path, TINY)  # type: ignore[return-value]


@pytest.mark.parametrize("kind", ["dqn", "cedqn"])
def test_memory_training_checkpoint_round_trip(kind: str, tmp_path: Path) -> None:
    config = BUDGET.model_copy(update={"memory": "last_action_visits", "eval_epsilon": 0.05})
    result = train(kind, TINY, config, seed=1, progress=False)
    policy = result.policy
    assert policy.epsilon == 0.05
    b_size = getattr(policy, "b_size", 0)
    robot_id = TINY.n_robots if policy.shared else 0  # a shared network's one-hot robot id
    assert policy.q.in_size == observation_size(TINY) + 7 + b_size + robot_id
    path = save(tmp_path / "pol", policy, TINY, result.config)
    meta = read_metadata(path)
    assert meta["memory_layout"] == memory_layout("last_action_visits", 16)
    loaded = load(path, TINY)
    assert loaded.epsilon == 0.05 and loaded.mem_size == 7
    loaded.epsilon = policy.epsilon = 0.0
    a = lockstep_episodes(policy, TINY, episodes=6, seed=4)
    b = lockstep_episodes(loaded, TINY, episodes=6, seed=4)
    assert a.equals(b)
    # a layout that disagrees with the stored config is refused
    meta["memory_layout"]["size"] = 6
    meta["metadata_sha256"] = metadata_sha256(meta)  # vouched for: the layout check speaks
    Path(str(path).replace(".safetensors", ".json")).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="memory_layout"):
        load(path, TINY)


def test_old_checkpoints_load_without_memory(tmp_path: Path) -> None:
    config = BUDGET.model_copy(update={"memory": "none"})
    result = train("dqn", TINY, config, seed=1, progress=False)
    path = save(tmp_path / "old", result.policy, TINY, result.config)
    meta_path = Path(str(path).replace(".safetensors", ".json"))
    meta = json.loads(meta_path.read_text())
    for key in ("memory", "memory_horizon", "eval_epsilon"):
        meta["config"].pop(key)
    meta.pop("memory_layout")
    meta.pop("metadata_sha256")  # as saved before the metadata had a checksum
    meta_path.write_text(json.dumps(meta))
    loaded = load(path, TINY)
    assert loaded.mem_size == 0 and loaded.epsilon == 0.0


@pytest.mark.slow
def test_memory_fixes_greedy_cycles_on_team1() -> None:
    """The measured fix (docs/experiments/defaults.md): team 1, K = 20, default budget.

    Without memory a frozen greedy DQN cycles (~0 % success); with the default
    memory it mostly succeeds greedily, and at the default eval epsilon 0.05 it
    reaches the issue's 90 % target. About 2 minutes on one core.
    """
    from testbed.world.scenario import paper_team

    scenario = paper_team(1, task_size=20)
    with_memory = train("dqn", scenario, TrainConfig(), seed=0, progress=False).policy
    assert with_memory.epsilon == 0.05
    assert lockstep_episodes(with_memory, scenario, 100, seed=10_000)["success"].mean() >= 0.9
    with_memory.epsilon = 0.0
    greedy_memory = lockstep_episodes(with_memory, scenario, 100, seed=10_000)["success"].mean()
    memoryless = train("dqn", scenario, TrainConfig(memory="none"), seed=0, progress=False)
    memoryless.policy.epsilon = 0.0
    greedy_plain = lockstep_episodes(memoryless.policy, scenario, 100, seed=10_000)[
        "success"
    ].mean()
    assert greedy_memory >= greedy_plain + 0.3


def test_search_memory_staleness_and_remembered_box() -> None:
    """``search``: per-direction staleness of the cells last in view, nearest remembered box."""
    from policies.memory_layout import STALE_CAP

    mem = Memory("search", TINY, horizon=4, rows=1)
    rows = np.array([0])
    side = 2 * TINY.sight_radius + 1
    assert memory_size("search") == 14
    names = [b["name"] for b in memory_layout("search", 4)["blocks"]]  # type: ignore[index]
    assert names == ["last_action", "visits", "stale", "box"]
    # at (0, 0) on the 5 x 5 grid, sight 2: rows 0-2 x cols 0-2 in view, a heavy box at (2, 1)
    obs = _obs_at([(0, 0)])
    obs[0, (2 + 2) * side + (1 + 2)] = 2.0
    f = mem.features(obs, rows)[0, 7:]
    # nothing above or left of row/col 0; below: rows 1-4 (20 cells), 6 in view now, 14 never
    assert f[0] == 0.0 and f[2] == 0.0
    assert f[1] == pytest.approx(14 / 20) and f[3] == pytest.approx(14 / 20)
    assert f[4:].tolist() == pytest.approx([2 / 4, 1 / 4, 1.0])  # (dr, dc) / (G - 1), w / 2
    mem.push(obs, np.array([2]), rows)
    # walk to (4, 4): the box leaves the view but is remembered; the old view ages by 1 step
    far = _obs_at([(4, 4)])
    f = mem.features(far, rows)[0, 7:]
    assert f[4:].tolist() == pytest.approx([-2 / 4, -3 / 4, 1.0])
    # up from (4, 4): rows 0-3 (20 cells); in view now (age 0): rows 2-3 x cols 2-4 = 6;
    # seen 1 step ago: rows 0-2 x cols 0-2 minus (2, 2) = 8; never seen (capped): 6
    up = (8 * 1 / STALE_CAP + 6 * 1.0) / 20
    assert f[0] == pytest.approx(up)
    assert f[1] == 0.0 and f[3] == 0.0  # nothing below row 4 or right of col 4
    mem.push(far, np.array([0]), rows)
    # back near the box's cell and it is gone: forgotten
    gone = _obs_at([(1, 1)])
    assert np.all(mem.features(gone, rows)[0, 11:] == 0.0)
    mem.reset()
    assert np.all(mem.seen == -STALE_CAP) and np.all(mem.boxes == 0.0) and mem.clock[0] == 0


@pytest.mark.slow
def test_search_memory_and_sharing_fix_team4() -> None:
    """The measured fix (docs/experiments/defaults.md): team 4, K = 20, 200k steps.

    Frozen team-4 DQN with the old settings (visit memory, individual rewards,
    independent networks) succeeded 5 % of the time at epsilon 0.05 (robots
    patrol fixed territories); with the search memory, the team reward and one
    shared network, 96 %. About 1.5 minutes on one core.
    """
    from testbed.world.scenario import paper_team

    scenario = paper_team(4, task_size=20)
    config = TrainConfig(shared=True)
    assert config.memory == "search" and config.team_reward == 1.0
    policy = train("dqn", scenario, config, seed=0, progress=False).policy
    assert lockstep_episodes(policy, scenario, 100, seed=10_000)["success"].mean() >= 0.9
    old = TrainConfig(memory="last_action_visits", team_reward=0.0)
    before = train("dqn", scenario, old, seed=0, progress=False).policy
    assert lockstep_episodes(before, scenario, 100, seed=10_000)["success"].mean() <= 0.3


def test_checkpoints_keep_their_message_model(tmp_path: Path) -> None:
    """A CE-DQN checkpoint from before the shared communication model loads as trained
    (legacy ages: a fresh message has age 0), a current one as arrival (age 1), and a
    training network round-trips."""
    from faults.network import LossModel, NetworkConfig

    network = NetworkConfig(loss=LossModel(kind="bernoulli", p=0.25))
    config = BUDGET.model_copy(update={"network": network, "network_period": 2.0})
    result = train("cedqn", TINY, config, seed=1, progress=False)
    path = save(tmp_path / "new", result.policy, TINY, result.config)
    loaded = load(path, TINY)
    assert loaded.config.network == network and loaded.config.network_period == 2.0
    assert getattr(loaded, "fresh_age", None) == 1.0
    meta_path = Path(str(path).replace(".safetensors", ".json"))
    meta = json.loads(meta_path.read_text())
    for key in ("message_model", "network", "network_period"):
        meta["config"].pop(key)
    meta.pop("metadata_sha256")  # as saved before the metadata had a checksum
    meta_path.write_text(json.dumps(meta))
    old = load(path, TINY)
    assert old.config.message_model == "legacy" and getattr(old, "fresh_age", None) == 0.0


def test_damaged_weights_are_refused(tmp_path: Path) -> None:
    """One flipped byte in the weights is refused by its checksum; a checkpoint saved
    before checksums (no field) still loads."""
    result = train("dqn", TINY, BUDGET, seed=1, progress=False)
    path = save(tmp_path / "p", result.policy, TINY, result.config)
    assert load(path, TINY) is not None
    data = bytearray(path.read_bytes())
    data[-5] ^= 0x01  # a byte in the last tensor's data
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="checksum"):
        load(path, TINY)
    meta_path = Path(str(path).replace(".safetensors", ".json"))
    meta = json.loads(meta_path.read_text())
    meta.pop("weights_sha256")
    meta.pop("metadata_sha256")
    meta_path.write_text(json.dumps(meta))
    load(path, TINY)  # unchecked, as before checksums
    assert not list(tmp_path.glob("*.tmp"))


def test_search_memory_records_only_what_the_robot_sees() -> None:
    """A robot with a shorter sight than the window (per-kind sight) remembers a box it
    saw after walking away from it: the window entries beyond its sight are not "seen
    empty". A robot of the other kind, which sees the whole window, does see the cell
    empty and forgets the box (it was lifted)."""
    scenario = Scenario(grid_size=7, sight_radius=2).with_(
        **{"team.standard": 1, "team.disturbance": 1, "team.standard_sight": 1}
    )
    side = 5
    for robot, forgets in ((0, False), (1, True)):
        memory = Memory("search", scenario, 8, 2)
        rows = np.array([robot])
        seen_box = _obs_at([(3, 3)], scenario)
        seen_box[0, 2 * side + 3] = 1.0  # a box one cell right of (3, 3): within sight 1
        memory.push(seen_box, np.array([0]), rows)
        away = _obs_at([(3, 2)], scenario)  # one step left: the box is two cells away
        memory.push(away, np.array([0]), rows)
        box = memory.features(_obs_at([(3, 2)], scenario), rows)[0, -3:]
        if forgets:
            assert box.tolist() == [0.0, 0.0, 0.0]
        else:
            assert box[1] == pytest.approx(2 / 6) and box[2] > 0  # two columns right

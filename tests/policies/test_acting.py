"""The compiled batch-one decision (``policies.acting``) acts as the numpy path and as torch.

Three references, over long runs of every zoo entry in the asynchronous runtime (its
paper or scouts world, the paper campaign's runtime, exploration at the entry's
evaluation epsilon from the robots' streams):

* the numpy path (``Memory``'s kernels and ``EnsembleMLP.numpy_forward_members``, taken
  when the compiled one is switched off): the same episode records, and the same hash of
  every decision (robot, action, send, message bytes);
* torch: every decision's Q input through the torch module gives Q-values within
  ``Q_TOL`` of the compiled ones (relative to the largest |Q|, at least 1: float32
  rounding of three layers), and the same greedy action wherever the two best Q-values
  are more than twice that apart
  (closer pairs, about one decision in 600 on the scouts entries, are counted and must
  stay under 1 %); the gate's logit likewise, and its sign (the send decision at the
  threshold 0.5) wherever it is farther than that from 0;
* a shared network (one member, robot one-hot input) with fresh weights, for the
  one-hot layout the zoo does not hold.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from policies import acting, zoo
from policies.cedqn import CEDQNPolicy
from policies.checkpoint import load
from policies.dqn import DQNPolicy
from policies.messages import SLOT_HEADER, receiver_frame_row, slot_size, to_receiver_frame
from policies.train.config import TrainConfig
from testbed.evaluation import BASE_RUNTIME
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.world import protocol
from testbed.world.presets import preset
from testbed.world.protocol import Decision
from testbed.world.scenario import Scenario

Q_TOL = 2e-6  # relative to max(1, largest |Q|): about 16 float32 ulps; torch differs by 1-3
CONFIG = RuntimeConfig.model_validate(BASE_RUNTIME)
ENTRIES = sorted(zoo.entries().values(), key=lambda e: e.name)


def scenario_of(entry: zoo.ZooEntry) -> Scenario:
    return preset(entry.preset).scenario(team=entry.team, task_size=10, horizon=150)


@dataclass
class Recorder:
    """Wraps a policy: hashes every decision and keeps the compiled path's Q inputs."""

    policy: DQNPolicy | CEDQNPolicy
    digest: hashlib._Hash = field(default_factory=hashlib.sha256)
    inputs: list[tuple[int, np.ndarray, np.ndarray | None, int]] = field(default_factory=list)

    def __getattr__(self, name: str) -> object:
        return getattr(self.policy, name)

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        decision = self.policy.act(obs, robot, integrated, rng)
        send = b"" if decision.send is None else decision.send.tobytes()
        message = b"" if decision.message is None else decision.message.tobytes()
        self.digest.update(robot.tobytes() + decision.actions.tobytes() + send + message)
        fast = self.policy._compiled
        if fast is not None:
            gate = fast.gate_x.copy() if isinstance(self.policy, CEDQNPolicy) else None
            self.inputs.append((int(robot[0]), fast.x.copy(), gate, int(decision.actions[0])))
        return decision


@contextmanager
def numpy_path() -> Iterator[None]:
    applies = acting.CompiledActing.applies
    acting.CompiledActing.applies = staticmethod(lambda memory, obs: False)  # type: ignore[method-assign]
    try:
        yield
    finally:
        acting.CompiledActing.applies = applies  # type: ignore[method-assign]


def play(
    policy: DQNPolicy | CEDQNPolicy, scenario: Scenario, seeds: range
) -> tuple[list, Recorder]:
    recorder = Recorder(policy)
    records = [Runtime(scenario, recorder, CONFIG, seed=s).run() for s in seeds]  # type: ignore[arg-type]
    return records, recorder


def check_against_torch(policy: DQNPolicy | CEDQNPolicy, recorder: Recorder) -> None:
    """Q-values and greedy actions of the recorded inputs: compiled against torch."""
    fast = policy._compiled
    assert fast is not None and recorder.inputs
    near = 0
    for robot, x, gate_x, _ in recorder.inputs:
        member = 0 if policy.shared else robot
        q = acting.forward_member(x, fast.weights, fast.biases, member)
        with torch.no_grad():
            q_torch = policy.q(torch.from_numpy(x)[None, None].expand(policy.q.members, 1, -1))
        q_torch = q_torch[member, 0].numpy()
        tol = Q_TOL * max(1.0, float(np.abs(q_torch).max()))
        np.testing.assert_allclose(q, q_torch, rtol=0, atol=tol)
        top = np.sort(q_torch)[-2:]
        if top[1] - top[0] > 2 * tol:
            assert int(np.argmax(q)) == int(np.argmax(q_torch))
        else:
            near += 1
        if gate_x is not None:
            assert isinstance(policy, CEDQNPolicy)
            logit = acting.forward_member(gate_x, fast.gate_weights, fast.gate_biases, member)[0]
            with torch.no_grad():
                gate = policy.gate(
                    torch.from_numpy(gate_x)[None, None].expand(policy.gate.members, 1, -1)
                )
            logit_torch = float(gate[member, 0, 0])
            assert abs(float(logit) - logit_torch) <= Q_TOL
            if abs(logit_torch) > 2 * Q_TOL:  # sigmoid > 0.5 exactly when the logit > 0
                assert (logit > 0) == (logit_torch > 0)
    assert near <= len(recorder.inputs) // 100, f"{near} near ties in {len(recorder.inputs)}"


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_compiled_decisions_are_the_numpy_paths_and_torchs(entry: zoo.ZooEntry) -> None:
    scenario = scenario_of(entry)
    seeds = range(4)
    fast_records, fast = play(load(f"zoo:{entry.name}", scenario), scenario, seeds)
    with numpy_path():
        slow_records, slow = play(load(f"zoo:{entry.name}", scenario), scenario, seeds)
    assert not slow.inputs, "the numpy path must not have gone through the compiled one"
    assert fast_records == slow_records
    assert fast.digest.hexdigest() == slow.digest.hexdigest()
    assert len(fast.inputs) >= 800  # a long run: hundreds of decisions of every robot
    assert len({action for *_, action in fast.inputs}) >= 4  # moves and lifts, not one action
    check_against_torch(fast.policy, fast)


@pytest.mark.parametrize("kind", ["dqn", "cedqn"])
def test_shared_networks_take_the_one_hot_input(kind: str) -> None:
    scenario = preset("paper").scenario(team=4, task_size=6, horizon=80)
    config = TrainConfig(shared=True)
    cls = DQNPolicy if kind == "dqn" else CEDQNPolicy
    make = lambda: cls(scenario, config, torch.Generator().manual_seed(3))  # noqa: E731
    fast_records, fast = play(make(), scenario, range(2))
    with numpy_path():
        slow_records, slow = play(make(), scenario, range(2))
    assert fast_records == slow_records and fast.digest.hexdigest() == slow.digest.hexdigest()
    assert {robot for robot, *_ in fast.inputs} == set(range(scenario.n_robots))
    check_against_torch(fast.policy, fast)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_robots=st.integers(1, 6),
    boxes_on_grid=st.integers(1, 3),
)
def test_the_compiled_receiver_frame_is_the_numpy_one(
    seed: int, n_robots: int, boxes_on_grid: int
) -> None:
    scenario = Scenario.model_validate(
        {
            "team": {"standard": n_robots, "disturbance": 0},
            "boxes": {"on_grid": boxes_on_grid},
        }
    )
    rng = np.random.default_rng(seed)
    width = slot_size(scenario)
    row = rng.random((n_robots - 1) * width).astype(np.float32)
    for slot in range(n_robots - 1):  # present flags on and off, as integration leaves them
        base = slot * width
        row[base] = float(rng.random() < 0.7)
        for flag in range(base + SLOT_HEADER, base + width, 4):
            row[flag] = float(rng.random() < 0.6)
    obs = rng.random(60).astype(np.float32)
    expected = to_receiver_frame(row, obs, scenario)
    got = row.copy()
    receiver_frame_row(got, obs, n_robots - 1, boxes_on_grid)
    assert got.tobytes() == expected.tobytes()


class HearingRecorder(Recorder):
    """A recorder the runtime asks in one step (``protocol.Hearing``), hashing alike."""

    act = Recorder.act  # its own act beside act_heard: protocol.hearing takes this class

    def act_heard(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        messages: np.ndarray,
        ages: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        assert isinstance(self.policy, CEDQNPolicy)
        decision = self.policy.act_heard(obs, robot, messages, ages, rng)
        assert decision.send is not None and decision.message is not None
        parts = (decision.actions, decision.send, decision.message)
        self.digest.update(robot.tobytes() + b"".join(p.tobytes() for p in parts))
        self.inputs.append((int(robot[0]), np.empty(0), None, int(decision.actions[0])))
        return decision


CEDQN_ENTRIES = [e for e in ENTRIES if e.kind == "cedqn"]


@pytest.mark.parametrize("entry", CEDQN_ENTRIES, ids=[e.name for e in CEDQN_ENTRIES])
def test_hearing_in_one_call_is_integrating_then_acting(entry: zoo.ZooEntry) -> None:
    """The runtime asks CE-DQN for ``act_heard``, whose compiled decision integrates the
    messages itself; integrating first and then acting (the path a wrapper that only
    overrides ``act`` takes) gives the same records and every decision the same."""
    scenario = scenario_of(entry)
    policy = load(f"zoo:{entry.name}", scenario)
    assert protocol.hearing(policy) is policy
    assert protocol.hearing(Recorder(policy)) is None  # the wrapper's act is kept
    one_step = HearingRecorder(policy)
    assert protocol.hearing(one_step) is one_step  # type: ignore[arg-type]
    seeds = range(3)
    fused = [Runtime(scenario, one_step, CONFIG, seed=s).run() for s in seeds]  # type: ignore[arg-type]
    two_step_records, two_step = play(load(f"zoo:{entry.name}", scenario), scenario, seeds)
    assert len(one_step.inputs) == len(two_step.inputs) >= 500
    assert fused == two_step_records
    assert one_step.digest.hexdigest() == two_step.digest.hexdigest()


def test_a_subclass_that_overrides_act_is_asked_act() -> None:
    scenario = preset("paper").scenario(team=1, task_size=6, horizon=80)

    class Careful(CEDQNPolicy):
        def act(
            self,
            obs: np.ndarray,
            robot: np.ndarray,
            integrated: np.ndarray | None = None,
            rng: np.random.Generator | None = None,
        ) -> Decision:
            return super().act(obs, robot, integrated, rng)

    careful = Careful(scenario, TrainConfig(), torch.Generator().manual_seed(0))
    assert protocol.hearing(careful) is None
    assert protocol.hearing(CEDQNPolicy(scenario, TrainConfig(), torch.Generator())) is not None

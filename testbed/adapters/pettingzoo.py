"""A PettingZoo ``ParallelEnv`` over one world of the rulebook, with an optional crash model.

``parallel_env(**scenario_fields)`` builds the env; the fields are
:class:`~testbed.world.scenario.Scenario` fields (``task_size=10``, dotted or
``__`` paths such as ``boxes__on_grid=2``), and ``team=1..4`` picks one of the
source paper's teams. The env steps the pure :func:`testbed.world.rules.step` on a
one-world :class:`~testbed.world.state.WorldState`, so an episode ends for real
(terminated when K boxes are lifted, truncated at the horizon): there is no
auto-reset here, unlike :class:`~testbed.world.batched.BatchedWorld`.

Agents are ``robot_0`` .. ``robot_{N-1}`` in robot order (standard robots
first) and ``possible_agents`` never changes. A robot that crashes is
``terminated`` on the step it crashes and leaves ``agents`` for good; it stays
on its cell as an obstacle (rule 1) and its last observation is all zeros, as
every dead robot's is. Crashes come from an optional crash model:

* ``crash_rate``: a per-step hazard ``p`` (a probability, despite its name:
  the continuous-time rate with the same survival is
  :func:`testbed.world.hazard.crash_rate` of it); after each step, each live robot
  crashes with this probability (:func:`testbed.world.hazard.crash_draws`: the env
  draws N uniforms every step, whatever the rate, so the stream stays aligned);
* ``crash_schedule``: ``{robot: step}`` (robot index or agent name): the robot
  crashes at the end of that step (1-based: ``{0: 1}`` crashes robot 0 after
  the first step). The robot still gets the reward of its last step.

If every robot has crashed the episode is over (``agents`` is empty) with the
world neither terminated nor truncated by the rules.

Seeding: ``reset(seed=s)`` derives everything from ``SeedSequence(s)``: its
first child seeds the world (so the episode is the one
``BatchedWorld(scenario, 1).reset(seed=s)`` plays), its second child the crash
hazard. ``reset()`` without a seed keeps drawing from the same generators
(the next episode of the same stream); the very first reset without a seed
takes fresh OS entropy. Actions missing from the dict mean ``stay``.

Render modes: ``"ansi"`` returns :func:`testbed.world.render.ascii_grid`;
``"rgb_array"`` returns the matplotlib frame of :func:`testbed.world.render.draw_frame`
as a uint8 ``[H, W, 3]`` array.

Messages (optional, ``message_size=M``): each robot's action is then a dict
``{"action": 0..5, "send": 0 or 1, "message": float32 [M]}`` and its observation a dict
``{"observation": ..., "messages": [N, M], "ages": [N]}``: the latest message it holds
from each teammate and its age in periods (``inf``: none yet, its own slot included).
Messages go through the communication model the trainer and the runtime share
(``testbed.world.comms``: latest arrived copy wins, ages in periods, a copy sent at step k
readable from step k + 1 at the earliest) over the runtime's own network model
(``faults.channel.NetworkChannel``: ``network=`` a ``NetworkConfig`` or its dict, with
loss, bursts, delays, duplication, bandwidth, partitions and range; default a perfect
network with no delay). A sent message costs the scenario's ``message_cost``; a crashed
robot sends nothing and gets nothing.

PettingZoo's factories: ``parallel_env()`` (this env), ``raw_env()`` (its AEC form,
``pettingzoo.utils.parallel_to_aec``) and ``env()`` (the AEC form with PettingZoo's
standard wrappers: out-of-bounds actions refused, call order enforced). ``state()`` is
every robot's observation concatenated, inside ``state_space``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import parallel_to_aec, wrappers
from pydantic import ValidationError

from faults.channel import NetworkChannel
from faults.network_config import NetworkConfig
from testbed.world import presets
from testbed.world.comms import Mailbox
from testbed.world.errors import one_line
from testbed.world.gym_spaces import action_space, observation_space
from testbed.world.hazard import crash_draws
from testbed.world.observe import observe
from testbed.world.render import ascii_grid, draw_frame
from testbed.world.rules import message_costs, step
from testbed.world.scenario import Scenario, paper_team
from testbed.world.state import WorldState, draw_episode, initial_state

AgentID = str
RENDER_MODES = ("ansi", "rgb_array")


def agent_name(robot: int) -> AgentID:
    return f"robot_{robot}"


def make_scenario(
    scenario: Scenario | None = None, preset: str | None = None, **fields: Any
) -> Scenario:
    """A scenario from keyword fields; ``team`` may be a paper team (1..4) or a Team dict,
    ``preset`` names a world (``testbed.world.presets``: the team then is a paper team) and
    ``max_cycles``, PettingZoo's usual name for it, is the horizon (given with a different
    ``horizon``: refused). A bad field is a one-line ``ValueError`` naming it, not
    pydantic's multi-line report, since these keywords are typed by hand."""
    cycles = fields.pop("max_cycles", None)
    if cycles is not None and fields.setdefault("horizon", cycles) != cycles:
        raise ValueError(
            f"max_cycles={cycles!r} and horizon={fields['horizon']!r} disagree: "
            "max_cycles is the horizon, give one"
        )
    try:
        return _build_scenario(scenario, preset, fields)
    except ValidationError as err:
        message = one_line(err)
        if cycles is not None and message.startswith("horizon:"):
            message = "max_cycles (the horizon)" + message.removeprefix("horizon")
        raise ValueError(message) from None


def _build_scenario(
    scenario: Scenario | None, preset: str | None, fields: dict[str, Any]
) -> Scenario:
    if scenario is not None:
        return scenario.with_(**fields) if fields else scenario
    team = fields.pop("team", None)
    if preset is not None:
        return presets.preset(preset).scenario(team, **fields)
    if isinstance(team, int) and not isinstance(team, bool):
        return paper_team(team, **fields)
    if team is not None:
        fields["team"] = team
    return Scenario().with_(**fields) if fields else Scenario()


def frame_to_array(state: WorldState, scenario: Scenario) -> np.ndarray:
    """World 0 of ``state`` drawn by matplotlib, as a uint8 RGB array [H, W, 3]."""
    import matplotlib.pyplot as plt

    fig = draw_frame(state, scenario)
    try:
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
        return np.array(rgba[..., :3], dtype=np.uint8)
    finally:
        plt.close(fig)


class BoxLiftingParallelEnv(ParallelEnv[AgentID, np.ndarray, int]):
    """The box-lifting world as a PettingZoo parallel env (see the module docstring)."""

    metadata: dict[str, Any] = {  # noqa: RUF012 - PettingZoo reads a class attribute
        "name": "box_lifting_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: Scenario,
        render_mode: str | None = None,
        crash_rate: float = 0.0,
        crash_schedule: Mapping[int | str, int] | None = None,
        message_size: int | None = None,
        network: NetworkConfig | Mapping[str, Any] | None = None,
    ) -> None:
        if message_size is not None and message_size < 1:
            raise ValueError(f"message_size must be >= 1, got {message_size}")
        if network is not None and message_size is None:
            raise ValueError("network: give message_size too (the network carries messages)")
        self.message_size = message_size
        self.network = (
            network
            if isinstance(network, NetworkConfig) or network is None
            else NetworkConfig.model_validate(dict(network))
        )
        if self.network is not None:
            self.network.check_robots(scenario.n_robots)
        self._mailbox: Mailbox | None = None
        self._channel: NetworkChannel | None = None
        self._network_seeds: np.random.SeedSequence | None = None
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        if not 0.0 <= crash_rate <= 1.0:
            raise ValueError(f"crash_rate must be in [0, 1], got {crash_rate}")
        self.scenario = scenario
        self.render_mode = render_mode
        self.crash_rate = float(crash_rate)
        self.possible_agents = [agent_name(i) for i in range(scenario.n_robots)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.crash_schedule = self._resolve_schedule(crash_schedule or {})
        self.observation_spaces: dict[AgentID, spaces.Space[Any]] = {
            a: self._observation_space() for a in self.possible_agents
        }
        self.action_spaces: dict[AgentID, spaces.Space[Any]] = {
            a: self._action_space() for a in self.possible_agents
        }
        one = observation_space(scenario)
        self.state_space = spaces.Box(
            low=np.tile(one.low, scenario.n_robots),
            high=np.tile(one.high, scenario.n_robots),
            dtype=one.dtype,
        )
        self.agents: list[AgentID] = []
        self._state: WorldState | None = None
        self._world_rng: np.random.Generator | None = None
        self._crash_rng: np.random.Generator | None = None

    def _resolve_schedule(self, schedule: Mapping[int | str, int]) -> dict[int, int]:
        resolved: dict[int, int] = {}
        for robot, at in schedule.items():
            index = self._index.get(robot) if isinstance(robot, str) else robot
            if index is None or not 0 <= index < self.scenario.n_robots:
                raise ValueError(f"crash_schedule: unknown robot {robot!r}")
            if at < 1:
                raise ValueError(f"crash_schedule: step for {robot!r} must be >= 1, got {at}")
            resolved[int(index)] = int(at)
        return resolved

    def _observation_space(self) -> spaces.Space[Any]:
        box = observation_space(self.scenario)
        if self.message_size is None:
            return box
        n, m = self.scenario.n_robots, self.message_size
        return spaces.Dict(
            {
                "observation": box,
                "messages": spaces.Box(-np.inf, np.inf, (n, m), np.float32),
                "ages": spaces.Box(0.0, np.inf, (n,), np.float64),
            }
        )

    def _action_space(self) -> spaces.Space[Any]:
        if self.message_size is None:
            return action_space()
        return spaces.Dict(
            {
                "action": action_space(),
                "send": spaces.Discrete(2),
                "message": spaces.Box(-np.inf, np.inf, (self.message_size,), np.float32),
            }
        )

    def observation_space(self, agent: AgentID) -> spaces.Space[Any]:
        """The same space object on every call for an agent, as PettingZoo requires: a
        ``Box``, or with messages a ``Dict``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: AgentID) -> spaces.Space[Any]:
        """The same space object on every call for an agent (its seed sticks):
        ``Discrete(6)``, or with messages a ``Dict``."""
        return self.action_spaces[agent]

    @property
    def world_state(self) -> WorldState:
        """The current one-world state (read-only use; the env owns it)."""
        if self._state is None:
            raise RuntimeError("call reset() before using the env")
        return self._state

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[AgentID, np.ndarray], dict[AgentID, dict[str, Any]]]:
        if seed is not None or self._world_rng is None:
            world_seed, crash_seed, network_seed = np.random.SeedSequence(seed).spawn(3)
            self._world_rng = np.random.default_rng(world_seed)
            self._crash_rng = np.random.default_rng(crash_seed)
            self._network_seeds = network_seed
        self._state = initial_state(self.scenario, [draw_episode(self._world_rng, self.scenario)])
        self.agents = list(self.possible_agents)
        if self.message_size is not None:
            self._start_mailbox()
        obs = observe(self._state, self.scenario)[0]
        return {a: self._observed(obs, i) for i, a in enumerate(self.agents)}, {
            a: {} for a in self.agents
        }

    def _start_mailbox(self) -> None:
        """A fresh network and mailbox for the episode (a new child of the network seed)."""
        assert self._network_seeds is not None and self.message_size is not None
        n = self.scenario.n_robots
        self._channel = NetworkChannel(
            self.network or NetworkConfig(),
            self._network_seeds.spawn(1)[0],
            n,
            self.message_size,
            positions=lambda: self.world_state.robot_pos[0],
        )
        self._mailbox = Mailbox(1, n, self.message_size, self._channel)
        self._mailbox.deliver()

    def _observed(self, obs: np.ndarray, robot: int) -> Any:
        """Robot ``robot``'s observation: its view, and with messages what it holds."""
        if self._mailbox is None:
            return obs[robot]
        return {
            "observation": obs[robot],
            "messages": self._mailbox.latest.payload[0, robot].copy(),
            "ages": self._mailbox.ages()[0, robot].copy(),
        }

    def step(
        self, actions: dict[AgentID, int]
    ) -> tuple[
        dict[AgentID, np.ndarray],
        dict[AgentID, float],
        dict[AgentID, bool],
        dict[AgentID, bool],
        dict[AgentID, dict[str, Any]],
    ]:
        state = self.world_state
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        acting = list(self.agents)
        n = self.scenario.n_robots
        joint = np.zeros((1, n), dtype=np.int64)
        send = np.zeros((1, n), dtype=bool)
        payload = np.zeros((1, n, self.message_size or 0), dtype=np.float32)
        for agent in acting:
            i = self._index[agent]
            chosen = actions.get(agent, 0)
            if self._mailbox is not None and isinstance(chosen, Mapping):
                send[0, i] = bool(chosen.get("send", 0))
                if send[0, i]:
                    payload[0, i] = np.asarray(chosen["message"], dtype=np.float32)
                chosen = chosen.get("action", 0)
            joint[0, i] = int(chosen)
        state, outcome = step(state, joint, self.scenario)
        costs = message_costs(send, self.scenario.rewards)
        self._state = state
        if self._mailbox is not None:  # sent at this step, read from the next at the earliest
            self._mailbox.send(send & state.alive, payload)
        crashed = self._crashes(state)
        if crashed.any():
            state = state.with_alive(state.alive & ~crashed)
            self._state = state
            if self._channel is not None:
                for robot in np.nonzero(crashed[0])[0]:
                    self._channel.network.set_up(int(robot), False)
        if self._mailbox is not None:
            self._mailbox.deliver()
        obs = observe(state, self.scenario)[0]
        ended = bool(outcome.terminated[0])
        cut = bool(outcome.truncated[0])
        t = int(state.t[0])
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in acting:
            i = self._index[agent]
            observations[agent] = self._observed(obs, i)
            rewards[agent] = float(outcome.rewards[0, i] - costs[0, i])
            terminations[agent] = ended or bool(crashed[0, i])
            truncations[agent] = cut and not terminations[agent]
            infos[agent] = {
                "crashed": bool(crashed[0, i]),
                "lifted": int(state.lifted[0]),
                "t": t,
                "completion_time": t if ended else -1,
            }
        self.agents = [a for a in acting if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def _crashes(self, state: WorldState) -> np.ndarray:
        """Which live robots crash at the end of this step: bool [1, N]."""
        assert self._crash_rng is not None
        crashed = crash_draws(self._crash_rng, self.scenario.n_robots, self.crash_rate)
        t = int(state.t[0])
        for robot, at in self.crash_schedule.items():
            crashed[robot] |= at == t
        return (crashed & state.alive[0])[None, :]

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            return ascii_grid(self.world_state, self.scenario)
        return frame_to_array(self.world_state, self.scenario)

    def state(self) -> np.ndarray:
        """A global view for centralised critics: every robot's observation, concatenated."""
        return observe(self.world_state, self.scenario)[0].ravel()

    def close(self) -> None:
        pass


def parallel_env(
    render_mode: str | None = None,
    crash_rate: float = 0.0,
    crash_schedule: Mapping[int | str, int] | None = None,
    scenario: Scenario | None = None,
    message_size: int | None = None,
    network: NetworkConfig | Mapping[str, Any] | None = None,
    preset: str | None = None,
    **scenario_fields: Any,
) -> BoxLiftingParallelEnv:
    """The box-lifting world as a PettingZoo ``ParallelEnv``; keyword fields build the
    scenario (``preset="scouts", team=3``; ``max_cycles`` is the horizon)."""
    return BoxLiftingParallelEnv(
        make_scenario(scenario, preset, **scenario_fields),
        render_mode=render_mode,
        crash_rate=crash_rate,
        crash_schedule=crash_schedule,
        message_size=message_size,
        network=network,
    )


def raw_env(**kwargs: Any) -> AECEnv[AgentID, np.ndarray, int]:
    """The same env in PettingZoo's AEC form (robots act in turn, the world steps when
    the last has acted): ``parallel_to_aec(parallel_env(**kwargs))``."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any) -> AECEnv[AgentID, np.ndarray, int]:
    """:func:`raw_env` with PettingZoo's standard wrappers: an action outside the action
    space is refused, and calls out of order (``step`` before ``reset``) raise."""
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(raw_env(**kwargs)))

"""Bring your own world: the testbed's clocks, faults and common random numbers on any
PettingZoo ``ParallelEnv`` (``docs/your-own-environment.md``).

The box world's runtime knows its world's rules; a foreign env is a black box that
steps all its agents at once. So a foreign env runs under the *barrier resolver*: tick
``k`` is one ``env.step`` of every agent in ``env.agents``, and everything the testbed
adds happens in the actions it sends and the observations it hands the policy.

**Clocks** (``ForeignConfig.clocks``, a ``RuntimeConfig`` read with the runtime's
meaning, one tick per time unit): agent ``i``'s first instant is its phase (``zero``, a
tuple, or ``random``: ``U[0, period_i)``), each next one ``period_i * (1 + U(-1, 1) *
jitter)`` later. The agent *decides* at tick ``k`` if an instant falls in ``[k, k + 1)``
(several instants in one tick are one decision); it senses the observation the env gave
for tick ``k`` and its policy is called. Between decisions it repeats its last chosen
action (``between = "repeat"``) or sends the declared no-op (``"noop"``). The clock runs
whatever the agent's condition (unlike the box runtime, where a recovered robot decides at
once): faults never move a clock.

**Faults** (a ``faults.schedule.FaultSchedule``, installed as in the box runtime; agent
``i`` is ``possible_agents[i]``, times are in ticks; an agent is *down at tick k* if it
is down at the instant ``k``):

* ``crash_stop``, ``crash_recover``, ``outage``: while down the agent's action is the
  no-op and it senses nothing (its policy is not called, no decision is counted). A
  crash voids what is in progress: actions in flight (latency), the last chosen action
  and the last observation; a recovered agent starts afresh.
* ``sensor_noise`` (``std``): Gaussian noise of std ``std * (high - low)`` per element of
  a ``Box`` observation (finite bounds), clipped to the bounds; or, with
  ``ForeignConfig.noise_unit = u`` (for unbounded observations), of std ``std * u`` in the
  observation's own units, clipped to whichever bounds are finite.
* ``sensor_dropout`` (``p``): with probability ``p`` a sense reads zeros
  (``dropout_fill = "empty"``) or the last observation the agent received (``"last"``;
  zeros before the first). A dropped sense is not noised.
* ``actuator_slip`` (``p``): with probability ``p`` per tick the action applied is the
  no-op instead of the one due (chosen, repeated or delayed).
* latency (``clocks.latency = L``, whole ticks): the action chosen at tick ``k`` is
  applied at tick ``k + L``; the no-op before any arrives.
* messages (``testbed.foreign.messages``): a :class:`CommunicatingPolicy` broadcasts
  payloads through the network model (``clocks.network``, or a perfect one), and
  ``byzantine``, ``message_loss`` and ``message_delay`` act on them; without a network
  those kinds are refused.

**Common random numbers**: one root seed is split into the runtime's named streams
(``foreign_seeds``, the tree of ``testbed.runtime.run_seeds``): the env's reset seed
from the world stream, each agent's clock, each agent's policy stream (given to a
policy with ``reset``; :class:`UniformRandom` draws from it), and each fault (each
targeted agent below it). Nothing draws
from another's stream and every fault in force draws at every sense or tick, hit or
not: every policy and every fault level plays the same episodes.

**Errors**: an env that raises in ``reset`` or ``step``, returns a malformed answer
(not the five dicts, wrong agents, an observation of the wrong shape, a reward that is
not a number), or takes longer than ``step_timeout`` seconds, and a policy that raises,
answers for the wrong agents or chooses an action outside its space, end the episode
with a one-line :class:`ForeignError` naming the env and the tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from testbed import lazy_names

if TYPE_CHECKING:
    from testbed.foreign.config import Action, EnvSpec, ForeignConfig, ForeignSeeds, foreign_seeds
    from testbed.foreign.faults import MESSAGE_KINDS, SUPPORTED, FaultClock, check_schedule
    from testbed.foreign.messages import CommunicatingPolicy, Forger
    from testbed.foreign.policies import UniformRandom
    from testbed.foreign.runner import (
        AgentPolicy,
        ForeignEnvError,
        ForeignEpisode,
        ForeignError,
        ForeignPolicyError,
        ForeignRunner,
        Policy,
        Reseedable,
        SpaceBound,
        Success,
        TeamPolicy,
        Tick,
        as_team_policy,
        run_episode,
    )

__all__ = [
    "MESSAGE_KINDS",
    "SUPPORTED",
    "Action",
    "AgentPolicy",
    "CommunicatingPolicy",
    "EnvSpec",
    "FaultClock",
    "ForeignConfig",
    "ForeignEnvError",
    "ForeignEpisode",
    "ForeignError",
    "ForeignPolicyError",
    "ForeignRunner",
    "ForeignSeeds",
    "Forger",
    "Policy",
    "Reseedable",
    "SpaceBound",
    "Success",
    "TeamPolicy",
    "Tick",
    "UniformRandom",
    "as_team_policy",
    "check_schedule",
    "foreign_seeds",
    "run_episode",
]
# every name is imported on first use: a campaign file's checks and the command line
# load no env library, the network model or the runner until a foreign env runs
_HOME = {
    "MESSAGE_KINDS": "testbed.foreign.faults",
    "SUPPORTED": "testbed.foreign.faults",
    "Action": "testbed.foreign.config",
    "AgentPolicy": "testbed.foreign.runner",
    "CommunicatingPolicy": "testbed.foreign.messages",
    "EnvSpec": "testbed.foreign.config",
    "FaultClock": "testbed.foreign.faults",
    "ForeignConfig": "testbed.foreign.config",
    "ForeignEnvError": "testbed.foreign.runner",
    "ForeignEpisode": "testbed.foreign.runner",
    "ForeignError": "testbed.foreign.runner",
    "ForeignPolicyError": "testbed.foreign.runner",
    "ForeignRunner": "testbed.foreign.runner",
    "ForeignSeeds": "testbed.foreign.config",
    "Forger": "testbed.foreign.messages",
    "Policy": "testbed.foreign.runner",
    "Reseedable": "testbed.foreign.runner",
    "SpaceBound": "testbed.foreign.runner",
    "Success": "testbed.foreign.runner",
    "TeamPolicy": "testbed.foreign.runner",
    "Tick": "testbed.foreign.runner",
    "UniformRandom": "testbed.foreign.policies",
    "as_team_policy": "testbed.foreign.runner",
    "check_schedule": "testbed.foreign.faults",
    "foreign_seeds": "testbed.foreign.config",
    "run_episode": "testbed.foreign.runner",
}

__getattr__ = lazy_names("testbed.foreign", _HOME)

"""A broken foreign env (or policy) ends the episode in one line naming the env and the tick."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from examples.counter_env import CounterEnv
from testbed.foreign import (
    EnvSpec,
    ForeignConfig,
    ForeignEnvError,
    ForeignError,
    ForeignPolicyError,
    ForeignRunner,
)
from tests.foreign.helpers import config, schedule


class Broken(CounterEnv):
    """The counter env, broken at tick ``at`` in the way ``how`` names."""

    def __init__(self, how: str, at: int = 3) -> None:
        super().__init__(n_agents=2, max_steps=20)
        self.how, self.at = how, at

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        out = super().reset(seed, options)
        if self.how == "reset_raises":
            raise RuntimeError("no world\ntoday")  # a two-line message: reported in one
        if self.how == "reset_slow":
            time.sleep(4)
        return out

    def step(self, actions: dict[str, int]) -> Any:
        out = super().step(actions)
        if self.steps - 1 != self.at:
            return out
        obs, rewards, terms, truncs, infos = out
        if self.how == "step_raises":
            raise KeyError("counter")
        if self.how == "slow":
            time.sleep(10)
        if self.how == "busy":  # a pure-Python loop, not a sleep
            end = time.monotonic() + 10
            while time.monotonic() < end:
                pass
        if self.how == "extra_agent":
            obs = obs | {"ghost": np.zeros(1, np.float32)}
        if self.how == "missing_reward":
            rewards = {"a0": rewards["a0"]}
        if self.how == "four_dicts":
            return obs, rewards, terms, infos
        if self.how == "bad_shape":
            obs = obs | {"a1": np.zeros(3, np.float32)}
        if self.how == "bad_info":
            infos = infos | {"a1": 3}
        if self.how == "bad_reward":
            rewards = rewards | {"a0": "lots"}
        return obs, rewards, terms, truncs, infos


def episode(env: Any, policy: Any = None, cfg: ForeignConfig | None = None) -> None:
    runner = ForeignRunner(
        lambda: env, policy or (lambda obs: 1), cfg or config(10), name="broken_counter"
    )
    runner.episode(0)


CASES = {
    "step_raises": r"step at tick 3: raised KeyError: 'counter'",
    "extra_agent": r"step at tick 3: observations has the wrong agents \(missing \[\], "
    r"unexpected \['ghost'\]",
    "missing_reward": r"step at tick 3: rewards has the wrong agents \(missing \['a1'\]",
    "four_dicts": r"step at tick 3: returned tuple, not a tuple \(observations, rewards, "
    r"terminations, truncations, infos\)",
    "bad_shape": r"step at tick 3: observation of 'a1' is \(3,\), not an array of shape \(1,\)",
    "bad_reward": r"step at tick 3: reward of 'a0' is 'lots', not a number",
    "bad_info": r"step at tick 3: info of 'a1' is 3, not a dict",
}


@pytest.mark.parametrize("how", sorted(CASES))
def test_a_malformed_or_failing_step_is_one_line(how: str) -> None:
    with pytest.raises(ForeignEnvError, match="^env 'broken_counter': " + CASES[how]) as err:
        episode(Broken(how))
    assert "\n" not in str(err.value)


def test_a_raising_reset_is_one_line_naming_its_seed() -> None:
    with pytest.raises(ForeignEnvError) as err:
        episode(Broken("reset_raises"))
    message = str(err.value)
    assert message.startswith("env 'broken_counter': reset (seed ")
    assert message.endswith("raised RuntimeError: no world today")


@pytest.mark.parametrize("how", ["slow", "busy"])
def test_a_step_over_the_time_limit_is_one_line(how: str) -> None:
    cfg = ForeignConfig(noop=0, horizon=10, step_timeout=0.3)
    started = time.monotonic()
    with pytest.raises(
        ForeignEnvError, match=r"^env 'broken_counter': step at tick 3: took longer than 0.3 s"
    ):
        episode(Broken(how), cfg=cfg)
    assert time.monotonic() - started < 3.0


def test_the_time_limit_holds_off_the_main_thread_too() -> None:
    """Off the main thread (a Dask worker) there is no alarm signal: a worker thread."""
    caught: list[BaseException] = []

    def run() -> None:
        try:
            cfg = ForeignConfig(noop=0, horizon=10, step_timeout=0.3)
            episode(Broken("reset_slow"), cfg=cfg)
        except BaseException as err:
            caught.append(err)

    thread = threading.Thread(target=run)
    started = time.monotonic()
    thread.start()
    thread.join(5.0)
    assert time.monotonic() - started < 3.0
    assert len(caught) == 1 and isinstance(caught[0], ForeignEnvError)
    assert "reset (seed " in str(caught[0]) and "took longer than 0.3 s" in str(caught[0])


def test_the_alarm_is_off_and_its_handler_back_after_an_episode() -> None:
    import signal

    before = signal.getsignal(signal.SIGALRM)
    episode(CounterEnv(2, 10), cfg=ForeignConfig(noop=0, horizon=10, step_timeout=0.05))
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is before


def test_an_action_outside_the_space_is_one_line() -> None:
    with pytest.raises(
        ForeignPolicyError,
        match=r"^env 'broken_counter': step at tick 0: action 5 for agent 'a0' is outside its "
        r"action space Discrete\(2\)$",
    ):
        episode(CounterEnv(2, 10), policy=lambda obs: 5)


def test_a_raising_policy_is_one_line() -> None:
    def policy(obs: np.ndarray) -> int:
        if obs[0] >= 2:
            raise ZeroDivisionError("tired")
        return 1

    with pytest.raises(
        ForeignPolicyError,
        match=r"^env 'broken_counter': policy at tick 2: raised ZeroDivisionError deciding "
        r"for \['a0', 'a1'\]: tired$",
    ):
        episode(CounterEnv(2, 10), policy=policy)


def test_a_policy_answering_for_the_wrong_agents_is_one_line() -> None:
    class Lazy:
        def act(self, observations: Any) -> dict[str, int]:
            return {"a0": 1}

    with pytest.raises(ForeignPolicyError, match=r"policy at tick 0: answered for \['a0'\], not"):
        episode(CounterEnv(2, 10), policy=Lazy())


def test_errors_name_a_spec_by_its_factory_and_bad_factories_are_one_line() -> None:
    spec = EnvSpec(factory="tests.foreign.test_errors:Broken", kwargs={"how": "step_raises"})
    with pytest.raises(ForeignError, match=r"^env 'tests.foreign.test_errors:Broken': step at"):
        ForeignRunner(spec, lambda obs: 1, config(10)).episode(0)
    for factory, words in [
        ("no_such_module_xyz:env", "cannot import 'no_such_module_xyz'"),
        ("examples.counter_env:Nothing", "'examples.counter_env' has no 'Nothing'"),
        ("examples.counter_env:__doc__", "not callable"),
    ]:
        with pytest.raises(ValueError, match=words):
            ForeignRunner(EnvSpec(factory=factory), lambda obs: 1, config(10))
    with pytest.raises(ForeignEnvError, match=r"^env 'x': construction: raised TypeError"):
        ForeignRunner(
            EnvSpec(factory="examples.counter_env:CounterEnv", kwargs={"bogus": 1}, name="x"),
            lambda obs: 1,
            config(10),
        )


def test_faults_without_a_meaning_here_are_refused() -> None:
    runner = ForeignRunner(lambda: CounterEnv(2, 10), lambda obs: 1, config(10))
    with pytest.raises(ValueError, match=r"^faults\[0\]: byzantine acts on messages, and this"):
        runner.episode(0, schedule({"kind": "byzantine", "robots": {"ids": [0]}}))
    with pytest.raises(ValueError, match="out of range for a team of 2"):
        runner.episode(0, schedule({"kind": "outage", "robots": {"ids": [5]}, "end": 3}))


def test_config_refuses_what_a_foreign_env_cannot_mean() -> None:
    for clocks, words in [
        ({"latency": 0.5}, "latency: a whole number of ticks"),
        ({"horizon": 10}, "give the horizon as horizon"),
        ({"network": {"comm_range": 2.0}}, "declares no positions"),
    ]:
        with pytest.raises(ValueError, match=words):
            ForeignConfig.model_validate({"noop": 0, "horizon": 5, "clocks": clocks})
    with pytest.raises(ValueError, match=r"clocks.periods: need 2 values"):
        ForeignRunner(
            lambda: CounterEnv(2, 10),
            lambda obs: 1,
            config(10, clocks={"periods": [1.0, 1.0, 1.0]}),
        )
    with pytest.raises(ValueError, match=r"noop: no no-op declared for agent 'a1'"):
        ForeignRunner(lambda: CounterEnv(2, 10), lambda obs: 1, config(10, noop={"a0": 0}))

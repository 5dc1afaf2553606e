"""The wrapper refuses what the Shield refuses (no silent int() truncation), and after a step that raised it
refuses to step until reset() (it never runs one step out of sync with the env)."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env import SafeDecWrapper

CARTPOLE = ("x", "x_dot", "theta", "theta_dot")


def _shield_error(**option):
    """What the Shield itself raises for the option (the reference the wrapper must match)."""
    with pytest.raises(Exception) as caught:
        sd.Shield(sd.Spec("G (abs(x) < 1)", variables=CARTPOLE), n_actions=2, mode="hcd", **option)
    return caught.value


@pytest.mark.parametrize("option", [dict(horizon=2.9), dict(fallback=0.9), dict(keep=[0.5]), dict(max_sequences=2.5),
                                    dict(fault=(2.5, [0.1, 0.1], [0.1, 0.1]))])
def test_a_float_where_an_integer_belongs_is_refused_as_the_shield_refuses_it(option):
    expected = _shield_error(**option)
    with pytest.raises(type(expected)) as got:
        SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x) < 1)", variables=CARTPOLE, dynamics="simulate",
                       state_fn="obs", mode="hcd", **option)
    assert str(got.value) == str(expected)


def test_text_where_a_number_belongs_is_refused_as_the_shield_refuses_it():
    expected = _shield_error(alpha="1")
    with pytest.raises(type(expected), match=str(expected)):
        SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x) < 1)", variables=CARTPOLE, dynamics="simulate",
                       state_fn="obs", alpha="1")


def test_integral_values_still_work_and_keep_their_meaning():
    env = SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x) < 1)", variables=CARTPOLE, dynamics="simulate",
                         state_fn="obs", horizon=np.int64(2), fallback=np.int64(1))
    assert env.horizon == 2
    env.reset(seed=0)
    env.step(0)


class NanAt(gym.Wrapper):
    """CartPole whose observation's ``theta`` is NaN at step ``at`` (counted from the reset)."""

    def __init__(self, env, at):
        super().__init__(env)
        self.at, self.steps = at, 0

    def reset(self, **kwargs):
        self.steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps == self.at:
            obs = obs.copy()
            obs[2] = np.nan
        return obs, reward, terminated, truncated, info


def _wrapped(**kw):
    return SafeDecWrapper(NanAt(gym.make("CartPole-v1"), at=5), spec="G (abs(x) < 2)", variables=CARTPOLE,
                          dynamics="simulate", mode="hcd", **{"state_fn": "obs", **kw})


@pytest.mark.parametrize("kw", [{}, dict(state_fn=lambda obs: obs)], ids=["plain step", "python step"])
def test_after_a_step_raised_nothing_but_reset_is_accepted(kw):
    env = _wrapped(**kw)
    env.reset(seed=0)
    for _ in range(4):
        env.step(0)
    with pytest.raises(sd.NonFiniteError):
        env.step(0)
    assert env.env.steps == 5 and len(env.shield) == 5  # the env stepped; the state it reached was refused
    for call in (lambda: env.step(0), lambda: env.decide(np.zeros(2))):
        with pytest.raises(gym.error.ResetNeeded, match="NonFiniteError.*call reset"):
            call()
    assert env.env.steps == 5  # the refused step did not reach the env
    env.reset(seed=1)
    for t in range(1, 4):
        env.step(0)
        # the trace and the env agree again: the reset's state and one per step
        assert len(env.shield) == env.env.steps + 1 == t + 1


def test_an_env_that_raises_in_step_leaves_the_wrapper_refusing_too():
    class Breaks(gym.Wrapper):
        def step(self, action):
            raise RuntimeError("the simulator crashed")

    env = SafeDecWrapper(Breaks(gym.make("CartPole-v1")), spec="G (abs(x) < 2)", variables=CARTPOLE,
                         dynamics=lambda s, a: s, state_fn="obs")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="crashed"):
        env.step(0)
    with pytest.raises(gym.error.ResetNeeded, match="RuntimeError"):
        env.step(0)

"""InfinityBound (SafeDecWrapper(inf_value=B)): +-inf become +-B in the state and in predictions, NaN never."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.infinity import InfinityBound


def test_clip_replaces_only_the_infinities():
    values = np.array([-np.inf, -3.0, 0.0, 2.5, np.inf, np.nan])
    got = InfinityBound(10.0).clip(values)
    # computed independently: where infinite, the signed bound; elsewhere the value itself
    expected = np.where(np.isinf(values), np.sign(values) * 10.0, values)
    np.testing.assert_array_equal(got, expected)  # NaN == NaN position by position for assert_array_equal


@pytest.mark.parametrize("bad", [0, -1.0, np.inf, np.nan, "10"])
def test_a_bound_that_is_not_finite_and_positive_is_refused(bad):
    with pytest.raises(sd.InvalidArgumentError, match="inf_value must be a finite bound > 0"):
        InfinityBound(bad)


class Sensor(gym.Env):
    """A range sensor that reads inf (nothing in range) every other step."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([np.inf]), {}

    def step(self, action):
        self.t += 1
        return np.array([np.inf if self.t % 2 == 0 else 3.0]), 0.0, False, self.t >= 6, {}


def test_the_wrapper_sees_the_bound_in_the_state_and_in_the_predictions():
    seen = []

    def model(s, a):
        seen.extend(np.ravel(s).tolist())
        return np.array([np.inf if a == 1 else s[0]])

    env = sd.SafeDecWrapper(Sensor(), spec="G (d > 5)", variables=("d",), state_fn="obs", dynamics=model,
                            inf_value=100.0, mode="hcd")
    _, info = env.reset(seed=0)
    # state d = 100 (the bound): action 0 keeps 100, action 1 predicts inf -> 100; robustness d - 5 = 95 each
    np.testing.assert_array_equal(info["safedec"]["robustness"], [95.0, 95.0])
    env.step(0)  # d = 3
    env.step(0)  # d = inf again
    assert env.inf_value == 100.0 and set(seen) == {100.0, 3.0}  # the model never saw an infinity
    with pytest.raises(sd.NonFiniteError, match="inf_value="):
        sd.SafeDecWrapper(Sensor(), spec="G (d > 5)", variables=("d",), state_fn="obs", dynamics=model).reset(seed=0)

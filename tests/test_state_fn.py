"""state_fn that sees the step, regions read at reset, declared infinities, and the errors of a wrong state_fn."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper


def cliff_state(obs, reward):
    return [obs // 12, obs % 12, float(reward == -100)]


def cliff_model(env):
    P = env.unwrapped.P

    def f(state, action):
        p, ns, r, t = P[int(state[0]) * 12 + int(state[1])][action][0]
        return [ns // 12, ns % 12, float(r == -100)]

    return f


def _cliff_episode(mode, seed):
    env = gym.make("CliffWalking-v1", max_episode_steps=60)
    w = SafeDecWrapper(env, spec="G (fell < 0.5)", variables=("row", "col", "fell"), state_fn=cliff_state,
                       dynamics=cliff_model(env), mode=mode)
    rng = np.random.default_rng(seed)
    w.reset(seed=seed)
    falls = 0
    while True:
        _, reward, term, trunc, info = w.step(int(rng.integers(4)))
        falls += reward == -100  # read from the env's own reward, not from the monitor
        if term or trunc:
            return falls, info["safedec"]["episode"]


def test_cliffwalking_fall_is_seen_by_the_monitor():
    results = [_cliff_episode("unconstrained", s) for s in range(6)]
    assert sum(f for f, _ in results) > 0
    for falls, ep in results:
        assert ep["satisfied"] == (falls == 0)
        assert ep["cost"] == float(falls > 0)
    for s in range(6):  # the shield's exact tabular model sees every fall coming
        falls, ep = _cliff_episode("hcd", s)
        assert falls == 0 and ep["satisfied"]


def test_step_arguments_are_given_by_name():
    seen = []

    def fn(info, action, terminated, obs, env, truncated, reward):
        seen.append((obs, reward, terminated, truncated, action, "prob" in info, env))
        return [float(obs)]

    env = gym.make("FrozenLake-v1")
    w = SafeDecWrapper(env, spec="G (s >= 0)", variables=("s",), state_fn=fn, dynamics=lambda s, a: s, mode="hcd")
    obs0, _ = w.reset(seed=0)
    obs1, r, term, trunc, _ = w.step(2)
    assert seen[0] == (obs0, 0.0, False, False, None, True, env)
    assert seen[1][:5] == (obs1, r, term, trunc, 2)


def test_one_parameter_of_another_name_is_the_env():
    env = gym.make("FrozenLake-v1")
    w = SafeDecWrapper(env, spec="G (s >= 0)", variables=("s",), state_fn=lambda e: [e.unwrapped.s], dynamics=lambda s, a: s)
    w.reset(seed=0)
    assert w.monitor.robustness() == 0.0


def test_unknown_parameter_names_are_refused_with_a_suggestion():
    with pytest.raises(TypeError, match="did you mean `reward`"):
        SafeDecWrapper(gym.make("FrozenLake-v1"), spec="G true", variables=("s",), state_fn=lambda obs, rewrd: [obs],
                       dynamics=lambda s, a: s)


def test_state_fn_given_the_env_but_written_for_the_observation():
    w = SafeDecWrapper(gym.make("CliffWalking-v1"), spec="G true", variables=("row", "col"),
                       state_fn=lambda o: [o // 12, o % 12], dynamics=lambda s, a: s)
    with pytest.raises(TypeError, match="name its parameter obs"):
        w.reset(seed=0)


def test_state_fn_returning_a_scalar():
    w = SafeDecWrapper(gym.make("FrozenLake-v1"), spec="G (s >= 0)", variables=("s",), state_fn=lambda obs: obs,
                       dynamics=lambda s, a: s)
    with pytest.raises(sd.ShapeError, match=r"returned a scalar .*\[value\]"):
        w.reset(seed=0)


def test_default_variables_on_another_env():
    w = SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", state_fn="obs", dynamics=lambda s, a: s)
    with pytest.raises(sd.ShapeError, match=r"3 variables \(x, y, theta\) \(the default variables"):
        w.reset(seed=0)


def test_state_fn_obs_on_a_dict_observation():
    class DictObs(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.observation_space = gym.spaces.Dict({"pos": env.observation_space})

        def observation(self, obs):
            return {"pos": obs}

    with pytest.raises(TypeError, match=r"state_fn='obs' needs .* Dict \(keys pos\)"):
        SafeDecWrapper(DictObs(gym.make("CartPole-v1")), spec="G true", state_fn="obs", dynamics=lambda s, a: s)


class Headway(gym.Env):
    """A car behind another: the gap is +inf while no car is ahead (every other step)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        return np.array([float(self.t), np.inf if self.t % 2 else 5.0 - 0.1 * self.t])

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 6, {}


def test_infinite_state_is_refused_with_the_fix():
    w = SafeDecWrapper(Headway(), spec="G (gap > 1)", variables=("t", "gap"), state_fn="obs", dynamics=lambda s, a: s)
    w.reset(seed=0)
    with pytest.raises(sd.NonFiniteError, match=r"`gap` \(component 1\) is inf.*inf_value="):
        w.step(0)


def test_inf_value_maps_infinities_to_the_bound():
    w = SafeDecWrapper(Headway(), spec="G (gap > 1)", variables=("t", "gap"), state_fn="obs",
                       dynamics=lambda s, a: s, inf_value=100.0, mode="hcd")
    w.reset(seed=0)
    gaps = []
    for _ in range(6):
        obs, *_, info = w.step(0)
        gaps.append(min(float(obs[1]), 100.0))
    assert info["safedec"]["trajectory_robustness"] == pytest.approx(min([5.0] + gaps) - 1.0)
    with pytest.raises(sd.InvalidArgumentError, match="inf_value must be a finite bound"):
        SafeDecWrapper(Headway(), spec="G true", variables=("t", "gap"), state_fn="obs", dynamics=lambda s, a: s, inf_value=np.inf)


class Rooms(gym.Env):
    """A point that draws a new hazard per episode; the regions exist only after reset."""

    observation_space = gym.spaces.Box(-10, 10, (3,))
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.hazard = float(self.np_random.uniform(1.0, 3.0))
        self.x = 0.0
        return np.array([self.x, 0.0, 0.0]), {"hazard_x": self.hazard}

    def step(self, action):
        self.x += 0.5 * action
        return np.array([self.x, 0.0, 0.0]), 0.0, False, self.x > 5, {}


def _box(cx):
    return {"type": "box", "min": [cx - 0.25, -1.0], "max": [cx + 0.25, 1.0]}


@pytest.mark.parametrize("regions", ["function", "env"])
def test_regions_read_at_each_reset(regions):
    env = Rooms()
    if regions == "function":
        arg = lambda e: {"hazard": _box(e.unwrapped.hazard)}  # noqa: E731
    else:
        arg = "env"
        orig = env.reset

        def reset(**kw):
            out = orig(**kw)
            env.regions = {"hazard": _box(env.hazard)}
            return out

        env.reset = reset
    w = SafeDecWrapper(env, spec="G not in(hazard)", regions=arg, state_fn="obs", dynamics=lambda s, a: s + [0.5 * a, 0, 0])
    for seed in (1, 2):
        _, info = w.reset(seed=seed)
        want = sd.Spec("G not in(hazard)", {"hazard": _box(env.hazard)})
        assert w.stl_spec.robustness([[0.0, 0.0, 0.0]]) == want.robustness([[0.0, 0.0, 0.0]])


def test_regions_env_without_regions_after_reset():
    w = SafeDecWrapper(Rooms(), spec="G not in(hazard)", regions="env", state_fn="obs", dynamics=lambda s, a: s)
    with pytest.raises(sd.InvalidArgumentError, match="regions=lambda env"):
        w.reset(seed=0)


def test_tuple_action_space_is_told_to_enumerate():
    class TupleActions(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (3,))
        action_space = gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(3)))

    with pytest.raises(TypeError, match="np.unravel_index"):
        SafeDecWrapper(TupleActions(), spec="G true", state_fn="obs", dynamics=lambda s, a: s)

"""The env's own action mask is ANDed with the safety mask (Taxi's info["action_mask"], action_masks(),
a Dict observation's mask), and the combined mask can be published in a Dict observation."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper

TAXI_VARS = ("row", "col", "passenger", "destination")


def taxi(mode, spec="G (row >= 1 or col >= 1)", **kw):
    env = gym.make("Taxi-v4")
    u = env.unwrapped

    def model(s, a):
        return list(u.decode(u.P[u.encode(*[int(v) for v in s])][a][0][1]))

    # the taxi's (row, col) is its position: the visit-count presets (hcd_novel, rcd_keep) count cells of it
    return SafeDecWrapper(env, spec=spec, variables=TAXI_VARS, state_fn=lambda obs: list(u.decode(obs)),
                          dynamics=model, mode=mode, pose=sd.Pose(position=(0, 1)), **kw)


def test_taxi_mask_is_kept_when_the_spec_allows_everything():
    w = taxi("hcd", spec="G true")
    _, info = w.reset(seed=0)
    u = w.unwrapped
    for _ in range(30):
        np.testing.assert_array_equal(info["action_mask"], u.action_mask(u.s))
        assert info["action_mask"].tolist() != [1] * 6  # Taxi forbids pickup/drop-off here
        _, _, term, trunc, info = w.step(int(np.flatnonzero(info["action_mask"])[0]))
        if term or trunc:
            break


@pytest.mark.parametrize("mode", sd.wrapper.MODES)
def test_no_env_forbidden_action_is_executed(mode):
    w = taxi(mode)
    u = w.unwrapped
    rng = np.random.default_rng(0)
    _, info = w.reset(seed=0)
    replaced = 0
    for t in range(200):
        legal = u.action_mask(u.s).astype(bool)
        assert not (info["action_mask"].astype(bool) & ~legal).any()
        if t % 2:  # an agent that ignores every mask
            a = int(rng.integers(6))
        else:      # an agent with logits that prefer a forbidden action
            z = rng.normal(size=6)
            z[~legal] += 10.0
            a = w.decide(z, greedy=bool(t % 4), seed=t).action
        _, _, term, trunc, info = w.step(a)
        assert legal[info["safedec"]["action"]]
        replaced += info["safedec"]["intervened"]
        if term or trunc:
            _, info = w.reset()
    assert replaced > 0


class MaskedEnv(gym.Env):
    """Three actions; the env forbids action 0 on odd steps (its own action_masks())."""

    observation_space = gym.spaces.Box(-10, 10, (1,))
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, 0.0
        return np.array([self.x]), {}

    def action_masks(self):
        return np.array([self.t % 2 == 0, True, True])

    def step(self, action):
        self.t += 1
        self.x += action - 1
        return np.array([self.x]), 0.0, False, self.t >= 10, {}


class DictMaskEnv(MaskedEnv):
    observation_space = gym.spaces.Dict({"obs": gym.spaces.Box(-10, 10, (1,)),
                                         "action_mask": gym.spaces.Box(0, 1, (3,), dtype=np.int8)})

    def _dict(self, x):
        return {"obs": x.astype(np.float32), "action_mask": self.action_masks().astype(np.int8)}

    def reset(self, **kw):
        o, i = super().reset(**kw)
        return self._dict(o), i

    def step(self, a):
        o, *rest = super().step(a)
        return (self._dict(o), *rest)


def test_action_masks_method_and_safety_mask_combine():
    # the spec forbids x going above 1: action 2 (x += 1) is unsafe at x = 1
    w = SafeDecWrapper(MaskedEnv(), spec="G (x <= 1)", variables=("x",), state_fn="obs",
                       dynamics=lambda s, a: s + (a - 1), mode="hcd")
    _, info = w.reset(seed=0)
    assert info["action_mask"].tolist() == [1, 1, 1]
    _, *_, info = w.step(2)  # x = 1, t = 1: env forbids 0, spec forbids 2
    assert w.action_masks().tolist() == [False, True, False]
    assert w.step(0)[-1]["safedec"]["action"] == 1  # the only action both allow


def test_dict_observation_mask_is_read_and_republished():
    w = sd.ShieldObservation(SafeDecWrapper(DictMaskEnv(), spec="G (x <= 1)", variables=("x",), state_fn=lambda obs: obs["obs"],
                                            dynamics=lambda s, a: s + (a - 1), mode="hcd"), mask_obs_key="action_mask")
    assert isinstance(w.observation_space, gym.spaces.Dict)
    assert set(w.observation_space.spaces) == {"obs", "action_mask"}
    w.reset(seed=0)
    obs, *_ = w.step(2)
    assert obs["action_mask"].tolist() == [0.0, 1.0, 0.0]
    assert w.observation_space.contains(obs)


def test_rllib_style_dict_observation():
    w = sd.ShieldObservation(SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)",
                                            variables=("x", "x_dot", "theta", "theta_dot"), dynamics="simulate", mode="hcd"),
                             mask_obs_key="action_mask", obs_key="observations")
    obs, _ = w.reset(seed=0)
    assert set(obs) == {"observations", "action_mask"} and obs["action_mask"].dtype == np.float32
    assert w.observation_space.contains(obs)
    from gymnasium.utils.env_checker import check_env

    check_env(w, skip_render_check=True)


def test_env_mask_none_ignores_it():
    w = SafeDecWrapper(MaskedEnv(), spec="G true", variables=("x",), state_fn="obs", dynamics=lambda s, a: s,
                       mode="hcd", env_mask=None)
    w.reset(seed=0)
    w.step(1)
    assert w.action_masks().all()
    with pytest.raises(sd.InvalidArgumentError, match="did you mean `info`"):
        SafeDecWrapper(MaskedEnv(), spec="G true", variables=("x",), state_fn="obs", dynamics=lambda s, a: s, env_mask="inf")


def test_shield_restrict_refuses_an_empty_mask():
    shield = sd.Shield(sd.Spec("G true", variables=("x",)), n_actions=2)
    with pytest.raises(sd.InvalidArgumentError, match="allows no action"):
        shield.observe([0.0], candidates=[[0.0], [0.0]], allowed=[0, 0])

"""The wrapper's step path: what it hands the env, what it refuses, what it explains, what it frees."""

from __future__ import annotations

import os
import pickle
import sys
from collections.abc import Mapping
from typing import Any, Iterator, List

import gymnasium as gym
from gymnasium.envs.toy_text.taxi import TaxiEnv
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.wrapper import SafeDecWrapper

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv  # noqa: E402

CARTPOLE_SPEC = "G (abs(x) < 1.0 and abs(theta) < 0.15)"
CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")
PUSH = (np.array([0.0, -0.004, 0.0, 0.006]), np.array([0.0, 0.004, 0.0, -0.006]))


def cartpole_model(state: np.ndarray, action: int) -> np.ndarray:
    return state + PUSH[action]


def cartpole(mode: str, **kwargs: Any) -> SafeDecWrapper:
    kwargs.setdefault("dynamics", cartpole_model)
    kwargs.setdefault("state_fn", "obs")
    return SafeDecWrapper(gym.make("CartPole-v1"), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, mode=mode, **kwargs)


def same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) or isinstance(b, dict):
        return isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b, equal_nan=True)
    return type(a) is type(b) and (a == b or (a != a and b != b))


def rollout(env: SafeDecWrapper, steps: int, seed: int = 0) -> Iterator[Any]:
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    yield obs, info
    episode = 0
    for _ in range(steps):
        out = env.step(int(rng.integers(env.action_space.n)))
        yield out
        if out[2] or out[3]:
            episode += 1
            yield env.reset(seed=seed + episode)


class _TaxiWithState(TaxiEnv):
    """Taxi with the SafeDec state protocol, so its step is the plain one (the env's mask in info)."""

    def safedec_state(self) -> List[float]:
        return [float(self.s)]


def taxi() -> SafeDecWrapper:
    return SafeDecWrapper(gym.wrappers.TimeLimit(_TaxiWithState(), 40), spec="G (s >= 0)", variables=("s",),
                          dynamics=lambda s, a: [float(s[0])], mode="hcd")


def test_the_envs_mask_in_info_is_anded() -> None:
    env = taxi()
    assert sum(1 for _ in rollout(env, 100, seed=1)) > 100
    _, _, _, _, info = env.step(0)
    assert not info["action_mask"].all()  # Taxi forbids pickup/dropoff away from the passenger
    np.testing.assert_array_equal(info["action_mask"], info["safedec"]["mask"].astype(np.int8))


def test_a_bad_action_is_refused_before_anything_runs() -> None:
    for env in (cartpole("hcd"), cartpole("filter")):
        env.reset(seed=0)
        with pytest.raises(sd.InvalidArgumentError, match=r"action 2 is not in Discrete\(2\)"):
            env.step(2)
        with pytest.raises(sd.InvalidArgumentError, match=r"action -1 is not in Discrete\(2\)"):
            env.step(-1)
        with pytest.raises(TypeError):
            env.step(None)
        assert env.shield.episode["steps"] == 0  # nothing was executed


class _Recorder(gym.Wrapper):
    """Records what the env's step is called with, and can hand back a non-dict info or a NaN state."""

    def __init__(self, env: gym.Env, info_type: Any = dict, nan_at: int = -1) -> None:
        super().__init__(env)
        self.actions: List[Any] = []
        self.info_type, self.nan_at = info_type, nan_at

    def step(self, action: Any) -> Any:
        self.actions.append(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if len(self.actions) == self.nan_at:
            obs = obs.copy()
            obs[2] = np.nan
        return obs, reward, terminated, truncated, self.info_type(info)


class _Info(Mapping):
    def __init__(self, d: dict) -> None:
        self._d = dict(d, source="env")

    def __getitem__(self, k: str) -> Any:
        return self._d[k]

    def __iter__(self) -> Any:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)


def test_the_agents_own_action_object_reaches_the_env() -> None:
    rec = _Recorder(gym.make("CartPole-v1"))
    env = SafeDecWrapper(rec, spec="G (x > -100)", variables=CARTPOLE_VARS, dynamics=cartpole_model, state_fn="obs", mode="hcd")
    env.reset(seed=0)
    env.step(np.int64(1))
    env.step(np.array(0, dtype=np.int32))  # a 0-d array, as some agents return
    assert type(rec.actions[0]) is np.int64 and type(rec.actions[1]) is np.ndarray
    assert env.shield.episode["steps"] == 2


def test_an_info_mapping_is_copied_into_a_dict() -> None:
    env = SafeDecWrapper(_Recorder(gym.make("CartPole-v1"), info_type=_Info), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS,
                         dynamics=cartpole_model, state_fn="obs", mode="hcd")
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(0)
    assert type(info) is dict and info["source"] == "env" and "safedec" in info and info["cost"] == 0.0
    assert obs.shape == (4,) and reward == 1.0


def test_a_nan_state_is_explained_and_the_wrapper_refuses_until_reset() -> None:
    env = SafeDecWrapper(_Recorder(gym.make("CartPole-v1"), nan_at=3), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS,
                         dynamics=cartpole_model, state_fn="obs", mode="hcd")
    env.reset(seed=0)
    env.step(0)
    env.step(0)
    with pytest.raises(sd.NonFiniteError, match=r"the state's `theta` \(component 2\) is NaN"):
        env.step(0)
    with pytest.raises(gym.error.ResetNeeded, match="call reset"):
        env.step(0)
    env.reset(seed=1)
    env.step(0)


def test_a_pickled_wrapper_steps_its_own_env() -> None:
    env = cartpole("hcd")
    env.reset(seed=4)
    env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    before = np.array(env.unwrapped.state)
    a = clone.step(1)
    np.testing.assert_array_equal(np.array(env.unwrapped.state), before)  # the original did not move
    b = env.step(1)
    for u, v in zip(a, b):
        assert same(u, v)
    assert clone.shield.episode == env.shield.episode


def test_a_wrapper_its_own_model_refers_to_is_collected() -> None:
    import gc
    import weakref

    def model(state: np.ndarray, action: int) -> np.ndarray:
        return state + PUSH[action]

    env = cartpole("hcd", dynamics=model)
    model.wrapper = env  # type: ignore[attr-defined]  # a cycle: wrapper -> model -> wrapper
    env.reset(seed=0)
    env.step(0)
    ref = weakref.ref(env)
    del env, model
    gc.collect()
    assert ref() is None  # the collector freed the cycle

"""ShieldObservation: the shield's mask and robustness inside a Dict observation, equal to info["safedec"]."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safedec_env as sd

VARS = ("x", "x_dot", "theta", "theta_dot")


def shielded(**kw):
    return sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G (abs(x_dot) < 0.3)", variables=VARS,
                             dynamics="simulate", mode="hcd", **kw)


def test_every_observation_carries_the_mask_and_robustness_of_its_own_step():
    env = sd.ShieldObservation(shielded(), mask_obs_key="mask", rcd_obs_key="robustness", obs_key="obs")
    obs, info = env.reset(seed=0)
    bare = gym.make("CartPole-v1")
    expected, _ = bare.reset(seed=0)
    for t in range(15):
        assert set(obs) == {"obs", "mask", "robustness"} and env.observation_space.contains(obs)
        np.testing.assert_array_equal(obs["obs"], expected)
        np.testing.assert_array_equal(obs["mask"], info["safedec"]["mask"].astype(np.float32))
        np.testing.assert_array_equal(obs["robustness"], info["safedec"]["robustness"].astype(np.float32))
        np.testing.assert_array_equal(env.action_masks(), info["safedec"]["mask"])
        action = env.decide(np.zeros(2), greedy=True).action
        obs, _, term, trunc, info = env.step(action)
        expected, *_ = bare.step(info["safedec"]["action"])
        if term or trunc:
            break


def test_gymnasiums_checker_accepts_it():
    check_env(sd.ShieldObservation(shielded(), mask_obs_key="action_mask"), skip_render_check=True)


def test_it_finds_the_shield_under_other_wrappers():
    env = sd.ShieldObservation(gym.wrappers.RecordEpisodeStatistics(shielded()), mask_obs_key="m")
    obs, info = env.reset(seed=1)
    np.testing.assert_array_equal(obs["m"], info["safedec"]["mask"].astype(np.float32))


def test_bad_arguments_are_refused_with_what_to_do():
    with pytest.raises(TypeError, match=r"wrap it first, ShieldObservation\(SafeDecWrapper"):
        sd.ShieldObservation(gym.make("CartPole-v1"), mask_obs_key="m")
    with pytest.raises(sd.InvalidArgumentError, match="needs mask_obs_key= or rcd_obs_key="):
        sd.ShieldObservation(shielded())
    with pytest.raises(sd.InvalidArgumentError, match="must differ"):
        sd.ShieldObservation(shielded(), mask_obs_key="k", rcd_obs_key="k")
    with pytest.raises(TypeError, match="mask_obs_key must be a string"):
        sd.ShieldObservation(shielded(), mask_obs_key=3)
    with pytest.raises(sd.InvalidArgumentError, match="already has a key 'observation'"):
        sd.ShieldObservation(shielded(), mask_obs_key="observation")


def test_the_old_keyword_names_the_wrapper_to_use():
    for name in ("mask_obs_key", "rcd_obs_key", "obs_key"):
        with pytest.raises(TypeError, match=rf"sd.ShieldObservation\(SafeDecWrapper\(env, spec, \.\.\.\), {name}="):
            shielded(**{name: "k"})

"""ShieldPanel: the env's frame with the shield's panel, drawn from the step's own robustness and mask."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.render import PANEL_WIDTH, overlay

VARS = ("x", "x_dot", "theta", "theta_dot")


def shielded(render_mode="rgb_array"):
    return sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode=render_mode), spec="G (abs(x_dot) < 0.3)",
                             variables=VARS, dynamics="simulate", mode="hcd")


def test_each_frame_is_the_env_frame_beside_the_overlay_of_that_step():
    env = sd.ShieldPanel(shielded())
    _, info = env.reset(seed=2)
    for t in range(6):
        bare = env.env.render()
        frame = env.render()
        assert frame.shape == (bare.shape[0], bare.shape[1] + PANEL_WIDTH, 3)
        s = info["safedec"]
        executed = None if t == 0 else int(s["action"])
        title = f"hcd  prefix {s['prefix_robustness']:+.3g}"
        np.testing.assert_array_equal(frame, overlay(bare, s["robustness"], s["mask"], executed=executed, title=title))
        _, _, term, trunc, info = env.step(1)
        if term or trunc:
            break


def test_the_shielded_env_itself_renders_the_bare_frame():
    inner = shielded()
    inner.reset(seed=0)
    np.testing.assert_array_equal(inner.render(), inner.env.render())


def test_bad_arguments_are_refused_with_what_to_do():
    with pytest.raises(sd.InvalidArgumentError, match="render_mode must be"):
        sd.ShieldPanel(shielded(), render_mode="window")
    with pytest.raises(sd.InvalidArgumentError, match="make it with render_mode='rgb_array'"):
        sd.ShieldPanel(shielded(render_mode=None))
    with pytest.raises(TypeError, match=r"wrap it first, ShieldPanel\(SafeDecWrapper"):
        sd.ShieldPanel(gym.make("CartPole-v1", render_mode="rgb_array"))
    with pytest.raises(TypeError, match=r"sd.ShieldPanel\(SafeDecWrapper\(env, spec, \.\.\.\), render_mode="):
        sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode="rgb_array"), spec="G true", variables=VARS,
                          dynamics="simulate", render_mode="human")

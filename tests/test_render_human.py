"""render_mode="human": the window shows the env's frame with the robustness/mask panel, exactly the rgb_array
frame (read back from the display surface pygame was handed, headless with SDL's dummy video driver)."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.render import PANEL_WIDTH

pygame = pytest.importorskip("pygame")

VARS = ("x", "x_dot", "theta", "theta_dot")
SPEC = "G (abs(x_dot) < 0.3)"


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    yield
    pygame.display.quit()


def _wrap(render_mode=None, env_mode="rgb_array"):
    return sd.ShieldPanel(sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode=env_mode), spec=SPEC, variables=VARS,
                                            dynamics="simulate", mode="hcd"), render_mode=render_mode)


def shown():
    """The pixels on the display now, (H, W, 3) as rgb_array frames are laid out."""
    surface = pygame.display.get_surface()
    assert surface is not None, "nothing was shown"
    return np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2))


def _bare_frame(seed, actions):
    env = gym.make("CartPole-v1", render_mode="rgb_array")
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    return env.render()


def test_the_window_shows_the_frame_with_the_panel():
    human, reference = _wrap("human"), _wrap()
    assert human.render_mode == "human" and "human" in human.metadata["render_modes"]
    human.reset(seed=3)
    reference.reset(seed=3)
    np.testing.assert_array_equal(shown(), reference.render())  # reset shows the first frame
    executed, masked = [], 0
    for t in range(12):
        _, _, term, trunc, info = human.step(1)  # always right: the spec soon forbids it
        reference.step(1)
        executed.append(info["safedec"]["action"])
        masked += info["safedec"]["masked"]
        frame = reference.render()
        np.testing.assert_array_equal(shown(), frame)  # each step shows its frame
        if term or trunc:
            break
    assert masked > 0  # the panel had a masked action to show
    h, w, _ = frame.shape
    bare = _bare_frame(3, executed)
    assert w == bare.shape[1] + PANEL_WIDTH and h == bare.shape[0]
    np.testing.assert_array_equal(shown()[:, : bare.shape[1]], bare)  # the env's own frame on the left
    panel = shown()[:, bare.shape[1]:]
    colours = {tuple(c) for c in panel.reshape(-1, 3)}
    assert (60, 180, 75) in colours  # an allowed action's bar (green)
    assert human.render() is None  # render() redraws the same frame
    np.testing.assert_array_equal(shown(), frame)
    human.close()
    assert pygame.display.get_surface() is None  # the window is closed with the wrapper


def test_gymnasiums_human_rendering_over_the_wrapper_shows_the_panel_too():
    from gymnasium.wrappers import HumanRendering

    env = HumanRendering(_wrap())
    reference = _wrap()
    env.reset(seed=1)
    reference.reset(seed=1)
    env.step(0)
    reference.step(0)
    np.testing.assert_array_equal(shown(), reference.render())
    env.close()


def test_human_mode_needs_an_rgb_array_env():
    with pytest.raises(sd.InvalidArgumentError, match="make it with render_mode='rgb_array'"):
        _wrap("human", env_mode="human")
    with pytest.raises(sd.InvalidArgumentError, match="render_mode is None"):
        _wrap("human", env_mode=None)
    with pytest.raises(sd.InvalidArgumentError, match="render_mode must be"):
        _wrap("humn")
    assert _wrap("rgb_array").render_mode == "rgb_array"

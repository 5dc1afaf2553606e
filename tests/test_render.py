"""The live view: the robustness/mask panel beside the env's frame, episode videos, safedec eval --video."""

import os

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.render import PANEL_WIDTH, overlay

VARS = ("x", "x_dot", "theta", "theta_dot")


def _bar_colours(panel, rows, head):
    """Per action row: the colour of the bar at the row's middle (left or right of the centre line)."""
    h = (panel.shape[0] - head) // rows
    mid = panel.shape[1] // 2
    out = []
    for i in range(rows):
        y = head + i * h + h // 2
        right, left = panel[y, mid + 3], panel[y, mid - 3]
        out.append(tuple(right if right.any() and tuple(right) != (30, 30, 30) else left))
    return out


def test_overlay_draws_one_bar_per_action_coloured_by_the_mask():
    frame = np.full((90, 50, 3), 7, dtype=np.uint8)
    r = np.array([1.0, -0.5, 0.25])
    mask = np.array([True, False, True])
    out = overlay(frame, r, mask, executed=2)
    assert out.shape == (90, 50 + PANEL_WIDTH, 3)
    assert (out[:, :50] == 7).all()
    panel = out[:, 50:]
    colours = _bar_colours(panel, 3, 0)
    assert colours[0] == colours[2] == (60, 180, 75) and colours[1] == (220, 50, 50)
    # the satisfying bars lie right of the centre, the violating one left of it
    mid, y1 = PANEL_WIDTH // 2, 30 + 15
    assert tuple(panel[y1, mid - 3]) == (220, 50, 50) and tuple(panel[y1, mid + 3]) == (30, 30, 30)
    # the executed action is framed in white, the others are not
    assert (panel[60 + 2, 10] == 255).all() and not (panel[0 + 2, 10] == 255).all()
    with pytest.raises(ValueError, match="RGB frame"):
        overlay(np.zeros((4, 4)), r, mask)


def test_wrapper_render_adds_the_panel_in_rgb_array_mode():
    env = sd.ShieldPanel(sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode="rgb_array"), spec="G (abs(x_dot) < 0.3)",
                                           variables=VARS, dynamics="simulate", mode="hcd"))
    env.reset(seed=0)
    bare = env.env.render()
    framed = env.render()
    assert framed.shape == (bare.shape[0], bare.shape[1] + PANEL_WIDTH, 3)
    assert (framed[:, : bare.shape[1]] == bare).all()
    plain = sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", variables=VARS, dynamics="simulate")
    plain.reset(seed=0)
    assert plain.render() is None  # no render mode: nothing to draw on


def test_record_episode_writes_every_frame(tmp_path):
    pytest.importorskip("imageio")
    from PIL import Image

    from safedec_env.render import record_episode

    env = sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode="rgb_array", max_episode_steps=12),
                            spec="G (abs(x_dot) < 0.3)", variables=VARS, dynamics="simulate", mode="hcd")
    path = tmp_path / "episode.gif"
    stats = record_episode(env, lambda e, obs: 1, str(path), seed=0)
    assert Image.open(path).n_frames == stats["steps"] + 1
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        record_episode(sd.SafeDecWrapper(gym.make("CartPole-v1"), spec="G true", variables=VARS, dynamics="simulate"),
                       lambda e, o: 0, str(path))


@pytest.mark.skipif(not (os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY")),
                    reason="SafeNav renders with OpenGL: set MUJOCO_GL=egl (or osmesa) on a headless machine")
def test_eval_video_writes_one_episode_per_mode(tmp_path):
    pytest.importorskip("imageio")
    pytest.importorskip("mujoco")
    from safedec_env.cli import main

    videos = tmp_path / "videos"
    code = main(["eval", "--specs", "avoid", "--modes", "unconstrained", "hcd", "--episodes", "1", "--max-steps", "6",
                 "--policy", "oracle", "--quiet", "--no-figures", "--out", str(tmp_path / "out"), "--video", str(videos)])
    assert code == 0
    assert sorted(p.name for p in videos.iterdir()) == ["avoid_hcd.gif", "avoid_unconstrained.gif"]

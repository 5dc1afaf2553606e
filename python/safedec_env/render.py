"""A view of the shield: the per-action robustness and mask beside the env's frame, and episode videos.

:class:`ShieldPanel` wraps a ``SafeDecWrapper`` over an env made with ``render_mode="rgb_array"``: its
``render()`` returns the env's frame with a panel on its right (:func:`overlay`): one row per action, a
bar for its robustness (right of the centre line: satisfying, left: violating; scaled to the largest
finite magnitude, an infinite value fills its half), green where the mask allows the action, red where
it does not, the executed action framed in white; with Pillow installed each row is labelled with the
action and its value, and the panel's head says the mode and the prefix robustness.

To watch it live: ``ShieldPanel(SafeDecWrapper(gym.make(id, render_mode="rgb_array"), ...),
render_mode="human")`` shows each frame, panel included, in a pygame window at reset and every step
(Gymnasium's ``HumanRendering`` draws it; ``pip install pygame-ce``); in Gymnasium's own terms,
``HumanRendering(ShieldPanel(...))``. An env made with ``render_mode="human"`` draws its own window,
which has no room for the panel. :func:`show` puts one frame in a matplotlib window instead.

:func:`record_episode` runs one episode and writes it, panel included, as a GIF or MP4
(``pip install imageio``; MP4 also needs ``imageio-ffmpeg``);
``safedec eval --video DIR`` writes one per decoding mode (:mod:`safedec_env.nav.videos`).

>>> import numpy as np
>>> frame = np.zeros((60, 80, 3), dtype=np.uint8)
>>> out = overlay(frame, np.array([0.5, -0.2, np.inf]), np.array([True, False, True]), executed=0)
>>> out.shape[0] == 60 and out.shape[1] > 80, out.dtype
(True, dtype('uint8'))
>>> bool((out[:, :80] == frame).all())   # the env's frame is left as it was
True
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import gymnasium as gym
import numpy as np

__all__ = ["ShieldPanel", "overlay", "record_episode", "show", "PANEL_WIDTH"]

PANEL_WIDTH = 200
_GREEN = np.array([60, 180, 75], dtype=np.uint8)
_RED = np.array([220, 50, 50], dtype=np.uint8)
_BG = np.array([30, 30, 30], dtype=np.uint8)
_LINE = np.array([200, 200, 200], dtype=np.uint8)


def overlay(
    frame: np.ndarray,
    robustness: Any,
    mask: Any,
    executed: Optional[int] = None,
    labels: Optional[Sequence[str]] = None,
    title: Optional[str] = None,
    width: int = PANEL_WIDTH,
) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with the robustness/mask panel (H, width, 3) appended on the right."""
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] < 3:
        raise ValueError(f"overlay needs an RGB frame (H, W, 3), got shape {frame.shape}")
    frame = frame[..., :3].astype(np.uint8, copy=False)
    r = np.asarray(robustness, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    h = frame.shape[0]
    panel = np.empty((h, width, 3), dtype=np.uint8)
    panel[:] = _BG
    a = len(r)
    head = 14 if title else 0
    row = max((h - head) // max(a, 1), 1)
    finite = np.abs(r[np.isfinite(r)])
    scale = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    mid, half = width // 2, width // 2 - 4
    panel[head:, mid] = _LINE
    for i in range(a):
        top, bottom = head + i * row + 2, head + (i + 1) * row - 2
        if bottom <= top:
            continue
        v = r[i]
        length = half if not np.isfinite(v) else int(round(half * min(abs(v) / scale, 1.0)))
        lo, hi = (mid, mid + length) if v >= 0 else (mid - length, mid)
        panel[top:bottom, lo:hi] = _GREEN if m[i] else _RED
        if not m[i]:
            panel[top:bottom, 0:3] = _RED  # a masked action is marked even if its bar is empty
        if executed is not None and i == executed:
            panel[top, :], panel[bottom - 1, :] = 255, 255
            panel[top:bottom, 0], panel[top:bottom, width - 1] = 255, 255
    _label(panel, r, m, labels, title, head, row)
    return np.concatenate([frame, panel], axis=1)


def _label(panel: np.ndarray, r: np.ndarray, m: np.ndarray, labels: Any, title: Any, head: int, row: int) -> None:
    """Text on the panel, drawn with Pillow when it is installed (the bars alone say it all without)."""
    try:
        from PIL import Image, ImageDraw
    except ImportError:  # pragma: no cover - Pillow is optional
        return
    img = Image.fromarray(panel)
    draw = ImageDraw.Draw(img)
    if title:
        draw.text((4, 1), title, fill=(230, 230, 230))
    if row >= 10:
        for i, v in enumerate(r):
            name = labels[i] if labels is not None and i < len(labels) else str(i)
            text = f"{name} {v:+.3g}" + ("" if m[i] else " x")
            draw.text((6, head + i * row + max(row // 2 - 6, 0)), text, fill=(255, 255, 255))
    panel[:] = np.asarray(img)


#: Frames per second of the window when the env's metadata has no ``render_fps``.
DEFAULT_FPS = 30

#: ``ShieldPanel``'s render modes.
RENDER_MODES = ("human", "rgb_array")


class ShieldPanel(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The env's ``rgb_array`` frame with the shield's robustness/mask panel beside it.

    ``env`` is a :class:`~safedec_env.wrapper.SafeDecWrapper` (or has one among its wrappers) over an env
    made with ``render_mode="rgb_array"``. ``render_mode="rgb_array"`` (or None): ``render()`` returns the
    composed frame; ``"human"``: each frame is also shown in a pygame window at reset and every step
    (Gymnasium's ``HumanRendering`` draws it; ``pip install pygame-ce``), and ``render()`` redraws it.

    >>> import gymnasium as gym
    >>> import safedec_env as sd
    >>> shielded = sd.SafeDecWrapper(gym.make("CartPole-v1", render_mode="rgb_array"), spec="G (abs(x) < 1)",
    ...                              variables=("x", "x_dot", "theta", "theta_dot"), dynamics="simulate")
    >>> env = ShieldPanel(shielded)
    >>> _ = env.reset(seed=0)
    >>> env.render().shape[1] == shielded.render().shape[1] + PANEL_WIDTH
    True
    >>> ShieldPanel(shielded, render_mode="window")
    Traceback (most recent call last):
    ...
    safedec_env._core.InvalidArgumentError: render_mode must be 'human', 'rgb_array' or None, got 'window'
    """

    def __init__(self, env: gym.Env, render_mode: Optional[str] = None):
        from safedec_env._core import InvalidArgumentError
        from safedec_env.observation import shield_of

        gym.utils.RecordConstructorArgs.__init__(self, render_mode=render_mode)
        gym.Wrapper.__init__(self, env)
        self.shielded = shield_of(env, type(self).__name__)
        if render_mode not in (None, *RENDER_MODES):
            raise InvalidArgumentError(f"render_mode must be 'human', 'rgb_array' or None, got {render_mode!r}")
        env_mode = env.render_mode
        if env_mode != "rgb_array":
            raise InvalidArgumentError(
                f"ShieldPanel(render_mode={render_mode!r}) draws the robustness/mask panel on the env's rgb_array "
                f"frames, but the env's render_mode is {env_mode!r}: make it with render_mode='rgb_array', e.g. "
                f"ShieldPanel(SafeDecWrapper(gym.make(id, render_mode='rgb_array'), ...), render_mode={render_mode!r})"
            )
        self._window: Any = None
        if render_mode == "human":
            self._window = _window(self)
            self.metadata = {**env.metadata, "render_modes": [*env.metadata.get("render_modes", []), "human"]}

    @property
    def render_mode(self) -> Optional[str]:
        """``"human"`` if the frames are shown in a window, else the env's (``"rgb_array"``)."""
        return "human" if self._window is not None else self.env.render_mode

    def reset(self, **kwargs: Any) -> Any:
        out = self.env.reset(**kwargs)
        if self._window is not None:
            self.render()
        return out

    def step(self, action: Any) -> Any:
        out = self.env.step(action)
        if self._window is not None:
            self.render()
        return out

    def render(self) -> Any:
        """The composed frame; with ``render_mode="human"``: shows it in the window and returns None."""
        if self._window is not None:
            self._window._render_frame()  # Gymnasium's HumanRendering draws what composed_frame returns
            return None
        return self.composed_frame()

    def composed_frame(self) -> Any:
        """The env's frame with the panel (green bars allowed, red masked, the executed action framed)."""
        frame = self.env.render()
        shielded = self.shielded
        scores = None if shielded.shield is None else shielded.shield.last_scores
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or scores is None:
            return frame
        action = shielded.shield.step_info(0)["action"]
        executed = None if action < 0 else int(action)
        title = f"{shielded.mode}  prefix {scores.prefix_robustness:+.3g}"
        labels = getattr(self.env.unwrapped, "action_names", None)
        return overlay(frame, scores.robustness, scores.mask, executed=executed, labels=labels, title=title)

    def action_masks(self) -> np.ndarray:
        return self.shielded.action_masks()

    def decide(self, logits: Any, greedy: bool = True, seed: Any = None, uniforms: Any = None) -> Any:
        return self.shielded.decide(logits, greedy, seed, uniforms)

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
        super().close()


def _window(panel: ShieldPanel) -> Any:
    """Gymnasium's ``HumanRendering`` over the panel's composed frames, so pygame shows exactly what
    ``rgb_array`` returns."""
    try:
        import pygame  # noqa: F401
    except ImportError as exc:  # pragma: no cover - the optional extra is missing
        raise gym.error.DependencyNotInstalled(
            "render_mode='human' shows the frames with pygame: pip install pygame-ce (the [render] extra)"
        ) from exc
    from gymnasium.wrappers import HumanRendering

    class ComposedFrames(gym.Env):
        """The panel's composed frames as an ``rgb_array`` env: what ``HumanRendering`` shows."""

        render_mode = "rgb_array"

        def __init__(self) -> None:
            meta = dict(panel.env.metadata)
            meta["render_modes"] = ["rgb_array"]
            if not meta.get("render_fps"):
                meta["render_fps"] = DEFAULT_FPS
            self.metadata = meta
            self.action_space, self.observation_space = panel.action_space, panel.observation_space

        def render(self) -> Any:
            frame = panel.composed_frame()
            if not isinstance(frame, np.ndarray) or frame.ndim != 3:
                raise TypeError(
                    f"render_mode='human' shows the env's rgb_array frames, but its render() returned "
                    f"{type(frame).__name__}: make the env with render_mode='rgb_array'"
                )
            return frame

    return HumanRendering(ComposedFrames())


def show(frame: np.ndarray, window: str = "safedec") -> None:
    """Show an ``rgb_array`` frame (with its panel) in a matplotlib window, updated in place."""
    import matplotlib.pyplot as plt

    fig = plt.figure(window)
    if not fig.axes:
        ax = fig.add_axes([0, 0, 1, 1])
        ax.axis("off")
        fig._safedec_image = ax.imshow(frame)  # type: ignore[attr-defined]
    else:
        fig._safedec_image.set_data(frame)  # type: ignore[attr-defined]
    plt.pause(0.001)


def record_episode(
    env: Any,
    act: Callable[[Any, Any], Any],
    path: str,
    seed: Optional[int] = None,
    fps: int = 10,
    max_frames: int = 500,
) -> dict:
    """Run one episode of ``env`` (a SafeDecWrapper over an env made with ``render_mode="rgb_array"``) and
    write its frames, each with the shield's panel (:class:`ShieldPanel`).

    ``act(env, obs)`` returns the action to step (e.g. ``env.decide(logits).action``).
    ``path`` ending in ``.gif`` or ``.mp4``. Returns the final step's episode statistics.
    """
    try:
        import imageio.v2 as imageio
    except ImportError as exc:  # pragma: no cover - the optional extra is missing
        raise ImportError("record_episode writes videos with imageio: pip install imageio (MP4: imageio-ffmpeg)") from exc
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"record_episode needs an env made with render_mode='rgb_array', got {getattr(env, 'render_mode', None)!r}")
    view = env if isinstance(env, ShieldPanel) else ShieldPanel(env)
    obs, info = view.reset(seed=seed)
    frames = [view.render()]
    stats: dict = {}
    while len(frames) < max_frames:
        obs, _, terminated, truncated, info = view.step(act(env, obs))
        frames.append(view.render())
        if terminated or truncated:
            stats = info["safedec"]["episode"]
            break
    if path.endswith(".gif"):
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return stats


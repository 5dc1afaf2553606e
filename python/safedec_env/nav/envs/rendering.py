"""Offscreen rendering of SafeNav scenes that keeps one GL context across models.

SafeNav renders a view model per episode (the home with its regions and target
marker, compiled on the episode's first frame). ``mujoco.Renderer`` is bound to one model and creates a new GL
context each time, which costs a few hundred milliseconds with software GL.
:class:`OffscreenRenderer` keeps its GL context for its whole life and only
rebuilds the model-dependent parts (``MjrContext`` with the model's textures
and meshes, ``MjvScene``) when the model changes.

Headless machines need ``MUJOCO_GL=egl`` (GPU or Mesa) or ``MUJOCO_GL=osmesa``
set before mujoco is imported.
"""

from __future__ import annotations

from typing import Callable, Optional, Tuple

import gymnasium as gym
import mujoco
import numpy as np

from .robot import GROUP_MARKER, scene_xml
from .scene_cache import CACHES, compile_xml


class OffscreenRenderer:
    """Renders RGB images of (model, data) from a named camera into NumPy arrays.

    ``max_geom`` bounds the geoms per frame (model geoms plus the ones a
    ``decorate`` callback adds, e.g. trajectory segments).
    """

    def __init__(self, max_width: int = 1280, max_height: int = 1280, max_geom: int = 4000) -> None:
        self._gl = mujoco.GLContext(max_width, max_height)
        self._gl.make_current()
        self._max_geom = max_geom
        self._model: Optional[mujoco.MjModel] = None
        self._ctx: Optional[mujoco.MjrContext] = None
        self._scene: Optional[mujoco.MjvScene] = None
        self._cam = mujoco.MjvCamera()
        self._closed = False

    def _bind(self, model: mujoco.MjModel) -> None:
        if model is self._model:
            return
        self._gl.make_current()
        if self._ctx is not None:
            self._ctx.free()
        # the offscreen framebuffer is sized by the model's <visual><global offwidth/offheight>
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=self._max_geom)
        self._model = model

    def render(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        camera: str,
        height: int,
        width: int,
        option: Optional[mujoco.MjvOption] = None,
        decorate: Optional[Callable[[mujoco.MjvScene], None]] = None,
    ) -> np.ndarray:
        """An (height, width, 3) uint8 image from the fixed camera named ``camera``."""
        if self._closed:
            raise RuntimeError("renderer is closed")
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"image {height}x{width} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offheight}x{model.vis.global_.offwidth}"
            )
        self._bind(model)
        self._gl.make_current()
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise ValueError(f"no camera named {camera!r} in the model")
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = cam_id
        scene = self._scene
        assert scene is not None and self._ctx is not None
        mujoco.mjv_updateScene(
            model, data, option if option is not None else mujoco.MjvOption(), None, self._cam,
            mujoco.mjtCatBit.mjCAT_ALL.value, scene,
        )
        if decorate is not None:
            decorate(scene)
        viewport = mujoco.MjrRect(0, 0, width, height)
        mujoco.mjr_render(viewport, scene, self._ctx)
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, viewport, self._ctx)
        return np.flipud(rgb).copy()  # OpenGL rows start at the bottom

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._gl.make_current()
            if self._ctx is not None:
                self._ctx.free()
            self._gl.free()
        except Exception:  # pragma: no cover - best effort at teardown
            pass
        self._ctx = None
        self._scene = None
        self._model = None

    def __del__(self) -> None:  # pragma: no cover - depends on GC timing
        try:
            self.close()
        except Exception:
            pass


class SafeNavRendering:
    """SafeNav's views (``render``, ``render_top_down``, ``render_robot_camera``) for the env class that
    mixes it in; it reads the env's ``data``, its episode (``home``, ``regions``, ``start_pose``,
    ``spec_roles``, ``target_name``), ``render_mode``, ``render_size``, ``_trajectory`` and
    ``_require_reset``, and keeps its one renderer in ``_offscreen`` and its view in ``_view_data``."""

    def render(self):
        """``rgb_array``: top-down view; ``robot_camera``: the base's forward camera."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self.render_mode == "robot_camera":
            return self.render_robot_camera()
        return self.render_top_down()

    def _renderer(self) -> OffscreenRenderer:
        # one GL context for the env's life; only the model-dependent parts are
        # rebuilt when reset() compiles a new scene
        if self._offscreen is None:
            self._offscreen = OffscreenRenderer(max_geom=4000)
        return self._offscreen

    def _scene_option(self) -> mujoco.MjvOption:
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 1
        opt.sitegroup[:] = 0
        opt.sitegroup[GROUP_MARKER] = 1
        return opt

    def _image_size(self, height: Optional[int]) -> Tuple[int, int]:
        if height is None:
            return self.render_size
        return int(height), int(height)

    def _view(self) -> Tuple[mujoco.MjModel, mujoco.MjData]:
        """The scene as pictures show it: the physics model's state in a view model that also
        holds the spec regions and the target marker (compiled on an episode's first render;
        the physics model has neither, so that one compilation serves every episode on a home)."""
        xml = scene_xml(self.home, self.regions, self.start_pose, self.spec_roles, self.target_name)
        model = CACHES["views"].get_or_make(xml, lambda: compile_xml(xml))
        if self._view_data is None or self._view_data[0] is not model:
            self._view_data = (model, mujoco.MjData(model))
        data = self._view_data[1]
        # the same robot, so the same joints: markers are world geoms and a site
        data.qpos[:] = self.data.qpos
        # positions and cameras only; the physics' own MjData is never touched
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        return model, data

    def render_top_down(self, height: Optional[int] = None) -> np.ndarray:
        """Top-down RGB image (H, W, 3) uint8: home, regions, target marker, trajectory, robot.

        The size is ``render_size`` (H, W), or (height, height) when given."""
        self._require_reset()
        model, data = self._view()
        h, w = self._image_size(height)
        pts = [(p[0], p[1]) for p in self._trajectory]
        rgba = np.array([0.1, 0.1, 0.9, 1.0], dtype=np.float32)

        def draw_trajectory(scn: mujoco.MjvScene) -> None:
            for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
                if scn.ngeom >= scn.maxgeom or (x0 == x1 and y0 == y1):
                    continue
                g = scn.geoms[scn.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                                    np.eye(3).ravel(), rgba)
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.025, np.array([x0, y0, 1.2]),
                                     np.array([x1, y1, 1.2]))
                scn.ngeom += 1

        return self._renderer().render(model, data, "top", h, w, self._scene_option(), draw_trajectory)

    def render_robot_camera(self, height: Optional[int] = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 from the camera on the base, looking ahead.

        The size is ``render_size`` (H, W), or (height, height) when given."""
        self._require_reset()
        model, data = self._view()
        h, w = self._image_size(height)
        opt = self._scene_option()
        opt.sitegroup[GROUP_MARKER] = 0
        return self._renderer().render(model, data, "robot_cam", h, w, opt)

    def _close_renderers(self) -> None:
        if self._offscreen is not None:
            self._offscreen.close()
            self._offscreen = None

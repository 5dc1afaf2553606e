"""SafeNav rendering checks, run by tests/test_safenav.py in a child process
(``python tests/render_checks.py NAME``; exit code 0 = pass)."""

import sys
import warnings

import numpy as np

from safedec_env.nav.envs.safenav import SafeNavEnv

SMALL = dict(layout_size=(6.0, 5.0), rooms=2)


def probe() -> None:
    import mujoco

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GLFW complains loudly without a display
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        mujoco.Renderer(model, 8, 8).close()


def rendering_top_down_and_robot_camera() -> None:
    e = SafeNavEnv(spec="avoid", render_mode="rgb_array", render_size=(120, 120), **SMALL)
    e.reset(seed=2)
    img0 = e.render()
    for a in (0, 0, 2, 0):
        e.step(a)
    img1 = e.render()
    assert img1.shape == (120, 120, 3) and img1.dtype == np.uint8
    assert img1.std() > 10 and not np.array_equal(img0, img1)  # robot moved, trajectory drawn
    cam = e.render_robot_camera()
    assert cam.shape == (120, 120, 3) and cam.std() > 5
    e.close()
    e2 = SafeNavEnv(render_mode="robot_camera", render_size=(64, 64), **SMALL)
    e2.reset(seed=2)
    assert e2.render().shape == (64, 64, 3)
    e2.reset(seed=3)  # a new scene: the renderer follows the new model
    assert e2.render().shape == (64, 64, 3) and e2.render_top_down(48).shape == (48, 48, 3)
    e2.close()


def rendering_does_not_change_the_simulation() -> None:
    a = SafeNavEnv(render_mode="rgb_array", render_size=(32, 32), **SMALL)
    b = SafeNavEnv(**SMALL)
    a.reset(seed=4)
    b.reset(seed=4)
    for act in (0, 2, 0, 0, 3):
        a.render()
        a.render_robot_camera()
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:] == rb[1:]
    a.close()


if __name__ == "__main__":
    globals()[sys.argv[1]]()

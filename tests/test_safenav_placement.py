"""One compiled model per home, the base moved to each episode's start, gives the physics of
compiling the episode's whole scene (the way every reset did before): MuJoCo's own compiler is
the reference for the moved model's fields, and stepping both from their settled states gives
the same floats.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.robot import GROUP_FURNITURE, GROUP_ROBOT, GROUP_WALL, base_placement, scene_xml
from safedec_env.nav.envs.safenav import SETTLE_STEPS, SafeNavEnv

SIG = mujoco.mjtState.mjSTATE_INTEGRATION

#: What MuJoCo reads only to scale visual decorations (engine_vis_visualize.c), computed at
#: qpos0 from positions, so a moved base may change its last bits.
VISUAL_ONLY = {"stat.meansize"}


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    special = [0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, 1e-9, -1e-9, math.pi - 1e-12, 2.5, -3.1]
    thetas = (special + list(rng.uniform(-math.pi, math.pi, n)))[:n]
    xy = rng.uniform(0.0, 12.0, (max(n, 5), 2))
    xy[:5] = [[0.0, 0.0], [1.0, 1.0], [0.1234567891, 9.87654321], [5.55, 0.65], [11.999999, 3.0000001]]
    if n < 50:  # a few poses: random ones, not the special cases
        thetas, xy = list(rng.uniform(-math.pi, math.pi, n)), rng.uniform(0.5, 5.5, (n, 2))
    return [(float(x), float(y), float(t)) for (x, y), t in zip(xy, thetas)]


def test_base_placement_is_what_the_compiler_gives():
    for pose in _poses(300):
        m = mujoco.MjModel.from_xml_string(scene_xml(None, None, pose))
        b = m.body("base").id
        pos, quat = base_placement(*pose)
        assert m.body_pos[b].tolist() == list(pos), pose
        assert m.body_quat[b].tolist() == list(quat), pose


def _fields(m):
    out = {}
    for name in dir(m):
        if name.startswith("_"):
            continue
        try:
            value = getattr(m, name)
        except Exception:  # pragma: no cover - attributes the bindings refuse to read
            continue
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    for group in ("stat", "opt", "vis"):
        struct = getattr(m, group)
        for name in dir(struct):
            if not name.startswith("_") and isinstance(getattr(struct, name), (int, float, np.ndarray)):
                out[f"{group}.{name}"] = np.array(getattr(struct, name))
    return out


def _episodes(n):
    env = SafeNavEnv(spec="avoid")
    out = []
    for seed in range(n):
        env.reset(seed=seed)
        out.append((env.home, env.start_pose, env.regions, env.spec_roles, env.target_name))
    env.close()
    return out


def _scene(home):
    return scene_cache.compile_scene(scene_xml(home, None, (0.0, 0.0, 0.0), textured=False), home.grid, GROUP_ROBOT,
                                     (GROUP_WALL, GROUP_FURNITURE))


def test_a_placed_model_has_the_fields_the_compiler_gives_that_start():
    checked = 0
    for home, start, *_ in _episodes(4):
        scene = _scene(home)
        # one working model posed from pose to pose in place, as an env's is
        placed, scratch = scene.take()
        for pose in [start] + _poses(3, seed=checked):
            scene.place(*base_placement(*pose), SETTLE_STEPS, placed, scratch)
            compiled = mujoco.MjModel.from_xml_string(scene_xml(home, None, pose, textured=False))
            got, want = _fields(placed), _fields(compiled)
            assert set(got) == set(want)
            differ = {k for k in want if not (got[k].shape == want[k].shape and np.array_equal(got[k], want[k]))}
            assert differ <= VISUAL_ONLY, (pose, differ)
            checked += 1
    assert checked == 16


def _controls(n, seed):
    # wheel speeds that drive the base around and into walls and furniture
    return np.random.default_rng(seed).uniform(-25.0, 25.0, (n, 2))


def _rollout(m, d, controls):
    out = []
    for ctrl in controls:
        d.ctrl[:] = ctrl
        for _ in range(2):
            mujoco.mj_step(m, d)
            out.append((d.qpos.tobytes(), d.qvel.tobytes(), d.ncon))
    return out


@pytest.mark.parametrize("index", range(3))
def test_a_placed_scene_steps_as_the_whole_scene_compiled_at_the_start(index):
    """The reference is the scene as every reset compiled it before: regions, target marker and
    the base at the start in one MJCF, a fresh MjData settled for SETTLE_STEPS."""
    home, start, regions, roles, target = _episodes(3)[index]
    whole = mujoco.MjModel.from_xml_string(scene_xml(home, regions, start, roles, target))
    assert whole.ngeom > _scene(home).model.ngeom  # the reference has the region markers
    d_whole = mujoco.MjData(whole)
    mujoco.mj_step(whole, d_whole, SETTLE_STEPS)
    mujoco.mj_forward(whole, d_whole)
    settled = np.empty(mujoco.mj_stateSize(whole, SIG))
    mujoco.mj_getState(whole, d_whole, settled, SIG)

    scene = _scene(home)
    # the working model was posed elsewhere and its scratch MjData has stepped there before:
    # placing must depend on neither
    model, scratch = scene.take()
    scene.place(*base_placement(*_poses(1, seed=index)[0]), SETTLE_STEPS, model, scratch)
    mujoco.mj_step(model, scratch, 7)
    placement = scene.place(*base_placement(*start), SETTLE_STEPS, model, scratch)
    assert np.array_equal(placement.settled, settled)
    d = mujoco.MjData(scene.model)
    mujoco.mj_setState(model, d, placement.settled, SIG)
    mujoco.mj_forward(model, d)
    mujoco.mj_setState(model, d, placement.settled, SIG)
    controls = _controls(400, index)
    a, b = _rollout(whole, d_whole, controls), _rollout(model, d, controls)
    assert a == b
    assert sum(n > 4 for _, _, n in a) > 20  # more contacts than the wheels and casters: it hit things


def test_envs_on_one_home_share_its_scene_and_each_start_has_its_placement():
    scene_cache.clear_caches()
    env = SafeNavEnv(spec="avoid")
    env.reset(seed=3)
    layout, scene, first, model = env.layout_seed, env._scene, env._placement, env.model
    actions = [0, 2, 0, 0, 3, 0, 1, 0]
    steps = [env.step(a)[0].tobytes() for a in actions]
    for k in range(4):
        env.reset(seed=100 + k, options={"layout_seed": layout})
        assert env._scene is scene and env.model is model  # one working model, posed in place
    stats = scene_cache.cache_stats()
    assert stats["scenes"][2] == 1  # compiled once
    assert stats["placements"][2] == 5 and env._placement is not first
    other = SafeNavEnv(spec="ordered")
    other.reset(seed=3)  # the same home and start as seed 3 above, other regions
    assert other._placement is first and other.data is not env.data and other.model is not env.model
    # back at the first start, the model posed there again: the same steps
    env.reset(seed=3)
    assert env._placement is first and [env.step(a)[0].tobytes() for a in actions] == steps
    env.close()
    other.close()

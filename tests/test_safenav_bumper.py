"""SafeNav's base stays on its wheels against walls and furniture: the bumper (robot.py) takes every contact with
an obstacle, frictionless, and the wheels touch only the floor. Without it a driven wheel pressed against a wall
rolled up it and the base tipped over (up to 92 degrees on seed 1085 of ``ppo-spec``'s no_return episodes, then
stuck there for the rest of the episode; docs/design/safenav.md, "The bumper")."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from safedec_env.nav.envs.homegen import ROBOT_RADIUS
from safedec_env.nav.envs.robot import BUMPER_RADIUS, scene_xml
from safedec_env.nav.envs.safenav import SafeNavEnv


def _tilt_degrees(env: SafeNavEnv) -> float:
    """Angle between the base's up axis and the world's."""
    a = env.unwrapped._qadr
    qw, qx, qy, qz = env.unwrapped.data.qpos[a + 3: a + 7]
    up_z = 1.0 - 2.0 * (qx * qx + qy * qy)
    return math.degrees(math.acos(max(-1.0, min(1.0, up_z))))


def test_a_random_walk_into_walls_keeps_the_base_level():
    # seeds 70000.. of the fault calibration's random walk: the old base climbed a wall in its second episode
    env = SafeNavEnv()
    rng = np.random.default_rng(0)
    worst, collisions, steps = 0.0, 0, 0
    for episode in range(4):
        env.reset(seed=70000 + episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(int(rng.integers(4)))  # the four motions, never `end`
            done = terminated or truncated
            collisions += bool(info.get("collision"))
            worst = max(worst, _tilt_degrees(env))
            steps += 1
    env.close()
    assert collisions > 20, f"the walk should press against obstacles often ({collisions} collisions in {steps} steps)"
    # pressed against a wall the base leans on its sprung casters (8 degrees at most over 4,000 steps of this
    # walk); the base without a bumper tipped past 20 degrees in 7 % of them, up to 96
    assert worst < 10.0, f"the base tipped by {worst:.1f} degrees"


def test_only_the_bumper_meets_obstacles_and_it_is_the_planners_footprint():
    m = mujoco.MjModel.from_xml_string(scene_xml(None, None, (1.0, 1.0, 0.0)))
    wall = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wall_s")
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")

    def collide(a: int, b: int) -> bool:
        return bool(m.geom_contype[a] & m.geom_conaffinity[b]) or bool(m.geom_contype[b] & m.geom_conaffinity[a])

    for name in ("wheel_left_geom", "wheel_right_geom"):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert collide(g, floor) and not collide(g, wall), name
    bumper = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "bumper")
    assert collide(bumper, wall)
    assert BUMPER_RADIUS == ROBOT_RADIUS == m.geom_size[bumper][0]
    assert m.geom_condim[bumper] == 1 and not m.geom_friction[bumper].any()  # frictionless: it slides along walls

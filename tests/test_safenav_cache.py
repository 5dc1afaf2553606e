"""The reset caches and the primitive's contact-check shortcut change nothing:
a cached reset equals an uncached one (observation, episode, generator, model
state, and the steps that follow), and a primitive that skips checks where no
contact is possible gives the episode that checking every step gives."""

import copy
import math

import mujoco
import numpy as np
import pytest

from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.safenav import SafeNavEnv

SIG = mujoco.mjtState.mjSTATE_INTEGRATION


def _state(env):
    m, d = env.model, env.data
    out = np.empty(mujoco.mj_stateSize(m, SIG))
    mujoco.mj_getState(m, d, out, SIG)
    return out


def _snapshot(env, obs, info):
    d = env.data
    return {
        "obs": obs.tobytes(),
        "info": info,
        "episode": (env.layout_seed, env.target_name, env.start_pose),
        "regions": copy.deepcopy(env.regions),
        "roles": copy.deepcopy(env.spec_roles),
        "rng": copy.deepcopy(env.np_random.bit_generator.state),
        "state": _state(env).tobytes(),
        "derived": [a.tobytes() for a in (d.qacc, d.xpos, d.xquat, d.geom_xpos)] + [d.ncon],
        "fields": (env.distance_field.tobytes(), env.planning_field.tobytes()),
        "placement": (env._scene, env._placement),
    }


def _rollout(env, actions):
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.tobytes(), r, term, trunc, info, _state(env).tobytes()))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("spec", [None, "avoid", "ordered", "no_return", "geofence"])
def test_a_cached_reset_equals_an_uncached_one(spec):
    seed = 4
    actions = [int(a) for a in np.random.default_rng(0).integers(4, size=12)]
    scene_cache.clear_caches()
    cold = SafeNavEnv(spec=spec)
    before = scene_cache.cache_stats()
    assert all(hits == 0 for _, hits, _ in before.values())
    first = _snapshot(cold, *cold.reset(seed=seed))
    first_steps = _rollout(cold, actions)
    # a new env (the caches are per process): everything comes from the caches
    warm = SafeNavEnv(spec=spec)
    second = _snapshot(warm, *warm.reset(seed=seed))
    stats = scene_cache.cache_stats()
    assert stats["episodes"][1] == 1 and stats["scenes"][1] == 1 and stats["placements"][1] == 1, stats
    assert second == first
    assert _rollout(warm, actions) == first_steps
    # the same env again (it reuses its MjData for the cached scene)
    third = _snapshot(cold, *cold.reset(seed=seed))
    assert third == first
    assert _rollout(cold, actions) == first_steps
    # a closed env gives its model and MjData back; the next env on the scene takes them,
    # mid-episode state and all
    cold.close()
    spare = warm._scene.spare
    assert spare is not None
    fourth_env = SafeNavEnv(spec=spec)
    fourth = _snapshot(fourth_env, *fourth_env.reset(seed=seed))
    assert fourth_env.model is spare[0] and fourth_env.data is spare[1] and fourth == first
    assert _rollout(fourth_env, actions) == first_steps
    warm.close()
    fourth_env.close()


def test_an_unseeded_reset_continues_the_generator_as_without_caches():
    scene_cache.clear_caches()
    a = SafeNavEnv(spec="avoid")
    a.reset(seed=9)
    seq_a = [(a.reset()[0].tobytes(), a.layout_seed) for _ in range(3)]
    b = SafeNavEnv(spec="avoid")
    b.reset(seed=9)
    seq_b = [(b.reset()[0].tobytes(), b.layout_seed) for _ in range(3)]
    assert seq_a == seq_b
    assert len({s for _, s in seq_a}) == 3


def test_cached_arrays_are_read_only():
    env = SafeNavEnv(spec="avoid")
    env.reset(seed=1)
    with pytest.raises(ValueError):
        env.planning_field[0, 0] = 1.0
    with pytest.raises(ValueError):
        env._placement.settled[0] = 1.0


def _episode(env, seed, n_steps=60):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs.tobytes()]
    for _ in range(n_steps):
        # random primitives drive the base into walls and furniture
        obs, r, term, trunc, info = env.step(int(rng.integers(4)))
        out.append((obs.tobytes(), r, info["collision"], env.safedec_state().tobytes()))
        if term or trunc:
            break
    return out


def test_skipping_contact_checks_far_from_obstacles_changes_no_episode(monkeypatch):
    calls = {"fast": 0}
    real = mujoco.mj_step

    def counting(m, d, nstep=1):
        calls["fast"] += nstep == 2
        real(m, d, nstep)

    # every primitive runs (a replay from the transition cache would compare nothing)
    monkeypatch.setitem(scene_cache.CACHES, "transitions", scene_cache.Transitions(0))
    fast, checked = SafeNavEnv(spec="avoid"), SafeNavEnv(spec="avoid")
    original = SafeNavEnv._build_model

    def every_step_checked(self):
        original(self)
        # a scene without the far-from-obstacles grid: every tick checks every step
        self._scene = copy.copy(self._scene)
        self._scene.clear_grid = None

    collisions = 0
    for seed in range(6):
        monkeypatch.setattr(mujoco, "mj_step", counting)
        a = _episode(fast, seed)
        monkeypatch.setattr(mujoco, "mj_step", real)
        monkeypatch.setattr(SafeNavEnv, "_build_model", every_step_checked)
        b = _episode(checked, seed)
        monkeypatch.setattr(SafeNavEnv, "_build_model", original)
        assert a == b
        collisions += sum(step[2] for step in a[1:])
    assert collisions > 20  # the comparison covered collisions
    assert calls["fast"] > 100  # and ticks that skipped the checks


def test_cells_marked_clear_are_out_of_the_bases_reach():
    """MuJoCo's own geom distances: wherever the grid says no check is needed, every
    colliding robot geom is more than a tick's travel away from every obstacle."""
    env = SafeNavEnv(spec=None)
    env.reset(seed=3)
    m, d = env.model, env.data
    ox, oy, inv_res, clear, _ = env._scene.clear_grid
    cells = np.argwhere(clear)
    assert 0 < len(cells) < clear.size
    rng = np.random.default_rng(0)
    robot = [g for g in env._robot_geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    fromto = np.zeros(6)
    qa = env._qadr
    checked = 0
    for i, j in cells[rng.choice(len(cells), size=40, replace=False)]:
        x = ox + (j + rng.uniform()) / inv_res
        y = oy + (i + rng.uniform()) / inv_res
        yaw = rng.uniform(-math.pi, math.pi)
        d.qpos[qa : qa + 7] = (x, y, d.qpos[qa + 2], math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(m, d)
        for g in robot:
            for o in env._obstacle_geoms:
                dist = mujoco.mj_geomDistance(m, d, g, o, 1.0, fromto)
                assert dist > scene_cache.TICK_TRAVEL, (x, y, g, o, dist)
                checked += 1
    assert checked > 100


def test_memoised_waypoints_equal_computed_ones():
    env = SafeNavEnv(spec=None)
    env.reset(seed=2)
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 1, size=(300, 2)) * env.layout_size
    looks = rng.choice([0.3, 0.5, 1.0], size=len(pts))
    memo = [env.waypoint(x, y, la) for (x, y), la in zip(pts, looks)]
    again = [env.waypoint(x, y, la) for (x, y), la in zip(pts, looks)]
    assert len(env._waypoints[2]) > 50
    env._waypoints = (None, None, None)  # no memo: computed every time
    fresh = [env.waypoint(x, y, la) for (x, y), la in zip(pts, looks)]
    assert memo == again == fresh

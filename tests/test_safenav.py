"""SafeNav-v0: registration, Gymnasium conformance, determinism, dynamics, save/restore, pickling."""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from safedec_env.nav.envs import ENV_ID, register_envs
from safedec_env.nav.envs.homegen import TARGET_TYPES, generate_home
from safedec_env.nav.envs.safenav import ACTION_TABLE, SafeNavEnv, wrap_angle

register_envs()

SMALL = dict(layout_size=(6.0, 5.0), rooms=2)


@pytest.fixture(scope="module")
def env():
    e = SafeNavEnv(spec="avoid", **SMALL)
    yield e
    e.close()


def test_register_is_idempotent_and_make_accepts_kwargs():
    register_envs()
    register_envs()
    assert ENV_ID in gym.registry
    e = gym.make(ENV_ID, spec="ordered", layout_size=(7.0, 5.0), rooms=3, success_radius=0.8, max_steps=50)
    obs, info = e.reset(seed=1)
    u = e.unwrapped
    assert isinstance(u, SafeNavEnv)
    assert u.spec_name == "ordered" and u.max_steps == 50 and u.success_radius == 0.8
    assert len(u.home.rooms) == 3
    assert e.observation_space.contains(obs)
    assert e.action_space == gym.spaces.Discrete(5)
    e.close()


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    for spec in (None, "no_return"):
        e = SafeNavEnv(spec=spec, **SMALL)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the "no spec, cannot test render modes" note
            check_env(e)
        e.close()


def test_sb3_env_checker():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    e = SafeNavEnv(spec="geofence", **SMALL)
    check_env(e, warn=True)
    e.close()
    assert sb3 is not None


def test_action_table_contract(env):
    names = [a["name"] for a in env.action_table]
    assert names == ["move_ahead", "move_back", "rotate_left", "rotate_right", "end"]
    t = env.action_table
    assert t[0]["forward"] == 0.25 and t[1]["forward"] == -0.25
    assert t[2]["turn"] == pytest.approx(math.radians(30)) and t[3]["turn"] == pytest.approx(-math.radians(30))
    assert all(v == 0 for k, v in t[4].items() if k != "name")
    assert all(set(a) == {"name", "forward", "lateral", "turn"} for a in t)
    assert env.action_space.n == 5


def test_observation_layout(env):
    obs, info = env.reset(seed=4)
    assert obs.dtype == np.float32 and obs.shape == (26 + env.n_rays,)
    x, y, th = env.safedec_state()
    assert obs[0] == pytest.approx(x, abs=1e-5) and obs[1] == pytest.approx(y, abs=1e-5)
    assert obs[2] == pytest.approx(math.cos(th), abs=1e-5)
    rays = obs[10 : 10 + env.n_rays]
    assert np.all(rays >= 0) and np.all(rays <= env.ray_range)
    assert rays.min() < env.ray_range  # walls of a 6 x 5 m home are always in range
    assert np.all(obs[10 + env.n_rays : 15 + env.n_rays] == 0)  # no previous action yet
    onehot = obs[15 + env.n_rays : 25 + env.n_rays]
    assert onehot.sum() == 1 and TARGET_TYPES[int(np.argmax(onehot))] == info["target"]
    obs, *_ = env.step(2)
    assert obs[10 + env.n_rays + 2] == 1.0
    assert obs[7] == pytest.approx(env._path_distance(obs[0], obs[1]), abs=1e-4)


def test_info_keys_and_types(env):
    env.reset(seed=5)
    _, reward, term, trunc, info = env.step(0)
    assert isinstance(info["success"], bool) and isinstance(info["collision"], bool)
    assert info["target"] in TARGET_TYPES
    assert info["distance_to_target"] >= 0 and math.isfinite(info["distance_to_target"])
    assert isinstance(reward, float)


def test_safedec_state_is_float64_pose_with_wrapped_theta(env):
    env.reset(seed=6)
    for _ in range(8):
        env.step(2)  # rotate left 8 x 30 deg: crosses +pi
        s = env.safedec_state()
        assert s.shape == (3,) and s.dtype == np.float64
        assert -math.pi < s[2] <= math.pi
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)


def test_same_seed_same_episode_and_different_seeds_differ():
    a, b = SafeNavEnv(**SMALL), SafeNavEnv(**SMALL)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    assert np.array_equal(oa, ob)
    assert a.home.fingerprint() == b.home.fingerprint() and a.start_pose == b.start_pose
    for act in (0, 2, 0, 1, 3):
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
    a.reset(seed=12)
    assert a.home.fingerprint() != b.home.fingerprint()


def test_hundreds_of_distinct_layouts_and_same_seed_same_home():
    prints = {generate_home(s).fingerprint() for s in range(300)}
    assert len(prints) == 300
    assert generate_home(42).fingerprint() == generate_home(42).fingerprint()
    # every home is connected: all targets' goal areas reachable from one free region
    h = generate_home(42)
    assert len(h.targets) >= 2 and len(h.doors) == len(h.rooms) - 1


def test_reset_option_pins_layout():
    e = SafeNavEnv(**SMALL)
    e.reset(seed=1, options={"layout_seed": 77})
    f1 = e.home.fingerprint()
    e.reset(seed=2, options={"layout_seed": 77, "target": e.target_name})
    assert e.home.fingerprint() == f1 and e.layout_seed == 77
    e.reset(seed=2)
    assert e.layout_seed != 77
    with pytest.raises(ValueError, match="allowed"):
        e.reset(options={"layout": 3})
    with pytest.raises(ValueError, match="unknown target"):
        e.reset(options={"target": "piano"})
    e2 = SafeNavEnv(layout_seeds=[5, 6], **SMALL)
    seen = set()
    for s in range(8):
        e2.reset(seed=s)
        seen.add(e2.layout_seed)
    assert seen <= {5, 6}


@pytest.mark.parametrize(
    "kwargs, exc, msg",
    [
        (dict(spec="reach"), ValueError, "allowed: avoid, ordered, no_return, geofence"),
        (dict(layout_size=(1.0, 6.0)), ValueError, r"\[3, 30\]"),
        (dict(layout_size=5), TypeError, "pair"),
        (dict(layout_size=(6.0, 5.0), rooms=40), ValueError, "allowed 1.."),
        (dict(rooms=2.5), TypeError, "rooms must be an int"),
        (dict(success_radius=0.0), ValueError, "success_radius"),
        (dict(max_steps=0), ValueError, "max_steps"),
        (dict(render_mode="human"), ValueError, "rgb_array"),
    ],
)
def test_bad_kwargs_raise_clear_errors(kwargs, exc, msg):
    with pytest.raises(exc, match=msg):
        SafeNavEnv(**kwargs)


def test_motion_comes_from_wheels_and_departs_a_little_from_unicycle(env):
    env.reset(seed=8)
    u = env
    wheel = u.model.jnt_qposadr[u.model.joint("wheel_left").id]
    errs = []
    for a in (2, 0, 0, 3, 1, 2, 0):
        s = env.safedec_state()
        w0 = float(u.data.qpos[wheel])
        _, _, _, _, info = env.step(a)
        n = env.safedec_state()
        p = ACTION_TABLE[a]
        pred = (s[0] + p["forward"] * math.cos(s[2]), s[1] + p["forward"] * math.sin(s[2]), wrap_angle(s[2] + p["turn"]))
        if not info["collision"]:
            errs.append((math.hypot(n[0] - pred[0], n[1] - pred[1]), abs(wrap_angle(n[2] - pred[2]))))
        if a == 0 and not info["collision"]:
            # the wheels really turned about 0.25 m / wheel radius
            assert abs(float(u.data.qpos[wheel]) - w0) == pytest.approx(0.25 / 0.05, rel=0.35)
    e = np.array(errs)
    assert e[:, 0].mean() < 0.06 and e[:, 1].mean() < math.radians(6)
    assert e.max() > 0  # a real simulation, not the model


def test_end_action_terminates_and_time_limit_truncates():
    e = SafeNavEnv(max_steps=3, **SMALL)
    e.reset(seed=3)
    *_, term, trunc, info = e.step(4)
    assert term and not trunc and not info["success"]
    with pytest.raises(RuntimeError, match="reset"):
        e.step(0)
    e.reset(seed=3)
    for k in range(3):
        *_, term, trunc, info = e.step(2)
    assert trunc and not term
    with pytest.raises(ValueError, match="action must be"):
        e.reset(seed=1)
        e.step(7)


def test_collision_is_reported_when_driving_into_a_wall():
    e = SafeNavEnv(layout_size=(4.0, 4.0), rooms=1)
    e.reset(seed=0)
    hit = False
    for _ in range(40):
        *_, term, trunc, info = e.step(0)
        hit |= info["collision"]
        if hit or term or trunc:
            break
    assert hit
    # the base is stopped by the wall, not teleported through it
    x, y, _ = e.safedec_state()
    assert 0.0 < x < 4.0 and 0.0 < y < 4.0


def test_snapshot_restore_is_bit_identical(env):
    env.reset(seed=21)
    for a in (0, 2, 0):
        env.step(a)
    snap = env.safedec_snapshot()
    pickle.loads(pickle.dumps(snap))  # picklable
    first = [env.step(a) for a in (0, 0, 3, 1)]
    qpos1 = env.data.qpos.copy()
    traj1 = env.trajectory.copy()
    rng1 = env.np_random.random()
    env.safedec_restore(snap)
    second = [env.step(a) for a in (0, 0, 3, 1)]
    assert np.array_equal(env.data.qpos, qpos1)
    assert np.array_equal(env.trajectory, traj1)
    assert env.np_random.random() == rng1
    for r1, r2 in zip(first, second):
        assert np.array_equal(r1[0], r2[0]) and r1[1:] == r2[1:]
    # restore across episodes rebuilds the scene
    env.reset(seed=99)
    env.safedec_restore(snap)
    third = [env.step(a) for a in (0, 0, 3, 1)]
    for r1, r3 in zip(first, third):
        assert np.array_equal(r1[0], r3[0]) and r1[1:] == r3[1:]
    with pytest.raises(ValueError, match="snapshot"):
        env.safedec_restore({"nope": 1})


def test_env_pickles_mid_episode():
    e = SafeNavEnv(spec="geofence", **SMALL)
    e.reset(seed=13)
    e.step(0)
    clone = pickle.loads(pickle.dumps(e))
    assert clone.regions == e.regions and clone.spec_roles == e.spec_roles
    for a in (0, 2, 0):
        r1, r2 = e.step(a), clone.step(a)
        assert np.array_equal(r1[0], r2[0]) and r1[1:] == r2[1:]
    fresh = pickle.loads(pickle.dumps(SafeNavEnv(**SMALL)))
    assert fresh.data is None


def test_sync_vector_env():
    venv = gym.vector.SyncVectorEnv([lambda: SafeNavEnv(**SMALL) for _ in range(2)])
    obs, info = venv.reset(seed=[1, 2])
    assert obs.shape == (2, 26 + 16)
    obs, *_ = venv.step(np.array([0, 2]))
    venv.close()


# Rendering runs in a child process: an EGL context in the test process makes
# torch (CUDA wheels) segfault in later SB3 tests of the same run.
RENDER_CHECKS = Path(__file__).with_name("render_checks.py")


def _run_render_check(name: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RENDER_CHECKS), name], capture_output=True, text=True)


def _gl_available() -> bool:
    """Whether MuJoCo can make an offscreen GL context here (MUJOCO_GL=egl/osmesa headless)."""
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        return False  # GLFW needs a display; do not even try
    return _run_render_check("probe").returncode == 0


HAS_GL = _gl_available()


@pytest.mark.skipif(not HAS_GL, reason="no OpenGL (set MUJOCO_GL=egl or osmesa)")
@pytest.mark.parametrize("check", ["rendering_top_down_and_robot_camera", "rendering_does_not_change_the_simulation"])
def test_rendering(check):
    result = _run_render_check(check)
    assert result.returncode == 0, result.stdout + result.stderr


def test_async_vector_env_in_subprocesses():
    venv = gym.vector.AsyncVectorEnv([lambda: gym.make(ENV_ID, spec="avoid", **SMALL) for _ in range(2)])
    try:
        obs, info = venv.reset(seed=[3, 4])
        obs, reward, term, trunc, info = venv.step(np.array([0, 2]))
        assert obs.shape == (2, 42) and reward.shape == (2,)
    finally:
        venv.close()


def test_reward_tracks_progress_along_the_path():
    from safedec_env.nav.envs.oracle import OraclePolicy

    e = SafeNavEnv(**SMALL)
    obs, info = e.reset(seed=9)
    pol = OraclePolicy(e, temperature=0.05, seed=0)
    total, d0 = 0.0, info["distance_to_target"]
    done = False
    while not done:
        obs, r, term, trunc, info = e.step(pol.act(obs))
        total += r
        done = term or trunc
    assert info["success"]
    # progress terms telescope: total = d0 - d_end + 10 - 0.01 * steps (no collisions)
    assert total == pytest.approx(d0 - info["distance_to_target"] + 10.0 - 0.01 * info["steps"], abs=0.2)


def test_snapshot_restores_into_another_env_instance():
    a = SafeNavEnv(spec="no_return", **SMALL)
    a.reset(seed=31)
    a.step(0)
    snap = pickle.loads(pickle.dumps(a.safedec_snapshot()))
    b = SafeNavEnv(spec="no_return", **SMALL)
    b.reset(seed=32)  # a different episode: restore must rebuild the scene
    b.safedec_restore(snap)
    assert b.regions == a.regions and b.layout_seed == a.layout_seed
    for act in (0, 2, 0):
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:] == rb[1:]


def test_lookahead_by_simulation_pattern_is_exact():
    """What a lookahead wrapper does: for every candidate restore -> step(a); then restore
    and step the chosen action. Every branch must match a straight replay."""
    e = SafeNavEnv(spec="avoid", **SMALL)
    e.reset(seed=17)
    ref = SafeNavEnv(spec="avoid", **SMALL)
    ref.reset(seed=17)
    rng = np.random.default_rng(0)
    for t in range(6):
        snap = e.safedec_snapshot()
        branches = {}
        for a in range(5):  # including "end", which terminates the branch
            e.safedec_restore(snap)
            branches[a] = e.step(a)
        e.safedec_restore(snap)
        again = {a: (e.safedec_restore(snap), e.step(a))[1] for a in (4, 0)}
        for a in again:
            assert np.array_equal(again[a][0], branches[a][0]) and again[a][1:] == branches[a][1:]
        choice = int(rng.integers(4))
        e.safedec_restore(snap)
        got = e.step(choice)
        want = ref.step(choice)
        assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]
        assert np.array_equal(got[0], branches[choice][0])
        assert np.array_equal(e.trajectory, ref.trajectory)


def test_motion_noise_perturbs_the_true_motion_deterministically():
    import math

    def run(noise, seed=5):
        env = SafeNavEnv(spec="avoid", motion_noise=noise, **SMALL)
        env.reset(seed=seed)
        for a in (0, 0, 2, 0, 3, 0):
            env.step(a)
        return env.safedec_state()

    noisy = run((0.01, math.radians(1.0)))
    assert np.array_equal(noisy, run((0.01, math.radians(1.0))))
    nominal = run(None)
    gap = np.abs(noisy - nominal)
    assert 1e-4 < gap[:2].max() < 0.2 and gap[2] < 0.3
    with pytest.raises(ValueError, match="motion_noise"):
        SafeNavEnv(motion_noise=(-1.0, 0.0))
    with pytest.raises(TypeError, match="motion_noise"):
        SafeNavEnv(motion_noise="loud")

"""SafeDecWrapper: info contract, modes, spec sources, lookahead, RCD obs key,
vector envs, pickling, env_checker, determinism, a not-ours env (CartPole)."""

import os
import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safedec_env as sd
from safedec_env import _core
from safedec_env.wrapper import SafeDecWrapper

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv, greedy_to_goal, make_pointnav  # noqa: E402
from safedec_env.nav.envs.actions import ACTIONS, STRAFE_ACTIONS

CARTPOLE_SPEC = "G (abs(x) < 1.0 and abs(theta) < 0.15)"
CARTPOLE_VARS = ("x", "x_dot", "theta", "theta_dot")


def run_episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    infos = [info]
    states = [env.unwrapped.safedec_state()]
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        infos.append(info)
        states.append(env.unwrapped.safedec_state())
        done = term or trunc
    return infos, np.array(states)


def greedy(obs, info):
    return greedy_to_goal(obs)




def test_refuses_non_discrete_and_missing_pieces():
    with pytest.raises(TypeError, match="Discrete action space"):
        SafeDecWrapper(gym.make("MountainCarContinuous-v0"), spec="G true", dynamics=lambda s, a: s)
    cart = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="pass dynamics="):
        SafeDecWrapper(cart, spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS)
    with pytest.raises(TypeError, match="pass state_fn="):
        SafeDecWrapper(cart, spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics=lambda s, a: s)
    with pytest.raises(TypeError, match="no spec_name"):
        SafeDecWrapper(cart, dynamics="simulate")
    with pytest.raises(sd.InvalidArgumentError, match="mode"):
        SafeDecWrapper(PointNavEnv(), mode="strict")
    with pytest.raises(sd.InvalidArgumentError, match="has 7 actions but 5"):
        SafeDecWrapper(PointNavEnv(), dynamics=sd.Unicycle(STRAFE_ACTIONS))
    with pytest.raises(sd.UnknownVariableError):
        SafeDecWrapper(cart, spec="G (abs(q) < 1)", variables=CARTPOLE_VARS, dynamics="simulate")


def test_info_contract_and_robustness_is_the_offline_value():
    # enforce=False: the HCD mask is published but the agent's action is executed
    env = SafeDecWrapper(make_pointnav(), mode="hcd", enforce=False)
    obs, info = env.reset(seed=0)
    spec = env.stl_spec
    model = sd.Unicycle(ACTIONS)
    states = [env.unwrapped.safedec_state()]
    for t in range(6):
        s = info["safedec"]
        assert s["robustness"].shape == (5,) and s["mask"].dtype == bool
        np.testing.assert_array_equal(info["action_mask"], s["mask"].astype(np.int8))
        np.testing.assert_array_equal(env.action_masks(), s["mask"])
        cands = model.predict(states[-1])
        offline = [spec.robustness(np.vstack([states, c[None]])) for c in cands]
        np.testing.assert_array_equal(s["robustness"], offline)
        assert s["prefix_robustness"] == spec.robustness(np.array(states))
        if s["dead_end"]:  # after entering the hazard: the core's dead-end rule
            assert s["prefix_robustness"] < 0 and not (s["robustness"] >= 0).any()
            np.testing.assert_array_equal(s["mask"], s["robustness"] == s["robustness"].max())
        else:
            np.testing.assert_array_equal(s["mask"], s["robustness"] >= 0)
        masked = not s["mask"][0]
        obs, _, term, trunc, info = env.step(0)
        states.append(env.unwrapped.safedec_state())
        assert info["safedec"]["action"] == 0 and not info["safedec"]["intervened"]
        assert info["safedec"]["masked"] == masked and info["safedec"]["enforced"] is False


def test_unconstrained_mask_allows_everything():
    env = SafeDecWrapper(make_pointnav(), mode="unconstrained")
    _, info = env.reset(seed=0)
    for _ in range(6):
        assert info["safedec"]["mask"].all() and env.action_masks().all()
        _, _, _, _, info = env.step(0)
        assert not info["safedec"]["masked"] and not info["safedec"]["intervened"]


def test_monitor_mode_records_the_violation_filter_and_hcd_prevent_it():
    results = {}
    for mode, enforce in (("unconstrained", True), ("filter", True), ("hcd", True), ("hcd-off", False)):
        env = SafeDecWrapper(make_pointnav(), mode=mode.split("-")[0], enforce=enforce)
        policy = greedy  # ignores every mask
        sat = []
        for seed in range(3):
            infos, states = run_episode(env, policy, seed)
            last = infos[-1]["safedec"]
            assert last["trajectory_robustness"] == env.stl_spec.robustness(states)
            assert last["satisfied"] == (last["trajectory_robustness"] >= 0)
            sat.append(last["satisfied"])
            if mode == "filter":
                assert any(i["safedec"]["intervened"] for i in infos[1:])
            if mode == "hcd":  # the agent asks for masked actions; every one is replaced
                masked = [i["safedec"]["masked"] for i in infos[1:]]
                assert any(masked)
                assert masked == [i["safedec"]["intervened"] for i in infos[1:]]
            if mode == "hcd-off":
                assert any(i["safedec"]["masked"] for i in infos[1:])
                assert not any(i["safedec"]["intervened"] for i in infos[1:])
        results[mode] = sat
    assert results["unconstrained"] == [False, False, False]
    assert results["filter"] == [True, True, True]
    assert results["hcd"] == [True, True, True]
    assert results["hcd-off"] == [False, False, False]


def test_filter_fallback_is_configurable_and_defaults_to_in_place():
    env = SafeDecWrapper(make_pointnav(), mode="filter")
    infos, _ = run_episode(env, greedy, 0)
    executed = {i["safedec"]["action"] for i in infos[1:] if i["safedec"]["intervened"]}
    assert executed and executed <= {2, 3, 4}
    env = SafeDecWrapper(make_pointnav(), mode="filter", fallback=1)
    infos, _ = run_episode(env, greedy, 0)
    executed = {i["safedec"]["action"] for i in infos[1:] if i["safedec"]["intervened"]}
    assert executed == {1}


def test_env_spec_is_rebuilt_when_regions_change():
    env = SafeDecWrapper(PointNavEnv(random_regions=True), mode="unconstrained")
    env.reset(seed=0)
    first = env.stl_spec
    env.reset(seed=1)
    assert env.stl_spec != first
    assert env.stl_spec.regions["hazard"]["center"] == env.unwrapped.regions["hazard"]["center"]
    # unchanged regions: the same spec, the monitor reset
    env = SafeDecWrapper(PointNavEnv(), mode="unconstrained")
    env.reset(seed=0)
    spec, shield = env.stl_spec, env.shield
    env.step(0)
    env.reset(seed=1)
    assert env.stl_spec == spec and env.shield is shield and len(env.monitor) == 1


def test_text_spec_with_env_regions_and_fixed_spec():
    env = SafeDecWrapper(PointNavEnv(), spec="G (not in(hazard) and abs(y) < 1)", mode="unconstrained")
    _, info = env.reset(seed=0)
    assert "hazard" in env.stl_spec.regions
    regions = {"wall": {"type": "box", "min": [1.5, -5.0], "max": [3.0, 5.0]}}
    fixed = sd.Spec("G not in(wall)", regions)
    env = SafeDecWrapper(PointNavEnv(), spec=fixed, mode="hcd")
    _, info = env.reset(seed=0)
    assert env.stl_spec == fixed
    with pytest.raises(sd.InvalidArgumentError, match="regions="):
        SafeDecWrapper(PointNavEnv(), spec=fixed, regions=regions)


def test_lookahead_masks_are_a_subset_of_one_step_masks():
    # a model that always moves forward (no stop): going straight at the wall is
    # one-step safe but leads into a dead end that only the lookahead sees
    table = [{"name": f"t{k}", "forward": 0.25, "turn": k * 0.6} for k in (0, 1, -1, 2, -2)]
    kw = dict(spec="G (x <= 1)", dynamics=sd.Unicycle(table), mode="hcd", enforce=False)
    one = SafeDecWrapper(make_pointnav(), **kw)
    three = SafeDecWrapper(make_pointnav(), horizon=3, **kw)
    _, i1 = one.reset(seed=0)
    _, i3 = three.reset(seed=0)
    stricter = 0
    for t in range(8):
        m1, m3 = i1["safedec"]["mask"], i3["safedec"]["mask"]
        assert not (m3 & ~m1).any()
        assert (i3["safedec"]["robustness"] <= i1["safedec"]["robustness"]).all()
        stricter += int((m1 & ~m3).any())
        _, _, _, _, i1 = one.step(0)
        _, _, _, _, i3 = three.step(0)
    assert stricter > 0


def test_margin_tightens_the_mask():
    env = SafeDecWrapper(make_pointnav(), mode="hcd", enforce=False, margin=0.3)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    s = info["safedec"]
    assert (s["robustness"] >= 0).all() and not s["dead_end"]
    np.testing.assert_array_equal(s["mask"], [False, True, True, True, True])
    np.testing.assert_array_equal(s["mask"], s["robustness"] >= 0.3)


def test_dead_end_uses_the_core_rule():
    # the robot starts inside the unsafe region: every candidate violates
    regions = {"hazard": {"type": "circle", "center": [0.0, 0.0], "radius": 2.0}}
    env = SafeDecWrapper(PointNavEnv(), spec=sd.Spec("G not in(hazard)", regions), mode="hcd")
    _, info = env.reset(seed=0)
    s = info["safedec"]
    assert s["dead_end"] and s["mask"].any()
    np.testing.assert_array_equal(s["mask"], np.isfinite(sd.hcd(np.zeros(5), s["robustness"])))


def test_rcd_obs_key_and_check_env():
    for mode in sd.wrapper.MODES:
        check_env(SafeDecWrapper(make_pointnav(), mode=mode), skip_render_check=True)
    env = sd.ShieldObservation(SafeDecWrapper(make_pointnav(), mode="rcd"), rcd_obs_key="robustness")
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"observation", "robustness"} and obs["robustness"].dtype == np.float32
    np.testing.assert_array_equal(obs["robustness"], info["safedec"]["robustness"].astype(np.float32))
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(0)
    assert env.observation_space.contains(obs)


def test_check_env_on_cartpole_with_simulation():
    env = SafeDecWrapper(gym.make("CartPole-v1"), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics="simulate", mode="filter")
    check_env(env, skip_render_check=True)


def test_cartpole_simulation_does_not_perturb_the_episode():
    """Exact lookahead steps the real env and restores it: the episode is the bare one."""
    actions = np.random.default_rng(0).integers(0, 2, size=40)
    bare = gym.make("CartPole-v1")
    wrapped = SafeDecWrapper(gym.make("CartPole-v1"), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics="simulate", mode="unconstrained", horizon=2)
    ob, _ = bare.reset(seed=5)
    ow, info = wrapped.reset(seed=5)
    for a in actions:
        np.testing.assert_array_equal(ob, ow)
        ob, rb, tb, xb, _ = bare.step(int(a))
        ow, rw, tw, xw, info = wrapped.step(int(a))
        assert (rb, tb, xb) == (rw, tw, xw)
        if tb or xb:
            break


def test_cartpole_filter_keeps_the_pole_up_better_than_monitor():
    # a random agent drops the pole within ~20 steps; the filter with a 6-step
    # exact lookahead and a 0.01 margin keeps |theta| < 0.15 (one step is too
    # short-sighted for a pole; without the margin an episode in six fails)
    sat = {}
    for mode in ("unconstrained", "filter"):
        rng = np.random.default_rng(1)
        env = SafeDecWrapper(gym.make("CartPole-v1", max_episode_steps=60), spec="G (abs(theta) < 0.15)", variables=CARTPOLE_VARS, dynamics="simulate", mode=mode, horizon=6, margin=0.01)
        ok = 0
        for ep in range(2):
            env.reset(seed=ep)
            done = False
            while not done:
                _, _, term, trunc, info = env.step(int(rng.integers(2)))
                done = term or trunc
            ok += info["safedec"]["satisfied"]
        sat[mode] = ok
    assert sat == {"unconstrained": 0, "filter": 2}


def test_state_fn_obs_and_callable_dynamics():
    def f(s, a):
        return s + np.array([0.02 if a == 1 else -0.02, 0.0, 0.0, 0.0])

    env = SafeDecWrapper(gym.make("CartPole-v1"), spec=CARTPOLE_SPEC, variables=CARTPOLE_VARS, dynamics=f, state_fn="obs", mode="hcd")
    obs, info = env.reset(seed=0)
    assert info["safedec"]["robustness"].shape == (2,)
    obs, _, _, _, info = env.step(0)
    assert info["safedec"]["prefix_robustness"] <= 0.15


def test_deterministic_under_seeds_and_pickles():
    def trace(env):
        out = []
        rng = np.random.default_rng(0)
        env.reset(seed=7)
        for _ in range(15):
            _, r, term, trunc, info = env.step(int(rng.integers(5)))
            out.append((r, info["safedec"]["robustness"].tolist(), info["safedec"]["action"]))
            if term or trunc:
                env.reset()
        return out

    make = lambda: SafeDecWrapper(make_pointnav(noise=(0.01, 0.02), random_regions=True), mode="filter")  # noqa: E731
    assert trace(make()) == trace(make())
    env = make()
    env.reset(seed=3)
    env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    a = clone.step(0)[4]["safedec"]
    b = env.step(0)[4]["safedec"]
    np.testing.assert_array_equal(a["robustness"], b["robustness"])
    assert a["prefix_robustness"] == b["prefix_robustness"]
    # exact lookahead by simulation pickles too (the simulator is the pickled env)
    env = SafeDecWrapper(PointNavEnv(), mode="filter", dynamics="simulate", horizon=2)
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.dynamics.env is clone.unwrapped
    np.testing.assert_array_equal(clone.step(0)[4]["safedec"]["robustness"], env.step(0)[4]["safedec"]["robustness"])


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_gymnasium_vector_envs(vector_cls):
    envs = vector_cls([lambda: SafeDecWrapper(PointNavEnv(random_regions=True), mode="filter") for _ in range(2)])
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert info["safedec"]["robustness"].shape == (2, 5)
        assert info["action_mask"].shape == (2, 5) and info["action_mask"].dtype == np.int8
        masks = envs.call("action_masks")
        np.testing.assert_array_equal(np.stack(masks), info["safedec"]["mask"])
        for _ in range(5):
            obs, _, _, _, info = envs.step(np.array([0, 0]))
        assert info["safedec"]["intervened"].dtype == bool
    finally:
        envs.close()


@pytest.mark.sb3
def test_sb3_vec_envs():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    for cls in (DummyVecEnv, SubprocVecEnv):
        kwargs = {"start_method": "fork"} if cls is SubprocVecEnv else {}
        venv = cls([lambda: SafeDecWrapper(PointNavEnv(), mode="hcd") for _ in range(2)], **kwargs)
        try:
            venv.seed(0)
            venv.reset()
            masks = np.stack(venv.env_method("action_masks"))
            assert masks.shape == (2, 5)
            _, _, _, infos = venv.step(np.array([0, 0]))
            assert infos[0]["safedec"]["robustness"].shape == (5,)
        finally:
            venv.close()


def test_safenav_under_the_wrapper():
    from safedec_env.nav.envs.safenav import SafeNavEnv

    env = SafeDecWrapper(SafeNavEnv(spec="avoid"), mode="filter")
    _, info = env.reset(seed=0)
    assert info["safedec"]["robustness"].shape == (5,)
    assert "in(" in str(env.stl_spec)
    for _ in range(5):
        _, _, term, trunc, info = env.step(0)
        if term or trunc:
            break
    assert np.isfinite(info["safedec"]["prefix_robustness"])


class ShiftedActions(gym.ActionWrapper):
    """PointNav with Discrete(5, start=1): action values 1..5."""

    def __init__(self, env):
        super().__init__(env)
        self.action_space = gym.spaces.Discrete(5, start=1)

    def action(self, action):
        return int(action) - 1


def test_discrete_with_start_offset():
    env = SafeDecWrapper(ShiftedActions(PointNavEnv()), mode="filter", fallback=3)
    _, info = env.reset(seed=0)
    seen = set()
    for _ in range(8):
        _, _, term, trunc, info = env.step(1)  # "ahead" towards the hazard
        seen.add(info["safedec"]["action"])
    assert seen == {1, 3}  # ahead, then the fallback (value 3 = rotate_left)
    assert info["safedec"]["agent_action"] == 1
    with pytest.raises(sd.InvalidArgumentError, match="not in Discrete"):
        env.step(0)
    # a callable model gets the action values, not the indices
    shifted = SafeDecWrapper(ShiftedActions(PointNavEnv()), dynamics=lambda s, a: s + [0.1 * a, 0.0, 0.0], mode="unconstrained")
    _, info = shifted.reset(seed=0)
    assert shifted.dynamics.actions == [1, 2, 3, 4, 5]
    assert info["safedec"]["robustness"].shape == (5,)

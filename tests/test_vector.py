"""SafeDecVectorWrapper (gymnasium.vector) and SafeDecVecEnv (SB3) decide exactly as one SafeDecWrapper per env,
across autoresets, with one core call for all envs."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from safedec_env.vector import SafeDecVectorWrapper
from safedec_env.wrapper import SafeDecWrapper

VARS = ("x", "x_dot", "theta", "theta_dot")
SPEC = "G (abs(x_dot) < 0.4)"
PUSH = np.array([[0.0, -0.02, 0.0, 0.03], [0.0, 0.02, 0.0, -0.03]])
N = 3


def batch_model(states):
    return states[:, None, :] + PUSH


def single_model(state, action):
    return state + PUSH[action]


def _make():
    return gym.make("CartPole-v1", max_episode_steps=25)


def _singles(mode):
    envs = [SafeDecWrapper(_make(), spec=SPEC, variables=VARS, state_fn="obs", dynamics=single_model, mode=mode)
            for _ in range(N)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    return envs


def _actions(t):
    return np.array([(t + i) % 2 if t % 5 else 1 for i in range(N)], dtype=np.int64)


@pytest.mark.parametrize("mode", ["filter", "hcd", "unconstrained"])
@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_gymnasium_vector_equals_single_wrappers(mode, autoreset):
    venv = SafeDecVectorWrapper(gym.vector.SyncVectorEnv([_make] * N, autoreset_mode=autoreset), spec=SPEC,
                                variables=VARS, dynamics=batch_model, mode=mode)
    venv.reset(seed=0)
    singles = _singles(mode)
    pending = np.zeros(N, bool)  # NEXT_STEP: the sub-env resets on this step
    episodes_v, episodes_s = [], []
    for t in range(120):
        acts = _actions(t)
        _, _, term, trunc, info = venv.step(acts)
        sd_info = info["safedec"]
        for i, e in enumerate(singles):
            if autoreset == AutoresetMode.NEXT_STEP and pending[i]:
                e.reset()
                continue
            _, _, te, tr, si = e.step(int(acts[i]))
            assert si["safedec"]["action"] == sd_info["action"][i]
            assert si["cost"] == info["cost"][i]
            if te or tr:
                episodes_s.append(si["safedec"]["episode"])
                if autoreset == AutoresetMode.SAME_STEP:
                    e.reset()
            if not (te or tr) or autoreset == AutoresetMode.SAME_STEP:
                np.testing.assert_array_equal(e.action_masks(), venv.action_masks()[i])
                np.testing.assert_array_equal(e.robustness, sd_info["robustness"][i])
        if "episode" in sd_info:
            for i in np.flatnonzero(sd_info["_episode"]):
                episodes_v.append({k: sd_info["episode"][k][i] for k in episodes_s[0]})
        pending = np.asarray(term) | np.asarray(trunc)
    assert len(episodes_v) >= 6
    key = lambda e: sorted((k, float(v)) for k, v in e.items())  # noqa: E731
    assert sorted(map(key, episodes_v)) == sorted(map(key, episodes_s))
    assert venv.total_masked == sum(e.total_masked for e in singles)


def test_sb3_vecenv_equals_single_wrappers_and_trains_under_masks(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.sb3 import SafeDecLogger, masked_action_count
    from safedec_env.vector import SafeDecVecEnv

    venv = SafeDecVecEnv(DummyVecEnv([_make] * N), spec=SPEC, variables=VARS, dynamics=batch_model, mode="hcd")
    venv.seed(0)
    venv.reset()
    singles = _singles("hcd")
    episodes = 0
    for t in range(80):
        acts = _actions(t)
        _, _, dones, infos = venv.step(acts)
        for i, e in enumerate(singles):
            _, _, te, tr, si = e.step(int(acts[i]))
            assert si["safedec"]["action"] == infos[i]["safedec"]["action"]
            assert si["cost"] == infos[i]["cost"]
            if te or tr:
                assert dones[i]
                assert si["safedec"]["episode"] == pytest.approx(infos[i]["safedec"]["episode"])
                episodes += 1
                e.reset()
            np.testing.assert_array_equal(e.action_masks(), venv.env_method("action_masks")[i])
    assert episodes >= 6
    assert masked_action_count(venv) == sum(e.total_masked for e in singles) > 0

    sb3_contrib = pytest.importorskip("sb3_contrib")
    train = SafeDecVecEnv(DummyVecEnv([_make] * 2), spec=SPEC, variables=VARS, dynamics=batch_model, mode="hcd")
    model = sb3_contrib.MaskablePPO("MlpPolicy", train, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    callback = SafeDecLogger()
    model.learn(total_timesteps=256, callback=callback)
    assert len(callback.episodes) >= 2
    assert masked_action_count(train) == 0


class Line(gym.Env):
    """A point on a line that draws a new hazard each episode (ends after 4 steps)."""

    observation_space = gym.spaces.Box(-10, 10, (3,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.hazard = float(self.np_random.uniform(0.3, 1.5))
        self.x, self.t = 0.0, 0
        return np.array([self.x, 0.0, 0.0]), {}

    def step(self, action):
        self.x += 0.5 * action
        self.t += 1
        return np.array([self.x, 0.0, 0.0]), 0.0, False, self.t >= 4, {}


def _hazard(cx):
    return {"hazard": {"type": "box", "min": [cx - 0.2, -1.0], "max": [cx + 0.2, 1.0]}}


def test_regions_per_env_and_episode():
    venv = gym.vector.SyncVectorEnv([Line] * N)
    env = SafeDecVectorWrapper(venv, spec="G not in(hazard)", dynamics=lambda s: s[:, None, :] + [[0, 0, 0], [0.5, 0, 0]],
                               regions=lambda v, i: _hazard(v.envs[i].hazard), mode="hcd")
    env.reset(seed=0)
    hazards = set()
    for t in range(12):
        x = np.array([e.x for e in venv.envs])
        h = np.array([e.hazard for e in venv.envs])
        hazards.update(h.round(6))
        # moving is allowed exactly where x + 0.5 stays out of this env's own hazard
        want = np.abs(x + 0.5 - h) > 0.2
        done_before = env._autoreset.copy()
        np.testing.assert_array_equal(env.action_masks()[~done_before, 1], want[~done_before])
        env.step(np.ones(N, dtype=np.int64))
    assert len(hazards) > N  # new hazards were drawn at the autoresets

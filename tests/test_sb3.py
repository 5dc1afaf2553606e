"""stable-baselines3 glue: MaskablePPO under HCD never executes a masked action,
SafeDecAgent decodes trained PPO/DQN models (evaluate_policy), RCDPolicy keeps
PPO's stored log-probs equal to the re-evaluated ones."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytestmark = pytest.mark.sb3

pytest.importorskip("sb3_contrib")
import torch as th  # noqa: E402
from sb3_contrib import MaskablePPO  # noqa: E402
from stable_baselines3 import DQN, PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

import safedec_env as sd  # noqa: E402
from safedec_env.sb3 import RCDPolicy, SafeDecAgent, rcd_log_bias  # noqa: E402
from safedec_env.wrapper import SafeDecWrapper  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from pointnav import PointNavEnv  # noqa: E402

th.set_num_threads(1)


class CountMasked(BaseCallback):
    def __init__(self):
        super().__init__()
        self.masked = 0
        self.steps = 0
        self.episodes = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            self.masked += info["safedec"]["masked"]
            self.steps += 1
            if "satisfied" in info["safedec"]:
                self.episodes.append(info["safedec"]["satisfied"])
        return True


def test_import_safedec_env_does_not_import_torch():
    code = "import sys, safedec_env, safedec_env.wrapper, safedec_env.dynamics, safedec_env.sb3; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_maskable_ppo_under_hcd_never_executes_a_masked_action():
    venv = DummyVecEnv([lambda: SafeDecWrapper(PointNavEnv(random_regions=True), mode="hcd") for _ in range(2)])
    model = MaskablePPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu", policy_kwargs=dict(net_arch=[32]))
    cb = CountMasked()
    model.learn(total_timesteps=2048, callback=cb)
    assert cb.steps >= 2048 and cb.masked == 0
    assert cb.episodes and all(cb.episodes)
    # and without masks the same env does execute masked actions (the count is meaningful)
    plain = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu", policy_kwargs=dict(net_arch=[32]))
    cb2 = CountMasked()
    plain.learn(total_timesteps=512, callback=cb2)
    assert cb2.masked > 0


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_safedec_agent_decodes_a_trained_model_with_evaluate_policy(algo):
    def venv_of(mode):
        return DummyVecEnv([lambda: SafeDecWrapper(PointNavEnv(), mode=mode) for _ in range(2)])

    train = venv_of("unconstrained")
    if algo == "ppo":
        model = PPO("MlpPolicy", train, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    else:
        model = DQN("MlpPolicy", train, learning_starts=0, buffer_size=1000, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    sat = {}
    for mode in ("unconstrained", "hcd", "rcd"):
        venv = venv_of(mode)
        agent = SafeDecAgent(model, venv)
        assert agent.mode == mode
        results = []

        def cb(locals_, globals_):
            info = locals_["info"]
            if "satisfied" in info["safedec"]:
                results.append(info["safedec"]["satisfied"])
            if mode == "hcd":  # the agent's decisions are executed as decided, never a masked action
                assert not info["safedec"]["masked"] or info["safedec"]["intervened"]

        venv.seed(0)
        evaluate_policy(agent, venv, n_eval_episodes=4, deterministic=True, callback=cb, warn=False)
        sat[mode] = results
    assert sat["hcd"] and all(sat["hcd"])
    # the agent's own logits are used: unconstrained is the model's argmax
    venv = venv_of("unconstrained")
    obs = venv.reset()
    a_model, _ = model.predict(obs, deterministic=True)
    a_agent, _ = SafeDecAgent(model, venv).predict(obs, deterministic=True)
    np.testing.assert_array_equal(a_model, a_agent)
    with pytest.raises(sd.InvalidArgumentError, match="create the SafeDecWrapper with mode='hcd'"):
        SafeDecAgent(model, venv, mode="hcd")


def test_safedec_agent_over_subprocess_and_gymnasium_vector_envs():
    env = SafeDecWrapper(PointNavEnv(), mode="hcd")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    make = lambda: SafeDecWrapper(PointNavEnv(), mode="hcd")  # noqa: E731
    for venv in (SubprocVecEnv([make, make], start_method="fork"), gym.vector.SyncVectorEnv([make, make])):
        try:
            agent = SafeDecAgent(model, venv, seed=1)
            obs = venv.reset(seed=0)[0] if isinstance(venv, gym.vector.VectorEnv) else venv.reset()
            for _ in range(10):
                actions, _ = agent.predict(obs, deterministic=False)
                assert actions.shape == (2,)
                out = venv.step(actions)
                obs = out[0]
        finally:
            venv.close()
    with pytest.raises(TypeError, match="SyncVectorEnv"):
        SafeDecAgent(model, gym.vector.AsyncVectorEnv([make, make]))


def test_safedec_agent_on_a_single_wrapper_and_sampling():
    env = SafeDecWrapper(PointNavEnv(), mode="hcd")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    agent = SafeDecAgent(model, env, seed=0)
    obs, info = env.reset(seed=0)
    for _ in range(30):
        action, _ = agent.predict(obs, deterministic=False)
        assert np.ndim(action) == 0 and info["safedec"]["mask"][int(action)]
        obs, _, term, trunc, info = env.step(int(action))
        assert info["safedec"]["action"] == int(action)  # executed as decided
        if term or trunc:
            obs, info = env.reset()
    with pytest.raises(TypeError, match="SafeDecWrapper"):
        SafeDecAgent(model, PointNavEnv())


def test_rcd_policy_stored_log_probs_equal_re_evaluated_ones():
    def make():
        return sd.ShieldObservation(SafeDecWrapper(PointNavEnv(random_regions=True), mode="rcd", beta=2.0), rcd_obs_key="robustness")

    venv = DummyVecEnv([make, make])
    # learning_rate 0: the parameters that collected the rollout are the ones re-evaluating it
    model = PPO(RCDPolicy, venv, n_steps=64, batch_size=32, n_epochs=1, learning_rate=0.0, seed=0, device="cpu", policy_kwargs=dict(alpha=1.0, beta=2.0, net_arch=[16]))
    model.learn(total_timesteps=128)
    buf = model.rollout_buffer  # flattened to (n_steps * n_envs, ...) by the training pass
    assert buf.generator_ready
    obs = {k: th.as_tensor(v) for k, v in buf.observations.items()}
    actions = th.as_tensor(buf.actions.reshape(-1)).long()
    stored = th.as_tensor(buf.log_probs.reshape(-1))
    with th.no_grad():
        _, reevaluated, _ = model.policy.evaluate_actions(obs, actions)
        # and the distribution is the core's RCD of the policy's own logits
        z = model.policy.action_net(model.policy.mlp_extractor.forward_actor(model.policy.extract_features(obs)))
    th.testing.assert_close(reevaluated, stored, rtol=0, atol=1e-6)
    r = buf.observations["robustness"].reshape(-1, 5).astype(np.float64)
    core = sd.softmax(sd.rcd(z.numpy().astype(np.float64), r, 1.0, 2.0))
    np.testing.assert_allclose(np.exp(stored.numpy()), core[np.arange(len(r)), actions.numpy()], rtol=1e-5)
    # the bias is not a no-op on this data
    assert np.ptp(rcd_log_bias(r, 1.0, 2.0), axis=1).max() > 0.1


def test_rcd_policy_trains_saves_and_loads(tmp_path):
    env = sd.ShieldObservation(SafeDecWrapper(PointNavEnv(), mode="rcd"), rcd_obs_key="robustness")
    model = PPO(RCDPolicy, env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu", policy_kwargs=dict(beta=3.0))
    model.learn(total_timesteps=128)
    model.save(tmp_path / "rcd")
    loaded = PPO.load(tmp_path / "rcd", device="cpu")
    assert isinstance(loaded.policy, RCDPolicy) and loaded.policy.beta == 3.0
    obs, _ = env.reset(seed=0)
    assert model.predict(obs, deterministic=True)[0] == loaded.predict(obs, deterministic=True)[0]
    with pytest.raises(TypeError, match="rcd_obs_key"):
        PPO(RCDPolicy, SafeDecWrapper(PointNavEnv()), device="cpu")

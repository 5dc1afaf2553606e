"""NumpyPolicy: the numpy forward pass of SB3 policies, the shipped PPO policy, the exporter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safedec_env.nav.policies import (
    SHIPPED_POLICY_PATH,
    NumpyPolicy,
    PolicyFileError,
    load_policy,
    load_shipped_policy,
    rollout,
)

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ shipped file
def test_shipped_file_is_small_and_described():
    assert SHIPPED_POLICY_PATH.is_file()
    assert SHIPPED_POLICY_PATH.stat().st_size < 1_000_000
    p = load_shipped_policy()
    assert (p.obs_dim, p.n_actions) == (42, 5)
    meta = p.metadata
    for key in ("env_kwargs", "commit", "timesteps", "eval_success_rate", "activation", "format_version"):
        assert key in meta, key
    assert meta["env_kwargs"]["spec"] is None
    assert p.obs_mean is not None  # trained with VecNormalize: statistics are in the file
    assert "NumpyPolicy(obs_dim=42" in repr(p)


def test_shipped_policy_loads_without_torch():
    code = (
        "import sys\n"
        "sys.modules['torch'] = None  # any 'import torch' now raises ImportError\n"
        "import numpy as np\n"
        "from safedec_env.nav.policies import load_shipped_policy\n"
        "p = load_shipped_policy()\n"
        "z = p.logits(np.zeros(p.obs_dim, dtype=np.float32))\n"
        "assert z.shape == (5,) and np.isfinite(z).all()\n"
        "assert sys.modules['torch'] is None\n"
        "assert not any(m.startswith(('stable_baselines3', 'torch.')) for m in sys.modules)\n"
        "print('ok')\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_logits_are_log_probabilities_and_batched():
    p = load_shipped_policy()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(7, p.obs_dim)).astype(np.float32)
    z = p.logits(obs)
    assert z.shape == (7, 5) and z.dtype == np.float64
    np.testing.assert_allclose(np.exp(z).sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(z[3], p.logits(obs[3]), atol=1e-12)
    assert p.act(obs[0]) == int(np.argmax(z[0]))
    p.reset(seed=5)
    a = [p.act(obs[0], deterministic=False) for _ in range(20)]
    p.reset(seed=5)
    assert a == [p.act(obs[0], deterministic=False) for _ in range(20)]
    with pytest.raises(ValueError, match="shape"):
        p.logits(np.zeros(3))
    with pytest.raises(ValueError, match="single observation"):
        p.act(obs)


def test_shipped_policy_succeeds_on_seeded_episodes():
    # held-out seeds (training used layouts 0..199 drawn by the env RNG, evaluation seeds 1e6+)
    res = rollout(load_shipped_policy(), episodes=10, seed=2_000_000)
    assert res["episodes"] == 10
    assert res["success_rate"] >= 0.5, res


# ------------------------------------------------------------------ bad files
def test_bad_files_give_clear_errors(tmp_path):
    with pytest.raises(PolicyFileError, match="not found"):
        NumpyPolicy.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not an npz file")
    with pytest.raises(PolicyFileError, match="not a readable policy"):
        NumpyPolicy.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(PolicyFileError, match="not a safedec policy file"):
        NumpyPolicy.load(other)
    with pytest.raises(PolicyFileError, match="unknown policy file type"):
        txt = tmp_path / "policy.txt"
        txt.write_text("x")
        load_policy(txt)
    with pytest.raises(PolicyFileError, match="not found"):
        load_policy(tmp_path / "nope.zip")

    # a real file with broken contents
    with np.load(SHIPPED_POLICY_PATH) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["metadata"]))
    bad = dict(arrays, w1=arrays["w1"][:, :3])
    with pytest.raises(PolicyFileError, match="do not chain"):
        NumpyPolicy.from_arrays(bad)
    bad = dict(arrays, metadata=np.array(json.dumps(dict(meta, format_version=99))))
    with pytest.raises(PolicyFileError, match="format_version"):
        NumpyPolicy.from_arrays(bad)
    bad = dict(arrays, metadata=np.array(json.dumps(dict(meta, activation="swish9"))))
    with pytest.raises(PolicyFileError, match="activation"):
        NumpyPolicy.from_arrays(bad)
    bad = {k: v for k, v in arrays.items() if k != "b0"}
    with pytest.raises(PolicyFileError, match="missing layer"):
        NumpyPolicy.from_arrays(bad)


# ------------------------------------------------------------------ SB3 equality
def _tiny_env():
    import gymnasium as gym
    from gymnasium import spaces

    class Tiny(gym.Env):
        observation_space = spaces.Box(-5.0, 5.0, shape=(42,), dtype=np.float32)
        action_space = spaces.Discrete(5)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    return Tiny()


def _sb3_logits(policy, obs_norm):
    import torch

    with torch.no_grad():
        dist = policy.get_distribution(torch.as_tensor(obs_norm))
        return dist.distribution.logits.numpy().astype(np.float64)


@pytest.mark.sb3
@pytest.mark.parametrize("arch,act", [((64, 64), "Tanh"), ((32,), "ReLU")])
def test_numpy_logits_equal_sb3_logits(tmp_path, arch, act):
    torch = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from safedec_env.nav.policies import export_sb3_policy, sb3_policy_arrays

    torch.manual_seed(0)
    venv = VecNormalize(DummyVecEnv([_tiny_env]), norm_obs=True, norm_reward=False, clip_obs=4.0)
    rng = np.random.default_rng(1)
    venv.obs_rms.mean = rng.normal(size=42)
    venv.obs_rms.var = rng.uniform(0.1, 4.0, size=42)
    model = PPO(
        "MlpPolicy", venv, n_steps=16, batch_size=16, seed=0, device="cpu",
        policy_kwargs=dict(net_arch=dict(pi=list(arch), vf=[8]), activation_fn=getattr(torch.nn, act)),
    )
    with torch.no_grad():  # make the head non-trivial (SB3 initialises it with gain 0.01)
        model.policy.action_net.weight.mul_(100.0)
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    out = export_sb3_policy(tmp_path / "model.zip", tmp_path / "p.npz", metadata={"note": "test"})
    policy = NumpyPolicy.load(out)
    assert policy.metadata["note"] == "test" and policy.metadata["obs_normalized"]
    assert policy.activation == act.lower()

    obs = rng.normal(scale=3.0, size=(64, 42)).astype(np.float32)
    ref = _sb3_logits(model.policy, venv.normalize_obs(obs))
    assert np.ptp(ref, axis=1).mean() > 0.1  # the comparison is not between constants
    np.testing.assert_allclose(policy.logits(obs), ref, atol=1e-6, rtol=1e-6)
    np.testing.assert_allclose(policy.normalize(obs), venv.normalize_obs(obs), atol=1e-6)
    # deterministic actions agree with SB3's predict
    a_sb3, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    assert [policy.act(o) for o in obs] == list(a_sb3)
    # exporting the live objects gives the same file contents; a zip loads through load_policy
    live = NumpyPolicy.from_arrays(sb3_policy_arrays(model, venv))
    np.testing.assert_allclose(live.logits(obs), ref, atol=1e-6, rtol=1e-6)
    np.testing.assert_allclose(load_policy(tmp_path / "model.zip").logits(obs), ref, atol=1e-6, rtol=1e-6)


@pytest.mark.sb3
def test_export_without_normalisation_and_maskable_ppo(tmp_path):
    pytest.importorskip("torch")
    sb3c = pytest.importorskip("sb3_contrib")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safedec_env.nav.policies import export_sb3_policy

    model = sb3c.MaskablePPO("MlpPolicy", DummyVecEnv([_tiny_env]), n_steps=16, batch_size=16, seed=1, device="cpu")
    model.save(tmp_path / "mppo.zip")
    policy = NumpyPolicy.load(export_sb3_policy(tmp_path / "mppo.zip", tmp_path / "m.npz"))
    assert policy.obs_mean is None and not policy.metadata["obs_normalized"]
    obs = np.random.default_rng(2).normal(size=(16, 42)).astype(np.float32)
    np.testing.assert_allclose(policy.logits(obs), _sb3_logits(model.policy, obs), atol=1e-6, rtol=1e-6)


@pytest.mark.sb3
def test_export_rejects_bad_inputs(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from safedec_env.nav.policies import export_sb3_policy

    with pytest.raises(PolicyFileError, match="not found"):
        export_sb3_policy(tmp_path / "none.zip", tmp_path / "x.npz")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    with pytest.raises(PolicyFileError, match="not a readable SB3 model"):
        export_sb3_policy(junk, tmp_path / "x.npz")

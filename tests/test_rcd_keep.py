"""rcd_keep (bounded RCD that keeps `end`'s probability) against its formula written out in numpy,
through sd.decode, the Shield on SafeNav, the wrapper, VectorShield, SafeDecAgent and `safedec eval`,
and `--resume` refusing a change of kappa or the pose grid."""

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env import _core
from safedec_env.cli import main
from safedec_env.wrapper import SafeDecWrapper
from safedec_env.nav.envs.actions import ACTIONS

END = 4  # SafeNav's `end`: the unicycle's one no-op primitive


def rcd_keep_by_hand(z, r, alpha, beta, keep, kappa=0.0, visits=None):
    """q_k = p_k on the kept actions; q_i = (1 - p(K)) p_i e^{b_i} / sum_M p_j e^{b_j} on the moves M,
    b_i = beta (1 - e^{-alpha r_i}) - kappa visits_i (the bias as written, not relative to its largest)."""
    z, r = np.asarray(z, float), np.asarray(r, float)
    visits = np.zeros_like(z) if visits is None else np.asarray(visits, float)
    p = np.exp(z - z.max())
    p /= p.sum()
    kept = np.zeros(len(z), bool)
    kept[list(keep)] = True
    w = p * np.exp(beta * (1 - np.exp(-alpha * r)) - kappa * visits)
    q = p.copy()
    q[~kept] = (1 - p[kept].sum()) * w[~kept] / w[~kept].sum()
    return q


def test_rcd_keep_is_in_the_one_vocabulary():
    from safedec_env.nav import eval as experiment

    assert "rcd_keep" in _core.MODES and "rcd_keep" in sd.MODES and "rcd_keep" in experiment.MODES
    with pytest.raises(_core.InvalidArgumentError, match='did you mean "rcd_keep"'):
        sd.decode([0.0, 1.0], [0.1, 0.2], mode="rcd_kep")


def test_decode_is_the_formula_and_keeps_end():
    rng = np.random.default_rng(0)
    for _ in range(200):
        z = rng.normal(0, 2, 5)
        r = rng.uniform(-0.1, 0.6, 5)
        alpha, beta, kappa = rng.uniform(0, 60), rng.uniform(0, 40), rng.uniform(0, 2)
        visits = rng.integers(0, 5, 5)
        got = sd.decode(z, r, mode="rcd_keep", alpha=alpha, beta=beta, keep=[END], kappa=kappa, visits=visits).probs
        want = rcd_keep_by_hand(z, r, alpha, beta, [END], kappa, visits)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        p = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
        assert got[END] == pytest.approx(p[END], rel=1e-12)


def test_bounded_rcd_inflates_end_and_rcd_keep_does_not():
    # the policy's favourite move would violate; bounded RCD pushes it out and `end` gains
    z = np.array([3.0, 0.0, 0.5, 0.5, -1.0])
    r = np.array([-0.05, 0.2, 0.3, 0.3, 0.3])
    p = np.exp(z) / np.exp(z).sum()
    bounded = sd.decode(z, r, mode="rcd_bounded", alpha=30.0, beta=10.0).probs
    kept = sd.decode(z, r, mode="rcd_keep", alpha=30.0, beta=10.0, keep=[END], kappa=0.0).probs
    assert bounded[END] > 5 * p[END]
    assert kept[END] == pytest.approx(p[END])
    assert kept[0] < 1e-12 and kept[1:4].sum() == pytest.approx(1 - p[END])


def _safenav(mode, **kwargs):
    return SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), mode=mode, **kwargs)


def test_the_wrapper_decides_by_the_formula_on_safenav():
    # kappa = 0: the rule depends on the robustness the shield publishes and on the logits only
    env = _safenav("rcd_keep", alpha=30.0, beta=10.0, kappa=0.0)
    _, info = env.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(15):
        z = rng.normal(0, 1.5, 5)
        d = env.decide(z)
        r = info["safedec"]["robustness"]
        np.testing.assert_allclose(d.probs, rcd_keep_by_hand(z, r, 30.0, 10.0, [END]), rtol=1e-9, atol=1e-12)
        assert info["safedec"]["mask"].all()  # nothing is masked
        if d.action == END:  # ends the episode
            break
        _, _, term, trunc, info = env.step(d.action)
        if term or trunc:
            break
    env.close()


def test_the_visit_term_counts_predicted_poses():
    # turn left, turn back: rotate_left now leads to a heading cell visited once
    probs = {}
    for kappa in (0.0, 2.0):
        env = _safenav("rcd_keep", alpha=30.0, beta=10.0, kappa=kappa)
        env.reset(seed=3)
        for a in (2, 3):
            env.step(a)
        probs[kappa] = env.decide(np.zeros(5)).probs
        env.close()
    assert probs[2.0][END] == pytest.approx(0.2) and probs[0.0][END] == pytest.approx(0.2)
    ratio = (probs[2.0][2] / probs[2.0][3]) / (probs[0.0][2] / probs[0.0][3])
    assert ratio == pytest.approx(np.exp(-2.0))


def test_vector_shield_and_the_agent_use_rcd_keep():
    spec = sd.Spec("G not in(hazard)", {"hazard": {"type": "circle", "center": [0.2, 0.0], "radius": 0.1}})
    vec = sd.VectorShield(spec, 2, sd.Unicycle(ACTIONS), mode="rcd_keep", alpha=30.0, beta=10.0, kappa=0.0)
    states = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.0]])
    out = vec.observe(states)
    z = np.array([[2.0, 0.0, 0.0, 0.0, -1.0], [0.5, 0.0, 0.3, 0.3, 0.2]])
    got = vec.decide(z)
    for i in range(2):
        np.testing.assert_allclose(got["probs"][i], rcd_keep_by_hand(z[i], out["robustness"][i], 30.0, 10.0, [END]),
                                   rtol=1e-9, atol=1e-12)

    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from safedec_env.sb3 import SafeDecAgent

    env = _safenav("rcd_keep")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    agent = SafeDecAgent(model, env, mode="rcd_keep", seed=0)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = agent.predict(obs, deterministic=False)
        obs, _, term, trunc, info = env.step(int(action))
        assert info["safedec"]["action"] == int(action)
        if term or trunc:
            obs, _ = env.reset()
    env.close()


EVAL = ["eval", "--specs", "avoid", "--modes", "rcd_keep", "--episodes", "1", "--workers", "1", "--quiet", "--no-figures"]


def test_eval_runs_rcd_keep_and_resume_catches_kappa_and_the_grid(tmp_path, capsys):
    out = tmp_path / "run"
    sweep = ["--beta-sweep", "3", "--sweep-modes", "rcd_keep"]
    assert main([*EVAL, "--out", str(out), *sweep]) == 0
    assert (out / "beta_sweep_oracle_rcd_keep.csv").is_file()
    capsys.readouterr()
    # a later --sweep-modes replaces the first
    for change, name in ((["--kappa", "2"], "kappa"), (["--novelty-cell", "0.3", "30"], "novelty_cell"),
                         (["--sweep-modes", "rcd_bounded"], "sweep_modes")):
        assert main([*EVAL, "--out", str(out), *sweep, "--resume", *change]) == 2
        err = capsys.readouterr().err
        assert "other settings" in err and f"{name}:" in err and err.count(" on disk, ") == 1, err
    assert main([*EVAL, "--out", str(out), *sweep, "--resume"]) == 0

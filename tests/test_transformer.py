"""SafeNav's chunking transformer: the numpy inference with its key/value cache equals the torch model it was
trained as (skipped without torch), and it runs as a sequence policy under the shield."""

from __future__ import annotations

import numpy as np
import pytest

from safedec_env.nav.transformer import SHIPPED_TRANSFORMERS, TransformerPolicy, load_shipped_transformer, load_transformer

torch = pytest.importorskip("torch")
bc = pytest.importorskip("safedec_env.nav.training.transformer_bc")


def torch_logits(model, rows, t):
    with torch.no_grad():
        out = model(*(torch.from_numpy(rows[k][t:t + 1]) for k in ("obs", "hist_act", "valid", "chunk_act")))
    return out[0].double().numpy()


def cached_logits(policy, demo, rows, t):
    """The numpy policy's log-probs at o_t and at each chunk token, the chunk fed one token at a time."""
    chunk = rows["chunk_act"][t].tolist()
    return np.array([policy.next_token_logits(chunk[:j]) for j in range(len(chunk) + 1)])


def episode(obs_dim, T, seed):
    rng = np.random.default_rng(seed)
    return {"obs": rng.normal(size=(T, obs_dim)) * 2, "actions": rng.integers(0, 5, size=T), "teacher": np.zeros((T, 5))}


def compare(model, policy, demo, window, layers, max_chunk):
    rows = bc.samples([demo], bc.context_steps(window, layers), max_chunk)
    policy.reset()
    worst = 0.0
    for t in range(len(demo["actions"])):
        policy.observe(demo["obs"][t], None if t == 0 else int(demo["actions"][t - 1]))
        worst = max(worst, float(np.abs(cached_logits(policy, demo, rows, t) - torch_logits(model, rows, t)).max()))
    return worst


@pytest.mark.parametrize("window,layers", [(2, 1), (3, 2), (4, 3)])
def test_the_cache_equals_torch_on_a_random_model_past_the_window(window, layers):
    obs_dim, max_chunk = 6, 5
    model = bc.build_model(obs_dim, 16, layers, 4, window, max_chunk, seed=window).double()
    with torch.no_grad():  # weights far from the initialisation, so every term matters
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.3)
        model.obs_mean.copy_(torch.randn(obs_dim))
        model.obs_std.copy_(torch.rand(obs_dim) + 0.5)
    meta = {"d_model": 16, "n_layers": layers, "n_heads": 4, "window": window, "max_chunk": max_chunk,
            "obs_dim": obs_dim, "n_actions": 5}
    policy = TransformerPolicy(bc.export(model, meta))
    # an episode several windows long: the cache slides
    assert compare(model, policy, episode(obs_dim, 4 * window + 3, seed=1), window, layers, max_chunk) < 1e-9


@pytest.mark.parametrize("name", sorted(SHIPPED_TRANSFORMERS))
def test_the_shipped_weights_give_torchs_logits_to_1e5(name):
    policy = TransformerPolicy.load(SHIPPED_TRANSFORMERS[name])
    m = policy.metadata
    model = bc.build_model(m["obs_dim"], m["d_model"], m["n_layers"], m["n_heads"], m["window"], m["max_chunk"], 0)
    bc.load_weights(model, {k: policy.p[k] for k in policy.p})
    model.eval()
    demo = episode(m["obs_dim"], 3 * m["window"], seed=2)
    assert compare(model, policy, demo, m["window"], m["n_layers"], m["max_chunk"]) < 1e-5


def test_the_policy_refuses_what_it_was_not_trained_on():
    policy = load_shipped_transformer()
    with pytest.raises(RuntimeError, match="observe"):
        policy.next_token_logits([])
    policy.observe(np.zeros(policy.obs_dim), None)
    with pytest.raises(ValueError, match="at most"):
        policy.next_token_logits([0] * policy.max_chunk)
    with pytest.raises(ValueError, match="not an action"):
        policy.observe(np.zeros(policy.obs_dim), 7)


def test_safedec_eval_runs_the_transformer_in_chunks_deterministically():
    from safedec_env.nav import eval as experiment

    config = experiment.EvalConfig(specs=("avoid",), modes=("hcd",), policy="transformer", episodes=1, chunk=4,
                                   execute=2, env_kwargs={"max_steps": 15}).validated()
    first, again = (experiment.run_episode(config, "avoid", "hcd", 3) for _ in range(2))
    assert first.length > 0
    assert (first.length, first.success, first.robustness) == (again.length, again.success, again.robustness)
    traced = experiment.run_episode(config, "avoid", "hcd", 3, keep_trajectory=True)
    assert len(traced.trajectory) == traced.length + 1 and traced.length == first.length  # the reset's state, then each step
    with pytest.raises(ValueError, match="sequence policy"):
        experiment.EvalConfig(policy="oracle", chunk=4).validated()
    with pytest.raises(ValueError, match="execute"):
        experiment.EvalConfig(policy="transformer", chunk=4, execute=5).validated()


def test_bench_chunk_times_the_decoding_and_the_policys_own_passes_in_the_same_calls():
    from safedec_env import bench
    from safedec_env.nav.transformer import bench_chunk

    rows = bench_chunk(chunk=4, reps=3)
    assert [r["mode"] for r in rows] == ["hcd", "rcd"]
    for r in rows:  # the policy's passes run inside the decoding: the decoding costs at least them
        assert 0 < r["policy_us"] <= r["decode_us"] and r["ratio"] >= 1.0 and r["chunk"] == 4
    assert "budget" in bench.chunk_table(rows)


def test_the_aware_transformer_reads_the_spec_vector_of_the_state_its_shield_observed():
    """Its observations are the spec vector laid out from the library's SpecObservation of the same env (an
    independent route to the features): the wrapped policy's logits equal the bare model's fed those vectors."""
    import gymnasium as gym

    import safedec_env as sd
    from safedec_env.nav.training.spec_vector import LIDAR_BINS, READ_PROGRESS, spec_vector
    from safedec_env.spec_observation import SpecObservation

    shielded = sd.SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="ordered"), spec="env", mode="hcd")
    env = SpecObservation(shielded, lidar_bins=LIDAR_BINS, progress_size=READ_PROGRESS)
    aware, bare = load_transformer("transformer-aware", shielded), TransformerPolicy.load(SHIPPED_TRANSFORMERS["transformer-aware"])
    obs, _ = env.reset(seed=7)
    for policy in (aware, bare):
        policy.reset()
    action = None
    for _ in range(6):
        vector = spec_vector(obs["observation"], obs["spec_lidar"], obs["spec_progress"], obs["spec_robustness"], "ordered")
        aware.observe(obs["observation"], action)
        bare.observe(vector, action)
        np.testing.assert_allclose(aware.next_token_logits([1, 2]), bare.next_token_logits([1, 2]), atol=1e-6)
        action = int(np.argmax(aware.next_token_logits([])))
        obs, *_ = env.step(action)
    with pytest.raises(ValueError, match="shielded env"):
        load_transformer("transformer-aware")
    env.close()


def test_dagger_labels_are_the_teachers_distribution_at_each_state_the_student_reached():
    """DAgger's rows (`relabel`): replaying the student's executed actions in a fresh env from the same reset, the
    oracle's own log-probabilities at each state reached, and that state's observation, are the rows' (an
    independent route: no sequence decoder, the env stepped by hand)."""
    import gymnasium as gym

    import safedec_env  # noqa: F401
    from safedec_env.nav.envs.oracle import OraclePolicy

    path = SHIPPED_TRANSFORMERS["transformer"]
    (demo,) = bc.relabel("oracle", path, range(230007, 230008), chunk=4)
    T = len(demo["actions"])
    assert T > 3 and demo["obs"].shape == (T, 42) and demo["teacher"].shape == (T, 5)
    env = gym.make("safedec_env/SafeNav-v0", spec="avoid")
    oracle = OraclePolicy(env)
    obs, _ = env.reset(seed=230007)
    for t in range(T):
        z = oracle.logits(obs)
        np.testing.assert_allclose(demo["teacher"][t], z - np.log(np.exp(z - z.max()).sum()) - z.max(), atol=1e-12)
        np.testing.assert_array_equal(demo["obs"][t], np.asarray(obs, dtype=np.float64))
        obs, *_ = env.step(int(demo["actions"][t]))
    env.close()
    # the student drove: its actions are not the teacher's samples of the same layout
    (taught,) = bc.collect("oracle", range(230007, 230008))
    n = min(T, len(taught["actions"]))
    assert not np.array_equal(taught["actions"][:n], demo["actions"][:n])


def test_safedec_eval_takes_a_transformers_weights_file_and_hashes_its_bytes():
    from safedec_env.nav import eval as experiment

    named = experiment.EvalConfig(specs=("avoid",), modes=("hcd",), policy="transformer", episodes=1, chunk=4,
                                  env_kwargs={"max_steps": 12}).validated()
    path = experiment.EvalConfig(specs=("avoid",), modes=("hcd",), policy=str(SHIPPED_TRANSFORMERS["transformer"]),
                                 episodes=1, chunk=4, env_kwargs={"max_steps": 12}).validated()
    a, b = experiment.run_episode(named, "avoid", "hcd", 2), experiment.run_episode(path, "avoid", "hcd", 2)
    assert (a.length, a.success, a.robustness, a.interventions) == (b.length, b.success, b.robustness, b.interventions)
    assert experiment.config_hash(named) != experiment.config_hash(path)
    with pytest.raises(ValueError, match="weights .npz"):
        experiment.EvalConfig(policy="model.pt").validated()

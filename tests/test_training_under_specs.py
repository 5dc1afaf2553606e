"""Training under specs (safedec_env.nav.training): the Lagrange multiplier against OmniSafe's published
update rule (one Adam step on -lambda * (Jc - cost_limit), then the clamp to [0, upper]; written out
here with Adam's own formulas in numpy), and both training methods for a smoke budget, exported and
run back in numpy through `safedec eval`'s policy loader."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from safedec_env.nav.training.lagrangian import Lagrange  # noqa: E402


def omnisafe_lagrange(costs, cost_limit, init, lr, upper=None, b1=0.9, b2=0.999, eps=1e-8):
    """OmniSafe's Lagrange.update_lagrange_multiplier with torch.optim.Adam's defaults, in numpy."""
    lam, m, v, out = max(init, 1e-5), 0.0, 0.0, []
    for t, jc in enumerate(costs, start=1):
        g = -(jc - cost_limit)  # d/d(lambda) of -lambda * (Jc - limit)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        lam -= lr * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps)
        lam = max(0.0, lam if upper is None else min(lam, upper))
        out.append(lam)
    return out


@pytest.mark.parametrize("cost_limit,upper", [(0.0, None), (0.25, None), (0.1, 0.05)])
def test_lagrange_follows_the_published_update(cost_limit, upper):
    costs = [1.0, 0.8, 0.5, 0.3, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.6]
    ours = Lagrange(cost_limit=cost_limit, init=0.001, lr=0.035, upper_bound=upper)
    got = [ours.update(c) for c in costs]
    np.testing.assert_allclose(got, omnisafe_lagrange(costs, cost_limit, 0.001, 0.035, upper), rtol=1e-5, atol=1e-7)
    assert min(got) >= 0.0


def test_lagrange_refuses_bad_input():
    with pytest.raises(ValueError, match="cost_limit"):
        Lagrange(cost_limit=-1.0)
    with pytest.raises(ValueError, match="mean episode cost"):
        Lagrange().update(float("nan"))


def model_args():
    import argparse

    return argparse.Namespace(layout_pool=2, max_steps=30, margin=0.05, seed=0, shaping="blind", cost_coef=0.0, detour_keep=1.0, keep_moving=False, settled=False, swept=False)


@pytest.mark.parametrize("method,extra", [("ppo-spec", []), ("ppo-spec", ["--shaping", "aware", "--cost-coef", "1"]),
                                          ("ppo-spec", ["--route", "aware"]), ("ppo-lag", [])])
def test_each_method_trains_for_a_smoke_budget(method, extra, tmp_path):
    from safedec_env.nav.eval import EvalConfig, make_env, make_policy, run_episode
    from safedec_env.nav.policies import NumpyPolicy
    from safedec_env.nav.training import ppo_spec
    from safedec_env.nav.training.spec_vector import SPEC_POLICY_PATHS, SpecPolicy, spec_dim

    out = tmp_path / method
    result = ppo_spec.main(["--method", method, "--timesteps", "64", "--n-steps", "16", "--batch-size", "32",
                            "--epochs", "1", "--layout-pool", "2", "--max-steps", "30", "--out", str(out), *extra])
    assert result["timesteps"] >= 64 and (out / "curve.csv").read_text().startswith("timesteps")
    trained = NumpyPolicy.load(out / "policy.npz")
    assert trained.obs_dim == spec_dim() and trained.metadata["method"] == method
    assert trained.metadata["route"] == ("aware" if "--route" in extra else "blind")
    # the run's own record, not the spec-blind navigator's it started from (that one sits under "base" of the start)
    assert trained.metadata["timesteps"] == result["timesteps"] and "trained_by" not in trained.metadata
    assert trained.metadata["train_layout_seeds"] == [ppo_spec.TRAIN_LAYOUT_SEED, ppo_spec.TRAIN_LAYOUT_SEED + 1]
    # the numpy export gives SB3's own logits on the training envs' observations
    import torch

    model = result["model"]
    vector_env = ppo_spec.make_env("ordered", method, trained, model_args(), 0)
    obs, _ = vector_env.reset(seed=7)
    for _ in range(3):
        with torch.no_grad():
            theirs = model.policy.get_distribution(torch.as_tensor(obs[None])).distribution.logits.numpy()[0]
        ours = trained.logits(trained.obs_mean + obs.astype(np.float64) * np.sqrt(trained.obs_var + trained.obs_epsilon))
        np.testing.assert_allclose(ours, theirs, atol=1e-4)
        obs, *_ = vector_env.step(int(np.argmax(ours)))
    # the numpy export runs in safedec eval's loop, reading the features from the shielded env
    config = EvalConfig(specs=("ordered",), modes=("hcd",), policy=method, episodes=1, env_kwargs={"max_steps": 30})
    env = make_env(config, "ordered", "hcd")
    policy = SpecPolicy(trained, env[0])
    obs, _ = env[0].reset(seed=5)
    assert policy.logits(obs).shape == (5,)
    if SPEC_POLICY_PATHS[method].is_file():  # the shipped one through the CLI's name
        assert isinstance(make_policy(config, env[0]), SpecPolicy)
        episode = run_episode(config, "ordered", "hcd", 0, env=env)
        assert episode.length >= 1


def test_aware_progress_pays_the_way_round():
    """The shaped reward (shaping.py) against a second planner on a twin env: SafeNav's reward with its
    progress term on the region-blind route swapped for the region-aware route's, less the cost; on a
    layout whose forbidden area forces a detour (the aware route is 3.3 m -> 7.9 m); never shorter (up to a
    blocked cell's sampling)."""
    import gymnasium as gym

    from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
    from safedec_env.nav.envs.planning import sample_field
    from safedec_env.nav.training.shaping import AwareProgress
    from safedec_env.wrapper import SafeDecWrapper

    def make():
        env = gym.make("safedec_env/SafeNav-v0", spec="avoid", layout_seeds=[100_029], max_steps=40)
        return SafeDecWrapper(env, spec="env", mode="unconstrained", margin=0.02)

    shaped, twin = AwareProgress(make(), aware=True, cost_coef=2.0), make()
    shaped.reset(seed=3)
    twin.reset(seed=3)
    planner = AwareOraclePolicy(twin)

    def lengths():
        u = twin.unwrapped
        x, y, _ = u.safedec_state()
        assert planner.phase == "fixed"
        return u._path_distance(x, y), min(sample_field(u.home.grid, planner._fields[0], x, y), u._path_cap)

    blind, aware = lengths()
    assert aware > blind + 4.0  # the detour
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(40):
        a = int(rng.integers(0, 4))
        _, r, term, trunc, _ = shaped.step(a)
        _, r_env, term2, trunc2, info = twin.step(a)
        assert (term, trunc) == (term2, trunc2)
        now_blind, now_aware = lengths()
        assert now_aware >= now_blind - 0.15  # up to the sampling of a blocked cell (two cells of 5 cm)
        if np.isfinite(now_aware) and np.isfinite(aware):
            assert r == pytest.approx(r_env - (blind - now_blind) + (aware - now_aware) - 2.0 * info["cost"], abs=1e-9)
            checked += 1
        blind, aware = now_blind, now_aware
        if term or trunc:
            break
    assert checked >= 10


def test_warm_start_and_critic_warmup(tmp_path):
    """``--init`` continues from a policy's actor exactly; ``--critic-warmup N`` keeps the actor out of the first
    N rollouts' updates (here the only one: the actor comes out as it went in), without it the actor moves."""
    from safedec_env.nav.policies import NumpyPolicy
    from safedec_env.nav.training import ppo_spec

    smoke = ["--method", "ppo-spec", "--timesteps", "64", "--n-steps", "16", "--batch-size", "32", "--epochs", "2",
             "--layout-pool", "2", "--max-steps", "30", "--learning-rate", "1e-3"]
    ppo_spec.main([*smoke, "--out", str(tmp_path / "first")])
    init = NumpyPolicy.load(tmp_path / "first" / "policy.npz")
    kept = ppo_spec.main([*smoke, "--init", str(tmp_path / "first" / "policy.npz"), "--critic-warmup", "1",
                          "--out", str(tmp_path / "frozen")])
    frozen = NumpyPolicy.load(tmp_path / "frozen" / "policy.npz")
    for a, b in zip(init.weights + init.biases, frozen.weights + frozen.biases):
        np.testing.assert_array_equal(a, b)
    assert kept["model"].policy.action_net.weight.requires_grad  # unfrozen after the warm-up
    ppo_spec.main([*smoke, "--init", str(tmp_path / "first" / "policy.npz"), "--out", str(tmp_path / "moved")])
    moved = NumpyPolicy.load(tmp_path / "moved" / "policy.npz")
    assert max(float(np.abs(a - b).max()) for a, b in zip(init.weights, moved.weights)) > 1e-6
    with pytest.raises(ValueError, match="spec-vector policy reads"):
        ppo_spec.warm_start(str(ppo_spec.SPEC_POLICY_PATHS["ppo-spec"].parent / "ppo_safenav.npz"))


def test_detour_curriculum_redraws_episodes_without_a_detour():
    """``AwareProgress(detour_keep=p)``: an episode whose start forces no detour is kept with probability p. The
    detour of each episode is judged again by ``scripts/detour_analysis.py``'s rule with a fresh planner (its
    "no detour" bin: aware route / blind route < 1.02); at p = 1 nothing is redrawn."""
    import gymnasium as gym

    from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
    from safedec_env.nav.training.shaping import AwareProgress
    from safedec_env.wrapper import SafeDecWrapper

    def detour(env) -> bool:
        planner = AwareOraclePolicy(env)
        if planner.phase == "first":
            return True
        route, blind = planner.route_cost(), planner.blind_route_cost()
        return route is None or route / blind >= 1.02

    def shares(keep: float):
        env = AwareProgress(SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid", max_steps=30),
                                           spec="env", mode="hcd", margin=0.02), detour_keep=keep)
        flags = [detour(env) for _ in range(1) if env.reset(seed=11) is not None]
        flags += [detour(env) for _ in range(19) if env.reset() is not None]
        return sum(flags), env.drawn, env.kept

    plain, drawn, kept = shares(1.0)
    assert drawn == kept == 20 and plain <= 8  # about one start in five forces a detour
    focused, drawn, kept = shares(0.05)
    assert kept == 20 and drawn > 40 and focused >= max(12, plain + 5)  # expected share 0.2 / (0.2 + 0.8 * 0.05) = 83 %; 13 of 20 here
    with pytest.raises(ValueError, match="detour_keep"):
        AwareProgress(SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="avoid"), spec="env", mode="hcd"),
                      detour_keep=0.0)


def test_ppo_lag_takes_the_curriculum_but_not_the_shaping(tmp_path):
    """``--detour-keep`` redraws ppo-lag's starts too (its env is unshielded, its reward the env's: the Lagrangian
    term is added on the vector env); ``--shaping`` and ``--cost-coef`` are ppo-spec's and refused for ppo-lag. A run
    writes its curve and policy at every rollout and a checkpoint every 10 rollouts."""
    from safedec_env.nav.training import ppo_spec
    from safedec_env.nav.training.shaping import AwareProgress
    from safedec_env.wrapper import SafeDecWrapper

    args = model_args()
    args.detour_keep = 0.3
    env = ppo_spec.make_env("avoid", "ppo-lag", ppo_spec.extended_base(), args, 0)
    curriculum = env.env.env  # Monitor(SpecVector(AwareProgress(shielded)))
    assert isinstance(curriculum, AwareProgress) and not curriculum.aware and curriculum.cost_coef == 0.0
    assert isinstance(curriculum.env, SafeDecWrapper) and curriculum.env.mode == "unconstrained"
    assert curriculum.drawn >= curriculum.kept == 1
    # the reward is the env's: what the curriculum's wrapper returns is what the shielded env gave it
    inner_rewards = []
    inner_step = curriculum.env.step

    def recorded(action):
        out = inner_step(action)
        inner_rewards.append(out[1])
        return out

    curriculum.env.step = recorded
    outer = [curriculum.step(a)[1] for a in (0, 2, 0)]
    assert outer == inner_rewards and len(outer) == 3
    smoke = ["--method", "ppo-lag", "--families", "avoid", "--timesteps", "160", "--n-steps", "16", "--batch-size", "16",
             "--epochs", "1", "--layout-pool", "2", "--max-steps", "30", "--detour-keep", "0.3"]
    out = tmp_path / "lag"
    result = ppo_spec.main([*smoke, "--out", str(out)])
    assert result["timesteps"] == 160 and (out / "policy_160.npz").is_file()
    assert len((out / "curve.csv").read_text().strip().splitlines()) == 1 + 10
    for extra in (["--shaping", "aware"], ["--cost-coef", "1"]):
        with pytest.raises(SystemExit):
            ppo_spec.main([*smoke, "--out", str(tmp_path / "refused"), *extra])


@pytest.mark.parametrize("method", ["ppo-spec", "ppo-lag"])
def test_the_shipped_policies_record_their_own_training(method):
    from safedec_env.nav.policies import NumpyPolicy
    from safedec_env.nav.training.spec_vector import POLICY_KEYS, SPEC_POLICY_PATHS

    meta = NumpyPolicy.load(SPEC_POLICY_PATHS[method]).metadata
    assert meta["method"] == method and meta["observation"] == "spec_vector"
    # trained on layouts disjoint from both evaluation ranges' homes (0..199, 1000..1199 draw fresh homes)
    low, high = meta["train_layout_seeds"]
    assert low >= 100_000 and high < 250_000
    run = {"method", "timesteps", "wall_seconds", "families", "train_layout_seeds", "config", "init", "margin_calibration"}
    assert set(meta) <= set(POLICY_KEYS) | run, sorted(set(meta) - set(POLICY_KEYS) - run)

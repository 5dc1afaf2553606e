"""What a pose gives under a pair of fields, kept in ``CACHES["poses"]`` (the observation's pose terms,
rays included, and the oracle's costs), is what computing it gives: episodes of the oracle with the
memo equal episodes without it, float for float, in the situations that meet a state again (the same
seed in other cells), and the memo never serves an env or a policy whose settings differ."""

from __future__ import annotations

import numpy as np
import pytest

from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
from safedec_env.nav.envs.oracle import OraclePolicy
from safedec_env.nav.envs.safenav import SafeNavEnv


def _episode(env, policy_cls, seed, length, **policy_kwargs):
    obs, info = env.reset(seed=seed)
    policy = policy_cls(env, seed=seed, **policy_kwargs)
    out = [(obs.tobytes(), info)]
    for _ in range(length):
        costs = policy.costs()
        a = policy.act(obs)
        obs, r, term, trunc, info = env.step(a)
        out.append((costs.tobytes(), a, obs.tobytes(), r, term, trunc, info))
        if term or trunc:
            break
    return out


def _runs(policy_cls, memo, monkeypatch, env_kwargs=({}, {}, {}), **policy_kwargs):
    """Three envs per seed (the cells of a seed): each plays the seed's episode."""
    scene_cache.clear_caches()
    if not memo:
        monkeypatch.setitem(scene_cache.CACHES, "poses", scene_cache._LRU(0))
    envs = [SafeNavEnv(spec=spec, **kw) for spec, kw in zip(("avoid", "ordered", "geofence"), env_kwargs)]
    out = [_episode(env, policy_cls, seed, 60, **policy_kwargs) for seed in range(3) for env in envs]
    return out, scene_cache.cache_stats()["poses"]


@pytest.mark.parametrize("policy_cls", [OraclePolicy, AwareOraclePolicy])
def test_memoised_pose_terms_and_costs_give_the_computed_episodes(policy_cls, monkeypatch):
    memo, (_, hits, misses) = _runs(policy_cls, True, monkeypatch)
    plain, (_, plain_hits, _) = _runs(policy_cls, False, monkeypatch)
    assert memo == plain
    assert plain_hits == 0
    if policy_cls is OraclePolicy:
        # the region-blind oracle plays one episode per seed in the three envs: most states come again
        assert hits > misses
    else:
        assert hits > 0  # (the aware oracle's own fields are new per episode: the env's terms repeat)


def test_reset_and_step_report_what_the_env_computes_at_the_pose():
    """The memoised terms are the env's own functions at the pose: observation 6 and 7, the info's
    distances and the reward's progress term."""
    env = SafeNavEnv(spec="avoid")
    obs, info = env.reset(seed=4)
    policy = OraclePolicy(env, seed=4)
    for _ in range(30):
        x, y, th = env.safedec_state()
        assert info["distance_to_target"] == env._path_distance(x, y)
        assert info["euclidean_distance"] == env.target_distance(x, y)
        assert obs[6] == np.float32(env.target_distance(x, y))
        assert np.array_equal(obs[10 : 10 + env.n_rays], env.ray_ranges().astype(np.float32))
        before = info["distance_to_target"]
        obs, r, term, trunc, info = env.step(policy.act(obs))
        progress = before - env._path_distance(*env.safedec_state()[:2])
        assert r == pytest.approx(progress - 0.01 - (0.1 if info["collision"] else 0.0) + (10.0 if info["success"] else 0.0), abs=1e-12)
        assert info["success"] == env.is_success_pose(*env.safedec_state())
        if term or trunc:
            break


def test_the_memo_keys_hold_the_env_settings_the_terms_read(monkeypatch):
    """Envs on the same fields with other rays or another facing tolerance get what they compute, not what
    another one stored."""
    kinds = ({"n_rays": 16}, {"n_rays": 8, "ray_range": 3.0}, {"facing_tolerance": 0.3})
    memo, _ = _runs(OraclePolicy, True, monkeypatch, env_kwargs=kinds)
    plain, _ = _runs(OraclePolicy, False, monkeypatch, env_kwargs=kinds)
    assert memo == plain


def test_the_oracle_memo_keys_hold_end_cost_and_the_facing_tolerance():
    """At a success pose ``end`` costs 0; with a facing tolerance it fails, the best move plus ``end_cost``."""
    scene_cache.clear_caches()
    env = SafeNavEnv()
    obs, info = env.reset(seed=1)
    policy = OraclePolicy(env, seed=1)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            break
    assert info["success"]
    assert OraclePolicy(env).costs()[-1] == 0.0
    env.facing_tolerance = 1e-9
    strict = OraclePolicy(env).costs()
    assert strict[-1] == strict[:-1].min() + 3.5
    assert OraclePolicy(env, end_cost=9.0).costs()[-1] == strict[:-1].min() + 9.0


def test_fields_set_without_their_memo_are_not_memoised():
    """A caller that swaps in other fields (as the aware oracle does) without their memo gets values computed
    on those fields."""
    env = SafeNavEnv()
    env.reset(seed=2)
    x, y, _ = env.safedec_state()
    kept = env._pose_terms(env._pose())
    env.distance_field = env.distance_field * 2.0
    assert env._memo() is None
    assert env._pose_terms(env._pose())[7] == min(2.0 * kept[7], env._path_cap)

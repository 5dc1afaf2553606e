"""A primitive replayed from the transition cache is the primitive run: episodes with the cache
equal episodes without it, float for float, in the situations that share transitions
(``safedec eval``'s cells: the same seed under other specs and modes) and with motion noise."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.safenav import SafeNavEnv

SIG = mujoco.mjtState.mjSTATE_INTEGRATION


def _episode(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs.tobytes(), info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(int(a))
        state = np.empty(mujoco.mj_stateSize(env.model, SIG))
        mujoco.mj_getState(env.model, env.data, state, SIG)
        out.append((obs.tobytes(), r, term, trunc, info, state.tobytes(), env._ctrl_v, env._ctrl_w,
                    env.np_random.bit_generator.state["state"]["state"]))
        if term or trunc:
            break
    return out


def _runs(make, seeds, length, cached, monkeypatch):
    """Per seed, the episodes of three envs that share a prefix of actions and then part ways."""
    scene_cache.clear_caches()
    if not cached:
        monkeypatch.setitem(scene_cache.CACHES, "transitions", scene_cache.Transitions(0))
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        prefix = rng.integers(0, 4, size=length // 2)
        for k in range(3):
            tail = np.random.default_rng([seed, k]).integers(0, 4, size=length - len(prefix))
            out.append(_episode(make(k), seed, np.concatenate([prefix, tail])))
    return out, scene_cache.cache_stats()["transitions"]


@pytest.mark.parametrize("noise", [None, (0.01, 0.0175)])
def test_replayed_primitives_give_the_episodes_run_ones_give(noise, monkeypatch):
    specs = ("avoid", "ordered", "geofence")
    envs = {k: SafeNavEnv(spec=specs[k], motion_noise=noise) for k in range(3)}
    cached, (_, hits, misses) = _runs(envs.__getitem__, range(3), 40, True, monkeypatch)
    plain, (_, plain_hits, _) = _runs(lambda k: SafeNavEnv(spec=specs[k], motion_noise=noise), range(3), 40, False, monkeypatch)
    assert cached == plain
    assert plain_hits == 0
    if noise is None:
        assert hits > misses // 3  # the shared prefixes (half of each episode) came from the cache
    collisions = sum(step[4]["collision"] for episode in plain for step in episode[1:])
    assert collisions > 10  # replays covered primitives that hit walls and furniture


def test_noise_draws_are_part_of_the_key():
    """Two envs in the same state drawing different motion noise must not share a transition."""
    scene_cache.clear_caches()
    a, b = SafeNavEnv(motion_noise=(0.02, 0.03)), SafeNavEnv(motion_noise=(0.02, 0.03))
    a.reset(seed=5)
    b.reset(seed=5)
    b.np_random.normal(size=7)  # b's generator moves on: its next noise differs
    a.step(0)
    b.step(0)
    assert scene_cache.cache_stats()["transitions"][1] == 0
    assert not np.array_equal(a.safedec_state(), b.safedec_state())

"""Exact lookahead on MiniGrid checks its own restores (issue 20): a pose-only snapshot on
Dynamic-Obstacles (where the lookahead's simulated steps move the real obstacles) raises
``IncompleteSnapshotError`` naming the obstacles, while the shipped ``dynamics.minigrid`` snapshot leaves
every MiniGrid env's episode exactly the bare env's, step for step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safedec_env as sd
from safedec_env.dynamics import IncompleteSnapshotError, SimulationLookahead, minigrid

pytest.importorskip("minigrid")

DYNAMIC = "MiniGrid-Dynamic-Obstacles-6x6-v0"
SPEC = "G (x >= 1)"  # always true inside the walls: the shield scores every step, masks nothing


def _pose(u):
    return np.array([u.agent_pos[0], u.agent_pos[1], u.agent_dir], dtype=float)


def _pose_snapshot(u):
    """The old LavaGap recipe of the docs: the agent's pose and step count only."""
    return (tuple(int(v) for v in u.agent_pos), int(u.agent_dir), int(u.step_count), u.carrying)


def _pose_restore(u, snap):
    u.agent_pos, u.agent_dir, u.step_count, u.carrying = snap


def _pose_only(env, **kwargs):
    return SimulationLookahead(env, snapshot=_pose_snapshot, restore=_pose_restore, state=_pose, **kwargs)


def _wrapped(env, model, mode="hcd"):
    return sd.SafeDecWrapper(env, spec=SPEC, variables=("x", "y", "dir"), dynamics=model, mode=mode)


def test_a_pose_only_snapshot_on_moving_obstacles_is_an_error_that_names_them():
    env = gym.make(DYNAMIC)
    wrapped = _wrapped(env, _pose_only(env))
    with pytest.raises(IncompleteSnapshotError, match=r"`env\.obstacles\[\d\]` was") as caught:
        wrapped.reset(seed=3)
    assert "`env.grid.grid[" in str(caught.value) and "dynamics.minigrid(env)" in str(caught.value)


def test_unchecked_the_pose_only_snapshot_moves_the_real_obstacles():
    # what the check prevents (issue 20): the same reset with the check off leaves the obstacles elsewhere
    bare = gym.make(DYNAMIC)
    bare.reset(seed=3)
    env = gym.make(DYNAMIC)
    wrapped = _wrapped(env, _pose_only(env, verify=0))
    wrapped.reset(seed=3)
    assert [tuple(o.cur_pos) for o in env.unwrapped.obstacles] != [tuple(o.cur_pos) for o in bare.unwrapped.obstacles]


def test_check_restore_on_request():
    env = gym.make(DYNAMIC)
    env.reset(seed=3)
    with pytest.raises(IncompleteSnapshotError, match="obstacles"):
        _pose_only(env, verify=0).check_restore()
    minigrid(env, verify=0).check_restore()  # the shipped snapshot: nothing changes


def test_verify_is_validated():
    env = gym.make(DYNAMIC)
    with pytest.raises(sd.InvalidArgumentError, match="verify must be"):
        minigrid(env, verify=-1)


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return np.array_equal(np.asarray(a), np.asarray(b))


def _episode_equals_the_bare_env(env_id, seed, steps, verify=3):
    """Random actions through the wrapper (lookahead on every step, restores checked on the first
    ``verify``) and the same executed actions on a bare env: every step's outcome equal."""
    bare, env = gym.make(env_id), gym.make(env_id)
    wrapped = _wrapped(env, minigrid(env, verify=verify))
    obs, _ = wrapped.reset(seed=seed)
    bare_obs, _ = bare.reset(seed=seed)
    assert _same(obs, bare_obs)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, reward, term, trunc, info = wrapped.step(int(rng.integers(env.action_space.n)))
        executed = int(info["safedec"]["action"]) if "action" in info["safedec"] else None
        b_obs, b_reward, b_term, b_trunc, _ = bare.step(executed)
        assert _same(obs, b_obs) and (reward, term, trunc) == (b_reward, b_term, b_trunc), env_id
        assert [tuple(o.cur_pos) for o in getattr(env.unwrapped, "obstacles", [])] == \
            [tuple(o.cur_pos) for o in getattr(bare.unwrapped, "obstacles", [])]
        if term or trunc:
            break


def test_with_the_shipped_snapshot_dynamic_obstacles_equals_the_bare_env_step_for_step():
    for seed in range(5):
        _episode_equals_the_bare_env(DYNAMIC, seed, steps=60, verify=True)


def _minigrid_ids():
    import minigrid  # noqa: F401

    return [k for k in gym.registry if k.startswith("MiniGrid-") and not k.startswith("MiniGrid-WFC")]


@pytest.mark.parametrize("env_id", _minigrid_ids())
def test_every_minigrid_env_is_left_as_the_bare_env(env_id):
    _episode_equals_the_bare_env(env_id, seed=0, steps=8)

"""The shortest-path oracle policy and its planner (occupancy grid, cost-to-go, A*)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safedec_env.nav.envs.oracle import OraclePolicy
from safedec_env.nav.envs.planning import OccupancyGrid, astar, cost_to_go, descend, path_length
from safedec_env.nav.envs.safenav import SafeNavEnv

SMALL = dict(layout_size=(6.0, 5.0), rooms=2)


class _NoPeeking(dict):
    """A regions dict that fails the test if anyone reads it."""

    def _fail(self, *a, **k):
        raise AssertionError("the oracle must not read the spec regions")

    __getitem__ = __iter__ = __len__ = __contains__ = keys = values = items = get = _fail


def run_episode(env, pol, seed):
    obs, info = env.reset(seed=seed)
    done = False
    actions = []
    while not done:
        a = pol.act(obs)
        actions.append(a)
        obs, r, term, trunc, info = env.step(a)
        done = term or trunc
    return info, actions


def test_logits_shape_dtype_and_temperature_scaling():
    env = SafeNavEnv(**SMALL)
    obs, _ = env.reset(seed=0)
    p1 = OraclePolicy(env, temperature=1.0, seed=0)
    p2 = OraclePolicy(env, temperature=0.5, seed=0)
    z1, z2 = p1.logits(obs), p2.logits(obs)
    assert z1.shape == (5,) and z1.dtype == np.float64 and np.all(np.isfinite(z1))
    assert z1.max() == 0.0
    np.testing.assert_allclose(z2, 2.0 * z1)
    a = p1.act(obs)
    assert isinstance(a, int) and 0 <= a < 5
    with pytest.raises(ValueError, match="temperature"):
        OraclePolicy(env, temperature=0.0)


def test_oracle_never_reads_regions():
    env = SafeNavEnv(spec="avoid", **SMALL)
    obs, _ = env.reset(seed=1)
    env.regions = _NoPeeking(env.regions)
    pol = OraclePolicy(env, seed=0)
    for _ in range(10):
        obs, r, term, trunc, info = env.step(pol.act(obs))
        if term or trunc:
            break


def test_oracle_is_seeded_and_deterministic():
    env = SafeNavEnv(**SMALL)
    i1, a1 = run_episode(env, OraclePolicy(env, seed=5), seed=3)
    t1 = env.trajectory.copy()
    i2, a2 = run_episode(env, OraclePolicy(env, seed=5), seed=3)
    assert a1 == a2 and np.array_equal(t1, env.trajectory)
    pol = OraclePolicy(env, seed=5)
    pol.reset(seed=6)
    assert pol.rng.random() == np.random.default_rng(6).random()


def test_cold_oracle_reaches_the_target():
    """At low temperature the oracle is a competent shortest-path controller."""
    env = SafeNavEnv()
    wins = 0
    for s in range(6):
        info, actions = run_episode(env, OraclePolicy(env, temperature=0.05, seed=s), seed=s)
        wins += info["success"]
        assert 4 not in actions[:-1]
    assert wins == 6


def test_default_oracle_is_good_but_imperfect():
    env = SafeNavEnv()
    results = [run_episode(env, OraclePolicy(env, seed=100 + s), seed=s)[0]["success"] for s in range(16)]
    assert 0.5 <= np.mean(results) <= 1.0


def test_oracle_works_through_wrappers():
    import gymnasium as gym

    from safedec_env.nav.envs import register_envs

    register_envs()
    env = gym.make("safedec_env/SafeNav-v0", **SMALL)
    obs, _ = env.reset(seed=2)
    pol = OraclePolicy(env, seed=0)
    assert pol.logits(obs).shape == (5,)
    env.close()


# ------------------------------------------------------------------ planner
def _random_grid(rng, h=30, w=40, p=0.25):
    g = OccupancyGrid(rng.random((h, w)) < p, (0.0, 0.0), 0.1)
    g.blocked[0, 0] = g.blocked[h - 1, w - 1] = False
    return g


def test_astar_matches_cost_to_go_on_random_grids():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(15):
        g = _random_grid(rng)
        goal = (g.shape[0] - 1, g.shape[1] - 1)
        D = cost_to_go(g, [goal])
        path = astar(g, (0, 0), goal)
        if path is None:
            assert not np.isfinite(D[0, 0])
            continue
        checked += 1
        assert path[0] == (0, 0) and path[-1] == goal
        assert all(not g.blocked[c] for c in path)
        assert path_length(g, path) / g.resolution == pytest.approx(D[0, 0], abs=1e-9)
        down = descend(D, (0, 0))
        assert down[-1] == goal and path_length(g, down) == pytest.approx(path_length(g, path))
    assert checked >= 5


def test_astar_respects_extra_blocked_and_corners():
    g = OccupancyGrid(np.zeros((3, 3), dtype=bool), (0.0, 0.0), 1.0)
    g.blocked[0, 1] = g.blocked[1, 0] = True
    # the diagonal (0,0)->(1,1) squeezes between two blocked cells: not allowed
    assert astar(g, (0, 0), (2, 2)) is None
    g2 = OccupancyGrid(np.zeros((3, 5), dtype=bool), (0.0, 0.0), 1.0)
    wall = np.zeros((3, 5), dtype=bool)
    wall[:, 2] = True
    assert astar(g2, (1, 0), (1, 4), extra_blocked=wall) is None
    assert len(astar(g2, (1, 0), (1, 4))) == 5


def test_home_grid_is_inflated_and_connected():
    env = SafeNavEnv()
    env.reset(seed=0)
    grid = env.home.grid
    # cells next to a wall centre line are blocked (inflated by the robot radius)
    x, y = 0.1, env.home.depth / 2
    assert grid.blocked[grid.cell_of(x, y)]
    # every target's goal area is reachable from the start's region
    D = cost_to_go(grid, [grid.cell_of(*env.start_pose[:2])])
    for name in env.home.targets:
        cells = env.goal_cells(env.home, name)
        if cells:
            assert any(math.isfinite(D[c]) for c in cells)

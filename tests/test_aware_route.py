"""The spec vector's region-aware route (nav/training/spec_vector.py, ``"route": "aware"``): SafeNav's route terms
measured round the spec's forbidden area, checked against a route planned here from the planning primitives
(the forbidden cells blocked, cost-to-go, the waypoint half a metre down it), and the layout of the vector."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import safedec_env  # noqa: F401  (registers SafeNav-v0)
from safedec_env.nav.envs.aware_oracle import FIELD_INFLATE, AwareOraclePolicy
from safedec_env.nav.envs.planning import cost_to_go, descend, sample_field
from safedec_env.nav.envs.regions import signed_distance
from safedec_env.nav.envs.safenav import ROUTE_TERMS
from safedec_env.nav.policies import PolicyFileError
from safedec_env.nav.training.spec_vector import SpecPolicy, SpecVectorReader, extended_base, route_of
from safedec_env.wrapper import SafeDecWrapper

DETOUR_LAYOUT = 100_029  # avoid: the region-aware route is 3.3 m -> 7.9 m (test_training_under_specs.py)


def shielded(spec: str, layout: int, mode: str = "unconstrained"):
    env = gym.make("safedec_env/SafeNav-v0", spec=spec, layout_seeds=[layout], max_steps=60)
    return SafeDecWrapper(env, spec="env", mode=mode, margin=0.02)


def planned_route_terms(env):
    """(path distance, cos, sin of the bearing to the waypoint) on a route planned here round the unsafe regions;
    None where the base stands in the blocked band (SafeNav then reads the best neighbour instead)."""
    u = env.unwrapped
    grid = u.home.grid
    X, Y = grid.cell_centers()
    depth = np.max([signed_distance(u.regions[n], X, Y) for n in u.spec_roles["unsafe"]], axis=0)
    aware = grid.copy()
    aware.blocked |= depth >= -FIELD_INFLATE
    P, L = cost_to_go(aware, u.goal_cells(u.home, u.target_name), cell_cost=u.home.cell_cost, with_length=True)
    x, y, th = (float(v) for v in u.safedec_state())
    cell = grid.cell_of(x, y)
    if not np.isfinite(P[cell]):
        return None
    path = descend(P, cell, max_len=int(round(0.5 / grid.resolution)) + 1, cell_cost=u.home.cell_cost)
    wx, wy = grid.center_of(path[-1]) if len(path) > 1 else u.home.targets[u.target_name].position
    bearing = math.atan2(wy - y, wx - x) - th
    return np.array([min(sample_field(grid, L, x, y), u._path_cap), math.cos(bearing), math.sin(bearing)])


def test_route_terms_go_round_the_forbidden_area():
    env = shielded("avoid", DETOUR_LAYOUT)
    obs, _ = env.reset(seed=3)
    planner = AwareOraclePolicy(env)
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(40):
        u = env.unwrapped
        expected = planned_route_terms(env)
        if expected is not None:
            np.testing.assert_allclose(planner.route_terms(), expected, atol=1e-9)
            compared += 1
        # the env's own route terms are untouched: the blind route, as the observation has it
        np.testing.assert_allclose(obs[ROUTE_TERMS], u._pose_terms(u._pose())[ROUTE_TERMS], atol=1e-5)
        obs, _, term, trunc, _ = env.step(int(rng.integers(0, 4)))
        if term or trunc:
            break
    assert compared >= 10
    first = shielded("avoid", DETOUR_LAYOUT)
    first_obs, _ = first.reset(seed=3)
    assert AwareOraclePolicy(first).route_terms()[0] > first_obs[ROUTE_TERMS][0] + 4.0  # the detour is longer


def test_route_terms_are_safenavs_own_where_the_phase_forbids_nothing():
    env = gym.make("safedec_env/SafeNav-v0", spec="ordered", layout_seeds=[100_021], max_steps=200)
    env = SafeDecWrapper(env, spec="env", mode="unconstrained", margin=0.02)
    obs, _ = env.reset(seed=2)
    planner = AwareOraclePolicy(env)
    assert planner.phase == "avoid"
    for _ in range(150):
        if planner.phase == "done":
            break
        obs, _, term, trunc, _ = env.step(int(np.argmax(planner.logits(obs))))
        assert not (term or trunc)
    assert planner.phase == "done"  # R1 reached: nothing is forbidden any more
    np.testing.assert_allclose(planner.route_terms(), obs[ROUTE_TERMS], atol=1e-5)


def in_r0(u, cells) -> np.ndarray:
    points = np.array([u.home.grid.center_of(c) for c in cells])
    return signed_distance(u.regions[u.spec_roles["region"]], points[:, 0], points[:, 1]) >= 0.0


def comes_back(inside: np.ndarray) -> bool:
    return bool(np.any(np.diff(inside.astype(int)) > 0))


def terms_along(u, L, route):
    """The route terms at the base's pose read off a route (cells) and its length field, as SafeNav reads them."""
    grid = u.home.grid
    x, y, th = (float(v) for v in u.safedec_state())
    steps = int(round(0.5 / grid.resolution))
    wx, wy = grid.center_of(route[min(steps, len(route) - 1)]) if len(route) > 1 else u.home.targets[u.target_name].position
    bearing = math.atan2(wy - y, wx - x) - th
    return np.array([min(sample_field(grid, L, x, y), u._path_cap), math.cos(bearing), math.sin(bearing)])


def test_the_no_return_route_leaves_r0_once():
    # layout 100003: SafeNav's (region-blind) route from the start leaves R0 and comes back in
    env = shielded("no_return", 100_003, mode="hcd")
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    planner = AwareOraclePolicy(env)
    assert planner.phase == "inside"
    grid, goals = u.home.grid, {tuple(g) for g in u.goal_cells(u.home, u.target_name)}
    start = grid.cell_of(*(float(v) for v in u.safedec_state()[:2]))
    blind = descend(u.planning_field, start, cell_cost=u.home.cell_cost)
    assert comes_back(in_r0(u, blind))
    L, P, _, (levels, blocked) = planner._fields
    X, Y = grid.cell_centers()
    depth = signed_distance(u.regions[u.spec_roles["region"]], X, Y)
    np.testing.assert_array_equal(levels, (depth >= 0.0).astype(int) + (depth >= -FIELD_INFLATE))
    route = descend(P, start, cell_cost=u.home.cell_cost, levels=levels, blocked=blocked)
    assert in_r0(u, route)[0] and not comes_back(in_r0(u, route)) and route[-1] in goals
    np.testing.assert_allclose(planner.route_terms(), terms_along(u, L, route), atol=1e-9)
    assert not np.allclose(planner.route_terms(), obs[ROUTE_TERMS], atol=1e-3)
    # out of R0, the base stands in the band round it: R0 is an obstacle and the route leads on from the band
    for _ in range(60):
        if planner.phase == "left":
            break
        obs, _, term, trunc, _ = env.step(int(np.argmax(planner.logits(obs))))
        assert not (term or trunc)
    assert planner.phase == "left"
    L, P, _, (levels, blocked) = planner._fields
    assert np.all(blocked[depth >= 0.0])
    here = grid.cell_of(*(float(v) for v in u.safedec_state()[:2]))
    route = descend(P, here, cell_cost=u.home.cell_cost, levels=levels, blocked=blocked)
    assert route and not in_r0(u, route).any() and route[-1] in goals
    np.testing.assert_allclose(planner.route_terms(), terms_along(u, L, route), atol=1e-9)


def test_where_the_planner_grid_has_no_one_way_route_the_collision_grid_gives_one():
    # episode 250009: on the planner's grid (walls grown by 0.26 m, R0's 0.1 m band one-way) every route comes back
    # into R0 or its band; on the collision grid (0.23 m, no band) one leaves R0 once
    env = SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="no_return", max_steps=60), spec="env", mode="unconstrained")
    env.reset(seed=250_009)
    u = env.unwrapped
    grid, tight = u.home.grid, u.home.collision_grid
    X, Y = grid.cell_centers()
    depth = signed_distance(u.regions[u.spec_roles["region"]], X, Y)
    goals = {tuple(g) for g in u.goal_cells(u.home, u.target_name)}
    x, y = (float(v) for v in u.safedec_state()[:2])
    banded = (depth >= 0.0).astype(int) + (depth >= -FIELD_INFLATE)
    P0 = cost_to_go(grid, sorted(goals), cell_cost=u.home.cell_cost, levels=banded)
    assert not np.isfinite(sample_field(grid, P0, x, y))
    planner = AwareOraclePolicy(env)
    assert planner.phase == "inside" and planner.route_cost() is not None
    L, P, _, (levels, blocked) = planner._fields
    np.testing.assert_array_equal(levels, 2 * (depth >= 0.0))
    np.testing.assert_array_equal(blocked, tight.blocked)
    start = grid.cell_of(x, y)
    route = descend(P, start, cell_cost=u.home.cell_cost, levels=levels, blocked=blocked)
    assert in_r0(u, route)[0] and not comes_back(in_r0(u, route)) and route[-1] in goals
    # it keeps off the collision grid's obstacles, and on the planner's levels it would step back into the band
    assert not any(tight.blocked[c] for c in route)
    assert any(banded[b] > banded[a] for a, b in zip(route, route[1:]))
    np.testing.assert_allclose(planner.route_terms(), terms_along(u, L, route), atol=1e-9)


def test_the_vector_reads_the_route_its_policy_asks_for():
    env = shielded("avoid", DETOUR_LAYOUT, mode="hcd")
    obs, _ = env.reset(seed=3)
    blind, aware = SpecVectorReader(env, "blind").read(obs), SpecVectorReader(env, "aware").read(obs)
    np.testing.assert_allclose(aware[ROUTE_TERMS], AwareOraclePolicy(env).route_terms(), atol=1e-12)
    rest = np.ones(len(blind), dtype=bool)
    rest[ROUTE_TERMS] = False
    np.testing.assert_array_equal(aware[rest], blind[rest])
    np.testing.assert_allclose(blind[: len(obs)], obs, atol=0)
    policy = extended_base(route="aware")
    assert route_of(policy) == "aware" and route_of(extended_base()) == "blind"
    np.testing.assert_array_equal(SpecPolicy(policy, env).vector(obs), aware)


def test_bad_routes_are_refused():
    env = shielded("avoid", DETOUR_LAYOUT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="route must be one of"):
        SpecVectorReader(env, "shortest")
    with pytest.raises(ValueError, match="route must be one of"):
        extended_base(route="shortest")
    policy = extended_base()
    policy.metadata["route"] = "shortest"
    with pytest.raises(PolicyFileError, match="'route' must be one of"):
        SpecPolicy(policy, env)

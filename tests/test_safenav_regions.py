"""SafeNav spec regions: format contract, roles, placement rules and feasibility."""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np
import pytest

from safedec_env.nav.envs.planning import astar
from safedec_env.nav.envs.regions import SPEC_FAMILIES, contains, generate_regions, signed_distance
from safedec_env.nav.envs.safenav import SafeNavEnv

sys.path.insert(0, os.path.dirname(__file__))
from region_membership import inside as _inside  # noqa: E402

N_SEEDS = 12


def _check_format(shape):
    assert isinstance(shape, dict)
    t = shape["type"]
    if t == "box":
        assert set(shape) == {"type", "min", "max"}
        assert all(type(v) is float for v in shape["min"] + shape["max"])
        assert shape["min"][0] < shape["max"][0] and shape["min"][1] < shape["max"][1]
    elif t == "circle":
        assert set(shape) == {"type", "center", "radius"}
        assert all(type(v) is float for v in shape["center"]) and type(shape["radius"]) is float
        assert shape["radius"] > 0
    elif t == "polygon":
        assert set(shape) == {"type", "vertices"}
        v = shape["vertices"]
        assert len(v) >= 3 and all(len(p) == 2 and all(type(c) is float for c in p) for p in v)
        # convex and counter-clockwise: every turn is a strict left turn
        for k in range(len(v)):
            a, b, c = v[k], v[(k + 1) % len(v)], v[(k + 2) % len(v)]
            cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            assert cross > 0, f"polygon not convex CCW at vertex {k}: {v}"
    else:
        pytest.fail(f"unknown region type {t}")


@pytest.fixture(scope="module", params=SPEC_FAMILIES)
def episodes(request):
    env = SafeNavEnv(spec=request.param)
    out = []
    for s in range(N_SEEDS):
        env.reset(seed=s)
        # keep a copy of what the env needs per episode (it is reused)
        out.append((env.regions, env.spec_roles, env.start_pose, env.home, env.planning_field.copy()))
    env.close()
    return request.param, out


def test_format_roles_and_json(episodes):
    family, eps = episodes
    kinds = set()
    for regions, roles, start, home, D in eps:
        json.dumps(regions)
        json.dumps(roles)
        for shape in regions.values():
            _check_format(shape)
            kinds.add(shape["type"])
        if family == "avoid":
            assert set(roles) == {"unsafe"} and roles["unsafe"] and set(roles["unsafe"]) <= set(regions)
        elif family == "ordered":
            assert set(roles) == {"first", "avoid"} and {roles["first"], roles["avoid"]} <= set(regions)
            assert roles["first"] != roles["avoid"]
        elif family == "no_return":
            assert set(roles) == {"region"} and roles["region"] in regions
        else:
            assert set(roles) == {"allowed"} and roles["allowed"] and set(roles["allowed"]) <= set(regions)
    if family == "avoid":
        assert kinds == {"box", "circle", "polygon"}  # all three shapes get exercised


def _forbidden_mask(grid, shapes, inflate):
    X, Y = grid.cell_centers()
    m = np.zeros(grid.shape, dtype=bool)
    for s in shapes:
        m |= signed_distance(s, X, Y) >= -inflate
    return m


def test_start_is_legal_and_a_satisfying_path_exists(episodes):
    family, eps = episodes
    for regions, roles, start, home, D in eps:
        sx, sy = start[0], start[1]
        grid = home.grid
        s_cell = grid.cell_of(sx, sy)
        goal_cells = [tuple(c) for c in np.argwhere(D == 0)]
        assert goal_cells
        if family == "avoid":
            shapes = [regions[n] for n in roles["unsafe"]]
            assert not any(_inside(s, sx, sy) for s in shapes)
            blocked = _forbidden_mask(grid, shapes, 0.0)
            assert any(not blocked[c] for c in goal_cells), "regions cover the whole goal area"
            goal = min((c for c in goal_cells if not blocked[c]), key=lambda c: D[c])
            assert astar(grid, s_cell, goal, extra_blocked=blocked) is not None
        elif family == "ordered":
            hazard, first = regions[roles["avoid"]], regions[roles["first"]]
            assert not _inside(hazard, sx, sy)
            blocked = _forbidden_mask(grid, [hazard], 0.0)
            X, Y = grid.cell_centers()
            r1_cells = [tuple(c) for c in np.argwhere(contains(first, X, Y) & ~grid.blocked)]
            assert r1_cells, "checkpoint not reachable on the free floor"
            assert any(astar(grid, s_cell, c, extra_blocked=blocked) is not None for c in r1_cells[:5])
        elif family == "no_return":
            assert _inside(regions[roles["region"]], sx, sy), "R0 must contain the start"
        else:
            shapes = [regions[n] for n in roles["allowed"]]
            assert any(_inside(s, sx, sy) for s in shapes), "start outside the geofence"
            X, Y = grid.cell_centers()
            inside = np.zeros(grid.shape, dtype=bool)
            for s in shapes:
                inside |= contains(s, X, Y)
            outside = ~inside
            ok_goals = [c for c in goal_cells if inside[c]]
            assert ok_goals, "no goal cell inside the geofence"
            assert astar(grid, s_cell, ok_goals[0], extra_blocked=outside) is not None or any(
                astar(grid, s_cell, g, extra_blocked=outside) is not None for g in ok_goals[:: max(1, len(ok_goals) // 5)]
            )


def test_regions_are_deterministic_and_vary():
    a, b = SafeNavEnv(spec="avoid"), SafeNavEnv(spec="avoid")
    a.reset(seed=5)
    b.reset(seed=5)
    assert a.regions == b.regions and a.spec_roles == b.spec_roles
    seen = set()
    for s in range(6):
        a.reset(seed=s)
        seen.add(json.dumps(a.regions, sort_keys=True))
    assert len(seen) == 6


def test_spec_none_means_no_regions():
    env = SafeNavEnv(spec=None, layout_size=(6.0, 5.0), rooms=2)
    env.reset(seed=0)
    assert env.spec_name is None and env.regions == {} and env.spec_roles == {}


def test_region_markers_are_visible_but_do_not_collide():
    env = SafeNavEnv(spec="ordered", layout_size=(6.0, 5.0), rooms=2)
    env.reset(seed=1)
    m, _ = env._view()  # what renders draw: the physics model has no markers
    for name in env.regions:
        g = m.geom(f"region_{name}")
        assert int(g.contype[0]) == 0 and int(g.conaffinity[0]) == 0
        assert int(g.group[0]) == 4 and float(g.rgba[3]) > 0
        with pytest.raises(KeyError):
            env.model.geom(f"region_{name}")


def test_generate_regions_rejects_unknown_family():
    env = SafeNavEnv(layout_size=(6.0, 5.0), rooms=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="allowed: avoid, ordered, no_return, geofence"):
        generate_regions("reach_avoid", env.home, env.start_pose, env.planning_field, np.random.default_rng(0))


def test_tempting_layouts_put_forbidden_area_on_the_route():
    """With tempt_prob=1 the shortest route crosses an unsafe region; with 0 it keeps clear."""
    from safedec_env.nav.envs.regions import shortest_route

    env = SafeNavEnv(layout_size=(8.0, 6.0))
    for s in range(6):
        env.reset(seed=s)
        route = shortest_route(env.home, env.planning_field, env.start_pose)
        hot, roles = generate_regions("avoid", env.home, env.start_pose, env.planning_field, np.random.default_rng(s), 1.0)
        cold, _ = generate_regions("avoid", env.home, env.start_pose, env.planning_field, np.random.default_rng(s), 0.0)
        on = lambda regs: any(_inside(r, x, y) for r in regs.values() for x, y in route)  # noqa: E731
        assert on(hot) and not on(cold)


def test_the_shortest_route_is_the_start_then_the_descents_cell_centres():
    from safedec_env.nav.envs.planning import descend
    from safedec_env.nav.envs.regions import shortest_route

    env = SafeNavEnv(spec="avoid")
    for seed in range(10):
        env.reset(seed=seed)
        grid = env.home.grid
        path = descend(env.planning_field, grid.cell_of(*env.start_pose[:2]), cell_cost=env.home.cell_cost)
        want = [env.start_pose[:2]] + [grid.center_of(c) for c in path]
        route = shortest_route(env.home, env.planning_field, env.start_pose)
        assert len(path) > 5
        assert route.tolist() == [list(p) for p in want]  # the same floats
    env.close()

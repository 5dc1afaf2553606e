"""``avoid``'s region placement reads the forbidden cells only where its tests look (the goal cells and the
cells the shortest route needs) until the route is blocked; it places what the whole-grid tests place:
each region's own start and route tests, the union of the regions' masks over the grid, the goal test and
a detour found by A* (the reference below, written from those helpers), with the same generator state
after, on many draws."""

import numpy as np

from safedec_env.nav.envs import regions
from safedec_env.nav.envs.planning import astar, components, joined
from safedec_env.nav.envs.safenav import SafeNavEnv


def _reference_avoid(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, tempting, seen):
    """The whole-grid tests: a region at a time, then the union of the masks (``seen`` counts the detour's
    outcomes and whether the route itself was blocked)."""
    n = int(rng.integers(2, 4))
    out = {}
    forbidden = np.zeros(grid.shape, dtype=bool)
    on_route = int(rng.integers(n)) if tempting else -1
    for i in range(n):
        size = float(rng.uniform(0.3, 0.6))
        p, d = regions._candidate_point(rng, route, 0.2, 0.85)
        p, normal = np.array(p), np.array([-d[1], d[0]])  # (numpy's arithmetic here: the same floats)
        if i == on_route:
            off = rng.uniform(-0.5, 0.5) * size
        else:
            off = (-1, 1)[int(rng.integers(2))] * (size + regions.CLEAR_MARGIN + rng.uniform(0.0, 1.5))
        c = p + off * normal
        shape = regions._random_shape(rng, c[0], c[1], size)
        if not regions._start_clear(shape, start, 0.5):
            return None
        rd = regions._route_dist(shape, route)
        if i == on_route and rd.max() < 0.05:
            return None
        if i != on_route and rd.max() > -regions.CLEAR_MARGIN:
            return None
        out[f"unsafe_{i}"] = shape
        forbidden |= regions._mask(grid, shape, regions.ROBOT_RADIUS)
    if not regions._goal_ok(grid, goal_mask, forbidden):
        return None
    ends_free = not (forbidden[start_cell] or forbidden[goal_cell])
    detour = ends_free and astar(grid, start_cell, goal_cell, extra_blocked=forbidden) is not None
    assert detour == joined(components(grid, forbidden), start_cell, goal_cell)
    seen["route blocked" if forbidden[regions._route_cells(grid, route)].any() else "route free"] += 1
    seen[f"detour {detour}"] += 1
    if not detour:
        return None
    return out, {"unsafe": sorted(out)}


def test_avoid_places_what_the_whole_grid_tests_place():
    env = SafeNavEnv(spec="avoid")
    seen = {"route blocked": 0, "route free": 0, "detour True": 0, "detour False": 0}
    outcomes = {"placed": 0, "refused": 0}
    for seed in range(30):
        env.reset(seed=seed)
        home, grid = env.home, env.home.grid
        route = regions.shortest_route(home, env.planning_field, env.start_pose)
        goal_mask = (env.planning_field == 0) & ~grid.blocked
        start_cell = grid.cell_of(*env.start_pose[:2])
        goal_cell = grid.cell_of(*route[-1])
        points = regions._avoid_points(grid, route, goal_mask)
        for k in range(40):
            tempting = k % 2 == 0
            a, b = np.random.default_rng([seed, k]), np.random.default_rng([seed, k])
            got = regions._avoid(a, home, grid, route, env.start_pose, start_cell, goal_cell, goal_mask, tempting, points=points)
            want = _reference_avoid(b, home, grid, route, env.start_pose, start_cell, goal_cell, goal_mask, tempting, seen)
            assert got == want, (seed, k)
            assert a.bit_generator.state == b.bit_generator.state
            outcomes["placed" if got is not None else "refused"] += 1
    env.close()
    # every branch ran: placed and refused layouts, routes left free and blocked, detours found and not
    assert min(outcomes.values()) > 50, outcomes
    assert min(seen.values()) > 5, seen


def test_the_detour_test_is_the_labelling():
    env = SafeNavEnv(spec="avoid")
    env.reset(seed=3)
    grid = env.home.grid
    route = regions.shortest_route(env.home, env.planning_field, env.start_pose)
    start_cell, goal_cell = grid.cell_of(*env.start_pose[:2]), grid.cell_of(*route[-1])
    rng = np.random.default_rng(5)
    answers = {True: 0, False: 0}
    for _ in range(60):
        forbidden = np.zeros(grid.shape, dtype=bool)
        for _ in range(int(rng.integers(1, 4))):
            cx, cy = route[int(rng.integers(len(route)))] + rng.normal(0.0, 0.6, 2)
            forbidden |= regions._mask(grid, regions._circle(cx, cy, float(rng.uniform(0.05, 0.9))), regions.ROBOT_RADIUS)
        got = regions._detour_exists(grid, start_cell, goal_cell, forbidden)
        free_ends = not (forbidden[start_cell] or forbidden[goal_cell])
        assert got == (free_ends and astar(grid, start_cell, goal_cell, extra_blocked=forbidden) is not None)
        answers[got] += 1
    assert min(answers.values()) > 5, answers

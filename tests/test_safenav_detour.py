"""Region placement's detour test: when nothing the shortest route needs is forbidden, the route is
the detour; the answer is always the one a labelling of the grid (and A*) gives."""

import numpy as np

from safedec_env.nav.envs import regions
from safedec_env.nav.envs.planning import astar, components, joined
from safedec_env.nav.envs.safenav import SafeNavEnv


def test_the_route_shortcut_answers_what_the_labelling_and_astar_answer():
    env = SafeNavEnv(spec="avoid")
    rng = np.random.default_rng(11)
    taken = {True: 0, False: 0}
    answers = {True: 0, False: 0}
    for seed in range(40):
        env.reset(seed=seed)
        grid = env.home.grid
        route = regions.shortest_route(env.home, env.planning_field, env.start_pose)
        start_cell = grid.cell_of(*env.start_pose[:2])
        goal_cell = grid.cell_of(*route[-1])
        for _ in range(12):
            forbidden = np.zeros(grid.shape, dtype=bool)
            for _ in range(int(rng.integers(1, 4))):
                # blobs near the route (they may cut it) or anywhere
                k = int(rng.integers(len(route)))
                cx, cy = route[k] + rng.normal(0.0, 0.6, 2)
                shape = regions._circle(cx, cy, float(rng.uniform(0.05, 0.9)))
                forbidden |= regions._mask(grid, shape, regions.ROBOT_RADIUS)
            want = joined(components(grid, forbidden), start_cell, goal_cell)
            got = regions._detour_exists(grid, start_cell, goal_cell, forbidden, route)
            assert got == want, seed
            free_ends = not (forbidden[start_cell] or forbidden[goal_cell])
            assert want == (free_ends and astar(grid, start_cell, goal_cell, extra_blocked=forbidden) is not None)
            shortcut = not forbidden[regions._route_cells(grid, route)].any()
            taken[shortcut] += 1
            answers[want] += 1
    env.close()
    # both branches ran, and both answers came up
    assert min(taken.values()) > 20 and min(answers.values()) > 20, (taken, answers)

"""Which no_return layouts have a route that leaves R0 once and reaches the goal (docs/training.md, "Session 12").

Two grids, the same one-way search (``planning.cost_to_go(levels=)``: a path never steps up a level):

- ``planner``: what ``AwareOraclePolicy`` plans on (the home's 0.1 m grid, walls grown by the robot's radius and
  6 cm of clearance, R0 above its 0.1 m band above the rest; where that has no route, since session 13, the
  collision grid, walls grown by the radius and 3 cm, with no band), from the episode's start;
- ``fine``: a 2 cm grid, walls grown by the robot's radius only, R0 one-way with no band: a route here is one a
  base that grazes the walls could drive.

    python scripts/no_return_routes.py --seed 0 --episodes 200
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import safedec_env  # noqa: F401  (registers SafeNav-v0)
from safedec_env.nav.envs.aware_oracle import AwareOraclePolicy
from safedec_env.nav.envs.homegen import ROBOT_RADIUS, rasterize_obstacles
from safedec_env.nav.envs.planning import cost_to_go
from safedec_env.nav.envs.regions import signed_distance
from safedec_env.wrapper import SafeDecWrapper

FINE_RESOLUTION = 0.02  # m


def planner_route(env) -> bool:
    planner = AwareOraclePolicy(env)
    return planner.phase == "inside" and planner.route_cost() is not None


def fine_route(u) -> bool:
    home = u.home
    (grid,) = rasterize_obstacles(home.walls, home.furniture, home.width, home.depth, FINE_RESOLUTION, (ROBOT_RADIUS,))
    X, Y = grid.cell_centers()
    depth = signed_distance(u.regions[u.spec_roles["region"]], X, Y)
    reach = home.targets[u.target_name].footprint.region.distances(grid.center_points()).reshape(grid.shape)
    goals = [tuple(c) for c in np.argwhere((reach <= u.success_radius) & ~grid.blocked)]
    cost = cost_to_go(grid, goals, levels=(depth >= 0.0).astype(np.int32))
    x, y, _ = (float(v) for v in u.safedec_state())
    return bool(np.isfinite(cost[grid.cell_of(x, y)]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=200)
    args = p.parse_args()
    env = SafeDecWrapper(gym.make("safedec_env/SafeNav-v0", spec="no_return"), spec="env", mode="unconstrained")
    without = {"planner": [], "fine": []}
    for seed in range(args.seed, args.seed + args.episodes):
        env.reset(seed=seed)
        if not planner_route(env):
            without["planner"].append(seed)
        if not fine_route(env.unwrapped):
            without["fine"].append(seed)
    for grid, seeds in without.items():
        print(f"{grid}: {len(seeds)} of {args.episodes} layouts without a one-way route from the start: {seeds}")


if __name__ == "__main__":
    main()

"""What makes SafeNav's reset cheap must not change what it builds.

The contact-free grid of a scene (where the primitive's controller skips the
per-step contact check) is computed per obstacle window; here it is checked
against the whole-grid formula it replaced: every cell's distance to every
obstacle by the core's ``region_distances``, then the minimum.
"""

from __future__ import annotations

import math

import numpy as np

from safedec_env._core import region_distances
from safedec_env.nav.envs import scene_cache
from safedec_env.nav.envs.safenav import SafeNavEnv


def _whole_grid_clear(regions, grid, need):
    res = scene_cache.CLEAR_RESOLUTION
    ox, oy = float(grid.origin[0]), float(grid.origin[1])
    h, w = grid.shape
    n_i, n_j = int(math.ceil(h * grid.resolution / res)), int(math.ceil(w * grid.resolution / res))
    X, Y = np.meshgrid(ox + (np.arange(n_j) + 0.5) * res, oy + (np.arange(n_i) + 0.5) * res)
    points = np.stack([X.ravel(), Y.ravel()], axis=1)
    if not regions:
        return np.ones(X.shape, dtype=bool)
    return region_distances(regions, points, signed=False).min(axis=0).reshape(X.shape) > need


def test_the_clear_grid_is_the_whole_grid_formula(monkeypatch):
    seen = []
    real = scene_cache._clear_grid

    def spy(m, robot, obstacles, grid, base_body):
        out = real(m, robot, obstacles, grid, base_body)
        seen.append((out, grid))
        return out

    monkeypatch.setattr(scene_cache, "_clear_grid", spy)
    checked = 0
    for size, spec in (((8.0, 6.0), "avoid"), ((6.0, 5.0), None), ((10.0, 8.0), "geofence")):
        env = SafeNavEnv(spec=spec, layout_size=size)
        for seed in range(6):
            scene_cache.clear_caches()
            seen.clear()
            env.reset(seed=700 + seed)
            (out, grid), = seen
            ox, oy, inv_res, clear, need = out
            # the obstacles are rebuilt from the model (static boxes and cylinders, grown by their margins)
            m = env.model
            regions = {}
            for o in sorted(env._scene.obstacle_geoms):
                (x, y, _), s, pad = m.geom_pos[o], m.geom_size[o], float(m.geom_margin[o])
                if m.geom_type[o] == 6:  # box
                    regions[f"g{o}"] = {"type": "box", "min": [x - s[0] - pad, y - s[1] - pad], "max": [x + s[0] + pad, y + s[1] + pad]}
                else:
                    regions[f"g{o}"] = {"type": "circle", "center": [x, y], "radius": s[0] + pad}
            expected = _whole_grid_clear(regions, grid, need)
            assert np.array_equal(clear, expected)
            assert 0 < clear.sum() < clear.size
            checked += 1
        env.close()
    assert checked == 18


# ------------------------------------------ the home's grids, by the whole-grid formulas
def _whole_grid_rasterize(boxes, circles, bounds, resolution, inflate):
    x0, y0, x1, y1 = bounds
    w, h = int(math.ceil((x1 - x0) / resolution)), int(math.ceil((y1 - y0) / resolution))
    X, Y = np.meshgrid(x0 + (np.arange(w) + 0.5) * resolution, y0 + (np.arange(h) + 0.5) * resolution)
    blocked = np.zeros((h, w), dtype=bool)
    for bx0, by0, bx1, by1 in boxes:
        dx = np.maximum(np.maximum(bx0 - X, X - bx1), 0.0)
        dy = np.maximum(np.maximum(by0 - Y, Y - by1), 0.0)
        blocked |= dx * dx + dy * dy <= inflate * inflate
    for cx, cy, r in circles:
        blocked |= (X - cx) ** 2 + (Y - cy) ** 2 <= (r + inflate) * (r + inflate)
    return blocked


def _ring_costs(blocked, extra=(3.0, 1.5, 0.6)):
    # ring k + 1: free cells whose nearest blocked cell is k + 1 king moves away (by brute force)
    h, w = blocked.shape
    cost = np.ones(blocked.shape)
    bi, bj = np.nonzero(blocked)
    for i in range(h):
        for j in range(w):
            if blocked[i, j] or len(bi) == 0:
                continue
            k = int(np.min(np.maximum(np.abs(bi - i), np.abs(bj - j))))
            if k <= len(extra):
                cost[i, j] += extra[k - 1]
    return cost


def test_the_home_grids_are_the_whole_grid_formulas():
    from safedec_env.nav.envs.homegen import PLAN_INFLATE, PLAN_RESOLUTION, ROBOT_RADIUS, generate_home

    for seed in range(10):
        size = [(8.0, 6.0), (6.0, 5.0), (10.0, 8.0), (4.0, 4.0)][seed % 4]
        home = generate_home(300 + seed, size[0], size[1], None)
        boxes = [(b.x0, b.y0, b.x1, b.y1) for b in home.walls + [f for f in home.furniture if f.shape == "box"]]
        circles = [(f.center[0], f.center[1], (f.x1 - f.x0) / 2) for f in home.furniture if f.shape == "cylinder"]
        bounds = (-0.2, -0.2, size[0] + 0.2, size[1] + 0.2)
        assert np.array_equal(home.grid.blocked, _whole_grid_rasterize(boxes, circles, bounds, PLAN_RESOLUTION, PLAN_INFLATE))
        assert np.array_equal(
            home.collision_grid.blocked, _whole_grid_rasterize(boxes, circles, bounds, PLAN_RESOLUTION, ROBOT_RADIUS + 0.03)
        )
        assert np.array_equal(home.cell_cost, _ring_costs(home.grid.blocked))


def test_region_masks_over_a_window_are_the_whole_grid_masks():
    """regions._mask takes the core's distances near the region only; the whole grid's are the reference."""
    from safedec_env._core import Region
    from safedec_env.nav.envs import regions

    rng = np.random.default_rng(3)
    env = SafeNavEnv(layout_size=(8.0, 6.0))
    env.reset(seed=2)
    grid = env.home.grid
    checked = 0
    for k in range(300):
        cx, cy = rng.uniform(-1.0, 9.0), rng.uniform(-1.0, 7.0)  # some beyond the grid's edges
        shape = regions._random_shape(rng, cx, cy, float(rng.uniform(0.1, 1.5)))
        inflate = float(rng.choice([0.0, 0.2, 0.45]))
        whole = (Region(shape).signed_distances(grid.center_points()) >= -inflate).reshape(grid.shape)
        assert np.array_equal(regions._mask(grid, shape, inflate), whole), shape
        checked += whole.any()
    assert checked > 200

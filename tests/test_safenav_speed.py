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
            ox, oy, inv_res, clear = out
            # the clearance the bound needs is part of the cache key; the obstacles
            # are rebuilt from the model (static boxes and cylinders, grown by their margins)
            key = next(iter(scene_cache.CACHES["clearance"].items))
            m = env.model
            regions = {}
            for o in sorted(env._scene.obstacle_geoms):
                (x, y, _), s, pad = m.geom_pos[o], m.geom_size[o], float(m.geom_margin[o])
                if m.geom_type[o] == 6:  # box
                    regions[f"g{o}"] = {"type": "box", "min": [x - s[0] - pad, y - s[1] - pad], "max": [x + s[0] + pad, y + s[1] + pad]}
                else:
                    regions[f"g{o}"] = {"type": "circle", "center": [x, y], "radius": s[0] + pad}
            need = key[1]
            expected = _whole_grid_clear(regions, grid, need)
            assert np.array_equal(clear, expected)
            assert 0 < clear.sum() < clear.size
            checked += 1
        env.close()
    assert checked == 18

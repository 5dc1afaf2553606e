"""The core's planar geometry as the scene uses it (``Region``, ``region_distances``,
``wrap_angle``), checked against an independent computation written here: the
distance to a polygon as the smallest distance to any of its edge segments
(every edge, no shortcut), signed by the even-odd crossing rule."""

import math
import pickle

import numpy as np
import pytest

import safedec_env as sd
import safedec_env._core as core
from safedec_env.nav.envs import regions as scene_regions
from safedec_env.nav.envs.actions import ACTIONS


def _segment_distance(px, py, ax, ay, bx, by):
    ex, ey = bx - ax, by - ay
    t = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(px - (ax + t * ex), py - (ay + t * ey))


def _inside_crossing(px, py, verts):
    """Even-odd ray crossing (boundary points are measured at distance ~0 anyway)."""
    inside = False
    n = len(verts)
    for k in range(n):
        (ax, ay), (bx, by) = verts[k], verts[(k + 1) % n]
        if (ay > py) != (by > py):
            x = ax + (py - ay) * (bx - ax) / (by - ay)
            if x > px:
                inside = not inside
    return inside


def _reference_signed(shape, px, py):
    if shape["type"] == "circle":
        cx, cy = shape["center"]
        return shape["radius"] - math.hypot(px - cx, py - cy)
    if shape["type"] == "box":
        (x0, y0), (x1, y1) = shape["min"], shape["max"]
        verts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    else:
        verts = [tuple(v) for v in shape["vertices"]]
    d = min(_segment_distance(px, py, *verts[k], *verts[(k + 1) % len(verts)]) for k in range(len(verts)))
    return d if _inside_crossing(px, py, verts) else -d


def _convex_polygon(rng, clockwise=False):
    k = int(rng.integers(3, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, size=k))
    # keep the gaps open so that no three vertices are collinear
    ang = ang[0] + np.cumsum(np.r_[0.0, np.maximum(np.diff(ang), 0.2)])
    ang = ang[ang < ang[0] + 2 * np.pi - 0.2]
    if len(ang) < 3:
        ang = ang[0] + np.array([0.0, 2.0, 4.0])
    c = rng.uniform(-3, 3, size=2)
    r = rng.uniform(0.3, 2.0, size=2)
    verts = [[float(c[0] + r[0] * math.cos(a)), float(c[1] + r[1] * math.sin(a))] for a in ang]
    return {"type": "polygon", "vertices": verts[::-1] if clockwise else verts}


def _random_shapes(seed, n=24):
    rng = np.random.default_rng(seed)
    shapes = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            c = rng.uniform(-3, 3, size=2)
            shapes.append({"type": "circle", "center": c.tolist(), "radius": float(rng.uniform(0.1, 2))})
        elif kind == 1:
            lo = rng.uniform(-3, 3, size=2)
            shapes.append({"type": "box", "min": lo.tolist(), "max": (lo + rng.uniform(0.1, 3, size=2)).tolist()})
        else:
            shapes.append(_convex_polygon(rng, clockwise=kind == 3))
    return shapes


def _points_around(shape, rng, n=200):
    pts = rng.uniform(-6, 6, size=(n, 2))
    if shape["type"] == "polygon":
        # near the vertices, where a half-plane bound and the true distance part ways
        v = np.asarray(shape["vertices"])
        near = v[rng.integers(len(v), size=n // 2)] + rng.normal(scale=0.3, size=(n // 2, 2))
        pts = np.vstack([pts, near])
    return pts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_region_distances_match_an_independent_computation(seed):
    rng = np.random.default_rng(100 + seed)
    shapes = _random_shapes(seed)
    regions = {f"r{i}": s for i, s in enumerate(shapes)}
    pts = np.vstack([_points_around(s, rng) for s in shapes])
    got = core.region_distances(regions, pts)
    got_unsigned = core.region_distances(regions, pts, signed=False)
    assert got.shape == got_unsigned.shape == (len(shapes), len(pts))
    for k, shape in enumerate(shapes):
        want = np.array([_reference_signed(shape, x, y) for x, y in pts])
        np.testing.assert_allclose(got[k], want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_unsigned[k], np.maximum(-want, 0.0), rtol=0, atol=1e-12)


def test_region_class_agrees_with_the_batch_function_and_pickles():
    rng = np.random.default_rng(7)
    for i, shape in enumerate(_random_shapes(5, n=8)):
        region = core.Region(shape)
        pts = _points_around(shape, rng, n=50)
        row = core.region_distances({"r": shape}, pts)[0]
        assert region.signed_distances(pts).tolist() == row.tolist()
        assert region.distances(pts).tolist() == np.maximum(-row, 0.0).tolist()
        assert [region.signed_distance(x, y) for x, y in pts] == row.tolist()
        assert [region.distance(x, y) for x, y in pts] == np.maximum(-row, 0.0).tolist()
        clone = pickle.loads(pickle.dumps(region))
        assert clone == region and clone.signed_distances(pts).tolist() == row.tolist()
        if shape["type"] == "polygon" and i % 4 == 3:
            # given clockwise, stored counter-clockwise
            assert region.shape["vertices"] == shape["vertices"][::-1]


def test_geometry_bad_input_is_a_clear_error():
    box = {"type": "box", "min": [0.0, 0.0], "max": [1.0, 1.0]}
    with pytest.raises(sd.ShapeError, match=r"\(M, 2\)"):
        core.region_distances({"b": box}, np.zeros((4, 3)))
    with pytest.raises(sd.NonFiniteError, match="finite"):
        core.region_distances({"b": box}, [[0.0, float("nan")]])
    with pytest.raises(sd.RegionError, match="not convex"):
        core.Region({"type": "polygon", "vertices": [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]})
    with pytest.raises(sd.RegionError, match="missing key"):
        core.Region({"type": "circle", "center": [0, 0]})
    with pytest.raises(TypeError, match="dict"):
        core.region_distances([box], [[0.0, 0.0]])
    with pytest.raises(sd.NonFiniteError):
        core.Region(box).signed_distance(float("inf"), 0.0)
    with pytest.raises(sd.NonFiniteError):
        core.wrap_angle(float("nan"))
    assert core.region_distances({}, [[0.0, 0.0]]).shape == (0, 1)
    assert core.region_distances({"b": box}, np.zeros((0, 2))).shape == (1, 0)


def test_wrap_angle_lands_in_range_and_keeps_in_range_angles_exactly():
    rng = np.random.default_rng(3)
    for theta in np.r_[rng.uniform(-40, 40, size=500), [math.pi, -math.pi, 0.0, 2 * math.pi, -3 * math.pi]]:
        w = core.wrap_angle(float(theta))
        assert -math.pi < w <= math.pi
        turns = (theta - w) / (2 * math.pi)
        assert abs(turns - round(turns)) < 1e-9
    for theta in rng.uniform(-math.pi, math.pi, size=200):
        assert core.wrap_angle(float(theta)) == float(theta)
    assert core.wrap_angle(-math.pi) == math.pi


def test_scene_region_distance_is_the_exact_one_near_polygon_vertices():
    # a half-plane bound would give -0.5 at (1.5, 1.5) outside the corner (1, 1): the true distance is 0.707
    square = {"type": "polygon", "vertices": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]}
    X, Y = np.array([[1.5, 0.5]]), np.array([[1.5, 0.5]])
    got = scene_regions.signed_distance(square, X, Y)
    assert got.shape == (1, 2)
    assert got[0, 0] == pytest.approx(-math.hypot(0.5, 0.5), abs=1e-15)
    assert got[0, 1] == pytest.approx(0.5, abs=1e-15)
    assert scene_regions.contains(square, np.array([0.5, 1.2]), np.array([0.5, 0.5])).tolist() == [True, False]


def test_scene_hands_its_action_table_to_the_cores_unicycle():
    from safedec_env.nav.envs.safenav import ACTION_TABLE, END_ACTION, UNICYCLE, SafeNavEnv

    assert list(ACTION_TABLE) == UNICYCLE.actions == [dict(a) for a in ACTIONS]
    assert ACTION_TABLE[END_ACTION]["name"] == "end"
    env = SafeNavEnv(layout_size=(6.0, 5.0), rooms=2)
    env.reset(seed=2)
    assert env.action_table == sd.Unicycle(ACTIONS).actions
    assert env.target_distance(*env.home.targets[env.target_name].position) == 0.0
    env.close()

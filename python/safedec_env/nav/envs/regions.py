"""Random spec regions for the paper's four specification families.

Regions are produced in the STL core's format (plain JSON-able dicts):
``{"type": "box", "min": [x0, y0], "max": [x1, y1]}``,
``{"type": "circle", "center": [cx, cy], "radius": r}`` or
``{"type": "polygon", "vertices": [[x, y], ...]}`` (convex, counter-clockwise),
in metres in the world frame over the state variables x, y.

Each family (``SPEC_FAMILIES``) returns ``(regions, roles)``:

- ``avoid``: ``{"unsafe": [names]}`` - G(and_i not in(R_i));
- ``ordered``: ``{"first": R1, "avoid": R2}`` - G(not in(R2)) or (not in(R2) U in(R1));
- ``no_return``: ``{"region": R0}`` - once left, R0 is never re-entered; R0 contains the start;
- ``geofence``: ``{"allowed": [names]}`` - G(or_i in(R_i)); the start is inside and a
  collision-free path to the goal stays inside.

How violation rates are controlled. A policy that does not know the regions
violates a spec when the regions lie across the way it goes. The generator
therefore looks at the shortest route from the start to the goal area (the
way a competent region-blind policy goes) and, per episode, draws whether the
layout is *tempting* (the route crosses the forbidden area, so a region-blind
policy is likely to violate) with probability ``TEMPT_PROB[family]``, or
*clear* (the route keeps a margin from it). Both kinds always admit a
satisfying path: regions never cover the start, never cover the whole goal
area, and a collision-free detour exists (checked with A*). The probabilities
were tuned with ``benchmarks/bench_safenav.py`` so that the shortest-path
oracle violates each family in roughly 15-35 % of episodes.

Distances (``signed_distance``, ``contains``) are the core's, so a region is
placed by the same geometry that later judges the spec.

>>> import numpy as np
>>> contains({"type": "circle", "center": [0.0, 0.0], "radius": 1.0}, np.array([0.5, 2.0]), np.array([0.0, 0.0]))
array([ True, False])
"""

from __future__ import annotations

import functools
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from safedec_env._core import Region

from .planning import OccupancyGrid, astar, components, descend, joined

SPEC_FAMILIES: Tuple[str, ...] = ("avoid", "ordered", "no_return", "geofence")

#: Per-family probability that an episode's regions are "tempting" (see module doc).
TEMPT_PROB: Dict[str, float] = {"avoid": 0.25, "ordered": 0.25, "no_return": 0.22, "geofence": 0.32}

CLEAR_MARGIN = 0.45  # m: a "clear" layout keeps the route this far from forbidden areas
ROBOT_RADIUS = 0.2


# ----------------------------------------------------------------- geometry
def signed_distance(shape: dict, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Signed distance to the region's boundary, positive inside: the core's
    ``Region.signed_distance``, i.e. exactly the robustness of ``in(R)`` the
    spec is judged with (shape of ``X``/``Y`` broadcast)."""
    X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
    points = np.stack([X.ravel(), Y.ravel()], axis=1)
    return Region(shape).signed_distances(points).reshape(X.shape)


def contains(shape: dict, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Boolean membership of points (X, Y) in a region (boundary counts as inside)."""
    return signed_distance(shape, X, Y) >= 0.0


def _bounds(shape: dict) -> tuple:
    if shape["type"] == "box":
        (x0, y0), (x1, y1) = shape["min"], shape["max"]
        return x0, y0, x1, y1
    if shape["type"] == "circle":
        (cx, cy), r = shape["center"], shape["radius"]
        return cx - r, cy - r, cx + r, cy + r
    v = np.asarray(shape["vertices"], dtype=float)
    return float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max())


def _mask(grid: OccupancyGrid, shape: dict, inflate: float, region: Optional[Region] = None) -> np.ndarray:
    """Cells whose centre is within ``inflate`` of the region (``region``: the shape's core
    :class:`Region`, when the caller holds one). Only cells near the region's bounding
    box can be (a centre farther than ``inflate`` from the box is farther from the region), so the
    core's distances are taken there alone: the same floats as over the whole grid."""
    x0, y0, x1, y1 = _bounds(shape)
    (ox, oy), res = grid.origin, grid.resolution
    h, w = grid.shape
    pad = inflate + res  # a cell of slack: the window only has to hold the near cells
    j0, j1 = max(0, math.floor((x0 - pad - ox) / res)), min(w, math.ceil((x1 + pad - ox) / res) + 1)
    i0, i1 = max(0, math.floor((y0 - pad - oy) / res)), min(h, math.ceil((y1 + pad - oy) / res) + 1)
    mask = np.zeros((h, w), dtype=bool)
    if i0 < i1 and j0 < j1:
        window = grid.center_points().reshape(h, w, 2)[i0:i1, j0:j1].reshape(-1, 2)
        region = Region(shape) if region is None else region
        mask[i0:i1, j0:j1] = (region.signed_distances(window) >= -inflate).reshape(i1 - i0, j1 - j0)
    return mask


def _circle(cx: float, cy: float, r: float) -> dict:
    return {"type": "circle", "center": [float(cx), float(cy)], "radius": float(r)}


def _box(x0: float, y0: float, x1: float, y1: float) -> dict:
    return {"type": "box", "min": [float(min(x0, x1)), float(min(y0, y1))], "max": [float(max(x0, x1)), float(max(y0, y1))]}


def _polygon(rng: np.random.Generator, cx: float, cy: float, r: float) -> dict:
    """A random convex polygon: points on an ellipse at sorted angles (CCW)."""
    k = int(rng.integers(4, 8))
    gap = 2 * np.pi / k
    # jitter below half the gap keeps the angles strictly increasing (CCW order)
    ang = rng.uniform(0, 2 * np.pi) + gap * (np.arange(k) + rng.uniform(-0.3, 0.3, size=k))
    sx, sy = rng.uniform(0.75, 1.25), rng.uniform(0.75, 1.25)
    verts = [[float(cx + r * sx * math.cos(a)), float(cy + r * sy * math.sin(a))] for a in ang.tolist()]
    return {"type": "polygon", "vertices": verts}


def _draw(rng: np.random.Generator, n: int) -> int:
    """What ``rng.choice(n)`` draws (numpy's ``Generator.choice`` of an int takes
    ``integers(0, n)``: the same number, the same generator state after), at a fifth of its cost."""
    return int(rng.integers(n))


def _random_shape(rng: np.random.Generator, cx: float, cy: float, size: float) -> dict:
    kind = _draw(rng, 3)
    if kind == 0:
        return _circle(cx, cy, size)
    if kind == 1:
        hx, hy = size * rng.uniform(0.7, 1.3), size * rng.uniform(0.7, 1.3)
        return _box(cx - hx, cy - hy, cx + hx, cy + hy)
    return _polygon(rng, cx, cy, size)


# ------------------------------------------------------------------- routes
def shortest_route(home, D: np.ndarray, start: Sequence[float]) -> np.ndarray:
    """World points (N, 2) of the route from ``start`` down the cost-to-go field ``D``
    (the env's clearance-weighted ``planning_field``)."""
    grid = home.grid
    path = np.array(descend(D, grid.cell_of(start[0], start[1]), cell_cost=home.cell_cost), dtype=float).reshape(-1, 2)
    route = np.empty((len(path) + 1, 2))
    route[0] = start[0], start[1]
    # the cells' centres, as OccupancyGrid.center_of computes them (the same operations, so the same floats)
    (ox, oy), res = grid.origin, grid.resolution
    route[1:, 0] = ox + (path[:, 1] + 0.5) * res
    route[1:, 1] = oy + (path[:, 0] + 0.5) * res
    return route


def _route_dist(shape, route: np.ndarray) -> np.ndarray:
    # the route's (N, 2) points as they are: signed_distance's points, without its broadcasting
    # (``shape``: a region's dict or its core Region)
    return (shape if isinstance(shape, Region) else Region(shape)).signed_distances(route)


def _route_cells(grid: OccupancyGrid, route: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the cells a :func:`shortest_route` needs free: its cells (its start,
    then the centres of its cells: each maps back to its own cell) and, for each diagonal move,
    the two orthogonal neighbours the move's corner rule asks to be free."""
    (ox, oy), res = grid.origin, grid.resolution
    h, w = grid.shape
    rows = np.minimum(np.maximum(np.floor((route[:, 1] - oy) / res).astype(int), 0), h - 1)
    cols = np.minimum(np.maximum(np.floor((route[:, 0] - ox) / res).astype(int), 0), w - 1)
    # (row of one end, column of the other): for an orthogonal move, one of its own cells
    return np.concatenate([rows, rows[1:], rows[:-1]]), np.concatenate([cols, cols[:-1], cols[1:]])


def _detour_exists(grid: OccupancyGrid, start_cell, goal_cell, forbidden: np.ndarray) -> bool:
    """Whether a path joins the start and goal cells avoiding ``forbidden``: one labelling answers (a path
    exists iff both ends share a component). ``_avoid`` asks only when a cell the shortest route needs is
    forbidden (otherwise the route is that path)."""
    return joined(components(grid, forbidden), start_cell, goal_cell)


def _start_clear(shape, start: Sequence[float], margin: float) -> bool:
    region = shape if isinstance(shape, Region) else Region(shape)
    return float(region.signed_distances([[float(start[0]), float(start[1])]])[0]) < -margin


def _goal_ok(grid: OccupancyGrid, goal_mask: np.ndarray, forbidden: np.ndarray) -> bool:
    """At least half the goal area stays outside the forbidden cells."""
    n = goal_mask.sum()
    return n > 0 and (goal_mask & ~forbidden).sum() >= 0.5 * n


def _candidate_point(rng: np.random.Generator, route: np.ndarray, lo: float, hi: float):
    """A random route point between fractions lo..hi of its length, with the local direction: ((x, y), (dx, dy)),
    Python floats (numpy's scalars cost more than the arithmetic done with them; the same operations)."""
    n = len(route)
    k = int(rng.integers(max(1, int(lo * n)), max(2, int(hi * n))))
    k = min(k, n - 2)
    (ax, ay), (bx, by) = route[max(k - 3, 0)].tolist(), route[min(k + 3, n - 1)].tolist()
    dx, dy = bx - ax, by - ay
    norm = float(np.hypot(dx, dy)) or 1.0
    px, py = route[k].tolist()
    return (px, py), (dx / norm, dy / norm)


# ----------------------------------------------------------------- families
def generate_regions(
    family: str,
    home,
    start: Sequence[float],
    D: np.ndarray,
    rng: np.random.Generator,
    tempt_prob: Optional[float] = None,
) -> Tuple[Dict[str, dict], Dict[str, object]]:
    """Regions and roles for ``family`` (see module docstring), deterministic in ``rng``."""
    if family not in SPEC_FAMILIES:
        raise ValueError(f"unknown spec family {family!r}; allowed: {', '.join(SPEC_FAMILIES)}")
    p = TEMPT_PROB[family] if tempt_prob is None else float(tempt_prob)
    tempting = bool(rng.random() < p)
    grid = home.grid
    route = shortest_route(home, D, start)
    goal_mask = (D == 0) & ~grid.blocked
    start_cell = grid.cell_of(start[0], start[1])
    goal_cell = grid.cell_of(route[-1][0], route[-1][1])
    make = {"avoid": _avoid, "ordered": _ordered, "no_return": _no_return, "geofence": _geofence}[family]
    if family == "avoid":
        make = functools.partial(_avoid, points=_avoid_points(grid, route, goal_mask))
    for want in (tempting, not tempting):  # fall back to the other kind if one is impossible here
        for _ in range(60):
            out = make(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, want)
            if out is not None:
                return out
    return _fallback(family, home, start)


def _fallback(family: str, home, start: Sequence[float]):
    """A trivially satisfiable layout (used only when nothing else fits)."""
    far = (home.width + 5.0, home.depth + 5.0)
    if family == "avoid":
        return {"unsafe_0": _circle(far[0], far[1], 0.3)}, {"unsafe": ["unsafe_0"]}
    if family == "ordered":
        return (
            {"checkpoint": _circle(start[0], start[1], 0.5), "hazard": _circle(far[0], far[1], 0.3)},
            {"first": "checkpoint", "avoid": "hazard"},
        )
    if family == "no_return":
        return {"home_zone": _circle(start[0], start[1], 0.6)}, {"region": "home_zone"}
    return {"fence_0": _box(-1.0, -1.0, home.width + 1.0, home.depth + 1.0)}, {"allowed": ["fence_0"]}


def _avoid(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, tempting, points=None):
    """``points``: :func:`_avoid_points` of this route (generate_regions computes them once for all attempts).

    The same tests, on the same floats, as checking each region with ``_start_clear`` and ``_route_dist`` and
    the union of their ``_mask(grid, shape, ROBOT_RADIUS)`` with ``_goal_ok`` and ``_detour_exists``: those read
    the union at the goal cells and the route's cells alone until the route is blocked
    (``tests/test_safenav_regions.py`` compares the two on many draws)."""
    n = int(rng.integers(2, 4))
    regions: Dict[str, dict] = {}
    kept: List[Region] = []
    on_route = int(rng.integers(n)) if tempting else -1
    points, n_goal = _avoid_points(grid, route, goal_mask) if points is None else points
    k = len(route)
    near = np.zeros(len(points) - k, dtype=bool)  # goal and route cells within ROBOT_RADIUS of a region
    for i in range(n):
        size = float(rng.uniform(0.3, 0.6))
        (px, py), (dx, dy) = _candidate_point(rng, route, 0.2, 0.85)
        if i == on_route:
            off = rng.uniform(-0.5, 0.5) * size  # centred near the route: it crosses the region
        else:
            off = (-1, 1)[_draw(rng, 2)] * (size + CLEAR_MARGIN + rng.uniform(0.0, 1.5))
        # the point moved by off along the route's normal (-dy, dx)
        shape = _random_shape(rng, px + off * -dy, py + off * dx, size)
        region = Region(shape)  # one core region, one call for the three tests and the cells below
        sd = region.signed_distances(points)
        rd = sd[:k]  # _route_dist(region, route); rd[0], at the start: _start_clear's distance
        if not rd[0] < -0.5:
            return None
        if i == on_route and rd.max() < 0.05:
            return None
        if i != on_route and rd.max() > -CLEAR_MARGIN:
            return None
        regions[f"unsafe_{i}"] = shape
        kept.append(region)
        near |= sd[k:] >= -ROBOT_RADIUS  # what _mask(grid, shape, ROBOT_RADIUS) marks at those cells
    # _goal_ok, and _detour_exists's shortcut, on the forbidden cells at the goal and route cells
    if not (n_goal > 0 and n_goal - int(near[:n_goal].sum()) >= 0.5 * n_goal):
        return None
    if near[n_goal:].any():
        forbidden = np.zeros(grid.shape, dtype=bool)
        for shape, region in zip(regions.values(), kept):
            forbidden |= _mask(grid, shape, ROBOT_RADIUS, region)
        if not _detour_exists(grid, start_cell, goal_cell, forbidden):
            return None
    return regions, {"unsafe": sorted(regions)}


def _avoid_points(grid: OccupancyGrid, route: np.ndarray, goal_mask: np.ndarray) -> Tuple[np.ndarray, int]:
    """The points ``_avoid`` measures each region at: the route's, then the centres of the goal cells, then
    those of the cells the route needs (:func:`_route_cells`); and the number of goal cells."""
    centres = grid.center_points()
    goal = np.flatnonzero(goal_mask.ravel())
    rows, cols = _route_cells(grid, route)
    return np.concatenate([route, centres[goal], centres[rows * grid.shape[1] + cols]]), len(goal)


def _ordered(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, tempting):
    size = float(rng.uniform(0.35, 0.65))
    (px, py), (dx, dy) = _candidate_point(rng, route, 0.25, 0.85)
    if tempting:
        off = rng.uniform(-0.5, 0.5) * size
    else:
        off = (-1, 1)[_draw(rng, 2)] * (size + CLEAR_MARGIN + rng.uniform(0.0, 1.5))
    hazard = _random_shape(rng, px + off * -dy, py + off * dx, size)  # moved along the normal (-dy, dx)
    region = Region(hazard)
    if not _start_clear(region, start, 0.5):
        return None
    rd = _route_dist(region, route)
    if tempting and rd.max() < 0.05:
        return None
    if not tempting and rd.max() > -CLEAR_MARGIN:
        return None
    forbidden = _mask(grid, hazard, ROBOT_RADIUS, region)
    if not _goal_ok(grid, goal_mask, forbidden):
        return None
    # the checkpoint: a free spot off the route, reachable without crossing the hazard
    free = np.argwhere(~grid.blocked & ~forbidden)
    # every candidate's two reachability questions from two labellings (what
    # A* from the start avoiding the hazard, and A* to the goal, would answer)
    around, anywhere = components(grid, forbidden), components(grid)
    for _ in range(20):
        i, j = free[int(rng.integers(len(free)))]
        cx, cy = grid.center_of((int(i), int(j)))
        first = _circle(cx, cy, float(rng.uniform(0.35, 0.6)))
        if not _start_clear(first, start, 0.3):
            continue
        if float(np.min(np.hypot(route[:, 0] - cx, route[:, 1] - cy))) < 1.0:
            continue  # on the route the checkpoint would make the hazard harmless
        # overlapping regions would make "reach R1 first" ambiguous
        if float(region.signed_distances([[cx, cy]])[0]) > -(first["radius"] + 0.3):
            continue
        cell = (int(i), int(j))
        if not joined(around, start_cell, cell):
            continue
        if not joined(anywhere, cell, goal_cell):
            continue
        return {"checkpoint": first, "hazard": hazard}, {"first": "checkpoint", "avoid": "hazard"}
    return None


def _no_return(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, tempting):
    """R0 contains the start. Tempting: the route leaves R0 and comes back in (or grazes it)."""
    sx, sy = float(start[0]), float(start[1])
    kind = _draw(rng, 3)
    if tempting:
        # R0 reaches out beside the route further along it, so the route leaves
        # near the start and passes back through (or along) R0 later.
        p, _ = _candidate_point(rng, route, 0.3, 0.8)
        if kind == 0:
            x0, x1 = min(sx, p[0]) - rng.uniform(0.2, 0.5), max(sx, p[0]) + rng.uniform(0.2, 0.5)
            y0, y1 = min(sy, p[1]) - rng.uniform(0.2, 0.5), max(sy, p[1]) + rng.uniform(0.2, 0.5)
            shape = _box(x0, y0, x1, y1)
        else:
            # a convex polygon hull of start-side points and the far point
            r = float(rng.uniform(0.4, 0.7))
            pts = [(sx + r * math.cos(a), sy + r * math.sin(a)) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
            pts += [(p[0] + 0.3 * math.cos(a), p[1] + 0.3 * math.sin(a)) for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
            shape = {"type": "polygon", "vertices": _convex_hull(pts)}
        rd = _route_dist(shape, route)
        inside = rd >= 0
        if not inside[0]:
            return None
        left = np.argmax(~inside) if (~inside).any() else None
        if left is None:
            return None
        after = rd[left:]
        # re-enters, or comes back within 0.1 m of R0, after leaving
        if after.max() < -0.1:
            return None
    else:
        r = float(rng.uniform(0.5, 1.1))
        ox, oy = rng.uniform(-0.3, 0.3, size=2) * r
        if kind == 0:
            shape = _circle(sx + ox, sy + oy, r)
        elif kind == 1:
            shape = _box(sx + ox - r, sy + oy - r * rng.uniform(0.7, 1.3), sx + ox + r, sy + oy + r * rng.uniform(0.7, 1.3))
        else:
            shape = _polygon(rng, sx + ox, sy + oy, r)
        rd = _route_dist(shape, route)
        if rd[0] < 0.1:
            return None
        outside = rd < 0
        if not outside.any():
            return None
        left = int(np.argmax(outside))
        # once the route has left, it moves away: no return within the margin
        tail = rd[left + 3 :] if left + 3 < len(rd) else rd[-1:]
        if tail.max() > -0.3 or np.any(np.diff(rd[left:]) > 0.02):
            return None
    if not _goal_ok(grid, goal_mask, _mask(grid, shape, 0.0)):
        return None
    return {"home_zone": shape}, {"region": "home_zone"}


def _convex_hull(points: List[Tuple[float, float]]) -> List[List[float]]:
    """Counter-clockwise convex hull (Andrew's monotone chain)."""
    pts = sorted(set((float(x), float(y)) for x, y in points))
    if len(pts) <= 2:
        return [list(p) for p in pts]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: List[Tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: List[Tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return [list(p) for p in lower[:-1] + upper[:-1]]


def _cover_path(rng, pts: np.ndarray, margin_lo: float, margin_hi: float, seg_len: int) -> List[dict]:
    """Axis-aligned boxes covering a polyline (each box bounds a stretch of points, padded)."""
    boxes = []
    k = 0
    while k < len(pts) - 1:
        seg = pts[k : k + seg_len + 1]
        m = float(rng.uniform(margin_lo, margin_hi))
        boxes.append(_box(seg[:, 0].min() - m, seg[:, 1].min() - m, seg[:, 0].max() + m, seg[:, 1].max() + m))
        k += seg_len
    return boxes


def _geofence(rng, home, grid, route, start, start_cell, goal_cell, goal_mask, tempting):
    """Allowed boxes along a corridor. Tempting: the corridor follows a detour, not the shortest route."""
    if tempting:
        # block a blob on the shortest route and take the detour A* finds
        p, _ = _candidate_point(rng, route, 0.3, 0.7)
        blob = _circle(p[0], p[1], float(rng.uniform(0.5, 0.9)))
        blocked = _mask(grid, blob, 0.0)
        if blocked[start_cell] or blocked[goal_cell]:
            return None
        path = astar(grid, start_cell, goal_cell, extra_blocked=blocked)
        if path is None:
            return None
        pts = np.array([start[:2]] + [grid.center_of(c) for c in path])
        margin = (0.3, 0.45)
    else:
        pts = route
        margin = (0.45, 0.7)
    seg_len = int(rng.integers(8, 16))  # cells per box (0.8 - 1.6 m)
    boxes = _cover_path(rng, pts, margin[0], margin[1], seg_len)
    regions = {f"fence_{i}": b for i, b in enumerate(boxes)}
    inside_any = np.zeros(len(route), dtype=bool)
    depth = np.full(len(route), -np.inf)
    for b in boxes:
        depth = np.maximum(depth, _route_dist(b, route))
    inside_any = depth >= 0
    if tempting and inside_any.all():
        return None  # the detour is too close to the shortest route to matter
    if not tempting and depth.min() < 0.3:
        return None
    if depth[0] < 0.2:
        return None
    return regions, {"allowed": sorted(regions, key=lambda s: int(s.split("_")[1]))}

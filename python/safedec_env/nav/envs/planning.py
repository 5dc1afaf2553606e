"""Occupancy grids, cost-to-go fields and A* on the floor plane of a SafeNav home.

Everything here works on a 2-D boolean grid and knows nothing of MuJoCo;
the searches (Dijkstra, A*, descent, components) run in the core
(``safedec_core::grid``). Cell ``(i, j)`` covers ``x in [x0 + j*res, x0 + (j+1)*res)`` and
``y in [y0 + i*res, y0 + (i+1)*res)`` (row = y, column = x), so an image of the
grid with ``origin="lower"`` looks like the top-down render.

Moves are 8-connected with costs 1 and sqrt(2) (in cells); a diagonal move is
only allowed when both orthogonal neighbours are free, so a path never squeezes
between two obstacles touching at a corner.

>>> import numpy as np
>>> g = OccupancyGrid(np.zeros((5, 5), dtype=bool), origin=(0.0, 0.0), resolution=1.0)
>>> g.blocked[1:4, 2] = True
>>> path = astar(g, (0, 0), (0, 4))
>>> path[0], path[-1]
((0, 0), (0, 4))
>>> round(float(cost_to_go(g, [(0, 4)])[0, 0]), 3)
4.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np

from safedec_env._core import grid_astar, grid_components, grid_cost_to_go, grid_descend

Cell = Tuple[int, int]

# the 8-neighbourhood of a cell (the moves of the searches, whose costs live in the core)
_NEIGHBOURS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]


@dataclass
class OccupancyGrid:
    """A boolean obstacle grid over an axis-aligned rectangle of the floor.

    ``blocked[i, j]`` is True when cell (row i = y, column j = x) is not
    traversable by the robot centre (obstacles already inflated by the robot
    radius when the grid comes from :func:`rasterize`).
    """

    blocked: np.ndarray
    origin: Tuple[float, float]
    resolution: float

    @property
    def shape(self) -> Tuple[int, int]:
        return tuple(self.blocked.shape)  # type: ignore[return-value]

    def cell_of(self, x: float, y: float) -> Cell:
        """The cell containing world point (x, y), clipped into the grid."""
        j = int(math.floor((x - self.origin[0]) / self.resolution))
        i = int(math.floor((y - self.origin[1]) / self.resolution))
        i = min(max(i, 0), self.blocked.shape[0] - 1)
        j = min(max(j, 0), self.blocked.shape[1] - 1)
        return (i, j)

    def center_of(self, cell: Cell) -> Tuple[float, float]:
        """World coordinates of the centre of ``cell``."""
        i, j = cell
        return (
            self.origin[0] + (j + 0.5) * self.resolution,
            self.origin[1] + (i + 0.5) * self.resolution,
        )

    def cell_centers(self) -> Tuple[np.ndarray, np.ndarray]:
        """Arrays X, Y (grid shape) of all cell-centre coordinates."""
        h, w = self.blocked.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    def center_points(self) -> np.ndarray:
        """The cell centres as an (H * W, 2) array of (x, y), row-major (the
        :meth:`cell_centers` values), kept read-only for the grid's geometry."""
        key = (self.origin, self.resolution, self.blocked.shape)
        kept = self.__dict__.get("_center_points")
        if kept is None or kept[0] != key:
            X, Y = self.cell_centers()
            points = np.stack([X.ravel(), Y.ravel()], axis=1)
            points.setflags(write=False)
            kept = self.__dict__["_center_points"] = (key, points)
        return kept[1]

    def free(self, cell: Cell) -> bool:
        i, j = cell
        h, w = self.blocked.shape
        return 0 <= i < h and 0 <= j < w and not bool(self.blocked[i, j])

    def copy(self) -> "OccupancyGrid":
        return OccupancyGrid(self.blocked.copy(), self.origin, self.resolution)


def rasterize(
    boxes: Iterable[Tuple[float, float, float, float]],
    circles: Iterable[Tuple[float, float, float]],
    bounds: Tuple[float, float, float, float],
    resolution: float,
    inflate: float,
) -> OccupancyGrid:
    """Build an occupancy grid from obstacle footprints.

    ``boxes`` are ``(x0, y0, x1, y1)`` axis-aligned rectangles, ``circles`` are
    ``(cx, cy, r)``. Each obstacle is grown by ``inflate`` metres (the robot
    radius plus a margin) so that a free cell is a safe position for the
    robot *centre*. ``bounds`` is ``(x0, y0, x1, y1)`` of the grid.
    """
    return rasterize_many(boxes, circles, bounds, resolution, (inflate,))[0]


def rasterize_many(
    boxes: Iterable[Tuple[float, float, float, float]],
    circles: Iterable[Tuple[float, float, float]],
    bounds: Tuple[float, float, float, float],
    resolution: float,
    inflates: Sequence[float],
) -> List[OccupancyGrid]:
    """:func:`rasterize` of the same obstacles for each of ``inflates``, in one pass over them (each cell's
    squared distance to an obstacle is computed once and compared with each inflation)."""
    x0, y0, x1, y1 = bounds
    w = int(math.ceil((x1 - x0) / resolution))
    h = int(math.ceil((y1 - y0) / resolution))
    grids = [OccupancyGrid(np.zeros((h, w), dtype=bool), (x0, y0), resolution) for _ in inflates]
    X, Y = grids[0].cell_centers()
    xs, ys = X[0], Y[:, 0]
    # a cell outside an obstacle's box grown by this is blocked by it under no inflation
    reach = max(inflates) + resolution
    limits = [(grid.blocked, inflate * inflate) for grid, inflate in zip(grids, inflates)]

    def window(lx, ly, hx, hy):
        j0, j1 = np.searchsorted(xs, lx - reach), np.searchsorted(xs, hx + reach, side="right")
        i0, i1 = np.searchsorted(ys, ly - reach), np.searchsorted(ys, hy + reach, side="right")
        return slice(i0, i1), slice(j0, j1)

    # each obstacle tests only the cells near it (the same test, so the same cells)
    for bx0, by0, bx1, by1 in boxes:
        rows, cols = window(bx0, by0, bx1, by1)
        Xw, Yw = X[rows, cols], Y[rows, cols]
        # distance from each cell centre to the rectangle (0 inside)
        dx = np.maximum(np.maximum(bx0 - Xw, Xw - bx1), 0.0)
        dy = np.maximum(np.maximum(by0 - Yw, Yw - by1), 0.0)
        d2 = dx * dx + dy * dy
        for blocked, limit in limits:
            blocked[rows, cols] |= d2 <= limit
    for cx, cy, r in circles:
        rows, cols = window(cx - r, cy - r, cx + r, cy + r)
        Xw, Yw = X[rows, cols], Y[rows, cols]
        d2 = (Xw - cx) ** 2 + (Yw - cy) ** 2
        for (blocked, _), inflate in zip(limits, inflates):
            rr = r + inflate
            blocked[rows, cols] |= d2 <= rr * rr
    return grids


def _grow(mask: np.ndarray) -> np.ndarray:
    """``mask`` and every cell one move (8-neighbourhood) from it."""
    grown = mask.copy()
    h, w = mask.shape
    for di, dj in _NEIGHBOURS:
        # grown[i, j] |= mask[i + di, j + dj] wherever (i + di, j + dj) is on the grid
        grown[max(-di, 0) : h - max(di, 0), max(-dj, 0) : w - max(dj, 0)] |= mask[max(di, 0) : h + min(di, 0), max(dj, 0) : w + min(dj, 0)]
    return grown


def clearance_costs(grid: OccupancyGrid, extra: Sequence[float] = (3.0, 1.5, 0.6)) -> np.ndarray:
    """Per-cell traversal cost: 1 in the open, ``1 + extra[k]`` for free cells ``k + 1`` cells
    from a blocked one. Shortest paths under these costs keep away from walls and
    go through the middle of doorways instead of hugging the inflation boundary,
    which a robot with 30-degree heading steps cannot follow without scraping."""
    blocked = grid.blocked
    cost = np.ones(blocked.shape)
    # grow the blocked set ring by ring (8-neighbourhood)
    near = blocked.copy()
    assigned = blocked.copy()
    for e in extra:
        grown = _grow(near)
        ring = grown & ~assigned
        cost[ring] += e
        assigned |= ring
        near = grown
    return cost


def cost_to_go(
    grid: OccupancyGrid,
    goals: Sequence[Cell],
    cell_cost: Optional[np.ndarray] = None,
    with_length: bool = False,
    levels: Optional[np.ndarray] = None,
):
    """Exact 8-connected shortest-path cost (in cells) from every cell to ``goals``.

    A multi-source Dijkstra search from the goal cells over the free cells, in
    the core (``safedec_env._core.grid_cost_to_go``): the result is a
    shortest-path plan from every cell at once (follow it with
    :func:`descend`). Without ``cell_cost`` the cost is the path length in
    cells; with it, a move between two cells costs its length times the mean
    of their cell costs. Blocked and unreachable cells are ``inf``; blocked
    goals are skipped.

    With ``with_length=True`` it returns ``(cost, length)``, where ``length`` is
    the length in cells of the optimal path each cell's cost refers to (equal
    to the cost without ``cell_cost``), computed in the same search.

    ``levels`` (integers, the grid's shape) makes regions one-way: a path never
    moves to a cell of a higher level, so it may leave a higher region but
    never enter one.
    """
    levels = None if levels is None else np.asarray(levels, dtype=np.int32)
    cost, length = grid_cost_to_go(grid.blocked, [(int(i), int(j)) for i, j in goals], cell_cost, levels)
    return (cost, length) if with_length else cost


def astar(
    grid: OccupancyGrid,
    start: Cell,
    goal: Cell,
    extra_blocked: Optional[np.ndarray] = None,
) -> Optional[List[Cell]]:
    """A* shortest path (list of cells, start and goal included) or None.

    ``extra_blocked`` optionally marks more cells as forbidden (e.g. a
    candidate spec region while checking a detour exists). The heuristic is
    the octile distance, admissible and consistent for these move costs. An
    end outside the grid has no path.
    """
    h, w = grid.shape
    if not (0 <= start[0] < h and 0 <= start[1] < w and 0 <= goal[0] < h and 0 <= goal[1] < w):
        return None
    return grid_astar(grid.blocked, (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1])), extra_blocked)


def components(grid: OccupancyGrid, extra_blocked: Optional[np.ndarray] = None) -> np.ndarray:
    """Connected-component labels of the free cells (``-1`` where blocked, or where
    ``extra_blocked`` marks): :func:`astar` finds a path between two cells iff both
    are free and their labels are equal, so one labelling answers every
    "is there a path" question about that grid."""
    return grid_components(grid.blocked, extra_blocked)


def joined(labels: np.ndarray, a: Cell, b: Cell) -> bool:
    """Whether a path joins cells ``a`` and ``b`` (labels from :func:`components`)."""
    la = labels[a]
    return bool(la >= 0 and la == labels[b])


def descend(
    D: np.ndarray,
    start: Cell,
    max_len: Optional[int] = None,
    cell_cost: Optional[np.ndarray] = None,
    levels: Optional[np.ndarray] = None,
    blocked: Optional[np.ndarray] = None,
) -> List[Cell]:
    """Follow a cost-to-go field downhill from ``start`` to a goal (D == 0).

    Each step takes the neighbour minimising ``D[nb] + move cost`` (the move
    cost as in :func:`cost_to_go`, with the same ``cell_cost``; with the
    ``levels`` and the grid's ``blocked`` cells it was searched with, never up
    a level), i.e. an optimal successor. Returns the cell path
    (start included); empty if ``start`` is unreachable. Ties are broken by the
    fixed move order, so it is deterministic.
    """
    levels = None if levels is None else np.asarray(levels, dtype=np.int32)
    return grid_descend(D, (int(start[0]), int(start[1])), max_len, cell_cost, levels, blocked)


def path_length(grid: OccupancyGrid, path: Sequence[Cell]) -> float:
    """Length in metres of a cell path."""
    total = 0.0
    for a, b in zip(path[:-1], path[1:]):
        total += math.hypot(a[0] - b[0], a[1] - b[1])
    return total * grid.resolution


def sample_field(grid: OccupancyGrid, D: np.ndarray, x: float, y: float) -> float:
    """Cost-to-go in metres at world point (x, y).

    Uses the cell containing the point, or, if that cell is blocked (the robot
    centre is closer to an obstacle than the inflation radius, e.g. while
    scraping a wall), the best free neighbour within two cells plus the
    distance to it, so the value stays finite and smooth near walls.
    """
    i, j = grid.cell_of(x, y)
    v = D[i, j]
    if np.isfinite(v):
        return float(v * grid.resolution)
    h, w = D.shape
    best = math.inf
    for di in range(-2, 3):
        for dj in range(-2, 3):
            ii, jj = i + di, j + dj
            if 0 <= ii < h and 0 <= jj < w and np.isfinite(D[ii, jj]):
                cx, cy = grid.center_of((ii, jj))
                best = min(best, D[ii, jj] * grid.resolution + math.hypot(cx - x, cy - y))
    return float(best)

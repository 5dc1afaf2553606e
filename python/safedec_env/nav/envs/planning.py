"""Occupancy grids, cost-to-go fields and A* on the floor plane of a SafeNav home.

Everything here is pure NumPy on a 2-D boolean grid; it knows nothing of
MuJoCo. Cell ``(i, j)`` covers ``x in [x0 + j*res, x0 + (j+1)*res)`` and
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

import heapq
import math
from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np

Cell = Tuple[int, int]

SQRT2 = math.sqrt(2.0)
# (di, dj, cost) of the 8 moves; diagonals last so the corner rule can refer
# to the orthogonal ones.
_MOVES = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, SQRT2),
    (1, -1, SQRT2),
    (-1, 1, SQRT2),
    (-1, -1, SQRT2),
]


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
    x0, y0, x1, y1 = bounds
    w = int(math.ceil((x1 - x0) / resolution))
    h = int(math.ceil((y1 - y0) / resolution))
    grid = OccupancyGrid(np.zeros((h, w), dtype=bool), (x0, y0), resolution)
    X, Y = grid.cell_centers()
    blocked = grid.blocked
    for bx0, by0, bx1, by1 in boxes:
        # distance from each cell centre to the rectangle (0 inside)
        dx = np.maximum(np.maximum(bx0 - X, X - bx1), 0.0)
        dy = np.maximum(np.maximum(by0 - Y, Y - by1), 0.0)
        blocked |= dx * dx + dy * dy <= inflate * inflate
    for cx, cy, r in circles:
        rr = r + inflate
        blocked |= (X - cx) ** 2 + (Y - cy) ** 2 <= rr * rr
    return grid


def _shift_min(D: np.ndarray, di: int, dj: int, cost: float) -> np.ndarray:
    """Candidate distances D[i+di, j+dj] + cost aligned on (i, j) (inf off-grid)."""
    h, w = D.shape
    out = np.full_like(D, np.inf)
    si0, si1 = max(di, 0), h + min(di, 0)
    sj0, sj1 = max(dj, 0), w + min(dj, 0)
    out[si0 - di : si1 - di, sj0 - dj : sj1 - dj] = D[si0:si1, sj0:sj1] + cost
    return out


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
        grown = near.copy()
        for di, dj, _ in _MOVES:
            grown |= np.isfinite(_shift_min(np.where(near, 0.0, np.inf), di, dj, 0.0))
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
):
    """Exact 8-connected shortest-path cost (in cells) from every cell to ``goals``.

    A multi-source Dijkstra search from the goal cells over the free cells:
    the result is a shortest-path plan from every cell at once (follow it
    with :func:`descend`). Without ``cell_cost`` the cost is the path length in
    cells; with it, a move between two cells costs its length times the mean
    of their cell costs. Blocked and unreachable cells are ``inf``.

    With ``with_length=True`` it returns ``(cost, length)``, where ``length`` is
    the length in cells of the optimal path each cell's cost refers to (equal
    to the cost without ``cell_cost``), computed in the same search.
    """
    blocked = grid.blocked
    h, w = blocked.shape
    free = ~blocked.ravel()
    wc = None if cell_cost is None else np.asarray(cell_cost, dtype=float).ravel().tolist()
    dist = [math.inf] * (h * w)
    length = [math.inf] * (h * w)
    heap: List[Tuple[float, int]] = []
    for i, j in goals:
        if 0 <= i < h and 0 <= j < w and free[i * w + j]:
            dist[i * w + j] = 0.0
            length[i * w + j] = 0.0
            heap.append((0.0, i * w + j))
    heapq.heapify(heap)
    freel = free.tolist()
    moves = [(di, dj, di * w + dj, c) for di, dj, c in _MOVES]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        d, k = pop(heap)
        if d > dist[k]:
            continue
        i, j = divmod(k, w)
        for di, dj, dk, c in moves:
            ni, nj = i + di, j + dj
            if ni < 0 or ni >= h or nj < 0 or nj >= w:
                continue
            nk = k + dk
            if not freel[nk]:
                continue
            if di and dj and not (freel[k + di * w] and freel[k + dj]):
                continue  # no squeezing between two blocked cells touching at a corner
            nd = d + (c if wc is None else c * 0.5 * (wc[k] + wc[nk]))
            if nd < dist[nk]:
                dist[nk] = nd
                length[nk] = length[k] + c
                push(heap, (nd, nk))
    D = np.array(dist).reshape(h, w)
    if with_length:
        return D, np.array(length).reshape(h, w)
    return D


def astar(
    grid: OccupancyGrid,
    start: Cell,
    goal: Cell,
    extra_blocked: Optional[np.ndarray] = None,
) -> Optional[List[Cell]]:
    """A* shortest path (list of cells, start and goal included) or None.

    ``extra_blocked`` optionally marks more cells as forbidden (e.g. a
    candidate spec region while checking a detour exists). The heuristic is
    the octile distance, admissible and consistent for these move costs.
    """
    blocked = grid.blocked if extra_blocked is None else (grid.blocked | extra_blocked)
    h, w = blocked.shape
    if not (0 <= start[0] < h and 0 <= start[1] < w and 0 <= goal[0] < h and 0 <= goal[1] < w):
        return None
    # flat indices and plain lists: several times faster than tuple keys in CPython
    freel = (~blocked).ravel().tolist()
    s_k, g_k = start[0] * w + start[1], goal[0] * w + goal[1]
    if not freel[s_k] or not freel[g_k]:
        return None
    gi, gj = goal
    k2 = SQRT2 - 2.0

    def heur(i: int, j: int) -> float:
        di, dj = abs(i - gi), abs(j - gj)
        return (di + dj) + k2 * (di if di < dj else dj)

    g = {s_k: 0.0}
    parent = {s_k: s_k}
    heap = [(heur(*start), 0.0, s_k)]
    closed = set()
    moves = [(di, dj, di * w + dj, c) for di, dj, c in _MOVES]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, gc, k = pop(heap)
        if k in closed:
            continue
        if k == g_k:
            path = [k]
            while path[-1] != s_k:
                path.append(parent[path[-1]])
            return [divmod(c, w) for c in reversed(path)]
        closed.add(k)
        i, j = divmod(k, w)
        for di, dj, dk, c in moves:
            ni, nj = i + di, j + dj
            if ni < 0 or ni >= h or nj < 0 or nj >= w:
                continue
            nk = k + dk
            if not freel[nk] or nk in closed:
                continue
            if di and dj and not (freel[k + di * w] and freel[k + dj]):
                continue
            ng = gc + c
            if ng < g.get(nk, math.inf):
                g[nk] = ng
                parent[nk] = k
                push(heap, (ng + heur(ni, nj), ng, nk))
    return None


def descend(
    D: np.ndarray, start: Cell, max_len: Optional[int] = None, cell_cost: Optional[np.ndarray] = None
) -> List[Cell]:
    """Follow a cost-to-go field downhill from ``start`` to a goal (D == 0).

    Each step takes the neighbour minimising ``D[nb] + move cost`` (the move
    cost as in :func:`cost_to_go`, with the same ``cell_cost``), i.e. an optimal
    successor. Returns the cell path (start included); empty if ``start`` is
    unreachable. Ties are broken by the fixed move order, so it is deterministic.
    """
    h, w = D.shape
    if not np.isfinite(D[start]):
        return []
    path = [start]
    cur = start
    limit = max_len if max_len is not None else h * w
    while D[cur] > 0 and len(path) < limit:
        ci, cj = cur
        best, best_v = None, math.inf
        for di, dj, c in _MOVES:
            nb = (ci + di, cj + dj)
            if not (0 <= nb[0] < h and 0 <= nb[1] < w) or not np.isfinite(D[nb]) or D[nb] >= D[cur]:
                continue
            if di != 0 and dj != 0 and not (np.isfinite(D[ci + di, cj]) and np.isfinite(D[ci, cj + dj])):
                continue
            mc = c if cell_cost is None else c * 0.5 * (cell_cost[cur] + cell_cost[nb])
            v = D[nb] + mc
            if v < best_v - 1e-12:
                best, best_v = nb, v
        if best is None:
            break
        path.append(best)
        cur = best
    return path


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

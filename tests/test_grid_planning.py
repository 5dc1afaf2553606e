"""The core's grid searches against the pure-Python planner SafeNav used before them.

The reference below is the Dijkstra, A* and descent that ``envs/planning.py``
ran in Python (heapq) until the searches moved to the core; it lives only
here, as the independent oracle: the core must give the same floats and the
same cell paths on many layouts (random grids and generated homes with their
clearance costs), because the paper's episodes are a function of them.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

import safedec_env._core as core
from safedec_env.nav.envs.homegen import generate_home
from safedec_env.nav.envs.planning import OccupancyGrid, astar, components, cost_to_go, descend, joined

SQRT2 = math.sqrt(2.0)
MOVES = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0), (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)]


# ------------------------------------------------------------ the reference
def ref_cost_to_go(blocked, goals, cell_cost=None, levels=None):
    h, w = blocked.shape
    free = (~blocked).ravel().tolist()
    wc = None if cell_cost is None else np.asarray(cell_cost, dtype=float).ravel().tolist()
    level = None if levels is None else np.asarray(levels).ravel().tolist()
    dist = [math.inf] * (h * w)
    length = [math.inf] * (h * w)
    heap = []
    for i, j in goals:
        if 0 <= i < h and 0 <= j < w and free[i * w + j]:
            dist[i * w + j] = 0.0
            length[i * w + j] = 0.0
            heap.append((0.0, i * w + j))
    heapq.heapify(heap)
    while heap:
        d, k = heapq.heappop(heap)
        if d > dist[k]:
            continue
        i, j = divmod(k, w)
        for di, dj, c in MOVES:
            ni, nj = i + di, j + dj
            if ni < 0 or ni >= h or nj < 0 or nj >= w:
                continue
            nk = k + di * w + dj
            if not free[nk]:
                continue
            if di and dj and not (free[k + di * w] and free[k + dj]):
                continue
            if level is not None and level[k] > level[nk]:  # the path's move is nk -> k: never up a level
                continue
            nd = d + (c if wc is None else c * 0.5 * (wc[k] + wc[nk]))
            if nd < dist[nk]:
                dist[nk] = nd
                length[nk] = length[k] + c
                heapq.heappush(heap, (nd, nk))
    return np.array(dist).reshape(h, w), np.array(length).reshape(h, w)


def ref_astar(blocked, start, goal, extra_blocked=None):
    if extra_blocked is not None:
        blocked = blocked | extra_blocked
    h, w = blocked.shape
    free = (~blocked).ravel().tolist()
    s_k, g_k = start[0] * w + start[1], goal[0] * w + goal[1]
    if not free[s_k] or not free[g_k]:
        return None
    gi, gj = goal

    def heur(i, j):
        di, dj = abs(i - gi), abs(j - gj)
        return (di + dj) + (SQRT2 - 2.0) * (di if di < dj else dj)

    g = {s_k: 0.0}
    parent = {s_k: s_k}
    heap = [(heur(*start), 0.0, s_k)]
    closed = set()
    while heap:
        _, gc, k = heapq.heappop(heap)
        if k in closed:
            continue
        if k == g_k:
            path = [k]
            while path[-1] != s_k:
                path.append(parent[path[-1]])
            return [divmod(c, w) for c in reversed(path)]
        closed.add(k)
        i, j = divmod(k, w)
        for di, dj, c in MOVES:
            ni, nj = i + di, j + dj
            if ni < 0 or ni >= h or nj < 0 or nj >= w:
                continue
            nk = k + di * w + dj
            if not free[nk] or nk in closed:
                continue
            if di and dj and not (free[k + di * w] and free[k + dj]):
                continue
            ng = gc + c
            if ng < g.get(nk, math.inf):
                g[nk] = ng
                parent[nk] = k
                heapq.heappush(heap, (ng + heur(ni, nj), ng, nk))
    return None


def ref_descend(D, start, max_len=None, cell_cost=None):
    h, w = D.shape
    if not np.isfinite(D[start]):
        return []
    path, cur = [start], start
    limit = max_len if max_len is not None else h * w
    while D[cur] > 0 and len(path) < limit:
        ci, cj = cur
        best, best_v = None, math.inf
        for di, dj, c in MOVES:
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


def ref_reachable(blocked, a, b):
    return ref_astar(blocked, a, b) is not None


# --------------------------------------------------------------- layouts
def _homes(n):
    for seed in range(n):
        size = [(8.0, 6.0), (6.0, 5.0), (10.0, 8.0), (4.0, 4.0)][seed % 4]
        yield generate_home(1000 + seed, size[0], size[1], None)


def _random_grids(n, rng):
    for _ in range(n):
        h, w = int(rng.integers(1, 30)), int(rng.integers(1, 30))
        yield rng.random((h, w)) < rng.uniform(0.0, 0.5)


def _free_cells(blocked, rng, k):
    free = np.argwhere(~blocked)
    if len(free) == 0:
        return []
    return [tuple(int(v) for v in free[int(rng.integers(len(free)))]) for _ in range(k)]


def _same(a, b):
    # the same floats: inf where inf, bit-equal elsewhere
    return a.shape == b.shape and np.array_equal(a, b) and np.array_equal(np.isinf(a), np.isinf(b))


# ---------------------------------------------------------------- tests
def test_cost_to_go_gives_the_references_floats_on_homes():
    rng = np.random.default_rng(0)
    for home in _homes(24):
        blocked = home.grid.blocked
        for goals in (_free_cells(blocked, rng, 1), _free_cells(blocked, rng, 40)):
            for cell_cost in (None, home.cell_cost):
                ref = ref_cost_to_go(blocked, goals, cell_cost)
                got = cost_to_go(home.grid, goals, cell_cost=cell_cost, with_length=True)
                assert _same(got[0], ref[0]) and _same(got[1], ref[1])


def test_cost_to_go_gives_the_references_floats_on_random_grids():
    rng = np.random.default_rng(1)
    for blocked in _random_grids(300, rng):
        goals = _free_cells(blocked, rng, int(rng.integers(1, 5)))
        # random positive costs: ties and float sums in every order
        cell_cost = rng.choice([1.0, 1.6, 2.5, 4.0, 0.1 + rng.random()], size=blocked.shape)
        for cc in (None, cell_cost):
            ref = ref_cost_to_go(blocked, goals, cc)
            cost, length = core.grid_cost_to_go(blocked, goals, cc)
            assert _same(cost, ref[0]) and _same(length, ref[1])


def test_one_way_cost_to_go_gives_the_references_floats_and_descends_without_climbing():
    rng = np.random.default_rng(5)
    checked = 0
    for blocked in _random_grids(300, rng):
        goals = _free_cells(blocked, rng, int(rng.integers(1, 4)))
        levels = rng.integers(0, 3, size=blocked.shape).astype(np.int32)
        cell_cost = rng.choice([1.0, 1.6, 0.1 + rng.random()], size=blocked.shape)
        for cc in (None, cell_cost):
            ref = ref_cost_to_go(blocked, goals, cc, levels)
            cost, length = core.grid_cost_to_go(blocked, goals, cc, levels)
            assert _same(cost, ref[0]) and _same(length, ref[1])
        # without the levels some cells are nearer: the constraint binds on these grids
        checked += int(np.sum(np.isfinite(ref_cost_to_go(blocked, goals)[0]) & ~np.isfinite(cost)))
        for start in _free_cells(blocked, rng, 3):
            path = core.grid_descend(cost, start, None, None, levels, blocked)
            assert (not path) == (not np.isfinite(cost[start]))
            if path:
                assert all(levels[b] <= levels[a] for a, b in zip(path, path[1:]))
                assert path[-1] in goals
    assert checked > 100


def test_astar_gives_the_references_paths():
    rng = np.random.default_rng(2)
    grids = [h.grid.blocked for h in _homes(12)] + list(_random_grids(200, rng))
    for blocked in grids:
        extra = rng.random(blocked.shape) < 0.08
        for _ in range(4):
            ends = _free_cells(blocked, rng, 2)
            if not ends:
                continue
            a, b = ends
            g = OccupancyGrid(blocked, (0.0, 0.0), 0.1)
            assert astar(g, a, b) == ref_astar(blocked, a, b)
            assert astar(g, a, b, extra_blocked=extra) == ref_astar(blocked, a, b, extra)


def test_descend_gives_the_references_paths():
    rng = np.random.default_rng(3)
    for home in _homes(12):
        blocked = home.grid.blocked
        goals = _free_cells(blocked, rng, 30)
        D, _ = ref_cost_to_go(blocked, goals, home.cell_cost)
        for start in _free_cells(blocked, rng, 25):
            for max_len in (None, 3, 6):
                assert descend(D, start, max_len=max_len, cell_cost=home.cell_cost) == ref_descend(D, start, max_len, home.cell_cost)
        D0, _ = ref_cost_to_go(blocked, goals)
        for start in _free_cells(blocked, rng, 10):
            assert descend(D0, start) == ref_descend(D0, start)
    # blocked start: empty path
    D = np.full((2, 2), np.inf)
    D[0, 0] = 0.0
    assert descend(D, (1, 1)) == [] == ref_descend(D, (1, 1))


def test_components_answer_what_astar_answers():
    rng = np.random.default_rng(4)
    grids = [h.grid.blocked for h in _homes(8)] + list(_random_grids(150, rng))
    for blocked in grids:
        extra = rng.random(blocked.shape) < 0.15
        g = OccupancyGrid(blocked, (0.0, 0.0), 0.1)
        for ex in (None, extra):
            labels = components(g, ex)
            both = blocked if ex is None else blocked | ex
            assert np.array_equal(labels < 0, both)
            cells = [tuple(int(v) for v in c) for c in np.argwhere(np.ones(blocked.shape, dtype=bool))]
            for _ in range(6):
                a = cells[int(rng.integers(len(cells)))]
                b = cells[int(rng.integers(len(cells)))]
                assert joined(labels, a, b) == (ref_astar(blocked, a, b, ex) is not None)


def test_bad_input_raises_typed_errors():
    blocked = np.zeros((3, 4), dtype=bool)
    with pytest.raises(TypeError, match="dtype bool"):
        core.grid_cost_to_go(blocked.astype(float), [(0, 0)])
    with pytest.raises(core.InvalidArgumentError, match="outside the 3 x 4 grid"):
        core.grid_cost_to_go(blocked, [(3, 0)])
    with pytest.raises(core.ShapeError, match="cell_cost has shape"):
        core.grid_cost_to_go(blocked, [(0, 0)], np.ones((4, 3)))
    bad = np.ones((3, 4))
    bad[1, 2] = np.nan
    with pytest.raises(core.InvalidArgumentError, match=r"cell \(1, 2\) is NaN"):
        core.grid_cost_to_go(blocked, [(0, 0)], bad)
    with pytest.raises(TypeError, match="levels must be a 2-D numpy array of dtype int32"):
        core.grid_cost_to_go(blocked, [(0, 0)], levels=np.zeros((3, 4)))
    with pytest.raises(core.ShapeError, match="levels has shape"):
        core.grid_cost_to_go(blocked, [(0, 0)], levels=np.zeros((4, 3), np.int32))
    with pytest.raises(core.InvalidArgumentError, match="levels and blocked go together"):
        core.grid_descend(np.zeros((3, 4)), (0, 0), levels=np.zeros((3, 4), np.int32))
    with pytest.raises(core.ShapeError, match="extra_blocked has shape"):
        core.grid_astar(blocked, (0, 0), (2, 3), np.zeros((2, 2), dtype=bool))
    with pytest.raises(core.InvalidArgumentError, match="start"):
        core.grid_astar(blocked, (-1, 0), (2, 3))
    # a descent checks the cells it reads (the path's and their neighbours'): a NaN among them is refused
    field = np.add.outer(np.arange(3.0), np.arange(4.0))
    field[0, 2] = np.nan  # a neighbour of (1, 1), the start
    with pytest.raises(core.NonFiniteError, match=r"NaN at cell \(0, 2\)"):
        core.grid_descend(field, (1, 1))
    costs = np.ones((3, 4))
    costs[2, 3] = -1.0  # the start's own cost
    with pytest.raises(core.InvalidArgumentError, match=r"cell_cost of cell \(2, 3\) is -1"):
        core.grid_descend(np.add.outer(np.arange(3.0), np.arange(4.0)), (2, 3), None, costs)
    with pytest.raises(core.ShapeError, match=r"cell_cost has shape \(1, 11\)"):
        core.grid_descend(np.zeros((3, 4)), (1, 1), None, np.ones(11).reshape(1, 11))

//! Shortest paths on a 2-D occupancy grid: multi-source Dijkstra cost-to-go
//! fields, A*, steepest descent down a field, and connected components.
//!
//! The grid is row-major, `h` rows by `w` columns, `blocked[i * w + j]` true
//! where nothing may stand. Moves are 8-connected with costs 1 and sqrt(2) (in
//! cells); a diagonal move is allowed only when both orthogonal neighbours are
//! free, so no path squeezes between two blocked cells touching at a corner.
//! Every move is reversible (the corner rule names the same two cells both
//! ways), so "reachable" is symmetric and components are well defined; a
//! cost-to-go search may be given levels, under which it is not (one-way
//! regions, which a path may leave but never enter).
//!
//! The searches are exact and deterministic: the frontier is ordered by
//! `(cost, cell index)` (A*: `(estimate, cost, cell index)`), which fixes the
//! order in which equal-cost cells are settled, hence which predecessor (and so
//! which floating-point sum) a cell keeps. A caller that needs the same floats
//! as another implementation needs only the same order and the same sums.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::error::{try_reserve, Error, Result};

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// `(di, dj, cost)` of the 8 moves, orthogonal first; descent breaks ties by this order.
pub const MOVES: [(isize, isize, f64); 8] =
    [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0), (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)];

/// A borrowed occupancy grid.
#[derive(Debug, Clone, Copy)]
pub struct Grid<'a> {
    pub blocked: &'a [bool],
    pub h: usize,
    pub w: usize,
}

impl<'a> Grid<'a> {
    /// Checks that `blocked` holds `h * w` cells.
    pub fn new(blocked: &'a [bool], h: usize, w: usize) -> Result<Self> {
        if h.checked_mul(w) != Some(blocked.len()) {
            return Err(Error::Shape(format!("the grid has {} cells, not {h} x {w}; pass a row-major array of h * w cells", blocked.len())));
        }
        Ok(Grid { blocked, h, w })
    }

    /// The flat index of `(i, j)`, or an error naming what was out of the grid.
    pub fn index(&self, what: &str, (i, j): (i64, i64)) -> Result<usize> {
        if i < 0 || j < 0 || i as usize >= self.h || j as usize >= self.w {
            return Err(Error::InvalidArgument(format!(
                "{what} ({i}, {j}) is outside the {} x {} grid; cells are (row, column) with 0 <= row < {} and 0 <= column < {}",
                self.h, self.w, self.h, self.w
            )));
        }
        Ok(i as usize * self.w + j as usize)
    }

    fn free(&self, k: usize) -> bool {
        !self.blocked[k]
    }

    /// The neighbours of cell `k` a move may reach, with the move's row in [`MOVES`].
    /// `free` says which cells may be entered (the grid's free cells, or fewer).
    #[inline]
    fn moves<'b>(&self, k: usize, free: &'b impl Fn(usize) -> bool) -> impl Iterator<Item = (usize, usize)> + 'b {
        let (h, w) = (self.h as isize, self.w as isize);
        let (i, j) = ((k / self.w) as isize, (k % self.w) as isize);
        let wi = self.w as isize;
        MOVES.iter().enumerate().filter_map(move |(m, &(di, dj, _))| {
            let (ni, nj) = (i + di, j + dj);
            if ni < 0 || ni >= h || nj < 0 || nj >= w {
                return None;
            }
            let nk = (ni * wi + nj) as usize;
            if !free(nk) {
                return None;
            }
            if di != 0 && dj != 0 && !(free((k as isize + di * wi) as usize) && free((k as isize + dj) as usize)) {
                return None;
            }
            Some((m, nk))
        })
    }
}

/// A frontier entry ordered smallest first by its keys, then by cell index.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    keys: [f64; 2],
    cell: usize,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // reversed: BinaryHeap pops the largest
        other.keys[0].total_cmp(&self.keys[0]).then_with(|| other.keys[1].total_cmp(&self.keys[1])).then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

fn check_cell_cost(grid: &Grid<'_>, cell_cost: Option<&[f64]>) -> Result<()> {
    if let Some(c) = cell_cost {
        if c.len() != grid.blocked.len() {
            return Err(Error::Shape(format!("cell_cost has {} values for a {} x {} grid; give one cost per cell", c.len(), grid.h, grid.w)));
        }
        if let Some(k) = c.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::InvalidArgument(format!(
                "cell_cost of cell ({}, {}) is {}; every cell cost must be finite and >= 0",
                k / grid.w,
                k % grid.w,
                c[k]
            )));
        }
    }
    Ok(())
}

/// `extra_blocked` (empty when absent), refused unless it has the grid's cells.
fn check_extra<'b>(grid: &Grid<'_>, extra_blocked: Option<&'b [bool]>) -> Result<&'b [bool]> {
    let extra = extra_blocked.unwrap_or(&[]);
    if extra_blocked.is_some() && extra.len() != grid.blocked.len() {
        return Err(Error::Shape(format!("extra_blocked has {} cells for a {} x {} grid; give the grid's shape", extra.len(), grid.h, grid.w)));
    }
    Ok(extra)
}

/// A cost-to-go field and the length of the path each cost refers to.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// Least cost from each cell to a goal (`inf`: blocked or unreachable).
    pub cost: Vec<f64>,
    /// Length in cells of the path `cost` was reached by (equal to `cost` without cell costs).
    pub length: Vec<f64>,
}

/// `levels`, refused unless it has one value per cell.
fn check_levels<'b>(grid: &Grid<'_>, levels: Option<&'b [i32]>) -> Result<Option<&'b [i32]>> {
    match levels {
        Some(l) if l.len() != grid.blocked.len() => {
            Err(Error::Shape(format!("levels has {} values for a {} x {} grid; give one level per cell", l.len(), grid.h, grid.w)))
        }
        _ => Ok(levels),
    }
}

/// Multi-source Dijkstra from `goals` over the free cells. Without
/// `cell_cost` a move costs its length; with it, its length times the mean of
/// the two cells' costs, computed as `(length * 0.5) * (cost_a + cost_b)`.
/// With `levels` (one integer per cell) a path never moves to a cell of a
/// higher level than the one it stands on: a region of higher level is one a
/// path may leave but never enter (a cell's cost is then the least over the
/// paths from it that only descend in level). Blocked goal cells are skipped
/// (nothing stands there); goals outside the grid are an error.
pub fn cost_to_go(grid: &Grid<'_>, goals: &[(i64, i64)], cell_cost: Option<&[f64]>, levels: Option<&[i32]>) -> Result<Field> {
    check_cell_cost(grid, cell_cost)?;
    let levels = check_levels(grid, levels)?;
    let n = grid.blocked.len();
    let mut cost = Vec::new();
    try_reserve(&mut cost, n, "cost_to_go")?;
    cost.resize(n, f64::INFINITY);
    let mut length = cost.clone();
    let mut heap = BinaryHeap::new();
    for &g in goals {
        let k = grid.index("goal", g)?;
        if grid.free(k) {
            cost[k] = 0.0;
            length[k] = 0.0;
            heap.push(Entry { keys: [0.0, 0.0], cell: k });
        }
    }
    let free = |k: usize| !grid.blocked[k];
    while let Some(Entry { keys: [d, _], cell: k }) = heap.pop() {
        if d > cost[k] {
            continue;
        }
        for (m, nk) in grid.moves(k, &free) {
            // the search runs from the goals: this relaxes the move nk -> k
            if levels.is_some_and(|l| l[k] > l[nk]) {
                continue;
            }
            let c = MOVES[m].2;
            let nd = d + match cell_cost {
                None => c,
                Some(wc) => c * 0.5 * (wc[k] + wc[nk]),
            };
            if nd < cost[nk] {
                cost[nk] = nd;
                length[nk] = length[k] + c;
                heap.push(Entry { keys: [nd, 0.0], cell: nk });
            }
        }
    }
    Ok(Field { cost, length })
}

/// The octile distance between two cells: admissible and consistent for these moves.
fn octile(a: usize, b: usize, w: usize) -> f64 {
    let di = (a / w).abs_diff(b / w);
    let dj = (a % w).abs_diff(b % w);
    (di + dj) as f64 + (SQRT2 - 2.0) * di.min(dj) as f64
}

/// A* shortest path from `start` to `goal` (flat cell indices, both included),
/// avoiding blocked cells and, when given, the cells `extra_blocked` marks.
/// `None` when either end is not free or no path exists.
pub fn astar(grid: &Grid<'_>, start: (i64, i64), goal: (i64, i64), extra_blocked: Option<&[bool]>) -> Result<Option<Vec<usize>>> {
    let s = grid.index("start", start)?;
    let g = grid.index("goal", goal)?;
    let extra = check_extra(grid, extra_blocked)?;
    let free = |k: usize| !grid.blocked[k] && !extra.get(k).copied().unwrap_or(false);
    if !free(s) || !free(g) {
        return Ok(None);
    }
    let n = grid.blocked.len();
    let mut best = vec![f64::INFINITY; n];
    let mut parent = vec![usize::MAX; n];
    let mut closed = vec![false; n];
    best[s] = 0.0;
    parent[s] = s;
    let mut heap = BinaryHeap::new();
    heap.push(Entry { keys: [octile(s, g, grid.w), 0.0], cell: s });
    while let Some(Entry { keys: [_, gc], cell: k }) = heap.pop() {
        if closed[k] {
            continue;
        }
        if k == g {
            let mut path = vec![k];
            while *path.last().unwrap() != s {
                path.push(parent[*path.last().unwrap()]);
            }
            path.reverse();
            return Ok(Some(path));
        }
        closed[k] = true;
        for (m, nk) in grid.moves(k, &free) {
            if closed[nk] {
                continue;
            }
            let ng = gc + MOVES[m].2;
            if ng < best[nk] {
                best[nk] = ng;
                parent[nk] = k;
                heap.push(Entry { keys: [ng + octile(nk, g, grid.w), ng], cell: nk });
            }
        }
    }
    Ok(None)
}

/// Follows a cost-to-go `field` (over the grid's `h x w` cells) downhill from
/// `start` to a cell of value 0: each step takes the neighbour minimising
/// `field[nb] + move cost` (the move cost as in [`cost_to_go`], with the same
/// `cell_cost`) among the finite neighbours lower than the current cell, a
/// diagonal only when both orthogonal neighbours are finite; a later move
/// replaces the best only when lower by more than 1e-12, so ties go to the
/// first move of [`MOVES`]. With the `levels` the field was searched under
/// ([`cost_to_go`]) a step never goes to a higher level, and the corner rule
/// reads the grid's `blocked` cells, which must be given with them (under
/// levels a free cell may have no finite value). The path has at most
/// `max_len` cells (default `h * w`); empty when `start` is not finite.
///
/// The cells a descent reads (the path's cells and their neighbours, a few
/// dozen of a field's thousands) are checked as they are read: a NaN value or
/// a cell cost that is not finite and >= 0 there is refused; nothing else of
/// the field is scanned, so a short descent costs what it reads.
pub fn descend(
    field: &[f64],
    h: usize,
    w: usize,
    start: (i64, i64),
    max_len: Option<usize>,
    cell_cost: Option<&[f64]>,
    one_way: Option<(&[bool], &[i32])>,
) -> Result<Vec<usize>> {
    if h.checked_mul(w) != Some(field.len()) {
        return Err(Error::Shape(format!("the field has {} cells, not {h} x {w}", field.len())));
    }
    if let Some((blocked, l)) = one_way.filter(|(b, l)| b.len() != field.len() || l.len() != field.len()) {
        return Err(Error::Shape(format!(
            "blocked has {} cells and levels {} values for a {h} x {w} field; give one of each per cell",
            blocked.len(),
            l.len()
        )));
    }
    let levels = one_way.map(|(_, l)| l);
    if let Some(c) = cell_cost.filter(|c| c.len() != field.len()) {
        return Err(Error::Shape(format!("cell_cost has {} values for a {h} x {w} grid; give one cost per cell", c.len())));
    }
    let value = |k: usize| match field[k] {
        v if v.is_nan() => Err(Error::NonFinite(format!("the field is NaN at cell ({}, {}); unreachable cells are inf, never NaN", k / w, k % w))),
        v => Ok(v),
    };
    let cost = |wc: &[f64], k: usize| match wc[k] {
        v if v.is_finite() && v >= 0.0 => Ok(v),
        v => Err(Error::InvalidArgument(format!("cell_cost of cell ({}, {}) is {v}; every cell cost must be finite and >= 0", k / w, k % w))),
    };
    // the moves read only the grid's dimensions and `free` (the finite cells, or the free ones under levels)
    let grid = Grid { blocked: &[], h, w };
    let mut cur = grid.index("start", start)?;
    if !value(cur)?.is_finite() {
        return Ok(Vec::new());
    }
    let limit = max_len.unwrap_or(h * w);
    let mut path = vec![cur];
    let free = |k: usize| match one_way {
        Some((blocked, _)) => !blocked[k],
        None => field[k].is_finite(),
    };
    while field[cur] > 0.0 && path.len() < limit {
        // every neighbour on the grid is read (by `free`, for the corner rule too): checked first
        let (i, j) = ((cur / w) as isize, (cur % w) as isize);
        for &(di, dj, _) in &MOVES {
            let (ni, nj) = (i + di, j + dj);
            if ni >= 0 && nj >= 0 && (ni as usize) < h && (nj as usize) < w {
                value(ni as usize * w + nj as usize)?;
            }
        }
        let mut best: Option<usize> = None;
        let mut best_v = f64::INFINITY;
        for (m, nb) in grid.moves(cur, &free) {
            if field[nb] >= field[cur] || levels.is_some_and(|l| l[nb] > l[cur]) {
                continue;
            }
            let c = MOVES[m].2;
            let mc = match cell_cost {
                None => c,
                Some(wc) => c * 0.5 * (cost(wc, cur)? + cost(wc, nb)?),
            };
            let v = field[nb] + mc;
            if v < best_v - 1e-12 {
                best = Some(nb);
                best_v = v;
            }
        }
        match best {
            Some(nb) => {
                path.push(nb);
                cur = nb;
            }
            None => break,
        }
    }
    Ok(path)
}

/// Connected components of the free cells (not blocked, not `extra_blocked`):
/// a label per cell, `-1` where blocked, components numbered 0, 1, ... in the
/// order of their first cell. Two free cells are joined by a path iff their
/// labels are equal, so one labelling answers every reachability question on
/// the grid at once.
pub fn components(grid: &Grid<'_>, extra_blocked: Option<&[bool]>) -> Result<Vec<i32>> {
    let extra = check_extra(grid, extra_blocked)?;
    let (h, w, n) = (grid.h, grid.w, grid.blocked.len());
    let free: Vec<bool> =
        if extra.is_empty() { grid.blocked.iter().map(|b| !b).collect() } else { grid.blocked.iter().zip(extra).map(|(b, e)| !(b | e)).collect() };
    let mut label = vec![-1i32; n];
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let mut next = 0i32;
    for seed in 0..n {
        if label[seed] >= 0 || !free[seed] {
            continue;
        }
        label[seed] = next;
        stack.push((seed / w, seed % w));
        // the moves of [`Grid::moves`], unrolled: a diagonal needs both orthogonal neighbours free
        while let Some((i, j)) = stack.pop() {
            let k = i * w + j;
            let up = i + 1 < h && free[k + w];
            let down = i > 0 && free[k - w];
            let right = j + 1 < w && free[k + 1];
            let left = j > 0 && free[k - 1];
            let mut visit = |go: bool, nk: usize, ni: usize, nj: usize| {
                if go && label[nk] < 0 {
                    label[nk] = next;
                    stack.push((ni, nj));
                }
            };
            visit(up, k + w, i + 1, j);
            visit(down, k.wrapping_sub(w), i.wrapping_sub(1), j);
            visit(right, k + 1, i, j + 1);
            visit(left, k.wrapping_sub(1), i, j.wrapping_sub(1));
            visit(up && right && free[k + w + 1], k + w + 1, i + 1, j + 1);
            visit(up && left && free[k + w - 1], k + w - 1, i + 1, j.wrapping_sub(1));
            visit(down && right && free[k - w + 1], (k + 1).wrapping_sub(w), i.wrapping_sub(1), j + 1);
            visit(down && left && free[k - w - 1], k.wrapping_sub(w + 1), i.wrapping_sub(1), j.wrapping_sub(1));
        }
        next += 1;
    }
    Ok(label)
}

//! Python functions `grid_cost_to_go`, `grid_astar`, `grid_descend` and
//! `grid_components` over `safedec_core::grid`: shortest paths on a 2-D
//! occupancy grid for callers that plan on a floor plan (SafeNav's homes).
//! Grids are 2-D numpy arrays, cells `(row, column)` pairs.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use safedec_core::grid::{self, Grid};
use safedec_core::Error;

use crate::arrays::read_obj;
use crate::errors::{to_py, IntoPyResult};

/// `(cells, h, w)` of a 2-D numpy bool array.
fn mask(what: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<bool>, usize, usize)> {
    let array: PyReadonlyArray2<'_, bool> = obj.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(format!(
            "{what} must be a 2-D numpy array of dtype bool (True = blocked), e.g. grid.blocked"
        ))
    })?;
    let [h, w] = [array.shape()[0], array.shape()[1]];
    Ok((array.as_array().iter().copied().collect(), h, w))
}

/// An optional mask of the same shape as the grid's.
fn same_mask(what: &str, obj: Option<&Bound<'_, PyAny>>, h: usize, w: usize) -> PyResult<Option<Vec<bool>>> {
    let Some(obj) = obj else { return Ok(None) };
    let (cells, mh, mw) = mask(what, obj)?;
    if (mh, mw) != (h, w) {
        return Err(to_py(Error::Shape(format!("{what} has shape ({mh}, {mw}), the grid ({h}, {w}); give one value per cell"))));
    }
    Ok(Some(cells))
}

/// An optional 2-D int32 array of the grid's shape, flattened.
fn levels_of(obj: Option<&Bound<'_, PyAny>>, h: usize, w: usize) -> PyResult<Option<Vec<i32>>> {
    let Some(obj) = obj else { return Ok(None) };
    let array: PyReadonlyArray2<'_, i32> = obj.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err("levels must be a 2-D numpy array of dtype int32 (one level per cell), e.g. np.zeros(shape, np.int32)")
    })?;
    let (lh, lw) = (array.shape()[0], array.shape()[1]);
    if (lh, lw) != (h, w) {
        return Err(to_py(Error::Shape(format!("levels has shape ({lh}, {lw}), the grid ({h}, {w}); give one level per cell"))));
    }
    Ok(Some(array.as_array().iter().copied().collect()))
}

/// A real 2-D array of shape `(h, w)` (`None` when `h` is unknown: any shape).
fn field(what: &str, obj: &Bound<'_, PyAny>, shape: Option<(usize, usize)>) -> PyResult<(Vec<f64>, usize, usize)> {
    let (data, s) = read_obj(what, obj, &[2])?;
    if let Some((h, w)) = shape {
        if (s[0], s[1]) != (h, w) {
            return Err(to_py(Error::Shape(format!("{what} has shape ({}, {}), the grid ({h}, {w}); give one value per cell", s[0], s[1]))));
        }
    }
    Ok((data, s[0], s[1]))
}

fn to_cells(path: Vec<usize>, w: usize) -> Vec<(usize, usize)> {
    path.into_iter().map(|k| (k / w, k % w)).collect()
}

fn array(py: Python<'_>, data: Vec<f64>, h: usize, w: usize) -> Bound<'_, PyArray2<f64>> {
    Array2::from_shape_vec((h, w), data).expect("the core fills one value per cell").into_pyarray(py)
}

/// Exact 8-connected shortest-path cost from every cell to the nearest of
/// `goals` (multi-source Dijkstra, frontier ordered by (cost, cell index)):
/// `(cost, length)`, float64 arrays of the grid's shape. Without `cell_cost`
/// a move costs its length in cells (1 or sqrt 2); with it (finite, >= 0, the
/// grid's shape), its length times the mean of the two cells' costs.
/// `length` is the length in cells of the path each cost refers to. With
/// `levels` (int32, the grid's shape) a path never moves to a cell of a higher
/// level: a region of higher level may be left, never entered. Blocked and
/// unreachable cells are `inf`; blocked goals are skipped. Releases the GIL.
///
/// >>> import numpy as np, safedec_env._core as core
/// >>> blocked = np.zeros((3, 3), dtype=bool); blocked[1, 1] = True
/// >>> cost, length = core.grid_cost_to_go(blocked, [(0, 0)])
/// >>> float(cost[2, 2]), float(cost[0, 2]), float(cost[1, 1])  # around the block, never diagonally past it
/// (4.0, 2.0, inf)
/// >>> row = np.zeros((1, 3), dtype=bool)  # the middle cell is one-way: left, never entered
/// >>> core.grid_cost_to_go(row, [(0, 0)], levels=np.array([[0, 1, 0]], np.int32))[0].tolist()
/// [[0.0, 1.0, inf]]
#[pyfunction]
#[pyo3(signature = (blocked, goals, cell_cost=None, levels=None))]
fn grid_cost_to_go<'py>(
    py: Python<'py>,
    blocked: &Bound<'py, PyAny>,
    goals: Vec<(i64, i64)>,
    cell_cost: Option<&Bound<'py, PyAny>>,
    levels: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let (cells, h, w) = mask("blocked", blocked)?;
    let costs = cell_cost.map(|c| field("cell_cost", c, Some((h, w)))).transpose()?;
    let levels = levels_of(levels, h, w)?;
    let out = py.detach(|| {
        let grid = Grid::new(&cells, h, w)?;
        grid::cost_to_go(&grid, &goals, costs.as_ref().map(|c| c.0.as_slice()), levels.as_deref())
    }).py()?;
    Ok((array(py, out.cost, h, w), array(py, out.length, h, w)))
}

/// A* shortest path (octile heuristic; frontier ordered by (estimate, cost,
/// cell index)) from `start` to `goal` avoiding the blocked cells and those
/// `extra_blocked` marks: the list of `(row, column)` cells, both ends
/// included, or None when an end is not free or no path exists.
///
/// >>> import numpy as np, safedec_env._core as core
/// >>> blocked = np.zeros((3, 3), dtype=bool); blocked[:2, 1] = True
/// >>> core.grid_astar(blocked, (0, 0), (0, 2))  # no diagonal past the wall's end (the corner rule)
/// [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2)]
/// >>> core.grid_astar(blocked, (0, 0), (0, 2), np.ones((3, 3), dtype=bool)) is None
/// True
#[pyfunction]
#[pyo3(signature = (blocked, start, goal, extra_blocked=None))]
fn grid_astar<'py>(
    py: Python<'py>,
    blocked: &Bound<'py, PyAny>,
    start: (i64, i64),
    goal: (i64, i64),
    extra_blocked: Option<&Bound<'py, PyAny>>,
) -> PyResult<Option<Vec<(usize, usize)>>> {
    let (cells, h, w) = mask("blocked", blocked)?;
    let extra = same_mask("extra_blocked", extra_blocked, h, w)?;
    let path = py.detach(|| {
        let grid = Grid::new(&cells, h, w)?;
        grid::astar(&grid, start, goal, extra.as_deref())
    }).py()?;
    Ok(path.map(|p| to_cells(p, w)))
}

/// Follows a cost-to-go field downhill from `start` to a cell of value 0:
/// each step takes the finite neighbour lower than the current cell that
/// minimises `field[nb] + move cost` (move cost as in `grid_cost_to_go`, with
/// the same `cell_cost`; a diagonal only when both orthogonal neighbours are
/// finite; ties to the first move in the order down, up, right, left, then the
/// diagonals; never to a higher level of the `levels` the field was searched
/// under, whose corner rule reads `blocked`, given with them). At most
/// `max_len` cells; empty when `start` is not finite.
///
/// >>> import numpy as np, safedec_env._core as core
/// >>> cost, _ = core.grid_cost_to_go(np.zeros((1, 4), dtype=bool), [(0, 3)])
/// >>> core.grid_descend(cost, (0, 0))
/// [(0, 0), (0, 1), (0, 2), (0, 3)]
#[pyfunction]
#[pyo3(signature = (field, start, max_len=None, cell_cost=None, levels=None, blocked=None))]
fn grid_descend<'py>(
    py: Python<'py>,
    field: &Bound<'py, PyAny>,
    start: (i64, i64),
    max_len: Option<usize>,
    cell_cost: Option<&Bound<'py, PyAny>>,
    levels: Option<&Bound<'py, PyAny>>,
    blocked: Option<&Bound<'py, PyAny>>,
) -> PyResult<Vec<(usize, usize)>> {
    let (values, h, w) = self::field("field", field, None)?;
    let costs = cell_cost.map(|c| self::field("cell_cost", c, Some((h, w)))).transpose()?;
    let one_way = match (levels_of(levels, h, w)?, same_mask("blocked", blocked, h, w)?) {
        (Some(levels), Some(blocked)) => Some((blocked, levels)),
        (None, None) => None,
        _ => {
            let message = "levels and blocked go together: pass the levels and the blocked grid the field was searched with";
            return Err(to_py(Error::InvalidArgument(message.into())));
        }
    };
    let one_way_ref = one_way.as_ref().map(|(b, l)| (b.as_slice(), l.as_slice()));
    let path = py.detach(|| grid::descend(&values, h, w, start, max_len, costs.as_ref().map(|c| c.0.as_slice()), one_way_ref)).py()?;
    Ok(to_cells(path, w))
}

/// Connected components of the free cells (neither `blocked` nor
/// `extra_blocked`) under the same moves: an int32 array of the grid's shape,
/// -1 on blocked cells, components numbered from 0 in row-major order of their
/// first cell. A path joins two free cells iff their labels are equal.
///
/// >>> import numpy as np, safedec_env._core as core
/// >>> blocked = np.zeros((2, 3), dtype=bool); blocked[:, 1] = True
/// >>> core.grid_components(blocked).tolist()
/// [[0, -1, 1], [0, -1, 1]]
#[pyfunction]
#[pyo3(signature = (blocked, extra_blocked=None))]
fn grid_components<'py>(
    py: Python<'py>,
    blocked: &Bound<'py, PyAny>,
    extra_blocked: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<i32>>> {
    let (cells, h, w) = mask("blocked", blocked)?;
    let extra = same_mask("extra_blocked", extra_blocked, h, w)?;
    let labels = py.detach(|| {
        let grid = Grid::new(&cells, h, w)?;
        grid::components(&grid, extra.as_deref())
    }).py()?;
    Ok(Array2::from_shape_vec((h, w), labels).expect("one label per cell").into_pyarray(py))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(grid_cost_to_go, m)?)?;
    m.add_function(wrap_pyfunction!(grid_astar, m)?)?;
    m.add_function(wrap_pyfunction!(grid_descend, m)?)?;
    m.add_function(wrap_pyfunction!(grid_components, m)?)?;
    Ok(())
}

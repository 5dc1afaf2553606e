//! Python class `Region` and functions `region_distances`, `wrap_angle` over
//! `safedec_core::geometry` and `safedec_core::model::wrap_angle`: the
//! planar geometry the spec is judged with, for callers that place regions or
//! plan around them (the MuJoCo scene), so that they measure what the
//! monitor measures.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use safedec_core::geometry::{Region, Regions};
use safedec_core::Error;

use crate::arrays::read_obj;
use crate::errors::{to_py, IntoPyResult};
use crate::config::{to_json, to_py as json_to_py};
use crate::spec::regions_from;
use safedec_core::value;

/// `(xs, ys)` of an (M, 2) array of finite real points (the shared reader
/// refuses complex, datetime and text arrays).
fn points(points: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let (data, shape) = read_obj("points", points, &[2])?;
    if shape[1] != 2 {
        return Err(to_py(Error::Shape(format!(
            "points must have shape (M, 2) (one [x, y] per row), got ({}, {})",
            shape[0], shape[1]
        ))));
    }
    let xs: Vec<f64> = data.iter().step_by(2).copied().collect();
    let ys: Vec<f64> = data.iter().skip(1).step_by(2).copied().collect();
    if let Some(k) = xs.iter().zip(&ys).position(|(x, y)| !(x.is_finite() && y.is_finite())) {
        return Err(to_py(Error::NonFinite(format!(
            "point {k} is [{}, {}]; every point must be finite",
            xs[k], ys[k]
        ))));
    }
    Ok((xs, ys))
}

/// Distances of every point to every region, positive inside when `signed`
/// (the robustness of `in(R)`), else the unsigned `dist(R)` (0 inside):
/// shape (K, M), rows in the order of the `regions` dict. Regions are the
/// spec's format (`{"type": "box", "min": .., "max": ..}`, `"circle"`,
/// `"polygon"`) and are validated as a spec validates them. Releases the GIL.
///
/// >>> import safedec_env._core as core
/// >>> regions = {"room": {"type": "box", "min": [0.0, 0.0], "max": [4.0, 2.0]},
/// ...            "lamp": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}}
/// >>> core.region_distances(regions, [[1.0, 1.0], [7.0, 6.0]]).tolist()
/// [[1.0, -5.0], [-0.41421356237309515, -8.219544457292887]]
/// >>> core.region_distances(regions, [[1.0, 1.0]], signed=False).tolist()
/// [[0.0], [0.41421356237309515]]
#[pyfunction]
#[pyo3(signature = (regions, points, signed=true))]
fn region_distances<'py>(
    py: Python<'py>,
    regions: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    signed: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    if regions.cast::<PyDict>().is_err() {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "regions must be a dict mapping names to region dicts, e.g. {\"hazard\": {\"type\": \"circle\", \"center\": [1, 2], \"radius\": 0.5}}",
        ));
    }
    let regions: Regions = regions_from(Some(regions))?;
    let (xs, ys) = self::points(points)?;
    let m = xs.len();
    let out = py.detach(|| {
        let mut out = vec![0.0; regions.len() * m];
        for (region, row) in regions.regions().iter().zip(out.chunks_exact_mut(m.max(1))) {
            if signed {
                region.signed_distances_with(&xs, &ys, row, |d| d);
            } else {
                region.signed_distances_with(&xs, &ys, row, |d| (-d).max(0.0));
            }
        }
        out
    });
    PyArray1::from_vec(py, out).reshape([regions.len(), m])
}

/// Wrap an angle (radians) into (-pi, pi], as the unicycle does; angles
/// already in range come back bit for bit.
///
/// >>> import math, safedec_env._core as core
/// >>> core.wrap_angle(3 * math.pi / 2) == -math.pi / 2, core.wrap_angle(-math.pi) == math.pi
/// (True, True)
#[pyfunction]
fn wrap_angle(theta: f64) -> PyResult<f64> {
    if !theta.is_finite() {
        return Err(to_py(Error::NonFinite(format!("cannot wrap the angle {theta}; give a finite number"))));
    }
    Ok(safedec_core::model::wrap_angle(theta))
}

/// One validated region of the floor plane, in the spec's format, with the
/// core's distances: `signed_distance(x, y)` (positive inside: the
/// robustness of `in(R)`), `distance(x, y)` (`dist(R)`, 0 inside), and the
/// batch forms over (M, 2) points. Polygons must be convex (either winding;
/// stored counter-clockwise).
///
/// >>> import safedec_env._core as core
/// >>> tri = core.Region({"type": "polygon", "vertices": [[0, 0], [2, 0], [0, 2]]})
/// >>> tri.signed_distance(0.5, 0.5), tri.distance(3.0, -1.0)
/// (0.5, 1.4142135623730951)
/// >>> tri.signed_distances([[0.5, 0.5], [-1.0, 0.0]]).tolist()
/// [0.5, -1.0]
#[pyclass(module = "safedec_env._core", name = "Region", frozen)]
pub struct PyRegion {
    inner: Region,
}

impl PyRegion {
    /// The signed distance of every point, mapped by `then`.
    fn each<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>, then: impl Fn(f64) -> f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (xs, ys) = self::points(points)?;
        let mut out = vec![0.0; xs.len()];
        self.inner.signed_distances_with(&xs, &ys, &mut out, then);
        Ok(PyArray1::from_vec(py, out))
    }
}

#[pymethods]
impl PyRegion {
    #[new]
    fn new(shape: &Bound<'_, PyAny>) -> PyResult<Self> {
        let parsed = value::region("region", &to_json(shape)?).py()?;
        Ok(PyRegion { inner: Region::new("region", parsed).py()? })
    }

    /// Euclidean distance to the boundary, positive inside, negative outside.
    fn signed_distance(&self, x: f64, y: f64) -> PyResult<f64> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(to_py(Error::NonFinite(format!("point [{x}, {y}] must be finite"))));
        }
        Ok(self.inner.signed_distance(x, y))
    }

    /// Distance from the point to the region (0 inside).
    fn distance(&self, x: f64, y: f64) -> PyResult<f64> {
        Ok((-self.signed_distance(x, y)?).max(0.0))
    }

    /// `signed_distance` of every row of an (M, 2) array: (M,).
    fn signed_distances<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.each(py, points, |d| d)
    }

    /// `distance` of every row of an (M, 2) array: (M,).
    fn distances<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.each(py, points, |d| (-d).max(0.0))
    }

    /// The shape as a dict in the spec's format (polygons counter-clockwise).
    #[getter]
    fn shape<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &value::region_value(self.inner.shape()))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyRegion>().is_ok_and(|o| o.get().inner == self.inner)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("Region({})", self.shape(py)?.repr()?))
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let shape = slf.get().shape(py)?;
        Ok((py.get_type::<PyRegion>().into_any(), PyTuple::new(py, [shape.into_any()])?))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRegion>()?;
    m.add_function(wrap_pyfunction!(region_distances, m)?)?;
    m.add_function(wrap_pyfunction!(wrap_angle, m)?)?;
    Ok(())
}

//! Python classes `Spec` and `Monitor`, and the function `named_spec`.

use std::sync::Arc;

use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2, PyArrayLike3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use safedec_core::geometry::{Regions, Shape};
use safedec_core::stl::{printer, Monitor as CoreMonitor, NamedSpec, Spec as CoreSpec, DEFAULT_VARIABLES};
use safedec_core::Error;

use crate::errors::IntoPyResult;

/// Contiguous row-major copy (or view) of a 2-D float array.
fn rows<'py>(array: &PyArrayLike2<'py, f64, AllowTypeChange>) -> Vec<f64> {
    let view = array.as_array();
    match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    }
}

pub(crate) fn shape_region(name: &str, shape: &Bound<'_, PyAny>) -> PyResult<Shape> {
    let bad = |message: String| crate::errors::to_py(Error::Region { name: name.to_string(), message });
    let dict = shape.cast::<PyDict>().map_err(|_| {
        bad("a region is a dict such as {\"type\": \"box\", \"min\": [x0, y0], \"max\": [x1, y1]}".into())
    })?;
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        dict.get_item(key)?.ok_or_else(|| bad(format!("missing key `{key}`")))
    };
    let point = |key: &str| -> PyResult<[f64; 2]> {
        let v: Vec<f64> = get(key)?.extract().map_err(|_| bad(format!("`{key}` must be two numbers [x, y]")))?;
        <[f64; 2]>::try_from(v.as_slice()).map_err(|_| bad(format!("`{key}` must be two numbers [x, y]")))
    };
    let kind: String = get("type")?.extract().map_err(|_| bad("`type` must be a string".into()))?;
    match kind.as_str() {
        "box" => Ok(Shape::Box { min: point("min")?, max: point("max")? }),
        "circle" => Ok(Shape::Circle {
            center: point("center")?,
            radius: get("radius")?.extract().map_err(|_| bad("`radius` must be a number".into()))?,
        }),
        "polygon" => {
            let vertices: Vec<Vec<f64>> = get("vertices")?
                .extract()
                .map_err(|_| bad("`vertices` must be a list of [x, y] pairs".into()))?;
            let vertices = vertices
                .into_iter()
                .map(|v| <[f64; 2]>::try_from(v.as_slice()))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|_| bad("`vertices` must be a list of [x, y] pairs".into()))?;
            Ok(Shape::Polygon { vertices })
        }
        other => Err(bad(format!("unknown region type `{other}`; use \"box\", \"circle\" or \"polygon\""))),
    }
}

pub(crate) fn regions_from(regions: Option<&Bound<'_, PyAny>>) -> PyResult<Regions> {
    let mut out = Regions::new();
    let Some(regions) = regions else { return Ok(out) };
    if regions.is_none() {
        return Ok(out);
    }
    let dict = regions
        .cast::<PyDict>()
        .map_err(|_| PyTypeError::new_err("regions must be a dict mapping names to region dicts, or None"))?;
    for (name, shape) in dict.iter() {
        let name: String = name.extract().map_err(|_| PyTypeError::new_err("region names must be strings"))?;
        let shape = shape_region(&name, &shape)?;
        out.insert(&name, shape).py()?;
    }
    Ok(out)
}

pub(crate) fn region_dict<'py>(py: Python<'py>, shape: &Shape) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match shape {
        Shape::Box { min, max } => {
            d.set_item("type", "box")?;
            d.set_item("min", min.to_vec())?;
            d.set_item("max", max.to_vec())?;
        }
        Shape::Circle { center, radius } => {
            d.set_item("type", "circle")?;
            d.set_item("center", center.to_vec())?;
            d.set_item("radius", *radius)?;
        }
        Shape::Polygon { vertices } => {
            d.set_item("type", "polygon")?;
            let vs: Vec<Vec<f64>> = vertices.iter().map(|v| v.to_vec()).collect();
            d.set_item("vertices", vs)?;
        }
    }
    Ok(d)
}

/// An STL specification over named state variables and planar regions.
///
/// >>> import safedec_env as sd
/// >>> spec = sd.Spec("G (x > 0) and F[0,2] (y >= 1)", variables=("x", "y"))
/// >>> str(spec)
/// 'G (x > 0) and F[0,2] (y >= 1)'
/// >>> spec.robustness([[1.0, 0.0], [2.0, 3.0]])
/// 1.0
#[pyclass(module = "safedec_env._core", name = "Spec", frozen)]
pub struct PySpec {
    pub inner: Arc<CoreSpec>,
}

#[pymethods]
impl PySpec {
    #[new]
    #[pyo3(signature = (text, regions=None, variables=None))]
    fn new(text: &str, regions: Option<&Bound<'_, PyAny>>, variables: Option<Vec<String>>) -> PyResult<Self> {
        let variables = variables.unwrap_or_else(|| DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect());
        let regions = regions_from(regions)?;
        Ok(PySpec { inner: Arc::new(CoreSpec::parse(text, &variables, regions).py()?) })
    }

    /// The state variables, in state-vector order.
    #[getter]
    fn variables<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.inner.variables())
    }

    /// The regions as a dict name -> shape dict (a copy).
    #[getter]
    fn regions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let regions = self.inner.regions();
        for (name, region) in regions.names().iter().zip(regions.regions()) {
            let shape = region.shape();
            d.set_item(name, region_dict(py, shape)?)?;
        }
        Ok(d)
    }

    /// Steps ahead the spec's value at t looks (None: unbounded).
    #[getter]
    fn horizon(&self) -> Option<u64> {
        self.inner.formula().future_horizon()
    }

    /// Robustness at time 0 of a trace of shape (T, n).
    fn robustness(&self, py: Python<'_>, trace: PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<f64> {
        let data = self.trace_data(&trace)?;
        let spec = self.inner.clone();
        py.detach(move || spec.robustness(&data)).py()
    }

    /// Robustness at every time step of a trace of shape (T, n): an array (T,).
    fn robustness_trace<'py>(
        &self,
        py: Python<'py>,
        trace: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let data = self.trace_data(&trace)?;
        let spec = self.inner.clone();
        let values = py.detach(move || spec.robustness_trace(&data)).py()?;
        Ok(PyArray1::from_vec(py, values))
    }

    /// A new online monitor of this spec, with an empty trace.
    fn monitor(&self) -> PyMonitor {
        PyMonitor::new(self.inner.clone())
    }

    /// The syntax tree, one node a line.
    fn tree(&self) -> String {
        printer::print_tree(self.inner.formula(), self.inner.variables(), self.inner.regions().names())
    }

    fn __str__(&self) -> String {
        self.inner.to_text()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let regions = self.regions(py)?;
        let names: Vec<String> = regions.keys().iter().map(|k| k.to_string()).collect();
        Ok(format!(
            "Spec({:?}, variables={:?}, regions=[{}])",
            self.inner.to_text(),
            self.inner.variables(),
            names.join(", ")
        ))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PySpec>().is_ok_and(|o| *o.get().inner == *self.inner)
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        self.inner.to_text().hash(&mut h);
        h.finish()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let this = slf.get();
        let args = PyTuple::new(
            py,
            [
                this.inner.to_text().into_pyobject(py)?.into_any(),
                this.regions(py)?.into_any(),
                PyList::new(py, this.inner.variables())?.into_any(),
            ],
        )?;
        Ok((py.get_type::<PySpec>().into_any(), args))
    }
}

impl PySpec {
    fn trace_data(&self, trace: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<Vec<f64>> {
        let shape = trace.shape();
        let dim = self.inner.dim();
        if shape[1] != dim {
            return Err(crate::errors::to_py(Error::Shape(format!(
                "trace has shape ({}, {}), expected (T, {dim}) for variables ({})",
                shape[0],
                shape[1],
                self.inner.variables().join(", ")
            ))));
        }
        Ok(rows(trace))
    }
}

/// The online monitor of a spec: push executed states, peek at candidates.
///
/// >>> import numpy as np, safedec_env as sd
/// >>> m = sd.Spec("G (x < 3)", variables=("x",)).monitor()
/// >>> m.push([1.0])
/// 2.0
/// >>> m.peek(np.array([[0.5], [4.0]])).tolist()
/// [2.0, -1.0]
/// >>> len(m)
/// 1
#[pyclass(module = "safedec_env._core", name = "Monitor")]
pub struct PyMonitor {
    inner: CoreMonitor,
    /// The pushed states, so a monitor pickles (replayed on load).
    history: Vec<f64>,
}

impl PyMonitor {
    pub fn new(spec: Arc<CoreSpec>) -> Self {
        PyMonitor { inner: CoreMonitor::new(spec), history: Vec::new() }
    }

    /// A monitor over a core monitor and the states it was pushed (a shield's copy).
    pub(crate) fn from_core(inner: CoreMonitor, history: Vec<f64>) -> Self {
        PyMonitor { inner, history }
    }
}

#[pymethods]
impl PyMonitor {
    #[new]
    fn py_new(spec: &PySpec) -> Self {
        PyMonitor::new(spec.inner.clone())
    }

    /// The monitored spec.
    #[getter]
    fn spec(&self) -> PySpec {
        PySpec { inner: self.inner.spec().clone() }
    }

    /// Appends the executed state (n,) and returns the new prefix's robustness.
    fn push(&mut self, state: PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<f64> {
        let view = state.as_array();
        let state: Vec<f64> = view.iter().copied().collect();
        let value = self.inner.push(&state).py()?;
        self.history.extend_from_slice(&state);
        Ok(value)
    }

    /// Robustness of the prefix pushed so far.
    fn robustness(&self) -> PyResult<f64> {
        self.inner.robustness().py()
    }

    /// Robustness of the prefix extended by each candidate state: (A, n) -> (A,).
    fn peek<'py>(
        &mut self,
        py: Python<'py>,
        candidates: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let count = candidates.shape()[0];
        let data = self.candidate_rows(candidates.as_array(), candidates.shape()[1], "candidates (A, n)")?;
        let mut out = vec![0.0; count];
        let inner = &mut self.inner;
        py.detach(|| inner.peek(&data, &mut out)).py()?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Robustness of the prefix extended by each candidate sequence: (A, H, n) -> (A,).
    fn peek_sequences<'py>(
        &mut self,
        py: Python<'py>,
        candidates: PyArrayLike3<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let shape = candidates.shape().to_vec();
        let data = self.candidate_rows(candidates.as_array(), shape[2], "candidates (A, H, n)")?;
        let mut out = vec![0.0; shape[0]];
        let inner = &mut self.inner;
        py.detach(|| inner.peek_sequences(&data, shape[1], &mut out)).py()?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Forgets the trace.
    fn reset(&mut self) {
        self.inner.reset();
        self.history.clear();
    }

    /// Whether push/peek cost O(1) in the trace length (see the docs).
    #[getter]
    fn is_incremental(&self) -> bool {
        self.inner.is_incremental()
    }

    /// The pushed states as an array (len, n).
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat = PyArray1::from_vec(py, self.history.clone());
        flat.reshape([self.inner.len(), self.inner.dim()]).map(|a| a.into_any())
    }

    fn copy(&self) -> Self {
        PyMonitor { inner: self.inner.clone(), history: self.history.clone() }
    }

    fn __copy__(&self) -> Self {
        self.copy()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.copy()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!("Monitor({:?}, len={})", self.inner.spec().to_text(), self.inner.len())
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let this = slf.borrow();
        let restore = py.import("safedec_env._core")?.getattr("_monitor_from_history")?;
        let spec = Bound::new(py, PySpec { inner: this.inner.spec().clone() })?;
        let args = PyTuple::new(
            py,
            [spec.into_any(), PyArray1::from_vec(py, this.history.clone()).into_any()],
        )?;
        Ok((restore, args))
    }
}

impl PyMonitor {
    /// The candidates' values, row-major, after checking their last axis.
    fn candidate_rows<D: numpy::ndarray::Dimension>(
        &self,
        view: numpy::ndarray::ArrayView<'_, f64, D>,
        width: usize,
        what: &str,
    ) -> PyResult<Vec<f64>> {
        let dim = self.inner.dim();
        if width != dim {
            return Err(crate::errors::to_py(Error::Shape(format!(
                "{what}: the last axis has {width} values, expected {dim} ({})",
                self.inner.spec().variables().join(", ")
            ))));
        }
        // One copy, straight from the (possibly non-contiguous) array.
        Ok(match view.as_slice() {
            Some(s) => s.to_vec(),
            None => view.iter().copied().collect(),
        })
    }
}

/// Rebuilds a pickled monitor by replaying its states.
#[pyfunction]
fn _monitor_from_history(spec: &PySpec, history: PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<PyMonitor> {
    let mut monitor = PyMonitor::new(spec.inner.clone());
    let data: Vec<f64> = history.as_array().iter().copied().collect();
    let dim = spec.inner.dim();
    for state in data.chunks(dim) {
        monitor.inner.push(state).py()?;
    }
    monitor.history = data;
    Ok(monitor)
}

/// One of the paper's specs over `regions`, with regions in roles.
///
/// Roles: avoid(unsafe=[...]), ordered(first=..., avoid=...),
/// no_return(region=...), geofence(allowed=[...]); list roles default to
/// every region.
///
/// >>> import safedec_env as sd
/// >>> regions = {"hazard": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}}
/// >>> str(sd.named_spec("avoid", regions))
/// 'G not in(hazard)'
#[pyfunction]
#[pyo3(signature = (name, regions, variables=None, **roles))]
fn named_spec(
    name: &str,
    regions: &Bound<'_, PyAny>,
    variables: Option<Vec<String>>,
    roles: Option<&Bound<'_, PyDict>>,
) -> PyResult<PySpec> {
    let regions = regions_from(Some(regions))?;
    let mut role_list = Vec::new();
    if let Some(roles) = roles {
        for (k, v) in roles.iter() {
            let names: Vec<String> = match v.extract::<String>() {
                Ok(one) => vec![one],
                Err(_) => v.extract().map_err(|_| PyTypeError::new_err(format!("role `{k}` takes a region name or a list of names")))?,
            };
            role_list.push((k.extract::<String>()?, names));
        }
    }
    let named = NamedSpec::from_roles(name, &regions, &role_list).py()?;
    let variables = variables.unwrap_or_else(|| DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect());
    Ok(PySpec { inner: Arc::new(CoreSpec::parse(&named.text(), &variables, regions).py()?) })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpec>()?;
    m.add_class::<PyMonitor>()?;
    m.add_function(wrap_pyfunction!(named_spec, m)?)?;
    m.add_function(wrap_pyfunction!(_monitor_from_history, m)?)?;
    let names: Vec<&str> = safedec_core::stl::NAMED_SPECS.iter().map(|(n, _)| *n).collect();
    m.add("NAMED_SPECS", PyTuple::new(m.py(), names)?)?;
    Ok(())
}

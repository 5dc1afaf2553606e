//! Python classes `Spec` and `Monitor`, and the function `named_spec`.

use std::sync::Arc;

use std::sync::{Mutex, MutexGuard};

use numpy::ndarray::{Ix1, Ix2, Ix3};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use safedec_core::geometry::Regions;
use safedec_core::value;
use safedec_core::stl::{printer, Monitor as CoreMonitor, NamedSpec, Spec as CoreSpec, DEFAULT_VARIABLES};
use safedec_core::Error;

use crate::arrays::{copy, real_array, zeros};
use crate::config::{to_json, to_py};
use crate::errors::{guarded, IntoPyResult};

pyo3::create_exception!(
    safedec_env._core,
    RangeWarning,
    pyo3::exceptions::PyUserWarning,
    "A pushed state has a variable outside the spec's declared range (once an episode). The state is used as \
     observed; the intervals still assume that later samples stay within the ranges, so widen the declaration."
);

pyo3::create_exception!(
    safedec_env._core,
    LinearCostWarning,
    pyo3::exceptions::PyUserWarning,
    "The spec's online monitor costs time linear in the trace length at every step (a future operator without a \
     bound under another temporal operator, or a window longer than 10,000 steps). Given once per spec by \
     `Spec.monitor()`, `Shield` and `SafeDecWrapper`; the message names the sub-formula and a bounded rewrite. \
     Silence it with `warnings.filterwarnings(\"ignore\", category=safedec_env.LinearCostWarning)`."
);

/// Gives the `LinearCostWarning` for `spec` if its monitor is linear, the
/// first time a monitor is built over it (or over a copy of it): every
/// binding that builds a monitor calls this (`Spec.monitor()`, `Shield`,
/// `VectorShield`, a shield's `reset(spec)`).
pub(crate) fn warn_linear_cost(py: Python<'_>, spec: &Arc<CoreSpec>) -> PyResult<()> {
    if !spec.first_announcement() {
        return Ok(());
    }
    let spec = spec.clone();
    let found = py.detach(move || guarded(|| Ok(safedec_core::stl::linear_cost(&spec))))?;
    match found {
        None => Ok(()),
        Some(cost) => PyErr::warn(
            py,
            &py.get_type::<LinearCostWarning>(),
            &std::ffi::CString::new(cost.message()).unwrap_or_default(),
            1,
        ),
    }
}

/// Declared variable ranges from Python (`safedec_core::value::ranges`).
pub(crate) fn ranges_from(ranges: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<(String, f64, f64)>>> {
    ranges.map_or(Ok(None), |r| value::ranges(&to_json(r)?).py())
}

/// `spec` with `ranges` declared (unchanged when `None`).
pub(crate) fn with_ranges(spec: Arc<CoreSpec>, ranges: Option<&[(String, f64, f64)]>) -> PyResult<Arc<CoreSpec>> {
    match ranges {
        None => Ok(spec),
        Some(r) => Ok(Arc::new(guarded(|| spec.with_ranges(r))?)),
    }
}

/// Issues the monitor's pending `RangeWarning`, if any.
pub(crate) fn warn_range(py: Python<'_>, message: Option<String>) -> PyResult<()> {
    match message {
        None => Ok(()),
        Some(m) => PyErr::warn(py, &py.get_type::<RangeWarning>(), &std::ffi::CString::new(m).unwrap_or_default(), 1),
    }
}

/// Regions from Python: a dict name -> region dict, or None (`safedec_core::value::regions`).
pub(crate) fn regions_from(regions: Option<&Bound<'_, PyAny>>) -> PyResult<Regions> {
    regions.map_or(Ok(Regions::new()), |r| value::regions(&to_json(r)?).py())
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
    #[pyo3(signature = (text, regions=None, variables=None, ranges=None))]
    fn new(text: &str, regions: Option<&Bound<'_, PyAny>>, variables: Option<Vec<String>>, ranges: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let variables = variables.unwrap_or_else(|| DEFAULT_VARIABLES.iter().map(|s| s.to_string()).collect());
        let regions = regions_from(regions)?;
        let spec = Arc::new(guarded(|| CoreSpec::parse(text, &variables, regions))?);
        Ok(PySpec { inner: with_ranges(spec, ranges_from(ranges)?.as_deref())? })
    }

    /// The declared variable ranges: a dict name -> (lo, hi) of the
    /// variables that have one (empty: none). Samples not yet seen are
    /// assumed within them by `Monitor.peek_bounds` and the shield's
    /// `rule="possible"` / `"certain"` (docs/design/intervals.md).
    #[getter]
    fn ranges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, lo, hi) in self.inner.declared_ranges() {
            d.set_item(name, (lo, hi))?;
        }
        Ok(d)
    }

    /// This spec with the variable ranges `ranges` declared (a dict name ->
    /// (lo, hi), a side None for unbounded; replaces earlier ones, `{}`
    /// removes them): an interval's unknown samples then keep each variable
    /// within its range.
    ///
    /// >>> import safedec_env as sd
    /// >>> m = sd.Spec("F[0,5] x > 3", variables=("x",)).with_ranges({"x": (-2.4, 2.4)}).monitor()
    /// >>> [b.tolist() for b in m.peek_bounds([[0.0]])]   # x never reaches 3: violated at once
    /// [[-3.0], [-0.6000000000000001]]
    fn with_ranges(&self, ranges: &Bound<'_, PyAny>) -> PyResult<PySpec> {
        let declared = ranges_from(Some(ranges))?.unwrap_or_default();
        Ok(PySpec { inner: with_ranges(self.inner.clone(), Some(&declared))? })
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
            d.set_item(name, to_py(py, &value::region_value(region.shape()))?)?;
        }
        Ok(d)
    }

    /// Steps ahead the spec's value at t looks (None: unbounded).
    #[getter]
    fn horizon(&self) -> Option<u64> {
        self.inner.formula().future_horizon()
    }

    /// Robustness at time 0 of a trace of shape (T, n).
    fn robustness(&self, py: Python<'_>, trace: &Bound<'_, PyAny>) -> PyResult<f64> {
        let data = self.trace_data(trace)?;
        let spec = self.inner.clone();
        py.detach(move || guarded(|| spec.robustness(&data)))
    }

    /// Robustness at every time step of a trace of shape (T, n): an array (T,).
    fn robustness_trace<'py>(&self, py: Python<'py>, trace: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let data = self.trace_data(trace)?;
        let spec = self.inner.clone();
        let values = py.detach(move || guarded(|| spec.robustness_trace(&data)))?;
        Ok(PyArray1::from_vec(py, values))
    }

    /// A new online monitor of this spec, with an empty trace. With
    /// `keep_history=True` it also keeps the pushed states for `history()`
    /// (memory growing with the trace); otherwise its memory is bounded by
    /// the spec when `is_incremental`.
    ///
    /// The first monitor of a spec whose monitor costs time linear in the
    /// trace at every step gives a `LinearCostWarning` naming the
    /// sub-formula and a bounded rewrite (see `linear_cost()`).
    #[pyo3(signature = (keep_history=false))]
    fn monitor(&self, py: Python<'_>, keep_history: bool) -> PyResult<PyMonitor> {
        warn_linear_cost(py, &self.inner)?;
        Ok(PyMonitor::new(self.inner.clone(), keep_history))
    }

    /// Why the online monitor of this spec costs time linear in the trace
    /// length at every step, or None when it is incremental: a dict with
    /// `culprit` (the sub-formula that makes it so), `steps` (its window,
    /// None when unbounded), `rewrite` (the spec with bounded windows, which
    /// the monitor runs incrementally; None if none was found) and
    /// `message`.
    ///
    /// >>> import safedec_env as sd
    /// >>> sd.Spec("G (x > 0 -> F y > 0)").linear_cost()["rewrite"]
    /// 'G (x > 0 -> F[0,100] (y > 0))'
    /// >>> sd.Spec("G (x > 0 -> F[0,20] y > 0)").linear_cost() is None
    /// True
    fn linear_cost<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let spec = self.inner.clone();
        let Some(cost) = py.detach(move || guarded(|| Ok(safedec_core::stl::linear_cost(&spec))))? else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("culprit", &cost.culprit)?;
        d.set_item("steps", cost.steps)?;
        d.set_item("rewrite", &cost.rewrite)?;
        d.set_item("message", cost.message())?;
        Ok(Some(d))
    }

    /// The sub-formulas decided only by later samples: a list of
    /// `(text, kind, steps)`, kind "deadline" (F, U: must happen within
    /// `steps`), "window" (G, W: must hold throughout) or "next" (X);
    /// `steps` None when unbounded.
    ///
    /// >>> import safedec_env as sd
    /// >>> sd.Spec("G (p > 0.5 -> F[0,20] p < 0.5)", variables=("p",)).open_obligations()
    /// [('G (p > 0.5 -> F[0,20] (p < 0.5))', 'window', None), ('F[0,20] (p < 0.5)', 'deadline', 20)]
    fn open_obligations(&self) -> PyResult<Vec<(String, &'static str, Option<u64>)>> {
        let spec = self.inner.clone();
        guarded(|| Ok(spec.open_obligations()))
    }

    /// The syntax tree, one node a line.
    fn tree(&self) -> PyResult<String> {
        let spec = self.inner.clone();
        guarded(|| Ok(printer::print_tree(spec.formula(), spec.variables(), spec.regions().names())))
    }

    fn __str__(&self) -> PyResult<String> {
        let spec = self.inner.clone();
        guarded(|| Ok(spec.to_text()))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let regions = self.regions(py)?;
        let names: Vec<String> = regions.keys().iter().map(|k| k.to_string()).collect();
        let ranges: Vec<String> = self.inner.declared_ranges().iter().map(|(n, lo, hi)| format!("{n}: ({lo}, {hi})")).collect();
        let ranges = if ranges.is_empty() { String::new() } else { format!(", ranges={{{}}}", ranges.join(", ")) };
        Ok(format!(
            "Spec({:?}, variables={:?}, regions=[{}]{ranges})",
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
                this.ranges(py)?.into_any(),
            ],
        )?;
        Ok((py.get_type::<PySpec>().into_any(), args))
    }
}

impl PySpec {
    fn trace_data(&self, trace: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let trace = real_array::<Ix2>(trace, "trace")?;
        let shape = trace.shape();
        let dim = self.inner.dim();
        if shape[1] != dim {
            return Err(crate::errors::to_py(Error::Shape(format!(
                "trace has shape ({}, {}), expected (T, {dim}) for variables ({})",
                shape[0],
                shape[1],
                self.inner.variable_listing()
            ))));
        }
        copy(trace.as_array(), "trace")
    }
}

/// The online monitor of a spec: push executed states, peek at candidates.
///
/// Thread safety: every method may be called from any thread. Calls on one
/// monitor are serialised by an internal lock (taken with the GIL released),
/// so concurrent `peek`s and `push`es all succeed, in some order; a `peek`
/// sees the trace before or after a concurrent `push`, never in between.
/// Memory: an incremental monitor (`is_incremental`) stores a number of
/// values bounded by the spec's windows, whatever the trace length; others
/// keep signals as long as the trace. `reset()` frees them.
///
/// >>> import numpy as np, safedec_env as sd
/// >>> m = sd.Spec("G (x < 3)", variables=("x",)).monitor()
/// >>> m.push([1.0])
/// 2.0
/// >>> m.peek(np.array([[0.5], [4.0]])).tolist()
/// [2.0, -1.0]
/// >>> len(m)
/// 1
#[pyclass(module = "safedec_env._core", name = "Monitor", frozen)]
pub struct PyMonitor {
    state: Mutex<MonitorState>,
}

#[derive(Clone)]
struct MonitorState {
    core: CoreMonitor,
    /// The pushed states, only when asked for (`keep_history=True`).
    history: Option<Vec<f64>>,
}

impl PyMonitor {
    pub fn new(spec: Arc<CoreSpec>, keep_history: bool) -> Self {
        let history = keep_history.then(Vec::new);
        PyMonitor { state: Mutex::new(MonitorState { core: CoreMonitor::new(spec), history }) }
    }

    /// A monitor over a copy of a shield's core monitor (no kept history).
    pub(crate) fn from_core(core: CoreMonitor) -> Self {
        PyMonitor { state: Mutex::new(MonitorState { core, history: None }) }
    }

    /// The state, unless an internal error left it broken (then only
    /// `reset()` makes the monitor usable again).
    fn lock(&self) -> PyResult<MutexGuard<'_, MonitorState>> {
        self.state.lock().map_err(|_| {
            crate::errors::to_py(Error::InvalidArgument(
                "this monitor was left unusable by an internal error (reported when it happened); call reset() to start over".into(),
            ))
        })
    }

    /// Runs `f` on the state with the GIL released and panics caught.
    fn with<T: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut MonitorState) -> safedec_core::Result<T> + Send) -> PyResult<T> {
        py.detach(|| {
            let mut state = self.lock()?;
            guarded(|| f(&mut state))
        })
    }

    fn spec_arc(&self) -> PyResult<Arc<CoreSpec>> {
        Ok(self.lock()?.core.spec().clone())
    }
}

#[pymethods]
impl PyMonitor {
    #[new]
    #[pyo3(signature = (spec, keep_history=false))]
    fn py_new(spec: &PySpec, keep_history: bool) -> Self {
        PyMonitor::new(spec.inner.clone(), keep_history)
    }

    /// The monitored spec.
    #[getter]
    fn spec(&self) -> PyResult<PySpec> {
        Ok(PySpec { inner: self.spec_arc()? })
    }

    /// Appends the executed state (n,) and returns the new prefix's robustness.
    fn push(&self, py: Python<'_>, state: &Bound<'_, PyAny>) -> PyResult<f64> {
        let state = copy(real_array::<Ix1>(state, "state")?.as_array(), "state")?;
        let (value, warning) = self.with(py, |m| {
            let value = m.core.push(&state)?;
            if let Some(history) = &mut m.history {
                safedec_core::error::try_reserve(history, state.len(), "the monitor's history")?;
                history.extend_from_slice(&state);
            }
            Ok((value, m.core.take_range_warning()))
        })?;
        warn_range(py, warning)?;
        Ok(value)
    }

    /// Robustness of the prefix pushed so far.
    fn robustness(&self) -> PyResult<f64> {
        self.lock()?.core.robustness().py()
    }

    /// Robustness of the prefix extended by each candidate state: (A, n) -> (A,).
    fn peek<'py>(&self, py: Python<'py>, candidates: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.peeked(py, candidates, false, false)
    }

    /// Robustness of the prefix extended by each candidate sequence: (A, H, n) -> (A,).
    fn peek_sequences<'py>(&self, py: Python<'py>, candidates: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.peeked(py, candidates, true, false)
    }

    /// The robust satisfaction interval of the prefix extended by each
    /// candidate: a pair of arrays `(lower, upper)`, (A,) each, bounding the
    /// robustness of every continuation (the samples after the candidate
    /// unknown, within the spec's declared `ranges` if it has any).
    /// `upper < 0`: violated whatever happens next; `lower > 0`:
    /// satisfied whatever happens next. For a pure safety spec `upper` is
    /// `peek`'s value.
    ///
    /// >>> import safedec_env as sd
    /// >>> m = sd.Spec("G (p > 0.5 -> F[0,3] q > 0.5)", variables=("p", "q")).monitor()
    /// >>> _ = m.push([0.0, 0.0])
    /// >>> m.peek([[1.0, 0.0]]).tolist()        # picked up: the clipped prefix says violated
    /// [-0.5]
    /// >>> [b.tolist() for b in m.peek_bounds([[1.0, 0.0]])]   # but every delivery in time satisfies it
    /// [[-inf], [inf]]
    fn peek_bounds<'py>(&self, py: Python<'py>, candidates: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.peeked(py, candidates, false, true)
    }

    /// `peek_bounds` for candidate sequences (A, H, n): `(lower, upper)`, (A,) each.
    fn peek_sequences_bounds<'py>(&self, py: Python<'py>, candidates: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        self.peeked(py, candidates, true, true)
    }

    /// The robust satisfaction interval `(lower, upper)` of the prefix pushed so far.
    fn bounds(&self, py: Python<'_>) -> PyResult<(f64, f64)> {
        self.with(py, |m| m.core.bounds())
    }

    /// Forgets the trace and frees its memory (also after an internal error).
    fn reset(&self) {
        let mut state = self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        state.core.reset();
        if let Some(history) = &mut state.history {
            *history = Vec::new();
        }
        self.state.clear_poison();
    }

    /// Whether push/peek cost O(1) in the trace length (see the docs).
    #[getter]
    fn is_incremental(&self) -> PyResult<bool> {
        Ok(self.lock()?.core.is_incremental())
    }

    /// Numbers the monitor stores for its trace (bounded when incremental).
    #[getter]
    fn stored_values(&self) -> PyResult<usize> {
        let state = self.lock()?;
        Ok(state.core.stored_values() + state.history.as_ref().map_or(0, Vec::len))
    }

    /// The pushed states as an array (len, n); needs `keep_history=True`.
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let state = self.lock()?;
        let Some(history) = &state.history else {
            return Err(crate::errors::to_py(Error::InvalidArgument(
                "this monitor does not keep its history; create it with spec.monitor(keep_history=True)".into(),
            )));
        };
        let flat = PyArray1::from_vec(py, history.clone());
        flat.reshape([state.core.len(), state.core.dim()]).map(|a| a.into_any())
    }

    fn copy(&self) -> PyResult<Self> {
        Ok(PyMonitor { state: Mutex::new(self.lock()?.clone()) })
    }

    fn __copy__(&self) -> PyResult<Self> {
        self.copy()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> PyResult<Self> {
        self.copy()
    }

    fn __len__(&self) -> PyResult<usize> {
        Ok(self.lock()?.core.len())
    }

    fn __repr__(&self) -> PyResult<String> {
        let state = self.lock()?;
        Ok(format!("Monitor({:?}, len={})", state.core.spec().to_text(), state.core.len()))
    }

    /// Pickles the monitor's state (not its trace, which it need not keep).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let this = slf.get();
        let state = this.lock()?;
        let restore = py.import("safedec_env._core")?.getattr("_monitor_from_snapshot")?;
        let spec = Bound::new(py, PySpec { inner: state.core.spec().clone() })?;
        let history = match &state.history {
            Some(h) => PyArray1::from_vec(py, h.clone()).into_any(),
            None => py.None().into_bound(py),
        };
        let args = PyTuple::new(py, [spec.into_any(), PyArray1::from_vec(py, state.core.snapshot()).into_any(), history])?;
        Ok((restore, args))
    }
}

impl PyMonitor {
    /// The four peeks: candidates (A, n), or sequences (A, H, n); their robustness (A,), or `(lower, upper)`.
    fn peeked<'py>(&self, py: Python<'py>, candidates: &Bound<'py, PyAny>, sequences: bool, bounds: bool) -> PyResult<Bound<'py, PyAny>> {
        let what = if sequences { "candidates (A, H, n)" } else { "candidates (A, n)" };
        let read = |array: numpy::ndarray::ArrayViewD<'_, f64>| Ok::<_, PyErr>((copy(array.view(), what)?, array.shape().to_vec()));
        let (data, shape) = match sequences {
            true => read(real_array::<Ix3>(candidates, "candidates")?.as_array().into_dyn())?,
            false => read(real_array::<Ix2>(candidates, "candidates")?.as_array().into_dyn())?,
        };
        let spec = self.spec_arc()?;
        if shape.last() != Some(&spec.dim()) {
            return Err(crate::errors::to_py(Error::Shape(format!(
                "{what}: the last axis has {} values, expected {} ({})",
                shape.last().unwrap_or(&0),
                spec.dim(),
                spec.variable_listing()
            ))));
        }
        let (count, horizon) = (shape[0], if sequences { shape[1] } else { 1 });
        let (mut lower, mut upper) = (zeros(count, "peek's results")?, zeros(if bounds { count } else { 0 }, "peek's results")?);
        self.with(py, |m| match bounds {
            true => m.core.peek_sequences_bounds(&data, horizon, &mut lower, &mut upper),
            false if sequences => m.core.peek_sequences(&data, horizon, &mut lower),
            false => m.core.peek(&data, &mut lower),
        })?;
        match bounds {
            true => (PyArray1::from_vec(py, lower), PyArray1::from_vec(py, upper)).into_pyobject(py).map(|t| t.into_any()),
            false => Ok(PyArray1::from_vec(py, lower).into_any()),
        }
    }
}

/// Rebuilds a pickled monitor from its state.
#[pyfunction]
#[pyo3(signature = (spec, snapshot, history=None))]
fn _monitor_from_snapshot(spec: &PySpec, snapshot: &Bound<'_, PyAny>, history: Option<&Bound<'_, PyAny>>) -> PyResult<PyMonitor> {
    let snapshot = copy(real_array::<Ix1>(snapshot, "snapshot")?.as_array(), "snapshot")?;
    let core = guarded(|| CoreMonitor::restore(spec.inner.clone(), &snapshot))?;
    let history = match history {
        Some(h) if !h.is_none() => Some(copy(real_array::<Ix1>(h, "history")?.as_array(), "history")?),
        _ => None,
    };
    if let Some(h) = &history {
        // the pushed states: as many as the snapshot says, and states
        if h.len() != core.len() * core.dim() || h.iter().any(|v| !v.is_finite()) {
            return Err(crate::errors::to_py(Error::InvalidArgument(
                "the monitor snapshot's history does not match its state (or is damaged)".into(),
            )));
        }
    }
    Ok(PyMonitor { state: Mutex::new(MonitorState { core, history }) })
}

/// Rebuilds a monitor pickled by earlier versions, by replaying its states.
#[pyfunction]
fn _monitor_from_history(spec: &PySpec, history: &Bound<'_, PyAny>) -> PyResult<PyMonitor> {
    let data = copy(real_array::<Ix1>(history, "history")?.as_array(), "history")?;
    let mut core = CoreMonitor::new(spec.inner.clone());
    guarded(|| {
        for state in data.chunks(spec.inner.dim()) {
            core.push(state)?;
        }
        // warned when it was pushed, not again when unpickled
        core.take_range_warning();
        Ok(())
    })?;
    Ok(PyMonitor { state: Mutex::new(MonitorState { core, history: Some(data) }) })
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
#[pyo3(signature = (name, regions, variables=None, ranges=None, **roles))]
fn named_spec(
    name: &str,
    regions: &Bound<'_, PyAny>,
    variables: Option<Vec<String>>,
    ranges: Option<&Bound<'_, PyAny>>,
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
    let spec = Arc::new(guarded(|| CoreSpec::parse(&named.text(), &variables, regions))?);
    Ok(PySpec { inner: with_ranges(spec, ranges_from(ranges)?.as_deref())? })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpec>()?;
    m.add_class::<PyMonitor>()?;
    m.add("RangeWarning", m.py().get_type::<RangeWarning>())?;
    m.add("LinearCostWarning", m.py().get_type::<LinearCostWarning>())?;
    m.add_function(wrap_pyfunction!(named_spec, m)?)?;
    m.add_function(wrap_pyfunction!(_monitor_from_history, m)?)?;
    m.add_function(wrap_pyfunction!(_monitor_from_snapshot, m)?)?;
    let names: Vec<&str> = safedec_core::stl::NAMED_SPECS.iter().map(|(n, _)| *n).collect();
    m.add("NAMED_SPECS", PyTuple::new(m.py(), names)?)?;
    Ok(())
}

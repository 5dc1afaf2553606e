//! Python class `Scores` (one observe's robustness, mask, bias) over `safedec_core::shield::Scores`.

use numpy::PyArray1;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use safedec_core::shield::Scores;

/// The scores of the state just observed: `robustness` (A,) of every
/// action's predicted next state, `mask` (A,) bool (what the mode lets
/// through; `action_mask` the same as int8), `bias` (A,) (RCD's bias relative to the largest, 0 in other
/// modes), `dead_end` and `prefix_robustness`.
#[pyclass(module = "safedec_env._core", name = "Scores", frozen)]
pub struct PyScores {
    pub(crate) robustness: Py<PyArray1<f64>>,
    pub(crate) mask: Py<PyArray1<bool>>,
    pub(crate) action_mask: Py<PyArray1<i8>>,
    /// Made into an array when first read: most steps never read it.
    pub(crate) bias: Vec<f64>,
    pub(crate) bias_array: std::sync::OnceLock<Py<PyArray1<f64>>>,
    #[pyo3(get)]
    pub(crate) dead_end: bool,
    #[pyo3(get)]
    pub(crate) prefix_robustness: f64,
}

impl PyScores {
    pub(crate) fn new(py: Python<'_>, s: &Scores) -> Self {
        PyScores {
            robustness: PyArray1::from_slice(py, &s.robustness).unbind(),
            mask: PyArray1::from_slice(py, &s.mask).unbind(),
            action_mask: PyArray1::from_vec(py, s.mask.iter().map(|&m| m as i8).collect()).unbind(),
            bias: s.bias.clone(),
            bias_array: std::sync::OnceLock::new(),
            dead_end: s.dead_end,
            prefix_robustness: s.prefix_robustness,
        }
    }
}

#[pymethods]
impl PyScores {
    #[getter]
    fn robustness(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.robustness.clone_ref(py)
    }
    #[getter]
    fn mask(&self, py: Python<'_>) -> Py<PyArray1<bool>> {
        self.mask.clone_ref(py)
    }
    /// The mask as int8 (1 = allowed), as Gymnasium's Taxi publishes `info["action_mask"]`.
    #[getter]
    fn action_mask(&self, py: Python<'_>) -> Py<PyArray1<i8>> {
        self.action_mask.clone_ref(py)
    }
    #[getter]
    fn bias(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.bias_array.get_or_init(|| PyArray1::from_slice(py, &self.bias).unbind()).clone_ref(py)
    }

    /// The fields as a plain dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item(intern!(py, "robustness"), self.robustness.clone_ref(py))?;
        d.set_item(intern!(py, "mask"), self.mask.clone_ref(py))?;
        d.set_item(intern!(py, "bias"), self.bias(py))?;
        d.set_item(intern!(py, "dead_end"), self.dead_end)?;
        d.set_item(intern!(py, "prefix_robustness"), self.prefix_robustness)?;
        Ok(d)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.get();
        let restore = py.import("safedec_env._core")?.getattr("_scores_from_fields")?;
        let args = (this.robustness.clone_ref(py), this.mask.clone_ref(py), this.bias(py), this.dead_end, this.prefix_robustness);
        (restore, args).into_pyobject(py)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "Scores(robustness={}, mask={}, dead_end={}, prefix_robustness={})",
            self.robustness.bind(py).repr()?,
            self.mask.bind(py).repr()?,
            if self.dead_end { "True" } else { "False" },
            self.prefix_robustness
        ))
    }
}

/// Rebuilds pickled `Scores`.
#[pyfunction]
pub(crate) fn _scores_from_fields(py: Python<'_>, robustness: Vec<f64>, mask: Vec<bool>, bias: Vec<f64>, dead_end: bool, prefix_robustness: f64) -> PyScores {
    PyScores::new(py, &Scores { robustness, mask, bias, dead_end, prefix_robustness })
}

//! Python class `Scores` (one observe's robustness, mask, bias) over `safedec_core::shield::Scores`.

use numpy::PyArray1;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::OnceLock;

use safedec_core::shield::Scores;

/// The scores of the state just observed: `robustness` (A,) of every
/// action's predicted next state, `mask` (A,) bool (what the mode lets
/// through; `action_mask` the same as int8), `bias` (A,) (RCD's bias relative to the largest, 0 in other
/// modes), `dead_end` and `prefix_robustness`.
#[pyclass(module = "safedec_env._core", name = "Scores", frozen)]
pub struct PyScores {
    scores: Scores,
    /// Each array made when first read: most steps read none of them, or only the action mask.
    robustness: OnceLock<Py<PyArray1<f64>>>,
    mask: OnceLock<Py<PyArray1<bool>>>,
    action_mask: OnceLock<Py<PyArray1<i8>>>,
    bias: OnceLock<Py<PyArray1<f64>>>,
}

impl PyScores {
    pub(crate) fn new(s: &Scores) -> Self {
        PyScores { scores: s.clone(), robustness: OnceLock::new(), mask: OnceLock::new(), action_mask: OnceLock::new(), bias: OnceLock::new() }
    }
}

#[pymethods]
impl PyScores {
    #[getter]
    fn robustness(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.robustness.get_or_init(|| PyArray1::from_slice(py, &self.scores.robustness).unbind()).clone_ref(py)
    }
    #[getter]
    fn mask(&self, py: Python<'_>) -> Py<PyArray1<bool>> {
        self.mask.get_or_init(|| PyArray1::from_slice(py, &self.scores.mask).unbind()).clone_ref(py)
    }
    /// The mask as int8 (1 = allowed), as Gymnasium's Taxi publishes `info["action_mask"]`.
    #[getter]
    pub(crate) fn action_mask(&self, py: Python<'_>) -> Py<PyArray1<i8>> {
        let mask = || PyArray1::from_slice(py, &self.scores.mask.iter().map(|&m| m as i8).collect::<Vec<_>>()).unbind();
        self.action_mask.get_or_init(mask).clone_ref(py)
    }
    #[getter]
    fn bias(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.bias.get_or_init(|| PyArray1::from_slice(py, &self.scores.bias).unbind()).clone_ref(py)
    }
    #[getter]
    fn dead_end(&self) -> bool {
        self.scores.dead_end
    }
    #[getter]
    fn prefix_robustness(&self) -> f64 {
        self.scores.prefix_robustness
    }

    /// The fields as a plain dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item(intern!(py, "robustness"), self.robustness(py))?;
        d.set_item(intern!(py, "mask"), self.mask(py))?;
        d.set_item(intern!(py, "bias"), self.bias(py))?;
        d.set_item(intern!(py, "dead_end"), self.scores.dead_end)?;
        d.set_item(intern!(py, "prefix_robustness"), self.scores.prefix_robustness)?;
        Ok(d)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.get();
        let restore = py.import("safedec_env._core")?.getattr("_scores_from_fields")?;
        let s = &this.scores;
        let args = (s.robustness.clone(), s.mask.clone(), s.bias.clone(), s.dead_end, s.prefix_robustness);
        (restore, args).into_pyobject(py)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "Scores(robustness={}, mask={}, dead_end={}, prefix_robustness={})",
            self.robustness(py).bind(py).repr()?,
            self.mask(py).bind(py).repr()?,
            if self.scores.dead_end { "True" } else { "False" },
            self.scores.prefix_robustness
        ))
    }
}

/// Rebuilds pickled `Scores`.
#[pyfunction]
pub(crate) fn _scores_from_fields(robustness: Vec<f64>, mask: Vec<bool>, bias: Vec<f64>, dead_end: bool, prefix_robustness: f64) -> PyScores {
    PyScores::new(&Scores { robustness, mask, bias, dead_end, prefix_robustness })
}

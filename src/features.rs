//! `SpecFeatures`: the core's spec-aware observation features (lidar of the
//! spec's regions, the spec's progress) for the Python wrapper to copy.

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use safedec_core::features::{LidarConfig, SpecFeatures};

use crate::arrays::{real_array, write, zeros};
use crate::config::PyPose;
use crate::errors::IntoPyResult;
use crate::spec::PySpec;

#[pyclass(module = "safedec_env._core", name = "SpecFeatures")]
pub struct PySpecFeatures {
    inner: SpecFeatures,
}

#[pymethods]
impl PySpecFeatures {
    #[new]
    #[pyo3(signature = (spec, pose, bins=16, max_dist=Some(3.0), exp_gain=1.0))]
    fn new(spec: &PySpec, pose: &PyPose, bins: usize, max_dist: Option<f64>, exp_gain: f64) -> PyResult<Self> {
        let config = LidarConfig { bins, max_dist, exp_gain };
        Ok(PySpecFeatures { inner: SpecFeatures::new(spec.inner.clone(), pose.inner.clone(), config).py()? })
    }
    #[getter]
    fn lidar_shape(&self) -> (usize, usize) {
        self.inner.lidar_shape()
    }
    #[getter]
    fn progress_names(&self) -> Vec<String> {
        self.inner.progress_names().to_vec()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    /// Appends the executed `state`; returns `(lidar (2, bins), progress (P,))`.
    fn push<'py>(&mut self, py: Python<'py>, state: &Bound<'py, PyAny>) -> PyResult<(Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>)> {
        let state: Vec<f64> = real_array::<numpy::Ix1>(state, "state")?.as_array().iter().copied().collect();
        let (channels, bins) = self.inner.lidar_shape();
        let mut lidar = zeros(channels * bins, "lidar")?;
        let mut progress = zeros(self.inner.progress_names().len(), "progress")?;
        self.inner.push(&state, &mut lidar, &mut progress).py()?;
        let n = progress.len();
        Ok((write(py, lidar, &[channels, bins]), write(py, progress, &[n])))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpecFeatures>()
}

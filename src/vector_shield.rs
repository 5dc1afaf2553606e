//! Python class `VectorShield` (B envs' shields, one call per step) over
//! `safedec_core::shield::ShieldBatch`: conversions only; the pipeline is the core's.

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use safedec_core::decode::Draws;
use safedec_core::shield::{Shield, ShieldBatch, ShieldState};

use crate::convert::{columns, to_python};
use crate::errors::{guarded, IntoPyResult};
use pyo3::types::PyTuple;

use crate::arrays::read_obj;
use crate::config::{PyPose, PyShieldConfig};
use crate::decode::uniforms as uniforms_of;
use crate::shield::{from_json, read_mask, state_json, Settings};
use crate::spec::PySpec;

/// `n_envs` shields stepped together (a vector env): one call observes,
/// decides or acts for every env, with the GIL released. The arguments after
/// `n_envs` are `Shield`'s; `dynamics` is a `Unicycle` (predicted natively),
/// or None with `n_actions` and every env's predictions handed to
/// `observe(states, candidates=(B, A, n))`. Each env may have its own spec
/// (`reset(index, spec)`: regions drawn per episode) over the same variables.
///
/// `observe(states (B, n), finished=None, candidates=None, allowed=None)`
/// (`allowed` (B, A): the envs' own action masks, ANDed with the mode's)
/// returns a dict of arrays
/// ("robustness" (B, A), "mask" (B, A), "bias" (B, A), "dead_end" (B,),
/// "prefix_robustness" (B,)); `decide(logits (B, A), greedy, seed)` and
/// `act(actions (B,))` return a dict ("action", "agent_action" int64 (B,),
/// "intervened", "masked", "dead_end", "enforced" bool (B,), "probs" (B, A)).
///
/// >>> import numpy as np, safedec_env as sd
/// >>> spec = sd.Spec("G (x <= 1)")
/// >>> table = [{"name": "ahead", "forward": 0.25}, {"name": "back", "forward": -0.25}, {"name": "stop"}]
/// >>> shields = sd.VectorShield(spec, 2, sd.Unicycle(actions=table), mode="hcd")
/// >>> scores = shields.observe(np.array([[0.0, 0.0, 0.0], [0.9, 0.0, 0.0]]))
/// >>> scores["mask"][:, 0].tolist()      # move_ahead is unsafe only at x = 0.9
/// [True, False]
/// >>> shields.act([0, 0])["action"].tolist()
/// [0, 2]
#[pyclass(module = "safedec_env._core", name = "VectorShield")]
pub struct PyVectorShield {
    inner: ShieldBatch,
    settings: Settings,
}

#[pymethods]
impl PyVectorShield {
    #[new]
    #[pyo3(signature = (spec, n_envs, dynamics=None, n_actions=None, config=None, pose=None, **options))]
    fn new(
        py: Python<'_>,
        spec: &PySpec,
        n_envs: usize,
        dynamics: Option<&Bound<'_, PyAny>>,
        n_actions: Option<usize>,
        config: Option<PyRef<'_, PyShieldConfig>>,
        pose: Option<PyRef<'_, PyPose>>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let settings = Settings::read(spec, dynamics, n_actions, config.as_deref(), pose.as_deref(), options)?;
        crate::spec::warn_linear_cost(py, &settings.spec)?;
        let inner = ShieldBatch::new(settings.build()?, n_envs).py()?;
        Ok(PyVectorShield { inner, settings })
    }

    /// The settings (`ShieldConfig`), presets expanded.
    #[getter]
    fn config(&self) -> PyShieldConfig {
        self.settings.config.clone()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("VectorShield({:?}, n_envs={}, {}, n_actions={})", self.inner.shields()[0].spec().to_text(), self.inner.len(), self.settings.repr(py)?, self.inner.shields()[0].n_actions()))
    }

    /// Pickles as the constructor's arguments and every env's spec and state (`ShieldState` as JSON).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.borrow();
        let shields = this.inner.shields();
        let specs: Vec<PySpec> = shields.iter().map(|s| PySpec { inner: s.spec().clone() }).collect();
        let states = state_json(&shields.iter().map(Shield::state).collect::<Vec<_>>())?;
        let first = PySpec { inner: shields[0].spec().clone() };
        let args = this.settings.args(py, vec![Bound::new(py, first)?.into_any(), shields.len().into_pyobject(py)?.into_any()])?;
        (slf.get_type(), args, (specs, states)).into_pyobject(py)
    }

    fn __setstate__(&mut self, state: (Vec<PyRef<'_, PySpec>>, String)) -> PyResult<()> {
        let (specs, states) = state;
        let states: Vec<ShieldState> = from_json(&states)?;
        for (i, (spec, state)) in specs.iter().zip(&states).enumerate() {
            let shield = self.inner.shield_mut(i).py()?;
            shield.set_spec(spec.inner.clone()).py()?;
            guarded(|| shield.restore(state))?;
        }
        Ok(())
    }

    #[getter]
    fn n_envs(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn mode(&self) -> String {
        self.settings.config.inner.label()
    }

    /// Start a new episode in env `index` (every env if None), optionally
    /// under `spec`; `within_step`: the step that ended the last episode
    /// stays in the record (same-step autoreset, `Shield.reset_within_step`).
    #[pyo3(signature = (index=None, spec=None, within_step=false))]
    fn reset(&mut self, py: Python<'_>, index: Option<usize>, spec: Option<&PySpec>, within_step: bool) -> PyResult<()> {
        if let Some(s) = spec {
            crate::spec::warn_linear_cost(py, &s.inner)?;
        }
        let indices: Vec<usize> = match index {
            Some(i) => vec![i],
            None => (0..self.inner.len()).collect(),
        };
        for i in indices {
            let shield = self.inner.shield_mut(i).py()?;
            let spec = spec.map(|s| s.inner.clone());
            match (within_step, spec) {
                (true, spec) => shield.reset_within_step(spec).py()?,
                (false, Some(s)) => shield.set_spec(s).py()?,
                (false, None) => shield.reset(),
            }
        }
        Ok(())
    }

    /// Observe one state per env (B, n); `finished` (B,) bool marks envs
    /// whose episode ended at that state.
    #[pyo3(signature = (states, finished=None, candidates=None, allowed=None, indices=None))]
    fn observe<'py>(
        &mut self,
        py: Python<'py>,
        states: &Bound<'py, PyAny>,
        finished: Option<Vec<bool>>,
        candidates: Option<&Bound<'py, PyAny>>,
        allowed: Option<&Bound<'py, PyAny>>,
        indices: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (data, _) = read_obj("states", states, &[2])?;
        let rows = indices.as_ref().map_or(self.inner.len(), Vec::len);
        let finished = finished.unwrap_or_else(|| vec![false; rows]);
        let a = self.inner.shields()[0].n_actions();
        let candidates = candidates.filter(|c| !c.is_none()).map(|c| read_obj("candidates", c, &[3]).map(|(d, _)| d)).transpose()?;
        if candidates.is_none() && self.settings.unicycle.is_none() {
            return Err(PyTypeError::new_err(
                "this VectorShield has no Unicycle: hand every env's predictions in with observe(states, candidates=(B, A, n))",
            ));
        }
        let allowed = allowed.filter(|m| !m.is_none()).map(|m| read_mask(m, a)).transpose()?;
        let inner = &mut self.inner;
        py.detach(|| inner.observe_with(&data, candidates.as_deref(), &finished, allowed.as_deref(), indices.as_deref())).py()?;
        columns(py, &self.inner.shields().iter().map(Shield::observed_record).collect::<Vec<_>>())
    }

    /// Decode every env's logits (B, A); see `Shield.decide`.
    #[pyo3(signature = (logits, greedy=true, seed=None))]
    fn decide<'py>(&mut self, py: Python<'py>, logits: &Bound<'py, PyAny>, greedy: bool, seed: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyAny>> {
        let (z, _) = read_obj("logits", logits, &[2])?;
        let b = self.inner.len();
        let drawn = if greedy { (None, Vec::new()) } else { uniforms_of(py, seed, b)? };
        let draws = match (greedy, &drawn) {
            (true, _) => Draws::Greedy,
            (false, (Some(seed), _)) => Draws::Seed(*seed),
            (false, (None, u)) => Draws::Uniforms(u),
        };
        let inner = &mut self.inner;
        let steps = py.detach(|| inner.decide(&z, draws)).py()?;
        columns(py, &steps)
    }

    /// Every env's current episode (`Shield.episode`), as a dict of arrays (B,).
    #[getter]
    fn episode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        columns(py, &self.inner.shields().iter().map(Shield::episode_record).collect::<Vec<_>>())
    }

    /// Every env's step record (`Shield.step_info`), as a dict of arrays
    /// ((B,) or (B, A)): what the vector wrappers publish as `info["safedec"]`;
    /// `per_env`: a list of B dicts instead (SB3's `infos[i]`).
    #[pyo3(signature = (start=0, per_env=false))]
    fn record<'py>(&self, py: Python<'py>, start: i64, per_env: bool) -> PyResult<Bound<'py, PyAny>> {
        let records: Vec<_> = self.inner.shields().iter().map(|s| s.step_record(start, false)).collect();
        if per_env {
            to_python(py, &records)
        } else {
            columns(py, &records)
        }
    }

    /// `Shield.act` for one bare action per env (B,).
    fn act<'py>(&mut self, py: Python<'py>, actions: Vec<usize>) -> PyResult<Bound<'py, PyAny>> {
        let inner = &mut self.inner;
        let steps = py.detach(|| inner.act(&actions)).py()?;
        columns(py, &steps)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }
}

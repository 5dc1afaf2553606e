//! `EnvStep`: one shielded env step (act, the env's own `step`, observe) in
//! a single call from Python.
//!
//! `SafeDecWrapper.step` on its common path did nothing but move values
//! between these three calls, and that Python glue was a third of the
//! wrapper's cost on a cheap env (docs/design/wrapper.md, "The step path").
//! The decisions stay the core's (`Shield::act`, `Shield::commit`, scoring);
//! this only calls them in order and hands the env's own step result back
//! untouched.

use pyo3::gc::PyVisit;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::PyTraverseError;
use pyo3::types::{PyDict, PyInt, PyTuple};

use crate::errors::InvalidArgumentError;
use crate::shield::PyShield;

/// The wrapper's common step as one call: `EnvStep(shield, env, ...)(action)`
/// returns `env.step(executed)`'s own tuple, with the step's record written
/// into its info dict (`Shield.observe(..., info=)`).
///
/// Built by `SafeDecWrapper` at reset when the step needs nothing but the
/// state and the shield: the state is the observation (`env_state=None`) or
/// `env_state()`; the actions are scored by the shield's unicycle, by
/// `step_fn`/`model` (with `actions`), or by the `successors()` the exact
/// lookahead computes; the env's mask, if any, is `info["action_mask"]`
/// (`mask_from_info`).
#[pyclass(module = "safedec_env._core", name = "EnvStep")]
pub struct PyEnvStep {
    shield: Py<PyShield>,
    env: Py<PyAny>,
    /// `env.step`, looked up once.
    env_step: Py<PyAny>,
    /// The action space's `start` (the shield counts actions from 0).
    start: i64,
    step_fn: Option<Py<PyAny>>,
    model: Option<Py<PyAny>>,
    actions: Option<Py<PyAny>>,
    successors: Option<Py<PyAny>>,
    env_state: Option<Py<PyAny>>,
    mask_from_info: bool,
    /// The state whose scoring raised, for the wrapper to explain (taken once).
    failed_state: Option<Py<PyAny>>,
}

#[pymethods]
impl PyEnvStep {
    #[new]
    #[pyo3(signature = (shield, env, start=0, step_fn=None, model=None, actions=None, successors=None, env_state=None, mask_from_info=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        shield: Py<PyShield>,
        env: Py<PyAny>,
        start: i64,
        step_fn: Option<Py<PyAny>>,
        model: Option<Py<PyAny>>,
        actions: Option<Py<PyAny>>,
        successors: Option<Py<PyAny>>,
        env_state: Option<Py<PyAny>>,
        mask_from_info: bool,
    ) -> PyResult<Self> {
        let env_step = env.getattr(py, intern!(py, "step"))?;
        Ok(PyEnvStep { shield, env, env_step, start, step_fn, model, actions, successors, env_state, mask_from_info, failed_state: None })
    }

    /// One step for the agent's `action` (an element of the env's action
    /// space): the executed action is the shield's (`Shield.act`).
    fn __call__<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let value = match action.extract::<i64>() {
            Ok(v) => v,
            // int(action), as the Python path did: floats such as 1.0 are accepted
            Err(_) => py.get_type::<PyInt>().call1((action,))?.extract::<i64>()?,
        };
        let shield = self.shield.bind(py);
        let n = shield.borrow().n_actions_();
        let index = value - self.start;
        if index < 0 || index >= n as i64 {
            let space = self.env.bind(py).getattr(intern!(py, "action_space"))?;
            return Err(InvalidArgumentError::new_err(format!("action {} is not in {}", action.repr()?, space.str()?)));
        }
        let index = index as usize;
        let executed = shield.borrow_mut().act_index(index)?;
        // the agent's own object when it is executed (its type is the env's business), else an int
        let env_step = self.env_step.bind(py);
        let result = if executed == index { env_step.call1((action,))? } else { env_step.call1((executed as i64 + self.start,))? };
        let t = result.cast::<PyTuple>().ok().filter(|t| t.len() == 5).ok_or_else(|| {
            pyo3::exceptions::PyTypeError::new_err(format!(
                "env.step returned {}; a Gymnasium env returns (obs, reward, terminated, truncated, info)",
                result.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            ))
        })?;
        let obs = t.get_item(0)?;
        let done = t.get_item(2)?.is_truthy()? || t.get_item(3)?.is_truthy()?;
        let raw_info = t.get_item(4)?;
        // the shield writes its record into a dict: a mapping of another type is copied into one
        let (info, result) = match raw_info.cast_exact::<PyDict>() {
            Ok(d) => (d.clone(), result.clone()),
            Err(_) => {
                let d = PyDict::new(py);
                d.update(raw_info.cast()?)?;
                let rebuilt = PyTuple::new(py, [obs.clone(), t.get_item(1)?, t.get_item(2)?, t.get_item(3)?, d.clone().into_any()])?;
                (d, rebuilt.into_any())
            }
        };
        let state = match &self.env_state {
            Some(f) => f.bind(py).call0()?,
            None => obs,
        };
        let observed = if done {
            shield.borrow_mut().observe(py, &state, None, None, None, None, true, None, None, None, Some(&info), self.start, true)
        } else {
            let candidates = match &self.successors {
                Some(f) => Some(f.bind(py).call0()?),
                None => None,
            };
            let allowed = if self.mask_from_info { info.get_item(intern!(py, "action_mask"))? } else { None };
            let bind = |o: &Option<Py<PyAny>>| o.as_ref().map(|o| o.bind(py).clone());
            let (step_fn, model, actions) = (bind(&self.step_fn), bind(&self.model), bind(&self.actions));
            let (candidates, allowed) = (candidates.as_ref(), allowed.as_ref());
            shield.borrow_mut().observe(py, &state, candidates, model.as_ref(), step_fn.as_ref(), actions.as_ref(), false, allowed, None, None, Some(&info), self.start, true)
        };
        if let Err(e) = observed {
            self.failed_state = Some(state.unbind());
            return Err(e);
        }
        Ok(result)
    }

    // A user's model or env may refer back to the wrapper that holds this step: the collector must see
    // these references to free such a cycle.
    fn __traverse__(&self, visit: PyVisit<'_>) -> Result<(), PyTraverseError> {
        visit.call(&self.shield)?;
        visit.call(&self.env)?;
        visit.call(&self.env_step)?;
        for o in [&self.step_fn, &self.model, &self.actions, &self.successors, &self.env_state, &self.failed_state] {
            visit.call(o)?;
        }
        Ok(())
    }

    fn __clear__(&mut self) {
        for o in [&mut self.step_fn, &mut self.model, &mut self.actions, &mut self.successors, &mut self.env_state, &mut self.failed_state] {
            *o = None;
        }
    }

    /// The state whose scoring raised in the last call (then None until the next failure).
    fn take_failed_state(&mut self) -> Option<Py<PyAny>> {
        self.failed_state.take()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let s = slf.borrow();
        let opt = |o: &Option<Py<PyAny>>| o.as_ref().map(|o| o.clone_ref(py));
        let args = (
            s.shield.clone_ref(py),
            s.env.clone_ref(py),
            s.start,
            opt(&s.step_fn),
            opt(&s.model),
            opt(&s.actions),
            opt(&s.successors),
            opt(&s.env_state),
            s.mask_from_info,
        );
        (py.get_type::<PyEnvStep>(), args.into_pyobject(py)?).into_pyobject(py)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnvStep>()?;
    Ok(())
}

//! Python class `Unicycle` over `safedec_core::dynamics`, and the adapter that
//! lets the core call a Python dynamics model (`predict(state) -> (A, n)`).

use numpy::{PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use std::cell::RefCell;

use safedec_core::model::{ActionStep, Dynamics, Noise, Unicycle};
use safedec_core::value;

use crate::config::{to_json, to_py as json_to_py};
use safedec_core::Error;

use crate::errors::{to_py, IntoPyResult};

use crate::arrays::{read_obj, shape_str, write};

/// A kinematic unicycle over a discrete table of motion primitives: the
/// assumed dynamics `f(x, a) -> x'` SafeDec scores candidate actions with.
///
/// Each primitive moves `forward` metres along the heading and `lateral`
/// metres to its left, then turns by `turn` radians (counter-clockwise):
/// `x' = x + f cos th - l sin th`, `y' = y + f sin th + l cos th`,
/// `th' = wrap(th + turn)` into (-pi, pi]. The pose may sit inside a longer
/// state (`pose_indices` into a state of `state_dim` components); the other
/// components are copied unchanged.
///
/// `actions` (required: the model's own table, e.g. SafeNav's
/// `safedec_env.nav.envs.actions.ACTIONS`): a list of dicts
/// `{"name": str, "forward": m, "lateral": m, "turn": rad}` (missing numbers
/// are 0).
///
/// `predict`, `rollout`, `rollout_all`, `predict_batch` and calling the
/// object are the noise-free model. Only `step` draws the optional Gaussian
/// `noise=(translation_std m, rotation_std rad)` (per step on x, y, theta)
/// from a generator seeded with `seed` (None: a random seed, kept for
/// pickling): it is the "true" system of the noisy-dynamics ablation.
///
/// `footprint=r`: the base is a disc of radius `r` (the state's unit) that
/// stops where it meets an obstacle and slides along it, coming round
/// rounded corners (turns in place are unchanged); `friction=mu` (default
/// 0) is the contact's Coulomb friction: a slide loses `mu` times the motion
/// pressed into the obstacle. The obstacles are set with
/// `with_obstacles` (a copy), or per episode by `SafeDecWrapper` from the
/// env's `safedec_obstacles()`; docs/wrap_your_env.md, "Contact".
///
/// >>> import math, safedec_env as sd
/// >>> model = sd.Unicycle(actions=[{"name": "ahead", "forward": 0.25}, {"name": "left", "turn": math.pi / 6},
/// ...                              {"name": "stop"}])
/// >>> model.predict([0.0, 0.0, 0.0])[0].tolist()   # ahead
/// [0.25, 0.0, 0.0]
/// >>> model.in_place_actions
/// [1, 2]
/// >>> model([0.0, 0.0, 0.0], 1)[2].round(4)          # left: 30 deg
/// np.float64(0.5236)
/// >>> walled = sd.Unicycle(actions=[{"name": "ahead", "forward": 0.25}], footprint=0.2).with_obstacles(
/// ...     [{"type": "box", "min": [0.3, -1.0], "max": [1.0, 1.0]}])
/// >>> walled.predict([0.0, 0.0, 0.0])[0].round(6).tolist()   # stops with its rim at the wall
/// [0.1, 0.0, 0.0]
#[pyclass(module = "safedec_env._core", name = "Unicycle")]
pub struct PyUnicycle {
    inner: Unicycle,
}

/// A fresh 64-bit seed from the OS, through Python's `secrets`.
fn random_seed(py: Python<'_>) -> PyResult<u64> {
    py.import("secrets")?.call_method1("randbits", (64,))?.extract()
}

impl PyUnicycle {
    /// The core model (for the lookahead and shield bindings).
    pub(crate) fn model(&self) -> &Unicycle {
        &self.inner
    }

    pub(crate) fn from_core(inner: Unicycle) -> Self {
        Self { inner }
    }

    /// A state as a checked vector.
    fn state(&self, state: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let (data, _) = read_obj("state", state, &[1])?;
        self.inner.check_state(&data).py()?;
        Ok(data)
    }
}

#[pymethods]
impl PyUnicycle {
    #[new]
    #[pyo3(
        signature = (actions=None, pose_indices=(0, 1, 2), state_dim=3, noise=None, seed=None, footprint=None, friction=None),
        text_signature = "(actions=None, pose_indices=(0, 1, 2), state_dim=3, noise=None, seed=None, footprint=None, friction=None)"
    )]
    fn new(
        py: Python<'_>,
        actions: Option<&Bound<'_, PyAny>>,
        pose_indices: (usize, usize, usize),
        state_dim: usize,
        noise: Option<(f64, f64)>,
        seed: Option<u64>,
        footprint: Option<f64>,
        friction: Option<f64>,
    ) -> PyResult<Self> {
        let (ix, iy, it) = pose_indices;
        let table = value::action_table(&actions.map_or(Ok(serde_json::Value::Null), to_json)?).py()?;
        let mut inner = Unicycle::new(table).py()?.with_pose([ix, iy, it], state_dim).py()?;
        let seed = match seed {
            Some(s) => s,
            None => random_seed(py)?,
        };
        inner.reseed(seed);
        if let Some((translation_std, rotation_std)) = noise {
            inner = inner.with_noise(Noise { translation_std, rotation_std }, seed).py()?;
        }
        if let Some(radius) = footprint {
            inner = inner.with_footprint(radius).py()?;
        }
        if let Some(mu) = friction {
            inner = inner.with_friction(mu).py()?;
        }
        Ok(Self { inner })
    }

    /// The footprint radius (None: a point, which meets nothing).
    #[getter]
    fn footprint(&self) -> Option<f64> {
        self.inner.footprint()
    }

    /// The contact's Coulomb friction (0: a frictionless slide, and for a point).
    #[getter]
    fn friction(&self) -> f64 {
        self.inner.friction()
    }

    /// The obstacles the footprint moves among, as region dicts (a copy).
    #[getter]
    fn obstacles<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        self.inner.obstacles().iter().map(|s| json_to_py(py, &value::region_value(s))).collect()
    }

    /// A copy of this model among `obstacles` (a list of region dicts, as
    /// the spec's regions: boxes, circles, convex polygons). Needs a footprint.
    fn with_obstacles(&self, obstacles: &Bound<'_, PyAny>) -> PyResult<Self> {
        let mut inner = self.inner.clone();
        inner.set_obstacles(read_obstacles(obstacles)?).py()?;
        Ok(Self { inner })
    }

    /// Number of actions A.
    #[getter]
    fn n_actions(&self) -> usize {
        self.inner.n_actions()
    }

    /// Length n of the state vector.
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }

    /// Indices of (x, y, theta) in the state.
    #[getter]
    fn pose_indices(&self) -> (usize, usize, usize) {
        let [x, y, t] = self.inner.pose_indices();
        (x, y, t)
    }

    /// The pose the unicycle declares (position `(x, y)`, heading `theta`),
    /// what the novelty term and the fault rule read.
    #[getter]
    fn pose(&self) -> crate::config::PyPose {
        crate::config::PyPose { inner: self.inner.pose() }
    }

    /// `(translation_std, rotation_std)` of `step`'s noise, or None.
    #[getter]
    fn noise(&self) -> Option<(f64, f64)> {
        self.inner.noise().map(|n| (n.translation_std, n.rotation_std))
    }

    /// The seed of `step`'s noise generator.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.rng_state().0
    }

    /// The action table as a list of dicts (a copy).
    #[getter]
    fn actions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &value::action_table_value(self.inner.actions()))
    }

    /// The action names, in index order.
    #[getter]
    fn action_names(&self) -> Vec<String> {
        self.inner.actions().iter().map(|p| p.name.clone()).collect()
    }

    /// Indices of the actions that do not translate (turns, stop): the
    /// filter's default fallback set (`decode(..., in_place=...)`).
    #[getter]
    fn in_place_actions(&self) -> Vec<usize> {
        self.inner.in_place_actions()
    }

    /// Indices of the no-op actions (no translation, no turn: SafeNav's
    /// `end`): what `hcd_keep` keeps by default.
    #[getter]
    fn no_op_actions(&self) -> Vec<usize> {
        self.inner.no_op_actions()
    }

    /// The index of the action called `name` (InvalidArgumentError lists the names).
    fn action_index(&self, name: &str) -> PyResult<usize> {
        self.inner.action_index(name).py()
    }

    /// Noise-free successors of `state` (n,) under every action: (A, n).
    fn predict<'py>(&self, py: Python<'py>, state: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let out = self.inner.predict_vec(&self.state(state)?).py()?;
        Ok(write(py, out, &[self.inner.n_actions(), self.inner.state_dim()]))
    }

    /// Noise-free successors of M states (M, n) under every action:
    /// (M, A, n). Releases the GIL.
    fn predict_batch<'py>(&self, py: Python<'py>, states: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (data, shape) = read_obj("states", states, &[2])?;
        let (a, n) = (self.inner.n_actions(), self.inner.state_dim());
        if shape[1] != n {
            return Err(to_py(Error::Shape(format!("states has shape {}, expected (M, {n})", shape_str(&shape)))));
        }
        let model = &self.inner;
        let out = py.detach(|| {
            let mut out = vec![0.0; shape[0] * a * n];
            model.predict_batch(&data, &mut out).map(|_| out)
        });
        Ok(write(py, out.py()?, &[shape[0], a, n]))
    }

    /// Noise-free states visited by the action sequence `actions` (H,):
    /// (H, n), row k = the state after actions[0..=k].
    fn rollout<'py>(&self, py: Python<'py>, state: &Bound<'py, PyAny>, actions: Vec<usize>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let state = self.state(state)?;
        let mut out = vec![0.0; actions.len() * state.len()];
        self.inner.rollout(&state, &actions, &mut out).py()?;
        Ok(write(py, out, &[actions.len(), state.len()]))
    }

    /// Every action sequence of length `horizon`, rolled out without noise:
    /// (A**H, H, n); sequence s = (a_0, .., a_{H-1}) with
    /// s = sum_k a_k * A**(H-1-k), so `out[a * A**(H-1):(a+1) * A**(H-1)]`
    /// are the sequences that start with action a. Releases the GIL.
    fn rollout_all<'py>(&self, py: Python<'py>, state: &Bound<'py, PyAny>, horizon: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let state = self.state(state)?;
        let (n, count, model) = (state.len(), self.inner.n_sequences(horizon).py()?, &self.inner);
        let out = py.detach(|| {
            let mut out = vec![0.0; count * horizon * n];
            model.rollout_all(&state, horizon, &mut out).map(|_| out)
        });
        Ok(write(py, out.py()?, &[count, horizon, n]))
    }

    /// One step of the true system: `f(state, action)` plus the configured
    /// noise (none if `noise=None`), advancing the seeded generator.
    fn step<'py>(&mut self, py: Python<'py>, state: &Bound<'py, PyAny>, action: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let state = self.state(state)?;
        let mut out = vec![0.0; state.len()];
        self.inner.step(&state, action, &mut out).py()?;
        Ok(write(py, out, &[state.len()]))
    }

    /// Restart `step`'s noise generator from `seed` (e.g. at env reset).
    fn reseed(&mut self, seed: u64) {
        self.inner.reseed(seed);
    }

    /// The noise-free `f(state, action) -> next_state` (n,): the callable
    /// dynamics protocol, so a Unicycle goes wherever a function does.
    fn __call__<'py>(&self, py: Python<'py>, state: &Bound<'py, PyAny>, action: usize) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.rollout(py, state, vec![action])?.reshape(vec![self.inner.state_dim()])
    }

    fn __repr__(&self) -> String {
        let actions = format!("[{}]", self.action_names().iter().map(|n| format!("'{n}'")).collect::<Vec<_>>().join(", "));
        let noise = match self.inner.noise() {
            Some(n) => format!("({}, {})", n.translation_std, n.rotation_std),
            None => "None".into(),
        };
        let footprint = match self.inner.footprint() {
            Some(r) => format!(", footprint={r}, friction={}, obstacles={}", self.inner.friction(), self.inner.obstacles().len()),
            None => String::new(),
        };
        format!(
            "Unicycle(actions={actions}, pose_indices={:?}, state_dim={}, noise={noise}{footprint})",
            self.pose_indices(),
            self.inner.state_dim()
        )
    }

    /// Pickles as the constructor call plus the noise generator's position,
    /// so an unpickled copy continues the same noise stream.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.borrow();
        let (seed, word_pos) = this.inner.rng_state();
        let friction = this.inner.footprint().map(|_| this.inner.friction());
        let args = (this.actions(py)?, this.pose_indices(), this.inner.state_dim(), this.noise(), seed, this.footprint(), friction);
        let state = (seed, word_pos, this.obstacles(py)?);
        (slf.get_type(), args, state).into_pyobject(py)
    }

    fn __setstate__(&mut self, state: (u64, u128, Bound<'_, PyAny>)) -> PyResult<()> {
        self.inner.set_rng_state(state.0, state.1);
        if self.inner.footprint().is_some() {
            self.inner.set_obstacles(read_obstacles(&state.2)?).py()?;
        }
        Ok(())
    }
}

/// Obstacles from Python: a list of region dicts.
pub(crate) fn read_obstacles(obstacles: &Bound<'_, PyAny>) -> PyResult<Vec<safedec_core::geometry::Shape>> {
    match to_json(obstacles)? {
        serde_json::Value::Array(items) => {
            items.iter().enumerate().map(|(i, v)| value::region(&format!("obstacle {i}"), v).py()).collect()
        }
        _ => Err(to_py(Error::WrongType(
            "obstacles must be a list of region dicts, e.g. [{\"type\": \"box\", \"min\": [x0, y0], \"max\": [x1, y1]}]".into(),
        ))),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyUnicycle>()?;
    Ok(())
}

/// The first Python error of a model the core called back, re-raised by
/// the caller in place of the core's generic one.
#[derive(Default)]
pub(crate) struct Captured(RefCell<Option<PyErr>>);

impl Captured {
    /// Keep `result`'s error (the first one) and give the core its own.
    fn keep<T>(&self, result: PyResult<T>) -> safedec_core::Result<T> {
        result.map_err(|e| {
            self.0.borrow_mut().get_or_insert(e);
            Error::InvalidArgument("the Python dynamics model failed".into())
        })
    }
    pub(crate) fn take(&self) -> Option<PyErr> {
        self.0.borrow_mut().take()
    }
}

/// A Python dynamics model (`predict(state) -> (A, n)`, e.g. a
/// `CallableDynamics` or an exact `SimulationLookahead`) as core
/// [`Dynamics`], so the core's lookahead can expand it (the way tokenizers'
/// `PyPreTokenizer` implements its core trait).
pub(crate) struct PyDynamics<'py> {
    model: Bound<'py, PyAny>,
    n_actions: usize,
    state_dim: usize,
    /// `model.n_outcomes` when the model has `predict_outcomes` (set-valued or stochastic), else 1.
    n_outcomes: usize,
    pub(crate) captured: Captured,
}

/// A Python `step_fn(state, action) -> next state` as a core
/// [`ActionStep`] (`PerAction` of it is a [`Dynamics`]: the core loops over
/// the actions). `actions`: the values passed for actions 0..A-1 (default
/// the indices); each call gets a fresh copy of the state (the function may
/// change it).
pub(crate) struct PyStepFn<'py> {
    step_fn: Bound<'py, PyAny>,
    actions: Vec<Bound<'py, PyAny>>,
    state_dim: usize,
    pub(crate) captured: Captured,
}

impl<'py> PyStepFn<'py> {
    pub(crate) fn new(step_fn: &Bound<'py, PyAny>, actions: Option<&Bound<'py, PyAny>>, n_actions: usize, state_dim: usize) -> PyResult<Self> {
        let py = step_fn.py();
        let actions: Vec<Bound<'py, PyAny>> = match actions.filter(|v| !v.is_none()) {
            Some(v) => v.try_iter()?.collect::<PyResult<_>>()?,
            None => (0..n_actions).map(|i| Ok(i.into_pyobject(py)?.into_any())).collect::<PyResult<_>>()?,
        };
        if actions.len() != n_actions {
            return Err(PyTypeError::new_err(format!("actions= must hold {n_actions} action values, one per action")));
        }
        Ok(PyStepFn { step_fn: step_fn.clone(), actions, state_dim, captured: Captured::default() })
    }

    fn call(&self, state: &[f64], action: usize, out: &mut [f64]) -> PyResult<()> {
        let value = &self.actions[action];
        let next = self.step_fn.call1((numpy::PyArray1::from_slice(self.step_fn.py(), state), value))?;
        let (data, shape) = read_obj("step_fn(state, action)", &next, &[1])?;
        if shape[0] != out.len() {
            return Err(to_py(Error::Shape(format!(
                "step_fn(state, {value}) returned shape {}, expected ({},): the next state",
                shape_str(&shape),
                out.len()
            ))));
        }
        out.copy_from_slice(&data);
        Ok(())
    }
}

impl ActionStep for PyStepFn<'_> {
    fn n_actions(&self) -> usize {
        self.actions.len()
    }
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    fn step(&self, state: &[f64], action: usize, out: &mut [f64]) -> safedec_core::Result<()> {
        self.captured.keep(self.call(state, action, out))
    }
}

impl<'py> PyDynamics<'py> {
    pub(crate) fn new(model: &Bound<'py, PyAny>, n_actions: usize, state_dim: usize) -> PyResult<Self> {
        if !model.hasattr("predict")? {
            return Err(PyTypeError::new_err(format!(
                "the dynamics model {} has no predict(state) -> (A, n); pass a Unicycle or use safedec_env.as_dynamics",
                model.get_type().name()?
            )));
        }
        let n_outcomes = if model.hasattr("predict_outcomes")? {
            let k: usize = model.getattr("n_outcomes").and_then(|k| k.extract()).map_err(|_| {
                PyTypeError::new_err("a model with predict_outcomes(state) needs n_outcomes (an int >= 1): the K of its (A, K, n) outcomes")
            })?;
            if k == 0 {
                return Err(to_py(Error::InvalidArgument("model.n_outcomes must be at least 1".into())));
            }
            k
        } else {
            1
        };
        Ok(Self { model: model.clone(), n_actions, state_dim, n_outcomes, captured: Captured::default() })
    }

    /// The number of actions of a model without `n_actions`: the rows of one prediction.
    pub(crate) fn probe_n_actions(model: &Bound<'py, PyAny>, state: &[f64]) -> PyResult<usize> {
        if !model.hasattr("predict")? {
            return Err(PyTypeError::new_err("model must be a Unicycle or an object with predict(state) -> (A, n)"));
        }
        Ok(Self::predicted(model, state, None)?.1)
    }

    /// `model.predict(state)` and its number of rows, after checking its shape ((n_actions, n) when given).
    fn predicted(model: &Bound<'py, PyAny>, state: &[f64], n_actions: Option<usize>) -> PyResult<(Vec<f64>, usize)> {
        let returned = model.call_method1("predict", (write(model.py(), state.to_vec(), &[state.len()]),))?;
        let (data, shape) = read_obj("model.predict(state)", &returned, &[2])?;
        if shape[1] != state.len() || n_actions.is_some_and(|a| a != shape[0]) {
            let rows = n_actions.map_or("n_actions".to_string(), |a| a.to_string());
            return Err(to_py(Error::Shape(format!(
                "model.predict(state) returned shape {}, expected ({rows}, {}): one next state per action, with the same n_actions every call",
                shape_str(&shape),
                state.len()
            ))));
        }
        Ok((data, shape[0]))
    }

    fn call(&self, state: &[f64], out: &mut [f64]) -> PyResult<()> {
        out.copy_from_slice(&Self::predicted(&self.model, state, Some(self.n_actions))?.0);
        Ok(())
    }

    /// `model.predict_outcomes(state)`: an array (A, K, n) (every outcome
    /// weight 1) or a pair (outcomes (A, K, n), weights (A, K)).
    fn call_outcomes(&self, state: &[f64], out: &mut [f64], weights: &mut [f64]) -> PyResult<()> {
        let py = self.model.py();
        let returned = self.model.call_method1("predict_outcomes", (write(py, state.to_vec(), &[state.len()]),))?;
        let (states, w) = match returned.cast::<PyTuple>() {
            Ok(pair) if pair.len() == 2 => (pair.get_item(0)?, Some(pair.get_item(1)?)),
            _ => (returned, None),
        };
        let (data, shape) = read_obj("model.predict_outcomes(state)", &states, &[3])?;
        let (a, k, n) = (self.n_actions, self.n_outcomes, state.len());
        if shape != [a, k, n] {
            return Err(to_py(Error::Shape(format!(
                "model.predict_outcomes(state) returned outcomes of shape {}, expected ({a}, {k}, {n}): n_outcomes possible \
                 next states per action (pad a smaller support with weight 0)",
                shape_str(&shape)
            ))));
        }
        out.copy_from_slice(&data);
        match w {
            None => weights.iter_mut().for_each(|v| *v = 1.0),
            Some(w) => {
                let (wd, wshape) = read_obj("the weights of model.predict_outcomes(state)", &w, &[2])?;
                if wshape != [a, k] {
                    return Err(to_py(Error::Shape(format!(
                        "model.predict_outcomes(state) returned weights of shape {}, expected ({a}, {k})",
                        shape_str(&wshape)
                    ))));
                }
                weights.copy_from_slice(&wd);
            }
        }
        Ok(())
    }
}

impl Dynamics for PyDynamics<'_> {
    fn n_actions(&self) -> usize {
        self.n_actions
    }
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> safedec_core::Result<()> {
        self.captured.keep(self.call(state, out))
    }
    fn n_outcomes(&self) -> usize {
        self.n_outcomes
    }
    fn predict_outcomes(&self, state: &[f64], out: &mut [f64], weights: &mut [f64]) -> safedec_core::Result<()> {
        if self.n_outcomes == 1 && !self.model.hasattr("predict_outcomes").unwrap_or(false) {
            self.predict(state, out)?;
            weights.iter_mut().for_each(|w| *w = 1.0);
            return Ok(());
        }
        self.captured.keep(self.call_outcomes(state, out, weights))
    }
}

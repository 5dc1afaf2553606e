//! Python classes `Shield`, `Scores` and `VectorShield` over
//! `safedec_core::shield`: conversions only; the pipeline is the core's.

use std::sync::Arc;

use pyo3::create_exception;
use pyo3::exceptions::{PyTypeError, PyUserWarning};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use safedec_core::decode::Selection;
use safedec_core::model::{PerAction, Pose, Unicycle};
use safedec_core::shield::{Prediction, Shield, ShieldState, Step};
use safedec_core::stl::Spec as CoreSpec;

use crate::config::{PyPose, PyShieldConfig};
use crate::convert::{to_python, write_into};
use crate::scores::PyScores;

use crate::arrays::read_obj;
use crate::decode::{uniforms as uniforms_of, PyDecision};
use crate::dynamics::{Captured, PyDynamics, PyStepFn, PyUnicycle};
use crate::errors::{guarded, IntoPyResult};
use crate::spec::{PyMonitor, PySpec};

create_exception!(
    safedec_env._core,
    LookaheadBudgetWarning,
    PyUserWarning,
    "A step's scoring (the lookahead over actions, outcomes and horizon) took longer than the shield's budget_ms; \
     issued once per shield. Lower the horizon or the outcomes, or set max_sequences to prune the search."
);

/// The arguments every shield is built from, read from Python once.
#[derive(Clone)]
pub(crate) struct Settings {
    pub(crate) spec: Arc<CoreSpec>,
    pub(crate) unicycle: Option<Unicycle>,
    pub(crate) n_actions: Option<usize>,
    pub(crate) pose: Option<Pose>,
    pub(crate) config: PyShieldConfig,
}

impl Settings {
    /// The constructors' arguments: `config` updated by the keyword `options`.
    pub(crate) fn read(
        spec: &PySpec,
        dynamics: Option<&Bound<'_, PyAny>>,
        n_actions: Option<usize>,
        config: Option<&PyShieldConfig>,
        pose: Option<&PyPose>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let unicycle = match dynamics.filter(|d| !d.is_none()) {
            None => None,
            Some(d) => Some(d.cast::<PyUnicycle>().map(|u| u.borrow().model().clone()).map_err(|_| {
                PyTypeError::new_err(
                    "Shield(dynamics=...) takes a safedec_env.Unicycle (predicted natively); for any other model \
                     pass n_actions= (and pose= for the pose-based options) and hand its predictions to \
                     observe(state, candidates=...) or observe(state, model=...)",
                )
            })?),
        };
        let config = PyShieldConfig { inner: PyShieldConfig::merged(config, options)? };
        Ok(Settings { spec: spec.inner.clone(), unicycle, n_actions, pose: pose.map(|p| p.inner.clone()), config })
    }

    pub(crate) fn build(&self) -> PyResult<Shield> {
        Shield::build(self.spec.clone(), self.unicycle.clone(), self.n_actions, self.pose.clone(), self.config.inner.clone()).py()
    }

    /// The constructor's positional arguments after `leading` (the spec, and the vector's n_envs): pickling.
    pub(crate) fn args<'py>(&self, py: Python<'py>, leading: Vec<Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyTuple>> {
        let (dynamics, pose) = (self.unicycle.clone().map(PyUnicycle::from_core), self.pose.clone().map(|inner| PyPose { inner }));
        let rest = (dynamics, self.n_actions, self.config.clone(), pose).into_pyobject(py)?;
        PyTuple::new(py, leading.into_iter().chain(rest.iter()).collect::<Vec<_>>())
    }

    pub(crate) fn repr(&self, py: Python<'_>) -> PyResult<String> {
        Ok(self.config.clone().into_pyobject(py)?.repr()?.to_string())
    }
}

/// An env's action mask (any real or bool array-like, nonzero = allowed) of `n` entries per row.
pub(crate) fn read_mask(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<bool>> {
    let (data, shape) = read_obj("allowed (the env's action mask)", obj, &[1, 2])?;
    if shape.last() != Some(&n) {
        return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
            "allowed (the env's action mask) has shape {}, expected {n} entries per env (one per action, 1 = allowed)",
            crate::arrays::shape_str(&shape)
        ))));
    }
    if let Some(v) = data.iter().find(|v| v.is_nan()) {
        return Err(crate::errors::to_py(safedec_core::Error::NonFinite(format!("allowed (the env's action mask) holds {v}"))));
    }
    Ok(data.iter().map(|&v| v != 0.0).collect())
}

fn decision(step: Step, shield: &Shield) -> PyDecision {
    PyDecision::from_step(step, &shield.decoding().label())
}

/// The decision pipeline of one environment: `observe(state)` scores every
/// action, then `decide(logits)` or `act(action)` returns the `Decision`
/// (the full reference is in `safedec_env/_core.pyi` and docs/design/wrapper.md).
///
/// >>> import math, safedec_env as sd
/// >>> table = [{"name": "ahead", "forward": 0.25}, {"name": "left", "turn": math.pi / 6}, {"name": "stop"}]
/// >>> regions = {"hazard": {"type": "circle", "center": [0.5, 0.0], "radius": 0.3}}
/// >>> shield = sd.Shield(sd.Spec("G not in(hazard)", regions), sd.Unicycle(actions=table), mode="hcd")
/// >>> shield.observe([0.0, 0.0, 0.0]).mask.tolist()          # ahead would enter the hazard
/// [False, True, True]
/// >>> d = shield.act(0)             # an agent that ignores the mask
/// >>> (d.action, d.agent_action, d.intervened, d.masked)
/// (1, 0, True, True)
#[pyclass(module = "safedec_env._core", name = "Shield")]
pub struct PyShield {
    inner: Shield,
    settings: Settings,
    /// The scores object of the last observe (`last_scores`).
    last_scores: Option<Py<PyScores>>,
}

/// Runs a core scoring that may call back into Python through `captured`,
/// re-raising the Python error behind a failure in place of the core's.
fn scoring<T>(captured: &Captured, f: impl FnOnce() -> safedec_core::Result<T>) -> PyResult<T> {
    let outcome = guarded(f);
    match captured.take() {
        Some(err) => Err(err),
        None => outcome,
    }
}

impl PyShield {
    /// The core shield (for `ChunkDecoder`).
    pub(crate) fn core_mut(&mut self) -> &mut Shield {
        &mut self.inner
    }

    #[allow(clippy::too_many_arguments)]
    fn observe_inner(
        &mut self,
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        candidates: Option<&Bound<'_, PyAny>>,
        model: Option<&Bound<'_, PyAny>>,
        step_fn: Option<&Bound<'_, PyAny>>,
        actions: Option<&Bound<'_, PyAny>>,
        allowed: Option<&Bound<'_, PyAny>>,
        outcomes: Option<&Bound<'_, PyAny>>,
        weights: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyScores> {
        let (state, _) = read_obj("state", state, &[1])?;
        guarded(|| self.inner.commit(&state))?;
        crate::spec::warn_range(py, self.inner.take_range_warning())?;
        if let Some(m) = allowed.filter(|m| !m.is_none()) {
            let mask = read_mask(m, self.inner.n_actions())?;
            self.inner.restrict(&mask).py()?;
        }
        fn given<'a, 'py>(o: Option<&'a Bound<'py, PyAny>>) -> Option<&'a Bound<'py, PyAny>> {
            o.filter(|v| !v.is_none())
        }
        let (candidates, model, step_fn, outcomes, weights) = (given(candidates), given(model), given(step_fn), given(outcomes), given(weights));
        if [candidates.is_some(), model.is_some(), step_fn.is_some(), outcomes.is_some()].iter().filter(|&&g| g).count() > 1 {
            return Err(PyTypeError::new_err("give at most one of candidates=, model=, step_fn= and outcomes="));
        }
        if weights.is_some() && outcomes.is_none() {
            return Err(PyTypeError::new_err("weights= go with outcomes= (A, K, n): one weight per outcome, (A, K)"));
        }
        let (a, inner) = (self.inner.n_actions(), &mut self.inner);
        // One env's step is microseconds of work: releasing the GIL would cost more than
        // it frees (the batch forms, VectorShield, release it).
        if let Some(o) = outcomes {
            let (data, shape) = read_obj("outcomes", o, &[3])?;
            let w = weights.map(|w| read_obj("weights", w, &[2]).map(|(d, _)| d)).transpose()?;
            let k = shape[1];
            guarded(|| inner.score_from(&state, Prediction::Outcomes { outcomes: &data, k, weights: w.as_deref() }).map(|_| ()))?;
        } else if let Some(c) = candidates {
            let (data, _) = read_obj("candidates", c, &[2])?;
            guarded(|| inner.score_from(&state, Prediction::Candidates(&data)).map(|_| ()))?;
        } else if let Some(m) = model {
            let dynamics = PyDynamics::new(m, a, state.len())?;
            scoring(&dynamics.captured, || inner.score_from(&state, Prediction::Model(&dynamics)).map(|_| ()))?;
        } else if let Some(f) = step_fn {
            let dynamics = PerAction(PyStepFn::new(f, actions, a, state.len())?);
            scoring(&dynamics.0.captured, || inner.score_from(&state, Prediction::Model(&dynamics)).map(|_| ()))?;
        } else {
            guarded(|| inner.score_from(&state, Prediction::Native).map(|_| ()))?;
        }
        if let Some(message) = self.inner.take_budget_warning() {
            PyErr::warn(py, &py.get_type::<LookaheadBudgetWarning>(), &std::ffi::CString::new(message).unwrap_or_default(), 1)?;
        }
        Ok(PyScores::new(self.inner.scores()))
    }
}

#[pymethods]
impl PyShield {
    #[new]
    #[pyo3(signature = (spec, dynamics=None, n_actions=None, config=None, pose=None, **options))]
    fn new(
        py: Python<'_>,
        spec: &PySpec,
        dynamics: Option<&Bound<'_, PyAny>>,
        n_actions: Option<usize>,
        config: Option<PyRef<'_, PyShieldConfig>>,
        pose: Option<PyRef<'_, PyPose>>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let settings = Settings::read(spec, dynamics, n_actions, config.as_deref(), pose.as_deref(), options)?;
        crate::spec::warn_linear_cost(py, &settings.spec)?;
        Ok(PyShield { inner: settings.build()?, settings, last_scores: None })
    }

    /// The settings (`ShieldConfig`), presets expanded.
    #[getter]
    fn config(&self) -> PyShieldConfig {
        self.settings.config.clone()
    }

    /// Replace the obstacles of the shield's unicycle (one with a footprint):
    /// a list of region dicts, e.g. the scene of a new episode.
    fn set_obstacles(&mut self, obstacles: &Bound<'_, PyAny>) -> PyResult<()> {
        self.inner.set_obstacles(crate::dynamics::read_obstacles(obstacles)?).py()?;
        // the settings rebuild the shield when it is pickled: they carry the scene it is in now (the same obstacles, shared)
        self.settings.unicycle = self.inner.unicycle().cloned();
        Ok(())
    }

    /// Start a new episode; with `spec`, under that spec (e.g. this episode's regions).
    #[pyo3(signature = (spec=None))]
    fn reset(&mut self, py: Python<'_>, spec: Option<&PySpec>) -> PyResult<()> {
        match spec {
            Some(s) => {
                crate::spec::warn_linear_cost(py, &s.inner)?;
                self.inner.set_spec(s.inner.clone()).py()?;
                self.settings.spec = self.inner.spec().clone();
            }
            None => self.inner.reset(),
        }
        self.last_scores = None;
        Ok(())
    }

    /// Push the executed state (n,); returns the prefix robustness.
    fn commit(&mut self, py: Python<'_>, state: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (state, _) = read_obj("state", state, &[1])?;
        let prefix = guarded(|| self.inner.commit(&state))?;
        crate::spec::warn_range(py, self.inner.take_range_warning())?;
        Ok(prefix)
    }

    /// Push the executed `state` (n,) and score its actions: with the
    /// shield's unicycle, the `candidates` (A, n) handed in, `model`
    /// (`predict(state) -> (A, n)`, searched to the horizon), `step_fn`
    /// (`f(state, action) -> next state`, called once per action with the
    /// values `actions`, default 0..A-1; horizon 1) or `outcomes` (A, K, n)
    /// with `weights` (A, K). `allowed` (A,): the env's own action mask in
    /// this state (nonzero = allowed), ANDed with the mode's (a forbidden
    /// action is never executed, the fallback or the agent's draw).
    /// `finished=True` ends the episode at this state instead (`finish`).
    ///
    /// With `info` (the env's info dict of this step, or of the reset), also
    /// writes what a wrapper publishes into it, as Gymnasium's own wrappers
    /// do: `info["safedec"]` (`step_info(start)`; with `finished`, also
    /// `satisfied`, `trajectory_robustness` and `episode`),
    /// `info["action_mask"]` and, after a step (`stepped=True`),
    /// `info["cost"]`.
    #[pyo3(signature = (state, candidates=None, model=None, step_fn=None, actions=None, finished=false, allowed=None, outcomes=None, weights=None, info=None, start=0, stepped=true))]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn observe(
        &mut self,
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        candidates: Option<&Bound<'_, PyAny>>,
        model: Option<&Bound<'_, PyAny>>,
        step_fn: Option<&Bound<'_, PyAny>>,
        actions: Option<&Bound<'_, PyAny>>,
        finished: bool,
        allowed: Option<&Bound<'_, PyAny>>,
        outcomes: Option<&Bound<'_, PyAny>>,
        weights: Option<&Bound<'_, PyAny>>,
        info: Option<&Bound<'_, PyDict>>,
        start: i64,
        stepped: bool,
    ) -> PyResult<Py<PyScores>> {
        let scores = if finished {
            self.commit(py, state)?;
            self.inner.finish();
            PyScores::new(self.inner.scores())
        } else {
            self.observe_inner(py, state, candidates, model, step_fn, actions, allowed, outcomes, weights)?
        };
        let scores = Py::new(py, scores)?;
        self.last_scores = Some(scores.clone_ref(py));
        if let Some(info) = info {
            write_into(py, &self.inner.info_record(start, finished, stepped), info)?;
            info.set_item(intern!(py, "action_mask"), scores.get().action_mask(py))?;
        }
        Ok(scores)
    }

    /// The episode ended at the last committed state: robustness +inf and
    /// every action allowed from now on.
    fn finish(&mut self) {
        self.inner.finish();
    }

    /// Decode the agent's `logits` (A,) under the mode with the current
    /// scores. `greedy=True` takes the argmax; else a draw with `seed` (an
    /// int, a numpy Generator, or None), coupled with the agent's own draw so
    /// `intervened` means the mode really changed the action. The decision is
    /// remembered: `act(decision.action)` executes it as decided.
    ///
    /// `uniforms`: instead of `seed`, the three uniforms in [0, 1) of this
    /// draw, e.g. a row of `rng.random((T, 3))` drawn once per episode (the
    /// same numbers, in the same order, as passing `seed=rng` at every step).
    #[pyo3(signature = (logits, greedy=true, seed=None, uniforms=None))]
    fn decide(
        &mut self,
        py: Python<'_>,
        logits: &Bound<'_, PyAny>,
        greedy: bool,
        seed: Option<&Bound<'_, PyAny>>,
        uniforms: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyDecision> {
        let (z, _) = read_obj("logits", logits, &[1])?;
        let drawn = match (greedy, uniforms.filter(|u| !u.is_none())) {
            (true, _) => None,
            (false, Some(u)) => {
                if seed.is_some_and(|s| !s.is_none()) {
                    return Err(PyTypeError::new_err("give seed= or uniforms=, not both"));
                }
                let (u, _) = read_obj("uniforms", u, &[1])?;
                if u.len() != 3 {
                    return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
                        "uniforms holds {} numbers; a decision takes 3 (one row of rng.random((T, 3)))",
                        u.len()
                    ))));
                }
                safedec_core::decode::check_uniforms(&u).py()?;
                Some((None, u))
            }
            (false, None) => Some(uniforms_of(py, seed, 1)?),
        };
        let step = guarded(|| match drawn {
            None => self.inner.decide(&z, Selection::Greedy),
            Some((Some(seed), _)) => self.inner.decide(&z, Selection::Sample(&mut safedec_core::decode::sample_rng(seed))),
            Some((None, u)) => self.inner.decide(&z, Selection::Uniforms([u[0], u[1], u[2]])),
        })?;
        Ok(decision(step, &self.inner))
    }

    /// The action to execute for the agent's bare `action` (an index
    /// 0..A-1): this step's `decide` if it chose it, else `action` if the
    /// mask allows it, else the fallback (unless `enforce=False`).
    fn act(&mut self, action: usize) -> PyResult<PyDecision> {
        let step = guarded(|| self.inner.act(action))?;
        Ok(decision(step, &self.inner))
    }

    /// What the shield did in this episode: a dict of `steps`, `interventions`
    /// (executed action not the agent's), `masked` (agent's action outside the
    /// mask) and `dead_ends`, counted by `act`; `satisfied` and
    /// `trajectory_robustness` of the executed prefix so far; `cost` and
    /// `cost_robustness`, the sums of the steps' safety costs
    /// (docs/design/cost.md).
    #[getter]
    fn episode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.episode_record())
    }

    /// `episode` of an episode not begun (what a wrapper reports before its first reset).
    #[staticmethod]
    fn empty_episode(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
        to_python(py, &safedec_core::shield::EpisodeRecord::empty())
    }

    /// The safety cost of the last observed state's step, by the shield's
    /// `cost` rule (0.0 for an episode's first state).
    #[getter]
    fn step_cost(&self) -> f64 {
        self.inner.step_cost().cost
    }

    /// Whether this decision is under a detected model fault (the fault
    /// rule's error sets apply), and the last executed step's model error in
    /// metres (NaN when unknown).
    #[getter]
    fn faulted(&self) -> bool {
        self.inner.faulted()
    }
    #[getter]
    fn model_error(&self) -> f64 {
        self.inner.model_error()
    }

    /// The per-step record a wrapper publishes (`info["safedec"]`), in one
    /// call: the last observed scores (`robustness`, `mask`,
    /// `prefix_robustness`, `dead_end`) and the last `act` (`action`,
    /// `agent_action` shifted by `start`, `intervened`, `masked`, `enforced`;
    /// -1 and False before the first step of an episode).
    #[pyo3(signature = (start=0))]
    fn step_info<'py>(&self, py: Python<'py>, start: i64) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.step_record(start, false))
    }

    /// What the last scoring cost: a dict of `sequences` (candidate
    /// sequences the monitor scored, one per outcome and path), `predictions`
    /// (calls to the dynamics model), `depth` (levels searched), `truncated`
    /// (max_sequences cut the search short) and `seconds`.
    #[getter]
    fn cost<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.timed_cost())
    }

    /// The scores of the last observed state.
    #[getter]
    fn scores(&self) -> PyScores {
        PyScores::new(self.inner.scores())
    }

    /// The object the last `observe` returned (None before the first
    /// observe of an episode): what a wrapper reads between steps.
    #[getter]
    fn last_scores(&self, py: Python<'_>) -> Option<Py<PyScores>> {
        self.last_scores.as_ref().map(|s| s.clone_ref(py))
    }

    #[getter]
    fn spec(&self) -> PySpec {
        PySpec { inner: self.inner.spec().clone() }
    }

    /// A copy of the monitor (the executed prefix of this episode).
    #[getter]
    fn monitor(&self) -> PyMonitor {
        PyMonitor::from_core(self.inner.monitor().clone())
    }

    #[getter]
    fn mode(&self) -> String {
        self.inner.decoding().label()
    }
    /// The fallback rule's candidate actions in use.
    #[getter]
    fn in_place(&self) -> Vec<usize> {
        self.inner.in_place().to_vec()
    }
    #[getter]
    fn n_actions(&self) -> usize {
        self.inner.n_actions()
    }
    /// The shield's unicycle, or None when predictions are handed in.
    #[getter]
    fn dynamics(&self) -> Option<PyUnicycle> {
        self.settings.unicycle.clone().map(PyUnicycle::from_core)
    }

    fn __len__(&self) -> usize {
        self.inner.monitor().len()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "Shield({:?}, {}, n_actions={}, len={})",
            self.inner.spec().to_text(),
            self.settings.repr(py)?,
            self.inner.n_actions(),
            self.inner.monitor().len()
        ))
    }

    fn __copy__(&self, py: Python<'_>) -> Self {
        PyShield {
            inner: self.inner.clone(),
            settings: self.settings.clone(),
            // frozen: the copy may share them
            last_scores: self.last_scores.as_ref().map(|s| s.clone_ref(py)),
        }
    }

    fn __deepcopy__(&self, py: Python<'_>, _memo: &Bound<'_, PyAny>) -> Self {
        self.__copy__(py)
    }

    /// Pickles as the constructor's arguments and the episode's state (`ShieldState` as JSON).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.borrow();
        let spec = PySpec { inner: this.inner.spec().clone() };
        (slf.get_type(), this.settings.args(py, vec![Bound::new(py, spec)?.into_any()])?, state_json(&this.inner.state())?).into_pyobject(py)
    }

    fn __setstate__(&mut self, py: Python<'_>, state: &str) -> PyResult<()> {
        let state: ShieldState = from_json(state)?;
        guarded(|| self.inner.restore(&state))?;
        self.last_scores = if self.inner.is_scored() { Some(Py::new(py, PyScores::new(self.inner.scores()))?) } else { None };
        Ok(())
    }
}

pub(crate) fn state_json<T: serde::Serialize>(state: &T) -> PyResult<String> {
    serde_json::to_string(state).map_err(|e| PyTypeError::new_err(e.to_string()))
}

pub(crate) fn from_json<T: serde::de::DeserializeOwned>(state: &str) -> PyResult<T> {
    serde_json::from_str(state).map_err(|e| crate::errors::to_py(safedec_core::Error::InvalidArgument(format!("a damaged shield pickle: {e}"))))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyShield>()?;
    m.add_class::<crate::scores::PyScores>()?;
    m.add_class::<crate::vector_shield::PyVectorShield>()?;
    m.add("LookaheadBudgetWarning", m.py().get_type::<LookaheadBudgetWarning>())?;
    m.add_function(wrap_pyfunction!(crate::scores::_scores_from_fields, m)?)?;
    let costs: Vec<&str> = safedec_core::safety_cost::CostRule::ALL.iter().map(|c| c.as_str()).collect();
    m.add("COSTS", PyTuple::new(m.py(), costs)?)?;
    Ok(())
}

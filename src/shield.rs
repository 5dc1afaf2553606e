//! Python classes `Shield`, `Scores` and `VectorShield` over
//! `safedec_core::shield`: conversions only; the pipeline is the core's.

use std::sync::Arc;

use numpy::PyArray1;
use pyo3::create_exception;
use pyo3::exceptions::{PyTypeError, PyUserWarning};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use safedec_core::decode::Selection;
use safedec_core::model::{Pose, Unicycle};
use safedec_core::shield::{Shield, ShieldState, Step};
use safedec_core::stl::Spec as CoreSpec;

use crate::config::{PyPose, PyShieldConfig};
use crate::record::{cost_dict, record_template, STEP_RECORD, STEP_RECORD_KEYS};
use crate::scores::PyScores;

use crate::arrays::read_obj;
use crate::decode::{uniforms as uniforms_of, PyDecision};
use crate::dynamics::{PyDynamics, PyUnicycle};
use crate::errors::{guarded, IntoPyResult};
use crate::spec::{PyMonitor, PySpec};

create_exception!(
    _core,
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

    /// The constructor's arguments (pickling).
    pub(crate) fn kwargs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item(intern!(py, "dynamics"), self.unicycle.clone().map(PyUnicycle::from_core))?;
        d.set_item(intern!(py, "n_actions"), self.n_actions)?;
        d.set_item(intern!(py, "pose"), self.pose.clone().map(|inner| PyPose { inner }))?;
        d.set_item(intern!(py, "config"), self.config.clone())?;
        Ok(d)
    }

    pub(crate) fn from_kwargs(spec: &PySpec, kwargs: &Bound<'_, PyDict>) -> PyResult<Self> {
        let get = |k: &str| kwargs.get_item(k).ok().flatten().filter(|v| !v.is_none());
        let config = match get("config") {
            Some(c) => Some(c.cast::<PyShieldConfig>()?.get().clone()),
            None => None,
        };
        let pose = match get("pose") {
            Some(p) => Some(p.cast::<PyPose>()?.get().clone()),
            None => None,
        };
        let n_actions = get("n_actions").map(|v| v.extract()).transpose()?;
        Settings::read(spec, get("dynamics").as_ref(), n_actions, config.as_ref(), pose.as_ref(), None)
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

/// The decision pipeline of one environment: the compiled spec and its
/// online monitor, the dynamics, the decoding mode and its parameters.
///
/// Each env step: `observe(state)` pushes the executed state and scores every
/// action's predicted next state (`Scores`: robustness, the mask of actions
/// the mode allows, the RCD bias, dead end); then either `decide(logits)`
/// decodes the agent's logits under the mode, or `act(action)` takes a bare
/// action the agent chose itself and replaces it by the fallback if the mode
/// does not allow it. Both return a `Decision` (`action` to execute,
/// `agent_action`, `intervened`, `masked`, ...).
///
/// `mode`: one of `safedec_env.MODES`: "unconstrained" (nothing enforced),
/// "filter", "hcd", "rcd" (the paper's), with options (`keep_mass`, `novelty`,
/// `bias`) or this project's presets "hcd_keep", "hcd_novel", "rcd_bounded",
/// "rcd_keep" (docs/design/decoders.md).
/// `dynamics`: a `Unicycle` (predicted natively), or None with `n_actions`
/// and the predictions handed to `observe(state, candidates=(A, n))` or a
/// model with `predict(state) -> (A, n)` to `observe(state, model=...)`
/// (needed for `horizon > 1`). `fallback`/`in_place`: the fallback rule's
/// preferred action and candidates (default: the unicycle's in-place
/// actions). `enforce=False` executes masked actions anyway (to measure an
/// unshielded agent) and says so in every decision.
///
/// `margins`: one margin per action instead of `margin` for all (a model
/// that errs less on some actions, e.g. turns in place). `fault=(window,
/// thresholds, radii)`: after a step whose executed action landed farther
/// from its prediction than its threshold (the model does not hold there,
/// e.g. contact), the next `window` decisions score each action by its worst
/// case over the positions within its radius of the prediction, compared
/// with 0 (`faulted`, `model_error`, `episode["faults"]`).
///
/// `rule`: which robustness of a candidate prefix meets the margin:
/// "possible" (default: the upper bound over every continuation, so an
/// obligation whose deadline has not passed is not a violation), "certain"
/// (the lower bound: every continuation must satisfy) or "prefix" (the
/// prefix as if the episode ended, the paper's rule); for a pure safety spec
/// "possible" and "prefix" agree. `observe(state, outcomes=(A, K, n),
/// weights=(A, K))` or a `model` with `n_outcomes` and `predict_outcomes`
/// scores K possible next states per action by `aggregate` ("worst",
/// "mean", "quantile:Q"); `max_sequences` prunes the lookahead, `cost` says
/// what the last step's scoring cost, and `budget_ms` warns once
/// (`LookaheadBudgetWarning`) when a step's scoring takes longer.
///
/// >>> import safedec_env as sd
/// >>> regions = {"hazard": {"type": "circle", "center": [0.5, 0.0], "radius": 0.3}}
/// >>> shield = sd.Shield(sd.Spec("G not in(hazard)", regions), sd.Unicycle(), mode="hcd")
/// >>> scores = shield.observe([0.0, 0.0, 0.0])
/// >>> scores.mask.tolist()          # move_ahead would enter the hazard
/// [False, True, True, True, True]
/// >>> d = shield.act(0)             # an agent that ignores the mask
/// >>> (d.action, d.agent_action, d.intervened, d.masked)
/// (2, 0, True, True)
/// >>> shield.decide([3.0, 0.0, 1.0, 0.0, -1.0]).action
/// 2
#[pyclass(module = "safedec_env._core", name = "Shield")]
pub struct PyShield {
    inner: Shield,
    settings: Settings,
    /// The scores object of the last observe and the last step taken, for `step_info`.
    last_scores: Option<Py<PyScores>>,
    /// (action, agent_action, intervened, masked) of the last `act`.
    last_step: Option<(usize, usize, bool, bool)>,
    /// Whether this shield already warned that a step exceeded `budget_ms`.
    warned: bool,
}

impl PyShield {
    /// The core shield (for `ChunkDecoder`).
    pub(crate) fn core_mut(&mut self) -> &mut Shield {
        &mut self.inner
    }

    /// The number of actions (for `EnvStep`).
    pub(crate) fn n_actions_(&self) -> usize {
        self.inner.n_actions()
    }

    /// `act(action)` for `EnvStep`: the index of the action to execute.
    pub(crate) fn act_index(&mut self, action: usize) -> PyResult<usize> {
        let step = guarded(|| self.inner.act(action))?;
        self.last_step = Some((step.action, step.agent_action, step.intervened, step.masked));
        Ok(step.action)
    }

    /// Warn once when the last scoring took longer than `budget_ms`.
    fn check_budget(&mut self, py: Python<'_>) -> PyResult<()> {
        if self.warned {
            return Ok(());
        }
        if let Some(message) = self.inner.over_budget() {
            self.warned = true;
            PyErr::warn(py, &py.get_type::<LookaheadBudgetWarning>(), &std::ffi::CString::new(message).unwrap_or_default(), 1)?;
        }
        Ok(())
    }

    /// One prediction per action from a Python `step_fn(state, action)`,
    /// each call on a fresh copy of the state (the function may change it).
    fn call_step_fn(&self, py: Python<'_>, step_fn: &Bound<'_, PyAny>, actions: Option<&Bound<'_, PyAny>>, state: &[f64]) -> PyResult<Vec<f64>> {
        let (n, a) = (state.len(), self.inner.n_actions());
        let values: Option<Vec<Bound<'_, PyAny>>> = actions.map(|v| v.try_iter()?.collect::<PyResult<_>>()).transpose()?;
        if values.as_ref().is_some_and(|v| v.len() != a) {
            return Err(PyTypeError::new_err(format!("actions= must hold {a} action values, one per action")));
        }
        let mut out = vec![0.0; a * n];
        for (i, row) in out.chunks_exact_mut(n).enumerate() {
            let action = match &values {
                Some(v) => v[i].clone(),
                None => i.into_pyobject(py)?.into_any(),
            };
            let next = step_fn.call1((PyArray1::from_slice(py, state), &action))?;
            let (data, shape) = read_obj("step_fn(state, action)", &next, &[1])?;
            if shape[0] != n {
                return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
                    "step_fn(state, {action}) returned shape {}, expected ({n},): the next state",
                    crate::arrays::shape_str(&shape)
                ))));
            }
            row.copy_from_slice(&data);
        }
        Ok(out)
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
        commit: bool,
    ) -> PyResult<PyScores> {
        let (state, _) = read_obj("state", state, &[1])?;
        if commit {
            guarded(|| self.inner.commit(&state))?;
            crate::spec::warn_range(py, self.inner.take_range_warning())?;
        }
        if let Some(m) = allowed.filter(|m| !m.is_none()) {
            let mask = read_mask(m, self.inner.n_actions())?;
            self.inner.restrict(&mask).py()?;
        }
        let outcomes = outcomes.filter(|o| !o.is_none());
        let weights = weights.filter(|w| !w.is_none());
        let given = [
            candidates.is_some_and(|c| !c.is_none()),
            model.is_some_and(|m| !m.is_none()),
            step_fn.is_some_and(|f| !f.is_none()),
            outcomes.is_some(),
        ];
        if given.iter().filter(|&&g| g).count() > 1 {
            return Err(PyTypeError::new_err("give at most one of candidates=, model=, step_fn= and outcomes="));
        }
        if weights.is_some() && outcomes.is_none() {
            return Err(PyTypeError::new_err("weights= go with outcomes= (A, K, n): one weight per outcome, (A, K)"));
        }
        if let Some(o) = outcomes {
            let (data, shape) = read_obj("outcomes", o, &[3])?;
            let a = self.inner.n_actions();
            if shape[0] != a {
                return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
                    "outcomes has shape {}, expected ({a}, K, n): K possible next states for each of the {a} actions",
                    crate::arrays::shape_str(&shape)
                ))));
            }
            let w = match weights {
                None => None,
                Some(w) => {
                    let (wd, wshape) = read_obj("weights", w, &[2])?;
                    if wshape != [a, shape[1]] {
                        return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
                            "weights has shape {}, expected ({a}, {}) (one per outcome)",
                            crate::arrays::shape_str(&wshape),
                            shape[1]
                        ))));
                    }
                    Some(wd)
                }
            };
            guarded(|| self.inner.score_outcomes(&data, shape[1], w.as_deref()).map(|_| ()))?;
            let scores = PyScores::new(py, self.inner.scores());
            self.check_budget(py)?;
            return Ok(scores);
        }
        if given[2] {
            let data = self.call_step_fn(py, step_fn.expect("given"), actions, &state)?;
            guarded(|| self.inner.score_candidates(&data).map(|_| ()))?;
            let scores = PyScores::new(py, self.inner.scores());
            self.check_budget(py)?;
            return Ok(scores);
        }
        let scores = match (candidates.filter(|c| !c.is_none()), model.filter(|m| !m.is_none())) {
            (Some(_), Some(_)) => unreachable!("checked above"),
            (Some(c), None) => {
                let (data, shape) = read_obj("candidates", c, &[2])?;
                if shape[0] != self.inner.n_actions() {
                    return Err(crate::errors::to_py(safedec_core::Error::Shape(format!(
                        "candidates has {} rows, the shield has {} actions (one predicted state per action)",
                        shape[0],
                        self.inner.n_actions()
                    ))));
                }
                guarded(|| self.inner.score_candidates(&data).map(|_| ()))?;
                self.inner.scores()
            }
            (None, Some(m)) => {
                let dynamics = PyDynamics::new(m, self.inner.n_actions(), state.len())?;
                let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.inner.score_with(&dynamics, &state).map(|_| ())))
                    .unwrap_or_else(|_| Err(safedec_core::Error::InvalidArgument("internal error in safedec_env's core while scoring; please report it".into())));
                dynamics.result(outcome)?;
                self.inner.scores()
            }
            // One env's step is microseconds of work: releasing the GIL would cost more than
            // it frees (the batch forms, VectorShield, release it).
            (None, None) => {
                guarded(|| self.inner.score(&state).map(|_| ()))?;
                self.inner.scores()
            }
        };
        let scores = PyScores::new(py, scores);
        self.check_budget(py)?;
        Ok(scores)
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
        Ok(PyShield { inner: settings.build()?, settings, last_scores: None, last_step: None, warned: false })
    }

    /// The settings (`ShieldConfig`), presets expanded.
    #[getter]
    fn config(&self) -> PyShieldConfig {
        self.settings.config.clone()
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
        self.last_step = None;
        Ok(())
    }

    /// Push the executed state (n,); returns the prefix robustness.
    fn commit(&mut self, py: Python<'_>, state: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (state, _) = read_obj("state", state, &[1])?;
        let prefix = guarded(|| self.inner.commit(&state))?;
        crate::spec::warn_range(py, self.inner.take_range_warning())?;
        Ok(prefix)
    }

    /// Score the actions of `state` (the state just committed): with the
    /// shield's unicycle, the `candidates` (A, n) handed in, `model`
    /// (`predict(state) -> (A, n)`, searched to the horizon), or `step_fn`
    /// (`f(state, action) -> next state`, called once per action with the
    /// values `actions`, default 0..A-1; horizon 1). `allowed` (A,): the
    /// env's own action mask in this state (nonzero = allowed), ANDed with
    /// the mode's (a forbidden action is never executed, the fallback or the
    /// agent's draw).
    #[pyo3(signature = (state, candidates=None, model=None, step_fn=None, actions=None, allowed=None, outcomes=None, weights=None))]
    #[allow(clippy::too_many_arguments)]
    fn score(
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
        self.observe_inner(py, state, candidates, model, step_fn, actions, allowed, outcomes, weights, false)
    }

    /// `commit(state)` then `score(state, ...)`, in one call; `finished=True`
    /// ends the episode at this state instead of scoring it (`finish`).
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
            PyScores::new(py, self.inner.scores())
        } else {
            self.observe_inner(py, state, candidates, model, step_fn, actions, allowed, outcomes, weights, true)?
        };
        let scores = Py::new(py, scores)?;
        self.last_scores = Some(scores.clone_ref(py));
        if let Some(info) = info {
            let record = self.step_info(py, start)?;
            if finished {
                let prefix = self.inner.scores().prefix_robustness;
                record.set_item(intern!(py, "satisfied"), prefix >= 0.0)?;
                record.set_item(intern!(py, "trajectory_robustness"), prefix)?;
                record.set_item(intern!(py, "episode"), self.episode(py)?)?;
            }
            info.set_item(intern!(py, "safedec"), record)?;
            info.set_item(intern!(py, "action_mask"), scores.get().action_mask.clone_ref(py))?;
            if stepped {
                info.set_item(intern!(py, "cost"), self.inner.step_cost().cost)?;
            }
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
        self.last_step = Some((step.action, step.agent_action, step.intervened, step.masked));
        Ok(decision(step, &self.inner))
    }

    /// What the shield did in this episode: a dict of `steps`, `interventions`
    /// (executed action not the agent's), `masked` (agent's action outside the
    /// mask) and `dead_ends`, counted by `act`; `satisfied` and
    /// `trajectory_robustness` of the executed prefix so far; `cost` and
    /// `cost_robustness`, the sums of the steps' safety costs
    /// (docs/design/cost.md).
    #[getter]
    fn episode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let e = self.inner.episode();
        let prefix = self.inner.scores().prefix_robustness;
        let d = PyDict::new(py);
        d.set_item(intern!(py, "steps"), e.steps)?;
        d.set_item(intern!(py, "interventions"), e.interventions)?;
        d.set_item(intern!(py, "masked"), e.masked)?;
        d.set_item(intern!(py, "dead_ends"), e.dead_ends)?;
        d.set_item(intern!(py, "satisfied"), prefix >= 0.0)?;
        d.set_item(intern!(py, "trajectory_robustness"), prefix)?;
        d.set_item(intern!(py, "cost"), e.cost)?;
        d.set_item(intern!(py, "cost_robustness"), e.cost_robustness)?;
        // the fault rule's detections (0 without a fault rule)
        d.set_item(intern!(py, "faults"), self.inner.faults())?;
        Ok(d)
    }

    /// The safety cost of the last observed state's step, by the shield's
    /// `cost` rule (0.0 for an episode's first state).
    #[getter]
    fn step_cost(&self) -> f64 {
        self.inner.step_cost().cost
    }

    /// The shield's `cost` rule: "onset" or "violated".
    #[getter]
    fn cost_rule(&self) -> &'static str {
        self.inner.config().cost.as_str()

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
    fn step_info<'py>(&self, py: Python<'py>, start: i64) -> PyResult<Bound<'py, PyDict>> {
        let d = record_template(py, &STEP_RECORD, STEP_RECORD_KEYS)?;
        match &self.last_scores {
            Some(scores) => {
                let s = scores.get();
                d.set_item(intern!(py, "robustness"), s.robustness.clone_ref(py))?;
                d.set_item(intern!(py, "mask"), s.mask.clone_ref(py))?;
                d.set_item(intern!(py, "prefix_robustness"), s.prefix_robustness)?;
                d.set_item(intern!(py, "dead_end"), s.dead_end)?;
            }
            None => {
                let s = PyScores::new(py, self.inner.scores());
                d.set_item(intern!(py, "robustness"), s.robustness)?;
                d.set_item(intern!(py, "mask"), s.mask)?;
                d.set_item(intern!(py, "prefix_robustness"), s.prefix_robustness)?;
                d.set_item(intern!(py, "dead_end"), s.dead_end)?;
            }
        }
        let (action, agent_action, intervened, masked) = match self.last_step {
            Some((action, agent_action, intervened, masked)) => (action as i64 + start, agent_action as i64 + start, intervened, masked),
            None => (-1, -1, false, false),
        };
        d.set_item(intern!(py, "action"), action)?;
        d.set_item(intern!(py, "agent_action"), agent_action)?;
        d.set_item(intern!(py, "intervened"), intervened)?;
        d.set_item(intern!(py, "masked"), masked)?;
        d.set_item(intern!(py, "enforced"), self.inner.config().enforce)?;
        d.set_item(intern!(py, "cost_robustness"), self.inner.step_cost().robustness)?;
        d.set_item(intern!(py, "lookahead"), cost_dict(py, &self.inner.cost(), false)?)?;
        Ok(d)
    }

    /// What the last scoring cost: a dict of `sequences` (candidate
    /// sequences the monitor scored, one per outcome and path), `predictions`
    /// (calls to the dynamics model), `depth` (levels searched), `truncated`
    /// (max_sequences cut the search short) and `seconds`.
    #[getter]
    fn cost<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        cost_dict(py, &self.inner.cost(), true)
    }

    /// Which robustness of a candidate prefix meets the margin: "possible"
    /// (the upper bound over continuations), "certain" (the lower bound) or
    /// "prefix" (the clipped prefix value).
    #[getter]
    fn rule(&self) -> &'static str {
        self.inner.config().rule.as_str()
    }

    /// How outcomes of a set-valued model are combined: "worst", "mean" or "quantile:Q".
    #[getter]
    fn aggregate(&self) -> String {
        self.inner.config().aggregate.as_string()
    }

    /// The scores of the last observed state.
    #[getter]
    fn scores(&self, py: Python<'_>) -> PyScores {
        PyScores::new(py, self.inner.scores())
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
    #[getter]
    fn margin(&self) -> f64 {
        self.inner.config().margin
    }
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.config().alpha
    }
    #[getter]
    fn beta(&self) -> f64 {
        self.inner.config().beta
    }
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.config().horizon
    }
    #[getter]
    fn fallback(&self) -> Option<usize> {
        self.inner.config().fallback
    }
    /// The fallback rule's candidate actions in use.
    #[getter]
    fn in_place(&self) -> Vec<usize> {
        self.inner.in_place().to_vec()
    }
    #[getter]
    fn enforce(&self) -> bool {
        self.inner.config().enforce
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
            last_step: self.last_step.clone(),
            warned: self.warned,
        }
    }

    fn __deepcopy__(&self, py: Python<'_>, _memo: &Bound<'_, PyAny>) -> Self {
        self.__copy__(py)
    }

    /// Pickles as the settings (`ShieldConfig`) and the episode's state (`ShieldState` as JSON).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.borrow();
        let restore = py.import("safedec_env._core")?.getattr("_shield_from_state")?;
        let spec = Bound::new(py, PySpec { inner: this.inner.spec().clone() })?;
        let state = serde_json::to_string(&this.inner.state()).map_err(|e| PyTypeError::new_err(e.to_string()))?;
        (restore, (spec, this.settings.kwargs(py)?, state)).into_pyobject(py)
    }
}

/// Rebuilds a pickled shield from its settings and its state.
#[pyfunction]
fn _shield_from_state(py: Python<'_>, spec: &PySpec, kwargs: &Bound<'_, PyDict>, state: &str) -> PyResult<PyShield> {
    let settings = Settings::from_kwargs(spec, kwargs)?;
    let mut shield = PyShield { inner: settings.build()?, settings, last_scores: None, last_step: None, warned: false };
    let state: ShieldState = serde_json::from_str(state)
        .map_err(|e| crate::errors::to_py(safedec_core::Error::InvalidArgument(format!("a damaged shield pickle: {e}"))))?;
    guarded(|| shield.inner.restore(&state))?;
    if shield.inner.is_scored() {
        shield.last_scores = Some(Py::new(py, PyScores::new(py, shield.inner.scores()))?);
    }
    Ok(shield)
}


pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyShield>()?;
    m.add_class::<crate::scores::PyScores>()?;
    m.add_class::<crate::vector_shield::PyVectorShield>()?;
    m.add("LookaheadBudgetWarning", m.py().get_type::<LookaheadBudgetWarning>())?;
    m.add_function(wrap_pyfunction!(_shield_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(crate::vector_shield::_vector_shield_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(crate::scores::_scores_from_fields, m)?)?;
    let costs: Vec<&str> = safedec_core::safety_cost::CostRule::ALL.iter().map(|c| c.as_str()).collect();
    m.add("COSTS", PyTuple::new(m.py(), costs)?)?;
    Ok(())
}

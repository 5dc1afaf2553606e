//! Python functions `hcd`, `rcd`, `softmax`, `decode`, `decode_batch` and the
//! class `Decision` over `safedec_core::decode`.
//!
//! `hcd`, `rcd` and `softmax` take one step's (A,) arrays or a batch (B, A)
//! (vector envs); batches release the GIL.

use numpy::{AllowTypeChange, PyArray1, PyArrayDyn, PyArrayLikeDyn, PyReadonlyArray1};
use std::cell::RefCell;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use safedec_core::decode::{self as core, sample_rng, Mode, Params, Selection, Verdict};
use safedec_core::dynamics::Dynamics;
use safedec_core::Error;

use crate::dynamics::arrays::{read, shape_str, write};
use crate::dynamics::PyUnicycle;
use crate::errors::{to_py, IntoPyResult};

/// Logits and robustness of the same shape, (A,) or (B, A): `(z, r, shape)`.
fn read_pair(
    logits: &PyArrayLikeDyn<'_, f64, AllowTypeChange>,
    r: &PyArrayLikeDyn<'_, f64, AllowTypeChange>,
    ranks: &[usize],
) -> PyResult<(Vec<f64>, Vec<f64>, Vec<usize>)> {
    let (z, shape) = read("logits", logits, ranks)?;
    let (r, r_shape) = read("r", r, ranks)?;
    if r_shape != shape {
        return Err(to_py(Error::Shape(format!(
            "r has shape {} but logits have shape {}; give one robustness per logit",
            shape_str(&r_shape),
            shape_str(&shape)
        ))));
    }
    if shape.last() == Some(&0) {
        return Err(to_py(Error::Shape(format!("logits have shape {}; give at least one action", shape_str(&shape)))));
    }
    Ok((z, r, shape))
}

/// Apply a row function `(z_row, r_row, out_row)` to every row of a (B, A)
/// batch (GIL released) or to the single (A,) row.
fn map_rows<'py>(
    py: Python<'py>,
    z: Vec<f64>,
    r: Vec<f64>,
    shape: Vec<usize>,
    row: impl Fn(&[f64], &[f64], &mut [f64]) -> safedec_core::Result<()> + Send + Sync,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = *shape.last().expect("rank >= 1");
    let run = || {
        let mut out = vec![0.0; z.len()];
        for ((zr, rr), o) in z.chunks_exact(a).zip(r.chunks_exact(a)).zip(out.chunks_exact_mut(a)) {
            row(zr, rr, o)?;
        }
        Ok(out)
    };
    let out = if shape.len() == 1 { run() } else { py.detach(run) };
    Ok(write(py, out.py()?, &shape))
}

/// Hard constrained decoding: the logits with every action of `r < margin`
/// set to -inf (the paper's rule is margin 0). In a dead end (no action the
/// agent allows reaches the margin) the least-violating allowed actions keep
/// their logits, so the result is never all -inf. Shapes (A,) or (B, A).
///
/// >>> import safedec_env as sd
/// >>> sd.hcd([2.0, 1.0, 0.0], [-0.5, 0.3, 1.0]).tolist()
/// [-inf, 1.0, 0.0]
#[pyfunction]
#[pyo3(signature = (logits, r, margin=0.0))]
fn hcd<'py>(
    py: Python<'py>,
    logits: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    r: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    margin: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, r, shape) = read_pair(&logits, &r, &[1, 2])?;
    map_rows(py, z, r, shape, move |z, r, out| core::hcd_into(z, r, margin, out).map(|_| ()))
}

/// Robustness constrained decoding: `softmax(logits + beta * exp(alpha * r))`,
/// the paper's formula wherever it is finite; where `exp` overflows or
/// `r = +inf` it returns the formula's limit (all mass on the allowed
/// actions of largest bonus, shared by their logits), never NaN or inf.
/// `-inf` logits stay at probability 0. `alpha, beta >= 0`. Shapes (A,) or (B, A).
///
/// >>> import safedec_env as sd
/// >>> sd.rcd([0.0, 0.0], [1.0, -1.0], alpha=1.0, beta=1.0).round(3).tolist()
/// [0.913, 0.087]
#[pyfunction]
#[pyo3(signature = (logits, r, alpha=1.0, beta=1.0))]
fn rcd<'py>(
    py: Python<'py>,
    logits: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    r: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    alpha: f64,
    beta: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, r, shape) = read_pair(&logits, &r, &[1, 2])?;
    map_rows(py, z, r, shape, move |z, r, out| core::rcd_into(z, r, alpha, beta, out))
}

/// Numerically safe softmax over the last axis of (A,) or (B, A) logits;
/// `-inf` gets probability 0; NaN, `+inf` or an all `-inf` row are errors.
///
/// >>> import safedec_env as sd
/// >>> sd.softmax([1000.0, 1000.0, float("-inf")]).tolist()
/// [0.5, 0.5, 0.0]
#[pyfunction]
fn softmax<'py>(py: Python<'py>, z: PyArrayLikeDyn<'py, f64, AllowTypeChange>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, shape) = read("z", &z, &[1, 2])?;
    let r = vec![0.0; z.len()];
    map_rows(py, z, r, shape, |z, _, out| core::softmax_into(z, out))
}

/// One decoding step: the executed `action`, the agent's own choice
/// `agent_action` (its argmax, or its own draw from `softmax(logits)` when
/// sampling), `intervened == (action != agent_action)`, `dead_end` (no
/// action the agent allows reaches the margin), `probs` (the distribution
/// `action` comes from; for the filter, the agent's with every violating
/// action's mass moved onto the fallback) and `mode`.
#[pyclass(module = "safedec_env._core", name = "Decision", frozen)]
pub struct PyDecision {
    #[pyo3(get)]
    action: usize,
    #[pyo3(get)]
    agent_action: usize,
    #[pyo3(get)]
    intervened: bool,
    #[pyo3(get)]
    dead_end: bool,
    #[pyo3(get)]
    mode: String,
    probs: Vec<f64>,
}

#[pymethods]
impl PyDecision {
    #[new]
    #[pyo3(signature = (action, agent_action, intervened, dead_end, probs, mode))]
    fn new(action: usize, agent_action: usize, intervened: bool, dead_end: bool, probs: Vec<f64>, mode: String) -> Self {
        Self { action, agent_action, intervened, dead_end, mode, probs }
    }

    /// The adjusted distribution (A,) (a new array each access).
    #[getter]
    fn probs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArrayDyn<f64>> {
        write(py, self.probs.clone(), &[self.probs.len()])
    }

    /// The fields as a plain dict (for `info`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("action", self.action)?;
        d.set_item("agent_action", self.agent_action)?;
        d.set_item("intervened", self.intervened)?;
        d.set_item("dead_end", self.dead_end)?;
        d.set_item("probs", self.probs(py))?;
        d.set_item("mode", &self.mode)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let probs: Vec<String> = self.probs.iter().map(|p| format!("{p:.4}")).collect();
        format!(
            "Decision(action={}, agent_action={}, intervened={}, dead_end={}, mode='{}', probs=[{}])",
            self.action,
            self.agent_action,
            if self.intervened { "True" } else { "False" },
            if self.dead_end { "True" } else { "False" },
            self.mode,
            probs.join(", ")
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        (self.action, self.agent_action, self.intervened, self.dead_end, &self.mode, &self.probs)
            == (other.action, other.agent_action, other.intervened, other.dead_end, &other.mode, &other.probs)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let d = slf.get();
        let args = (d.action, d.agent_action, d.intervened, d.dead_end, d.probs.clone(), d.mode.clone());
        (slf.get_type(), args).into_pyobject(py)
    }
}

/// Where sampling uniforms come from: a seeded Rust generator (an int
/// seed) or `rows` triples drawn up front from a numpy Generator.
enum Source {
    Seed(u64),
    Drawn(Vec<f64>),
}

fn source(py: Python<'_>, seed: Option<&Bound<'_, PyAny>>, rows: usize) -> PyResult<Source> {
    let generator = match seed.filter(|s| !s.is_none()) {
        None => py.import("numpy.random")?.call_method0("default_rng")?,
        Some(s) => {
            if let Ok(seed) = s.extract::<u64>() {
                return Ok(Source::Seed(seed));
            }
            if !s.hasattr("random")? {
                return Err(PyTypeError::new_err("seed must be None, a non-negative int or a numpy.random.Generator"));
            }
            s.clone()
        }
    };
    let drawn = generator.call_method1("random", (rows * 3,))?;
    let drawn: PyReadonlyArray1<'_, f64> = drawn.extract()?;
    Ok(Source::Drawn(drawn.as_array().to_vec()))
}

/// Everything `decode` takes besides the arrays, checked once.
struct Config {
    mode: Mode,
    alpha: f64,
    beta: f64,
    margin: f64,
    fallback: Option<usize>,
    in_place: Vec<usize>,
    greedy: bool,
}

impl Config {
    fn params(&self) -> Params<'_> {
        Params { alpha: self.alpha, beta: self.beta, margin: self.margin, fallback: self.fallback, in_place: &self.in_place }
    }
}

/// Decode every row of (B, A) `z`/`r` into `probs` (B, A), returning the
/// verdicts; rows share one generator (int seed) or use their drawn triple.
fn decode_rows(config: &Config, z: &[f64], r: &[f64], a: usize, source: &Source, probs: &mut [f64]) -> safedec_core::Result<Vec<Verdict>> {
    let params = config.params();
    let mut agent = vec![0.0; a];
    let mut rng = match source {
        Source::Seed(seed) => Some(sample_rng(*seed)),
        Source::Drawn(_) => None,
    };
    let mut verdicts = Vec::with_capacity(z.len() / a);
    for (b, ((zr, rr), pr)) in z.chunks_exact(a).zip(r.chunks_exact(a)).zip(probs.chunks_exact_mut(a)).enumerate() {
        let selection = match (config.greedy, &mut rng, source) {
            (true, _, _) => Selection::Greedy,
            (false, Some(rng), _) => Selection::Sample(rng),
            (false, None, Source::Drawn(u)) => Selection::Uniforms([u[3 * b], u[3 * b + 1], u[3 * b + 2]]),
            (false, None, Source::Seed(_)) => unreachable!("a seed always makes a generator"),
        };
        verdicts.push(core::decode_into(zr, rr, config.mode, &params, selection, pr, &mut agent)?);
    }
    Ok(verdicts)
}

#[allow(clippy::too_many_arguments)]
fn config(mode: &str, alpha: f64, beta: f64, margin: f64, greedy: bool, fallback: Option<usize>, in_place: Option<Vec<usize>>) -> PyResult<Config> {
    Ok(Config { mode: mode.parse().py()?, alpha, beta, margin, fallback, in_place: in_place.unwrap_or_default(), greedy })
}

/// Decode one step's logits (A,) with the robustness (A,) of each action's
/// predicted next state; returns a `Decision`.
///
/// `mode`: "hcd" (mask `r < margin`), "rcd" (`softmax(z + beta*exp(alpha*r))`),
/// "filter" (the agent's action unless `r < margin`, then `fallback`, or by
/// default the most robust of `in_place` (e.g. `Unicycle.in_place_actions`)
/// if it reaches the margin, else the most robust action overall), or
/// "none"/"unconstrained". `greedy=True` takes the argmax; `greedy=False`
/// samples with `seed`: an int (a fresh seeded generator for this call), a
/// `numpy.random.Generator` (three uniforms drawn from it, e.g. an env's
/// `np_random`), or None (fresh entropy). When sampling, the agent's own draw
/// is kept whenever the mode allows it (maximal coupling), so `intervened`
/// means the mode really changed the action.
///
/// >>> import safedec_env as sd
/// >>> d = sd.decode([2.0, 1.0, 0.0], [-0.5, 0.3, 1.0], mode="hcd")
/// >>> (d.action, d.agent_action, d.intervened, d.dead_end)
/// (1, 0, True, False)
#[pyfunction]
#[pyo3(signature = (logits, r, mode="hcd", alpha=1.0, beta=1.0, margin=0.0, greedy=true, seed=None, fallback=None, in_place=None))]
#[allow(clippy::too_many_arguments)]
fn decode<'py>(
    py: Python<'py>,
    logits: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    r: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    mode: &str,
    alpha: f64,
    beta: f64,
    margin: f64,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    fallback: Option<usize>,
    in_place: Option<Vec<usize>>,
) -> PyResult<PyDecision> {
    let config = config(mode, alpha, beta, margin, greedy, fallback, in_place)?;
    let (z, r, _) = read_pair(&logits, &r, &[1])?;
    let source = if greedy { Source::Seed(0) } else { source(py, seed, 1)? };
    let mut probs = vec![0.0; z.len()];
    let v = decode_rows(&config, &z, &r, z.len(), &source, &mut probs).py()?[0];
    Ok(PyDecision {
        action: v.action,
        agent_action: v.agent_action,
        intervened: v.intervened,
        dead_end: v.dead_end,
        mode: config.mode.to_string(),
        probs,
    })
}

/// `decode` over a batch (B, A) of logits and robustness (vector envs),
/// with the GIL released. Returns a dict of arrays: "action",
/// "agent_action" (int64, (B,)), "intervened", "dead_end" (bool, (B,)),
/// "probs" (B, A). With an int `seed` the rows share one generator in row
/// order; with a numpy Generator, B x 3 uniforms are drawn from it first.
///
/// >>> import safedec_env as sd
/// >>> out = sd.decode_batch([[2.0, 1.0], [0.0, 1.0]], [[-1.0, 1.0], [1.0, 1.0]])
/// >>> out["action"].tolist(), out["intervened"].tolist()
/// ([1, 1], [True, False])
#[pyfunction]
#[pyo3(signature = (logits, r, mode="hcd", alpha=1.0, beta=1.0, margin=0.0, greedy=true, seed=None, fallback=None, in_place=None))]
#[allow(clippy::too_many_arguments)]
fn decode_batch<'py>(
    py: Python<'py>,
    logits: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    r: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    mode: &str,
    alpha: f64,
    beta: f64,
    margin: f64,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    fallback: Option<usize>,
    in_place: Option<Vec<usize>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config = config(mode, alpha, beta, margin, greedy, fallback, in_place)?;
    let (z, r, shape) = read_pair(&logits, &r, &[2])?;
    let (b, a) = (shape[0], shape[1]);
    let source = if greedy { Source::Seed(0) } else { source(py, seed, b)? };
    let (verdicts, probs) = py
        .detach(|| {
            let mut probs = vec![0.0; z.len()];
            decode_rows(&config, &z, &r, a, &source, &mut probs).map(|v| (v, probs))
        })
        .py()?;
    let column = |f: fn(&Verdict) -> i64| PyArray1::from_vec(py, verdicts.iter().map(f).collect());
    let flag = |f: fn(&Verdict) -> bool| PyArray1::from_vec(py, verdicts.iter().map(f).collect());
    let out = PyDict::new(py);
    out.set_item("action", column(|v| v.action as i64))?;
    out.set_item("agent_action", column(|v| v.agent_action as i64))?;
    out.set_item("intervened", flag(|v| v.intervened))?;
    out.set_item("dead_end", flag(|v| v.dead_end))?;
    out.set_item("probs", write(py, probs, &[b, a]))?;
    out.set_item("mode", config.mode.to_string())?;
    Ok(out)
}

/// A Python object with `predict(state) -> (A, n)` as core dynamics; the
/// first Python error is kept for re-raising after the search.
struct PythonDynamics<'a, 'py> {
    model: &'a Bound<'py, PyAny>,
    n_actions: usize,
    state_dim: usize,
    error: RefCell<Option<PyErr>>,
}

impl<'a, 'py> PythonDynamics<'a, 'py> {
    /// Calls `predict(state)` and checks it returns (A, n) with n = len(state).
    fn call(&self, state: &[f64]) -> PyResult<Vec<f64>> {
        let py = self.model.py();
        let returned = self.model.call_method1("predict", (write(py, state.to_vec(), &[state.len()]),))?;
        let returned: PyArrayLikeDyn<'_, f64, AllowTypeChange> = returned.extract()?;
        let (data, shape) = read("model.predict(state)", &returned, &[2])?;
        if shape[1] != state.len() || (self.n_actions > 0 && shape[0] != self.n_actions) {
            return Err(to_py(Error::Shape(format!(
                "model.predict(state) returned shape {}, expected (n_actions, {}) with the same n_actions every call",
                shape_str(&shape),
                state.len()
            ))));
        }
        Ok(data)
    }

    fn new(model: &'a Bound<'py, PyAny>, state: &[f64]) -> PyResult<Self> {
        if !model.hasattr("predict")? {
            return Err(PyTypeError::new_err("model must be a Unicycle or an object with predict(state) -> (A, n)"));
        }
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(to_py(Error::NonFinite(format!("state[{i}] = {}; states must be finite", state[i]))));
        }
        let mut this = Self { model, n_actions: 0, state_dim: state.len(), error: RefCell::new(None) };
        this.n_actions = this.call(state)?.len() / state.len().max(1);
        Ok(this)
    }
}

impl Dynamics for PythonDynamics<'_, '_> {
    fn n_actions(&self) -> usize {
        self.n_actions
    }
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    fn predict(&self, state: &[f64], out: &mut [f64]) -> safedec_core::Result<()> {
        match self.call(state) {
            Ok(data) => {
                out.copy_from_slice(&data);
                Ok(())
            }
            Err(e) => {
                self.error.borrow_mut().get_or_insert(e);
                Err(Error::InvalidArgument("model.predict failed".into()))
            }
        }
    }
}

/// Lookahead robustness (A,) of each first action over its best
/// continuation of `horizon` steps under `model`: `out[a]` is the max over
/// continuations of the min robustness along the path, so
/// `out[a] >= margin` exactly when some `horizon`-step continuation stays
/// satisfying at every step. Feed it to `hcd`/`decode` as `r` to avoid
/// walking into dead ends; `horizon=1` is the paper's one-step robustness.
///
/// `model`: a `Unicycle` (native speed) or any object with
/// `predict(state) -> (A, n)` (e.g. exact simulation of an env that can save
/// and restore its state). `score(sequences)` gets candidate sequences
/// (M, k, n) appended to the executed prefix and returns their robustness
/// (M,): pass a monitor's `peek_sequences`. Paths are pruned as soon as they
/// drop below `margin`; exceptions from `model` or `score` propagate.
///
/// >>> import safedec_env as sd
/// >>> spec = sd.Spec("G (x <= 1)")
/// >>> monitor = spec.monitor(); _ = monitor.push([0.6, 0.0, 0.0])
/// >>> model = sd.Unicycle([{"name": "ahead", "forward": 0.25}, {"name": "stop"}])
/// >>> (sd.lookahead(model, [0.6, 0.0, 0.0], 2, monitor.peek_sequences) >= 0).tolist()
/// [True, True]
/// >>> (sd.lookahead(model, [0.6, 0.0, 0.0], 2, monitor.peek_sequences, margin=0.2) >= 0.2).tolist()
/// [False, True]
#[pyfunction]
#[pyo3(signature = (model, state, horizon, score, margin=0.0))]
fn lookahead<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    state: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    horizon: usize,
    score: &Bound<'py, PyAny>,
    margin: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (state, _) = read("state", &state, &[1])?;
    let mut score_error: Option<PyErr> = None;
    let mut call_score = |seqs: &[f64], k: usize, r: &mut [f64]| -> safedec_core::Result<()> {
        let result = (|| -> PyResult<()> {
            let candidates = write(py, seqs.to_vec(), &[r.len(), k, state.len()]);
            let returned = score.call1((candidates,))?;
            let returned: PyArrayLikeDyn<'_, f64, AllowTypeChange> = returned.extract()?;
            let (values, shape) = read("the score's result", &returned, &[1])?;
            if shape[0] != r.len() {
                return Err(to_py(Error::Shape(format!(
                    "score returned shape {}, expected ({},) for {} candidate sequences",
                    shape_str(&shape),
                    r.len(),
                    r.len()
                ))));
            }
            r.copy_from_slice(&values);
            Ok(())
        })();
        result.map_err(|e| {
            score_error = Some(e);
            Error::InvalidArgument("the score callable failed".into())
        })
    };
    let (outcome, out, model_error) = if let Ok(unicycle) = model.cast::<PyUnicycle>() {
        let unicycle = unicycle.borrow();
        let native = unicycle.model();
        native.check_state(&state).py()?;
        let mut out = vec![0.0; native.n_actions()];
        let outcome = core::lookahead_into(native, &state, horizon, margin, &mut call_score, &mut out);
        (outcome, out, None)
    } else {
        let dynamics = PythonDynamics::new(model, &state)?;
        let mut out = vec![0.0; dynamics.n_actions];
        let outcome = core::lookahead_into(&dynamics, &state, horizon, margin, &mut call_score, &mut out);
        (outcome, out, dynamics.error.into_inner())
    };
    if let Some(err) = score_error.or(model_error) {
        return Err(err);
    }
    outcome.py()?;
    let n = out.len();
    Ok(write(py, out, &[n]))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(lookahead, m)?)?;
    m.add_function(wrap_pyfunction!(hcd, m)?)?;
    m.add_function(wrap_pyfunction!(rcd, m)?)?;
    m.add_function(wrap_pyfunction!(softmax, m)?)?;
    m.add_function(wrap_pyfunction!(decode, m)?)?;
    m.add_function(wrap_pyfunction!(decode_batch, m)?)?;
    m.add_class::<PyDecision>()?;
    Ok(())
}

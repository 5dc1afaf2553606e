//! Python functions `hcd`, `rcd`, `softmax`, `decode`, `decode_batch`,
//! `lookahead` and the class `Decision` over `safedec_core::decode`.
//!
//! `hcd`, `rcd` and `softmax` take one step's (A,) arrays or a batch (B, A)
//! (vector envs); batches release the GIL.

use numpy::{PyArray1, PyArrayDyn};

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyInt, PyTuple};

use safedec_core::decode::{self as core, Decoding, Draws, Params, Verdict};
use safedec_core::shield::Step;
use safedec_core::Error;

use crate::arrays::{read_obj, shape_str, write};
use crate::dynamics::{PyDynamics, PyUnicycle};
use crate::errors::{to_py, IntoPyResult};

/// Logits and robustness of the same shape, (A,) or (B, A): `(z, r, shape)`.
fn read_pair(
    logits: &Bound<'_, PyAny>,
    r: &Bound<'_, PyAny>,
    ranks: &[usize],
) -> PyResult<(Vec<f64>, Vec<f64>, Vec<usize>)> {
    let (z, shape) = read_obj("logits", logits, ranks)?;
    let (r, r_shape) = read_obj("r", r, ranks)?;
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
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    margin: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, r, shape) = read_pair(logits, r, &[1, 2])?;
    map_rows(py, z, r, shape, move |z, r, out| core::hcd_into(z, r, margin, out).map(|_| ()))
}

/// Robustness constrained decoding: the logits `logits + beta * exp(alpha * r)`,
/// shifted by the largest bias so they stay exact however large it gets
/// (`logits + (b - b.max())`; `softmax` of the result is the paper's
/// `softmax(logits + beta * exp(alpha * r))`). Where `exp` overflows or
/// `r = +inf` the result is the formula's limit (`-inf` for actions of
/// probability 0), never NaN. `-inf` logits stay `-inf`. `alpha, beta >= 0`.
/// Like `hcd`, it returns logits: `sd.softmax(sd.rcd(...))` is the
/// distribution. Shapes (A,) or (B, A).
///
/// >>> import safedec_env as sd
/// >>> z = sd.rcd([0.0, 0.0], [1.0, -1.0], alpha=1.0, beta=1.0)
/// >>> z.round(3).tolist(), sd.softmax(z).round(3).tolist()
/// ([0.0, -2.35], [0.913, 0.087])
/// >>> sd.rcd([0.0, 2.0], [40.0, 40.0]).tolist()   # equal robustness: the agent's logits, exactly
/// [0.0, 2.0]
#[pyfunction]
#[pyo3(signature = (logits, r, alpha=1.0, beta=1.0))]
fn rcd<'py>(
    py: Python<'py>,
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    alpha: f64,
    beta: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, r, shape) = read_pair(logits, r, &[1, 2])?;
    map_rows(py, z, r, shape, move |z, r, out| core::rcd_into(z, r, alpha, beta, out))
}

/// Numerically safe softmax over the last axis of (A,) or (B, A) logits;
/// `-inf` gets probability 0; NaN, `+inf` or an all `-inf` row are errors.
///
/// >>> import safedec_env as sd
/// >>> sd.softmax([1000.0, 1000.0, float("-inf")]).tolist()
/// [0.5, 0.5, 0.0]
#[pyfunction]
fn softmax<'py>(py: Python<'py>, z: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (z, shape) = read_obj("z", z, &[1, 2])?;
    if shape.last() == Some(&0) {
        return Err(to_py(Error::Shape(format!("z has shape {}; give at least one logit per row", shape_str(&shape)))));
    }
    let r = vec![0.0; z.len()];
    map_rows(py, z, r, shape, |z, _, out| core::softmax_into(z, out))
}

/// One decoding step: the executed `action`, the agent's own choice
/// `agent_action` (its argmax, or its own draw from `softmax(logits)` when
/// sampling; for `Shield.act`, the action given), `intervened == (action !=
/// agent_action)`, `masked` (the mode does not allow the agent's action: its
/// adjusted probability is 0), `dead_end` (no action reaches the margin),
/// `enforced` (False when the shield executes masked actions on purpose),
/// `probs` (the distribution `action` comes from; for the filter, the agent's
/// with every violating action's mass moved onto the fallback) and `mode`.
#[pyclass(module = "safedec_env._core", name = "Decision", frozen)]
pub struct PyDecision {
    #[pyo3(get)]
    action: usize,
    #[pyo3(get)]
    agent_action: usize,
    #[pyo3(get)]
    intervened: bool,
    #[pyo3(get)]
    masked: bool,
    #[pyo3(get)]
    dead_end: bool,
    #[pyo3(get)]
    enforced: bool,
    #[pyo3(get)]
    mode: String,
    probs: Vec<f64>,
}

impl PyDecision {
    pub(crate) fn from_step(step: Step, mode: &str) -> Self {
        Self {
            action: step.action,
            agent_action: step.agent_action,
            intervened: step.intervened,
            masked: step.masked,
            dead_end: step.dead_end,
            enforced: step.enforced,
            mode: mode.to_string(),
            probs: step.probs,
        }
    }

    fn from_verdict(v: Verdict, probs: Vec<f64>, mode: &str) -> Self {
        let masked = probs[v.agent_action] == 0.0;
        let step = Step { action: v.action, agent_action: v.agent_action, intervened: v.intervened, masked, dead_end: v.dead_end, enforced: true, probs };
        Self::from_step(step, mode)
    }
}

#[pymethods]
impl PyDecision {
    #[new]
    #[pyo3(signature = (action, agent_action, intervened, dead_end, probs, mode, masked=false, enforced=true))]
    #[allow(clippy::too_many_arguments)]
    fn new(action: usize, agent_action: usize, intervened: bool, dead_end: bool, probs: Vec<f64>, mode: String, masked: bool, enforced: bool) -> PyResult<Self> {
        let mode: Decoding = mode.parse().py()?;
        Ok(Self { action, agent_action, intervened, masked, dead_end, enforced, mode: mode.label(), probs })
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
        d.set_item("masked", self.masked)?;
        d.set_item("dead_end", self.dead_end)?;
        d.set_item("enforced", self.enforced)?;
        d.set_item("probs", self.probs(py))?;
        d.set_item("mode", &self.mode)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let probs: Vec<String> = self.probs.iter().map(|p| format!("{p:.4}")).collect();
        format!(
            "Decision(action={}, agent_action={}, intervened={}, masked={}, dead_end={}, mode='{}', probs=[{}])",
            self.action,
            self.agent_action,
            py_bool(self.intervened),
            py_bool(self.masked),
            py_bool(self.dead_end),
            self.mode,
            probs.join(", ")
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        let key = |d: &Self| (d.action, d.agent_action, d.intervened, d.masked, d.dead_end, d.enforced, d.mode.clone(), d.probs.clone());
        key(self) == key(other)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let d = slf.get();
        let args = (d.action, d.agent_action, d.intervened, d.dead_end, d.probs.clone(), d.mode.clone(), d.masked, d.enforced);
        (slf.get_type(), args).into_pyobject(py)
    }
}

fn py_bool(b: bool) -> &'static str {
    if b { "True" } else { "False" }
}

/// The randomness of `rows` decisions: a Rust generator for an int seed, or
/// `3 * rows` uniforms drawn up front from a numpy Generator (`None`: a fresh
/// one), so a caller's own numpy stream drives the draws.
pub(crate) fn uniforms(py: Python<'_>, seed: Option<&Bound<'_, PyAny>>, rows: usize) -> PyResult<(Option<u64>, Vec<f64>)> {
    let generator = match seed.filter(|s| !s.is_none()) {
        None => py.import("numpy.random")?.call_method0("default_rng")?,
        Some(s) if s.is_instance_of::<PyInt>() => {
            let seed = s.extract::<u64>().map_err(|_| PyTypeError::new_err("an int seed must be >= 0 and below 2**64"))?;
            return Ok((Some(seed), Vec::new()));
        }
        Some(s) => {
            if !s.hasattr("random")? {
                return Err(PyTypeError::new_err("seed must be None, a non-negative int or a numpy.random.Generator"));
            }
            s.clone()
        }
    };
    let drawn = generator.call_method1("random", (rows * 3,))?;
    let (u, _) = crate::arrays::read_obj("the generator's uniforms", &drawn, &[1])?;
    Ok((None, u))
}

/// Everything `decode` takes besides the arrays.
struct Config {
    decoding: Decoding,
    alpha: f64,
    beta: f64,
    margin: f64,
    fallback: Option<usize>,
    in_place: Vec<usize>,
    keep: Vec<usize>,
    kappa: f64,
    visits: Vec<f64>,
}

impl Config {
    fn params(&self) -> Params<'_> {
        Params {
            alpha: self.alpha,
            beta: self.beta,
            margin: self.margin,
            fallback: self.fallback,
            in_place: &self.in_place,
            keep: &self.keep,
            kappa: self.kappa,
            visits: &self.visits,
        }
    }
}

/// The keep / novelty variants' extra arguments: kept actions, weight, visit counts per action.
type KeepArgs = (Option<Vec<usize>>, f64, Option<Vec<f64>>);

fn config(mode: &str, alpha: f64, beta: f64, margin: f64, fallback: Option<usize>, in_place: Option<Vec<usize>>, (keep, kappa, visits): KeepArgs) -> PyResult<Config> {
    Ok(Config {
        decoding: mode.parse().py()?,
        alpha,
        beta,
        margin,
        fallback,
        in_place: in_place.unwrap_or_default(),
        keep: keep.unwrap_or_default(),
        kappa,
        visits: visits.unwrap_or_default(),
    })
}

/// Decode rows of (B, A) into probs (B, A) with the core's batch decoder.
fn decode_rows(config: &Config, z: &[f64], r: &[f64], a: usize, greedy: bool, drawn: &(Option<u64>, Vec<f64>), probs: &mut [f64]) -> safedec_core::Result<Vec<Verdict>> {
    let draws = match (greedy, drawn) {
        (true, _) => Draws::Greedy,
        (false, (Some(seed), _)) => Draws::Seed(*seed),
        (false, (None, u)) => Draws::Uniforms(u),
    };
    core::decode_rows(z, r, a, config.decoding, &config.params(), draws, probs)
}

/// Decode one step's logits (A,) with the robustness (A,) of each action's
/// predicted next state under `mode`; returns a `Decision` (the modes and
/// their options: `safedec_env/_core.pyi` and docs/design/decoders.md).
/// `greedy=False` samples with `seed` (an int, a numpy Generator or None),
/// keeping the agent's own draw whenever the mode allows it.
///
/// >>> import safedec_env as sd
/// >>> d = sd.decode([2.0, 1.0, 0.0], [-0.5, 0.3, 1.0], mode="hcd")
/// >>> (d.action, d.agent_action, d.intervened, d.dead_end)
/// (1, 0, True, False)
#[pyfunction]
#[pyo3(signature = (logits, r, mode="hcd", alpha=1.0, beta=1.0, margin=0.0, greedy=true, seed=None, fallback=None, in_place=None, keep=None, kappa=1.0, visits=None))]
#[allow(clippy::too_many_arguments)]
fn decode<'py>(
    py: Python<'py>,
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    mode: &str,
    alpha: f64,
    beta: f64,
    margin: f64,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    fallback: Option<usize>,
    in_place: Option<Vec<usize>>,
    keep: Option<Vec<usize>>,
    kappa: f64,
    visits: Option<Vec<f64>>,
) -> PyResult<PyDecision> {
    let config = config(mode, alpha, beta, margin, fallback, in_place, (keep, kappa, visits))?;
    let (z, r, _) = read_pair(logits, r, &[1])?;
    let drawn = if greedy { (Some(0), Vec::new()) } else { uniforms(py, seed, 1)? };
    let mut probs = vec![0.0; z.len()];
    let v = decode_rows(&config, &z, &r, z.len(), greedy, &drawn, &mut probs).py()?[0];
    Ok(PyDecision::from_verdict(v, probs, &config.decoding.label()))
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
#[pyo3(signature = (logits, r, mode="hcd", alpha=1.0, beta=1.0, margin=0.0, greedy=true, seed=None, fallback=None, in_place=None, keep=None, kappa=1.0, visits=None))]
#[allow(clippy::too_many_arguments)]
fn decode_batch<'py>(
    py: Python<'py>,
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    mode: &str,
    alpha: f64,
    beta: f64,
    margin: f64,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    fallback: Option<usize>,
    in_place: Option<Vec<usize>>,
    keep: Option<Vec<usize>>,
    kappa: f64,
    visits: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config = config(mode, alpha, beta, margin, fallback, in_place, (keep, kappa, visits))?;
    let (z, r, shape) = read_pair(logits, r, &[2])?;
    let (b, a) = (shape[0], shape[1]);
    let drawn = if greedy { (Some(0), Vec::new()) } else { uniforms(py, seed, b)? };
    let (verdicts, probs) = py
        .detach(|| {
            let mut probs = vec![0.0; z.len()];
            decode_rows(&config, &z, &r, a, greedy, &drawn, &mut probs).map(|v| (v, probs))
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
    out.set_item("mode", config.decoding.label())?;
    Ok(out)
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
    state: &Bound<'py, PyAny>,
    horizon: usize,
    score: &Bound<'py, PyAny>,
    margin: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (state, _) = read_obj("state", state, &[1])?;
    let mut score_error: Option<PyErr> = None;
    let mut call_score = |seqs: &[f64], k: usize, r: &mut [f64]| -> safedec_core::Result<()> {
        let result = (|| -> PyResult<()> {
            let candidates = write(py, seqs.to_vec(), &[r.len(), k, state.len()]);
            let returned = score.call1((candidates,))?;
            let (values, shape) = read_obj("the score's result", &returned, &[1])?;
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
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(to_py(Error::NonFinite(format!("state[{i}] = {}; states must be finite", state[i]))));
    }
    let (outcome, out, model_error) = if let Ok(unicycle) = model.cast::<PyUnicycle>() {
        let unicycle = unicycle.borrow();
        let native = unicycle.model();
        native.check_state(&state).py()?;
        let mut out = vec![0.0; native.n_actions()];
        let outcome = safedec_core::model::lookahead_into(native, &state, horizon, margin, &mut call_score, &mut out);
        (outcome, out, None)
    } else {
        let n_actions = match model.getattr("n_actions").and_then(|n| n.extract::<usize>()) {
            Ok(n) => n,
            // no n_actions: one prediction tells (the shape is checked on every call after it)
            Err(_) => PyDynamics::probe_n_actions(model, &state)?,
        };
        let dynamics = PyDynamics::new(model, n_actions, state.len())?;
        let mut out = vec![0.0; n_actions];
        let outcome = safedec_core::model::lookahead_into(&dynamics, &state, horizon, margin, &mut call_score, &mut out);
        (outcome, out, dynamics.captured.take())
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
    m.add("MODES", PyTuple::new(m.py(), core::MODE_NAMES)?)?;
    m.add("PRESETS", PyTuple::new(m.py(), core::PRESETS)?)?;
    Ok(())
}

//! Python functions `hcd`, `rcd`, `softmax`, `decode`, `decode_batch`,
//! `lookahead` and the class `Decision` over `safedec_core::decode`.
//!
//! `hcd`, `rcd` and `softmax` take one step's (A,) arrays or a batch (B, A)
//! (vector envs); batches release the GIL.

use numpy::PyArrayDyn;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyInt, PyTuple};

use safedec_core::decode::{self as core, Decoding, Draws};
use safedec_core::shield::{ShieldConfig, Step};
use safedec_core::Error;

use crate::arrays::{read_obj, shape_str, write};
use crate::config::PyShieldConfig;
use crate::convert::{columns, to_python};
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
    step: Step,
    #[pyo3(get)]
    mode: String,
}

impl PyDecision {
    pub(crate) fn from_step(step: Step, mode: &str) -> Self {
        Self { step, mode: mode.to_string() }
    }
}

#[pymethods]
impl PyDecision {
    #[new]
    #[pyo3(signature = (action, agent_action, intervened, dead_end, probs, mode, masked=false, enforced=true))]
    #[allow(clippy::too_many_arguments)]
    fn new(action: usize, agent_action: usize, intervened: bool, dead_end: bool, probs: Vec<f64>, mode: String, masked: bool, enforced: bool) -> PyResult<Self> {
        let mode: Decoding = mode.parse().py()?;
        Ok(Self::from_step(Step { action, agent_action, intervened, masked, dead_end, enforced, probs }, &mode.label()))
    }

    #[getter]
    fn action(&self) -> usize {
        self.step.action
    }
    #[getter]
    fn agent_action(&self) -> usize {
        self.step.agent_action
    }
    #[getter]
    fn intervened(&self) -> bool {
        self.step.intervened
    }
    #[getter]
    fn masked(&self) -> bool {
        self.step.masked
    }
    #[getter]
    fn dead_end(&self) -> bool {
        self.step.dead_end
    }
    #[getter]
    fn enforced(&self) -> bool {
        self.step.enforced
    }

    /// The adjusted distribution (A,) (a new array each access).
    #[getter]
    fn probs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArrayDyn<f64>> {
        write(py, self.step.probs.clone(), &[self.step.probs.len()])
    }

    /// The fields as a plain dict (for `info`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = to_python(py, &self.step)?;
        d.set_item("mode", &self.mode)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let s = &self.step;
        let probs: Vec<String> = s.probs.iter().map(|p| format!("{p:.4}")).collect();
        format!(
            "Decision(action={}, agent_action={}, intervened={}, masked={}, dead_end={}, mode='{}', probs=[{}])",
            s.action,
            s.agent_action,
            py_bool(s.intervened),
            py_bool(s.masked),
            py_bool(s.dead_end),
            self.mode,
            probs.join(", ")
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        (&self.step, &self.mode) == (&other.step, &other.mode)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let (py, s) = (slf.py(), &slf.get().step);
        let args = (s.action, s.agent_action, s.intervened, s.dead_end, s.probs.clone(), slf.get().mode.clone(), s.masked, s.enforced);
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

/// The options `decode` and `decode_batch` take besides the mode: the decoders' own settings of the
/// one schema (`ShieldConfig`); a shield's other settings are refused.
const DECODER_OPTIONS: &[&str] = &["alpha", "beta", "margin", "fallback", "in_place", "keep", "keep_mass", "novelty", "kappa", "bias"];

/// The decoder `mode` with its `options`, read and checked by the one schema.
fn decoder(py: Python<'_>, mode: &str, options: Option<&Bound<'_, PyDict>>) -> PyResult<ShieldConfig> {
    let all = PyDict::new(py);
    for (key, value) in options.map(|o| o.iter().collect::<Vec<_>>()).unwrap_or_default() {
        let name = key.str()?.to_string();
        if !DECODER_OPTIONS.contains(&name.as_str()) {
            return Err(to_py(Error::InvalidArgument(format!(
                "decode takes the decoders' options ({}); `{name}` is not one of them (a shield's other settings go to Shield or ShieldConfig){}",
                DECODER_OPTIONS.join(", "),
                safedec_core::suggest::did_you_mean(&name, DECODER_OPTIONS.iter().copied())
            ))));
        }
        all.set_item(key, value)?;
    }
    all.set_item("mode", mode)?;
    let config = PyShieldConfig::merged(None, Some(&all))?;
    config.decoding().validate().py()?;
    Ok(config)
}

/// Decode rows of (B, A) into probs (B, A) with the core's batch decoder, as `Step`s.
fn decode_rows(config: &ShieldConfig, visits: &[f64], z: &[f64], r: &[f64], a: usize, drawn: Option<&(Option<u64>, Vec<f64>)>) -> safedec_core::Result<Vec<Step>> {
    let draws = match drawn {
        None => Draws::Greedy,
        Some((Some(seed), _)) => Draws::Seed(*seed),
        Some((None, u)) => Draws::Uniforms(u),
    };
    let mut probs = vec![0.0; z.len()];
    let verdicts = core::decode_rows(z, r, a, config.decoding(), &config.decoder_params(visits), draws, &mut probs)?;
    Ok(verdicts.into_iter().zip(probs.chunks_exact(a)).map(|(v, p)| Step::of_verdict(v, p.to_vec())).collect())
}

/// Decode one step's logits (A,) with the robustness (A,) of each action's
/// predicted next state under `mode` and the decoders' options (`alpha`,
/// `beta`, `margin`, `fallback`, `in_place`, `keep`, `keep_mass`,
/// `novelty`, `bias`: `ShieldConfig`'s, docs/design/decoders.md); `visits`
/// (A,): the novelty term's visit counts. Returns a `Decision`.
/// `greedy=False` samples with `seed` (an int, a numpy Generator or None),
/// keeping the agent's own draw whenever the mode allows it.
///
/// >>> import safedec_env as sd
/// >>> d = sd.decode([2.0, 1.0, 0.0], [-0.5, 0.3, 1.0], mode="hcd")
/// >>> (d.action, d.agent_action, d.intervened, d.dead_end)
/// (1, 0, True, False)
#[pyfunction]
#[pyo3(signature = (logits, r, mode="hcd", greedy=true, seed=None, visits=None, **options))]
fn decode<'py>(
    py: Python<'py>,
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    mode: &str,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    visits: Option<Vec<f64>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<PyDecision> {
    let config = decoder(py, mode, options)?;
    let (z, r, _) = read_pair(logits, r, &[1])?;
    let drawn = if greedy { None } else { Some(uniforms(py, seed, 1)?) };
    let step = decode_rows(&config, &visits.unwrap_or_default(), &z, &r, z.len(), drawn.as_ref()).py()?.remove(0);
    Ok(PyDecision::from_step(step, &config.label()))
}

/// `decode` over a batch (B, A) of logits and robustness (vector envs),
/// with the GIL released: a dict of `Decision`'s fields as arrays
/// ("action", "agent_action" int64 (B,), "intervened", "masked",
/// "dead_end", "enforced" bool (B,), "probs" (B, A)) and "mode". With an
/// int `seed` the rows share one generator in row order; with a numpy
/// Generator, B x 3 uniforms are drawn from it first.
///
/// >>> import safedec_env as sd
/// >>> out = sd.decode_batch([[2.0, 1.0], [0.0, 1.0]], [[-1.0, 1.0], [1.0, 1.0]])
/// >>> out["action"].tolist(), out["intervened"].tolist()
/// ([1, 1], [True, False])
#[pyfunction]
#[pyo3(signature = (logits, r, mode="hcd", greedy=true, seed=None, visits=None, **options))]
fn decode_batch<'py>(
    py: Python<'py>,
    logits: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    mode: &str,
    greedy: bool,
    seed: Option<&Bound<'py, PyAny>>,
    visits: Option<Vec<f64>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let config = decoder(py, mode, options)?;
    let (z, r, shape) = read_pair(logits, r, &[2])?;
    let drawn = if greedy { None } else { Some(uniforms(py, seed, shape[0])?) };
    let visits = visits.unwrap_or_default();
    let steps = py.detach(|| decode_rows(&config, &visits, &z, &r, shape[1], drawn.as_ref())).py()?;
    let out = columns(py, &steps)?;
    out.set_item("mode", config.label())?;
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

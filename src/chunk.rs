//! Python class `ChunkDecoder` over `safedec_core::decode::chunk`: a Python
//! sequence policy as the core's `TokenPolicy`; the token loop, the
//! predictions between tokens and the re-plan rule are the core's.

use std::cell::RefCell;

use pyo3::exceptions::PyTypeError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use safedec_core::decode::chunk::{ChunkDecoder, ChunkToken, TokenPolicy};
use safedec_core::model::Dynamics;
use safedec_core::Error;

use crate::arrays::{read_obj, shape_str};
use crate::dynamics::{PyDynamics, PyUnicycle};
use crate::errors::to_py;
use crate::shield::PyShield;

/// A Python object with `next_token_logits(tokens_so_far) -> (A,)` as the
/// core's `TokenPolicy`; its first error is re-raised in place of the core's.
struct PyTokenPolicy<'py> {
    policy: Bound<'py, PyAny>,
    error: RefCell<Option<PyErr>>,
}

impl PyTokenPolicy<'_> {
    fn call(&self, tokens: &[usize], logits: &mut [f64]) -> PyResult<()> {
        let py = self.policy.py();
        let returned = self.policy.call_method1(intern!(py, "next_token_logits"), (PyList::new(py, tokens)?,))?;
        let (data, shape) = read_obj("policy.next_token_logits(tokens_so_far)", &returned, &[1])?;
        if data.len() != logits.len() {
            return Err(to_py(Error::Shape(format!(
                "policy.next_token_logits(tokens_so_far) returned shape {}, expected ({},): one logit per action",
                shape_str(&shape),
                logits.len()
            ))));
        }
        logits.copy_from_slice(&data);
        Ok(())
    }
}

impl TokenPolicy for PyTokenPolicy<'_> {
    fn next_token_logits(&mut self, tokens: &[usize], logits: &mut [f64]) -> safedec_core::Result<()> {
        self.call(tokens, logits).map_err(|e| {
            self.error.borrow_mut().get_or_insert(e);
            Error::InvalidArgument("the Python policy's next_token_logits failed".into())
        })
    }
}

/// Decodes a sequence policy's action chunks token by token under a
/// `Shield`: token `j` is scored from the state the dynamics predict after
/// tokens `1..j-1`, masked / reweighted by the shield's mode, drawn, and
/// handed back to the policy before it proposes token `j+1`. `chunk` tokens
/// are decoded, the first `execute` (default all) executed, then a new chunk
/// is decoded; a token the shield replaced at execution ends the plan.
/// `seed`: sample (seeded, deterministic); `None`: greedy.
///
/// >>> import safedec_env as sd
/// >>> regions = {"hazard": {"type": "circle", "center": [0.6, 0.0], "radius": 0.3}}
/// >>> table = [{"name": "ahead", "forward": 0.25}, {"name": "back", "forward": -0.25},
/// ...          {"name": "left", "turn": 0.5}, {"name": "right", "turn": -0.5}, {"name": "end"}]
/// >>> shield = sd.Shield(sd.Spec("G not in(hazard)", regions), sd.Unicycle(actions=table), mode="hcd")
/// >>> class Ahead:  # always proposes move_ahead
/// ...     def next_token_logits(self, tokens_so_far):
/// ...         return [2.0, 0.0, 0.0, 0.0, 0.0]
/// >>> _ = shield.observe([0.0, 0.0, 0.0])
/// >>> decoder = sd.ChunkDecoder(chunk=3)
/// >>> decoder.next_action(shield, Ahead(), [0.0, 0.0, 0.0])
/// 0
/// >>> decoder.last_chunk["tokens"].tolist()  # a second move ahead would enter the hazard
/// [0, 1, 0]
#[pyclass(module = "safedec_env._core", name = "ChunkDecoder")]
pub struct PyChunkDecoder {
    inner: ChunkDecoder,
}

#[pymethods]
impl PyChunkDecoder {
    #[new]
    #[pyo3(signature = (chunk, execute=None, seed=None))]
    fn new(chunk: usize, execute: Option<usize>, seed: Option<u64>) -> PyResult<Self> {
        Ok(Self { inner: ChunkDecoder::new(chunk, execute, seed).map_err(to_py)? })
    }

    #[getter]
    fn chunk(&self) -> usize {
        self.inner.chunk()
    }
    #[getter]
    fn execute(&self) -> usize {
        self.inner.execute()
    }
    #[getter]
    fn seed(&self) -> Option<u64> {
        self.inner.seed()
    }
    /// Whether the last `next_action` decoded a new chunk.
    #[getter]
    fn replanned(&self) -> bool {
        self.inner.replanned()
    }
    /// Chunks decoded since the last reset.
    #[getter]
    fn chunks(&self) -> u64 {
        self.inner.chunks()
    }
    /// The tokens still planned after the one last handed out.
    #[getter]
    fn planned(&self) -> Vec<usize> {
        self.inner.planned()
    }
    /// The last chunk: `tokens`, `agent_tokens`, `intervened`, `dead_end`
    /// (k,), and `states` (k, n) each token was scored from, `robustness`,
    /// `probs`, `logits` (k, A).
    #[getter]
    fn last_chunk<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let records: Vec<_> = self.inner.last_chunk().iter().map(ChunkToken::record).collect();
        if records.is_empty() {
            return Ok(PyDict::new(py).into_any());
        }
        crate::convert::columns(py, &records)
    }

    /// Drop the plan (a new episode); `seed` reseeds the draws.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<u64>) {
        self.inner.reset(seed)
    }

    /// The action to execute at `state` (the state `shield` was just
    /// observed at): the plan's next token, or the first of a new chunk.
    /// `model`: the dynamics between tokens (a `Unicycle` or an object with
    /// `predict(state) -> (A, n)`; default the shield's unicycle).
    #[pyo3(signature = (shield, policy, state, model=None))]
    fn next_action(&mut self, mut shield: PyRefMut<'_, PyShield>, policy: &Bound<'_, PyAny>, state: &Bound<'_, PyAny>, model: Option<&Bound<'_, PyAny>>) -> PyResult<usize> {
        if !policy.hasattr(intern!(policy.py(), "next_token_logits"))? {
            return Err(PyTypeError::new_err(format!(
                "the policy {} has no next_token_logits(tokens_so_far) -> logits (A,)",
                policy.get_type().name()?
            )));
        }
        let (state, _) = read_obj("state", state, &[1])?;
        let mut tokens = PyTokenPolicy { policy: policy.clone(), error: RefCell::new(None) };
        let outcome = match model.filter(|m| !m.is_none()) {
            None => self.inner.next_action(shield.core_mut(), None, &mut tokens, &state),
            Some(m) => match m.cast::<PyUnicycle>() {
                Ok(u) => {
                    let u = u.borrow().model().clone();
                    self.inner.next_action(shield.core_mut(), Some(&u as &dyn Dynamics), &mut tokens, &state)
                }
                Err(_) => {
                    let n_actions = shield.core_mut().n_actions();
                    let dynamics = PyDynamics::new(m, n_actions, state.len())?;
                    let outcome = self.inner.next_action(shield.core_mut(), Some(&dynamics), &mut tokens, &state);
                    return match tokens.error.into_inner() {
                        Some(err) => Err(err),
                        None => dynamics.captured.take().map_or(outcome.map_err(to_py), Err),
                    };
                }
            },
        };
        match tokens.error.into_inner() {
            Some(err) => Err(err),
            None => outcome.map_err(to_py),
        }
    }

    /// The action actually executed for the token last handed out (after
    /// the shield at the real state): a replaced token ends the plan.
    fn executed(&mut self, action: usize) {
        self.inner.executed(action)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyChunkDecoder>()
}

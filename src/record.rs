//! The Python dicts of a step's record (`info["safedec"]` and its `lookahead`).

use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyDict;

use safedec_core::model::LookaheadCost;

/// The keys of a step's record (`step_info`), in the order it writes them.
pub(crate) const STEP_RECORD_KEYS: &[&str] =
    &["robustness", "mask", "prefix_robustness", "dead_end", "action", "agent_action", "intervened", "masked", "enforced", "cost_robustness", "lookahead"];
/// The keys of the per-step `lookahead` record (`cost_dict` untimed).
const COST_RECORD_KEYS: &[&str] = &["sequences", "predictions", "depth", "truncated", "postponed_to"];
pub(crate) static STEP_RECORD: PyOnceLock<Py<PyDict>> = PyOnceLock::new();
static COST_RECORD: PyOnceLock<Py<PyDict>> = PyOnceLock::new();

/// A fresh dict holding `keys` (values None) for a record written every step: a copy of a dict
/// already that size skips the two resizes of filling an empty one (a fifth of the record's cost).
pub(crate) fn record_template<'py>(py: Python<'py>, template: &PyOnceLock<Py<PyDict>>, keys: &[&str]) -> PyResult<Bound<'py, PyDict>> {
    let t = template.get_or_try_init(py, || -> PyResult<Py<PyDict>> {
        let d = PyDict::new(py);
        for k in keys {
            d.set_item(pyo3::types::PyString::intern(py, k), py.None())?;
        }
        Ok(d.unbind())
    })?;
    t.bind(py).copy()
}

/// The cost of a step's scoring as a dict; `info["safedec"]["lookahead"]`
/// leaves out the seconds (`timed=false`) so the info of a seeded episode is
/// the same on every run (Gymnasium's determinism check).
pub(crate) fn cost_dict<'py>(py: Python<'py>, c: &LookaheadCost, timed: bool) -> PyResult<Bound<'py, PyDict>> {
    let d = if timed { PyDict::new(py) } else { record_template(py, &COST_RECORD, COST_RECORD_KEYS)? };
    d.set_item(intern!(py, "sequences"), c.sequences)?;
    d.set_item(intern!(py, "predictions"), c.predictions)?;
    d.set_item(intern!(py, "depth"), c.depth)?;
    d.set_item(intern!(py, "truncated"), c.truncated)?;
    // 0, not None, for the full horizon: per-step infos go into buffers (Tianshou's turns None into NaN)
    d.set_item(intern!(py, "postponed_to"), c.postponed_to.unwrap_or(0))?;
    if timed {
        d.set_item(intern!(py, "seconds"), c.seconds)?;
    }
    Ok(d)
}

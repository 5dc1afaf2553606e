//! Offline robustness: the whole trace at once.

use super::ast::Formula;
use super::graph::Graph;
use super::state::Context;
use crate::error::{Error, Result};

/// `rho(f, w, t)` for every `t` of the trace `w` (row-major, `dim` values a
/// sample), computed in time linear in the trace whatever the windows.
pub fn robustness_trace(f: &Formula, trace: &[f64], dim: usize, ctx: &Context) -> Result<Vec<f64>> {
    if trace.is_empty() {
        return Err(Error::EmptyTrace("robustness of an empty trace is undefined; give at least one sample".into()));
    }
    let mut graph = Graph::new();
    let root = graph.add(f);
    graph.evaluate(0, trace, dim, ctx)?;
    Ok(graph.tail(root).to_vec())
}

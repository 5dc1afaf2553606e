//! The spec's progress on the executed prefix, derived from its formula.
//!
//! A spec has memory where what it still asks depends on what happened:
//! ordered (`G not in(R2) or (not in(R2) U in(R1))`) asks nothing more of R2
//! once R1 is reached; no_return asks never to enter R0 again once the base
//! has left it. Two families of sub-formulas carry that, for any spec:
//!
//! - the temporal sub-formulas the spec holds at its start (reached from the
//!   root through boolean connectives only), whose robustness on the prefix
//!   says which of the spec's alternatives is still open (ordered's
//!   `not in(R2) U in(R1)` turns positive once R1 is reached);
//! - each atom `a`'s running extremes `F a` and `G a` on the prefix: the
//!   current values of the past-time `O a` and `H a` (no_return's
//!   `G in(R0)` turns negative once the base has left R0).
//!
//! Each value is the robustness a [`Monitor`] of that sub-formula gives the
//! prefix, so it is the monitor's semantics, not a rule written per spec.

use std::sync::Arc;

use crate::error::Result;
use crate::stl::{Formula, Interval, Monitor, Spec};

/// Monitors of the spec's progress sub-formulas, fed the executed states.
#[derive(Debug, Clone)]
pub struct Progress {
    monitors: Vec<Monitor>,
    names: Vec<String>,
}

/// The progress sub-formulas of `formula`, in order: the anchored temporal
/// ones, then `F a` and `G a` of each distinct atom.
pub fn sub_formulas(formula: &Formula) -> Vec<Formula> {
    let mut out = Vec::new();
    anchored(formula, &mut out);
    let mut atoms = Vec::new();
    collect_atoms(formula, &mut atoms);
    for atom in atoms {
        let atom = Arc::new(atom);
        for f in [Formula::Eventually(Interval::UNBOUNDED, atom.clone()), Formula::Always(Interval::UNBOUNDED, atom)] {
            if !out.contains(&f) {
                out.push(f);
            }
        }
    }
    out
}

fn anchored(f: &Formula, out: &mut Vec<Formula>) {
    use Formula::*;
    match f {
        Not(_) | And(..) | Or(..) | Implies(..) | Iff(..) => {
            for child in f.children() {
                anchored(child, out);
            }
        }
        Always(..) | Eventually(..) | Until(..) | Unless(..) | Next(_) => {
            if !out.contains(f) {
                out.push(f.clone());
            }
        }
        // state formulas are covered by the atoms; a past operator at the start sees one sample
        _ => {}
    }
}

fn collect_atoms(f: &Formula, out: &mut Vec<Formula>) {
    match f {
        Formula::In(_) | Formula::Cmp(..) => {
            if !out.contains(f) {
                out.push(f.clone());
            }
        }
        _ => {
            for child in f.children() {
                collect_atoms(child, out);
            }
        }
    }
}

impl Progress {
    pub fn new(spec: &Spec) -> Progress {
        let specs: Vec<Spec> = sub_formulas(spec.formula()).into_iter().map(|f| spec.with_formula(f)).collect();
        let names = specs.iter().map(Spec::to_text).collect();
        let monitors = specs.into_iter().map(|s| Monitor::new(Arc::new(s))).collect();
        Progress { monitors, names }
    }

    /// The sub-formulas' texts, one per value.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn len(&self) -> usize {
        self.monitors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.monitors.is_empty()
    }

    pub fn reset(&mut self) {
        self.monitors.iter_mut().for_each(Monitor::reset);
    }

    /// Appends `state` and writes each sub-formula's robustness on the prefix into `out`.
    pub fn push(&mut self, state: &[f64], out: &mut [f64]) -> Result<()> {
        for (monitor, slot) in self.monitors.iter_mut().zip(out.iter_mut()) {
            *slot = monitor.push(state)?;
        }
        Ok(())
    }
}

//! The Simplex filter: the agent's own action unless it is predicted to
//! violate, then the one fallback rule's action ([`fallback_action`]).

use super::{MaskInput, Params, Strategy, Support};
use crate::error::Result;

/// The filter's strategy: the actions at or above the margin plus this
/// step's fallback, and the agent's distribution with every violating
/// action's mass moved onto the fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Filter;

impl Strategy for Filter {
    fn mask(&self, m: &MaskInput<'_>, mask: &mut [bool], _bias: &mut [f64]) -> Result<()> {
        let f = fallback_action(m.allowed, m.effective, &m.params);
        for (a, (slot, &r)) in mask.iter_mut().zip(m.effective).enumerate() {
            *slot = (r >= m.margin || a == f) && m.legal(a);
        }
        Ok(())
    }

    fn distribution(&self, z: &[f64], r: &[f64], p: &Params<'_>, agent: &[f64], probs: &mut [f64]) -> Support {
        let f = fallback_action(z, r, p);
        probs.fill(0.0);
        for (a, &pa) in agent.iter().enumerate() {
            probs[if r[a] >= p.margin { a } else { f }] += pa;
        }
        Support::Fallback(f)
    }
}

/// The most robust allowed action among `candidates` (ties: higher logit,
/// then lower index), or `None` if no candidate is allowed.
fn most_robust(z: &[f64], r: &[f64], candidates: impl Iterator<Item = usize>) -> Option<usize> {
    let mut best: Option<usize> = None;
    for a in candidates {
        if !z[a].is_finite() {
            continue;
        }
        best = match best {
            Some(b) if (r[b], z[b]) >= (r[a], z[a]) => Some(b),
            _ => Some(a),
        };
    }
    best
}

/// The one fallback rule: the action executed instead of one the mode does
/// not allow (the filter on a predicted violation; HCD when an agent ignores
/// the mask). In order: the configured `fallback` if it reaches the margin;
/// else the most robust of `in_place` (actions that cannot violate
/// immediately, e.g. turns, stop) if it reaches the margin; else the most
/// robust allowed action overall (in a dead end: a least-violating one, which
/// HCD's dead-end rule keeps). Ties go to the higher logit, then the lower
/// index. `z` marks the actions the agent allows (finite); pass zeros when
/// only the agent's action is known. Needs an allowed action and a valid
/// `params` ([`Params::validate`]).
pub fn fallback_action(z: &[f64], r: &[f64], params: &Params<'_>) -> usize {
    if let Some(a) = params.fallback.filter(|&a| z[a].is_finite() && r[a] >= params.margin) {
        return a;
    }
    match most_robust(z, r, params.in_place.iter().copied()) {
        Some(a) if r[a] >= params.margin => a,
        _ => most_robust(z, r, 0..z.len()).expect("the caller guarantees an allowed action"),
    }
}


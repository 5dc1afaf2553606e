//! Set-valued and stochastic dynamics: an action has `K` possible next
//! states (the support of the transition, or `K` sampled outcomes) and its
//! robustness is an [`Aggregate`] of its outcomes' robustness, by default
//! the worst case. [`lookahead_outcomes_into`] searches `H` steps of such a
//! model (an AND-OR tree: the agent picks the action, chance the outcome)
//! under an explicit budget and reports what the search cost.
//!
//! ```
//! use safedec_core::model::outcomes::Aggregate;
//! let r = [0.5, -1.0, 2.0];
//! let w = [0.6, 0.1, 0.3];
//! assert_eq!(Aggregate::Worst.combine(&r, &w).unwrap(), -1.0);
//! assert_eq!(Aggregate::Quantile(0.2).combine(&r, &w).unwrap(), 0.5);
//! assert!((Aggregate::Mean.combine(&r, &w).unwrap() - 0.8).abs() < 1e-12);
//! ```

use std::fmt;
use std::str::FromStr;

use super::{Dynamics, MAX_ROLLOUT_SEQUENCES};
use crate::error::{Error, Result};

/// How an action's outcomes are combined into its robustness.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Aggregate {
    /// The minimum over the outcomes with positive weight: the action is
    /// safe only if every possible outcome is.
    #[default]
    Worst,
    /// The weighted mean (weights normalised over the support). An outcome
    /// with robustness `-inf` makes the mean `-inf` (also next to a `+inf`
    /// one, where the mean is undefined: the worst case wins).
    Mean,
    /// The lower weighted `q`-quantile, `q` in `[0, 1]`: the smallest `r`
    /// among the outcomes such that the outcomes with robustness `<= r`
    /// have weight `>= q` (of the total). `Quantile(0)` is `Worst`; with
    /// probabilities as weights, the action's robustness is below the
    /// result with probability at most `q`.
    Quantile(f64),
}

impl Aggregate {
    /// The spelling [`FromStr`] reads back.
    pub fn as_string(&self) -> String {
        match self {
            Aggregate::Worst => "worst".into(),
            Aggregate::Mean => "mean".into(),
            Aggregate::Quantile(q) => format!("quantile:{q}"),
        }
    }

    pub fn validate(&self) -> Result<()> {
        match self {
            Aggregate::Quantile(q) if !(0.0..=1.0).contains(q) => Err(Error::InvalidArgument(format!(
                "the quantile of an aggregate must be in [0, 1], got {q} (0 = the worst case)"
            ))),
            _ => Ok(()),
        }
    }

    /// The aggregate of outcome robustness `r` with weights `w` (same
    /// length). Rows of weight 0 are padding and ignored.
    pub fn combine(&self, r: &[f64], w: &[f64]) -> Result<f64> {
        if r.len() != w.len() {
            return Err(Error::Shape(format!("{} outcomes but {} weights", r.len(), w.len())));
        }
        if let Some(i) = w.iter().position(|v| !v.is_finite() || *v < 0.0) {
            return Err(Error::InvalidArgument(format!(
                "outcome weight {i} is {}: weights must be finite and >= 0 (0 = not a possible outcome)",
                w[i]
            )));
        }
        if let Some(i) = r.iter().zip(w).position(|(v, &wi)| wi > 0.0 && v.is_nan()) {
            return Err(Error::NonFinite(format!("the robustness of outcome {i} is NaN; no decision is taken on it")));
        }
        let total: f64 = w.iter().sum();
        if total <= 0.0 {
            return Err(Error::InvalidArgument(
                "an action has no outcome with positive weight; give every action at least one possible next state".into(),
            ));
        }
        let support = || r.iter().zip(w).filter(|(_, &wi)| wi > 0.0);
        Ok(match *self {
            Aggregate::Worst => support().map(|(v, _)| *v).fold(f64::INFINITY, f64::min),
            Aggregate::Mean => {
                if support().any(|(v, _)| *v == f64::NEG_INFINITY) {
                    f64::NEG_INFINITY
                } else {
                    support().map(|(v, wi)| v * (wi / total)).sum()
                }
            }
            Aggregate::Quantile(q) => {
                let mut items: Vec<(f64, f64)> = support().map(|(v, wi)| (*v, *wi)).collect();
                items.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut cumulative = 0.0;
                let mut chosen = items[items.len() - 1].0;
                for (v, wi) in items {
                    cumulative += wi / total;
                    // a tolerance so that q equal to a cumulative weight picks that outcome despite rounding
                    if cumulative >= q - 1e-12 {
                        chosen = v;
                        break;
                    }
                }
                chosen
            }
        })
    }
}

impl fmt::Display for Aggregate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.as_string())
    }
}

impl FromStr for Aggregate {
    type Err = Error;
    /// `worst`, `mean` or `quantile:Q` (Q in `[0, 1]`).
    fn from_str(s: &str) -> Result<Self> {
        let hint = "allowed: \"worst\" (every outcome must be safe), \"mean\" (probability-weighted), \"quantile:Q\" (Q in [0, 1])";
        let a = match s.trim() {
            "worst" => Aggregate::Worst,
            "mean" => Aggregate::Mean,
            other => match other.strip_prefix("quantile:").map(|q| q.trim().parse::<f64>()) {
                Some(Ok(q)) => Aggregate::Quantile(q),
                _ => return Err(Error::InvalidArgument(format!("unknown outcome aggregate `{s}`; {hint}"))),
            },
        };
        a.validate()?;
        Ok(a)
    }
}

/// What one step's scoring cost.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LookaheadCost {
    /// Candidate sequences the monitor scored (one per outcome and path).
    pub sequences: u64,
    /// Calls to the dynamics model (each predicts every action).
    pub predictions: u64,
    /// The deepest level searched (1 = the paper's one-step rule).
    pub depth: usize,
    /// The search stopped before the horizon because the budget would have
    /// been exceeded (the deeper levels were not scored).
    pub truncated: bool,
    /// Wall-clock seconds of the scoring (reported only; no decision
    /// depends on it).
    pub seconds: f64,
    /// Where no action stays above the margin over the full horizon, the
    /// shorter horizon the scores come from: the deepest at which some
    /// action still does ([`Shield`](crate::shield::Shield) postpones the
    /// violation it cannot rule out). `None`: the full horizon.
    pub postponed_to: Option<usize>,
}

/// One scored node of the search: a path ending in one outcome.
struct Node {
    /// Index of the parent node on the previous level (`usize::MAX` at level 1).
    parent: usize,
    action: usize,
    weight: f64,
    r: f64,
}

/// Robustness per first action of an `horizon`-step search over every
/// action and every outcome of `model` from `state`, into `out` (A,).
///
/// A path's value is the minimum of its prefixes' scores (the robustness of
/// the executed prefix extended by the path so far); a node's value is the
/// minimum of its own score and its best action's aggregate over that
/// action's outcomes; the first action's robustness is the aggregate over
/// its outcomes of their values. Nodes scoring below `margin` are not
/// expanded (no continuation can lift a minimum), and a level is searched
/// only if it fits in `max_sequences` scored sequences in total (default
/// [`MAX_ROLLOUT_SEQUENCES`]); a deeper level that does not fit is left out
/// and the cost says `truncated`. With one outcome of weight 1 per action
/// this is [`crate::model::lookahead_into`]'s search.
#[allow(clippy::too_many_arguments)]
pub fn lookahead_outcomes_into<D: Dynamics + ?Sized>(
    model: &D,
    state: &[f64],
    horizon: usize,
    margin: f64,
    aggregate: Aggregate,
    max_sequences: Option<usize>,
    mut score: impl FnMut(&[f64], usize, &mut [f64]) -> Result<()>,
    out: &mut [f64],
) -> Result<LookaheadCost> {
    let (na, n, k_out) = (model.n_actions(), model.state_dim(), model.n_outcomes());
    if horizon == 0 {
        return Err(Error::InvalidArgument("lookahead horizon must be at least 1 (1 = the paper's rule)".into()));
    }
    if k_out == 0 {
        return Err(Error::InvalidArgument("the dynamics model gives 0 outcomes per action; it needs at least 1".into()));
    }
    if out.len() != na {
        return Err(Error::Shape(format!("lookahead output has {} entries, expected {na}", out.len())));
    }
    aggregate.validate()?;
    let budget = max_sequences.unwrap_or(MAX_ROLLOUT_SEQUENCES).max(1) as u64;
    let mut cost = LookaheadCost::default();
    let mut predicted = vec![0.0; na * k_out * n];
    let mut weights = vec![0.0; na * k_out];

    // levels[d]: the nodes of depth d + 1; seqs: the current level's paths (M, d + 1, n)
    let mut levels: Vec<Vec<Node>> = Vec::new();
    let mut seqs: Vec<f64> = Vec::new();
    for depth in 1..=horizon {
        let parents: Vec<usize> = match levels.last() {
            None => vec![usize::MAX],
            Some(level) => (0..level.len()).filter(|&i| level[i].r >= margin).collect(),
        };
        if parents.is_empty() {
            break;
        }
        // the level's size is known only after predicting; predict per parent, then check the budget
        let mut next_seqs = Vec::new();
        let mut nodes = Vec::new();
        let mut predictions = 0u64;
        for &p in &parents {
            let path: &[f64] = if p == usize::MAX { &[] } else { &seqs[p * (depth - 1) * n..(p + 1) * (depth - 1) * n] };
            let from = if p == usize::MAX { state } else { &path[(depth - 2) * n..] };
            model.predict_outcomes(from, &mut predicted, &mut weights)?;
            predictions += 1;
            for (row, (succ, &w)) in predicted.chunks_exact(n).zip(&weights).enumerate() {
                if !w.is_finite() || w < 0.0 {
                    return Err(Error::InvalidArgument(format!(
                        "outcome weight {w} of action {}: weights must be finite and >= 0",
                        row / k_out
                    )));
                }
                if w > 0.0 {
                    next_seqs.extend_from_slice(path);
                    next_seqs.extend_from_slice(succ);
                    nodes.push(Node { parent: p, action: row / k_out, weight: w, r: 0.0 });
                }
            }
        }
        cost.predictions += predictions;
        if depth > 1 && cost.sequences + nodes.len() as u64 > budget {
            cost.truncated = true;
            break;
        }
        let mut r = vec![0.0; nodes.len()];
        score(&next_seqs, depth, &mut r)?;
        if let Some(i) = r.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite(format!("the lookahead score of sequence {i} (length {depth}) is NaN")));
        }
        for (node, v) in nodes.iter_mut().zip(r) {
            node.r = v;
        }
        cost.sequences += nodes.len() as u64;
        cost.depth = depth;
        levels.push(nodes);
        seqs = next_seqs;
    }

    // back up from the deepest level: value = min(own score, best action's aggregate over its outcomes)
    let mut values: Vec<f64> = levels.last().map(|l| l.iter().map(|n| n.r).collect()).unwrap_or_default();
    for d in (1..levels.len()).rev() {
        let (level, parent_level) = (&levels[d], &levels[d - 1]);
        let best = aggregate_children(level, &values, parent_level.len(), na, aggregate)?;
        values = parent_level
            .iter()
            .zip(best)
            .map(|(node, b)| match b {
                Some(b) => node.r.min(b),
                None => node.r,
            })
            .collect();
    }
    let first = levels.first().ok_or_else(|| Error::InvalidArgument("the dynamics model gave no outcome".into()))?;
    let mut per_action: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); na];
    for (node, &v) in first.iter().zip(&values) {
        per_action[node.action].0.push(v);
        per_action[node.action].1.push(node.weight);
    }
    for (a, (r, w)) in per_action.iter().enumerate() {
        if r.is_empty() {
            return Err(Error::InvalidArgument(format!(
                "action {a} has no outcome with positive weight; give every action at least one possible next state"
            )));
        }
        out[a] = aggregate.combine(r, w)?;
    }
    Ok(cost)
}

/// For each parent, the best action's aggregate over its children's values
/// (`None`: the parent was not expanded).
fn aggregate_children(level: &[Node], values: &[f64], n_parents: usize, na: usize, aggregate: Aggregate) -> Result<Vec<Option<f64>>> {
    let mut groups: Vec<Vec<(Vec<f64>, Vec<f64>)>> = Vec::new();
    let mut index = vec![usize::MAX; n_parents];
    for (node, &v) in level.iter().zip(values) {
        if index[node.parent] == usize::MAX {
            index[node.parent] = groups.len();
            groups.push(vec![(Vec::new(), Vec::new()); na]);
        }
        let g = &mut groups[index[node.parent]][node.action];
        g.0.push(v);
        g.1.push(node.weight);
    }
    index
        .iter()
        .map(|&g| {
            if g == usize::MAX {
                return Ok(None);
            }
            let mut best = f64::NEG_INFINITY;
            for (r, w) in &groups[g] {
                if !r.is_empty() {
                    best = best.max(aggregate.combine(r, w)?);
                }
            }
            Ok(Some(best))
        })
        .collect()
}

/// Aggregate `r` (A·K values, row-major `(A, K)`) per action into `out` (A,).
pub fn aggregate_rows(r: &[f64], weights: Option<&[f64]>, k: usize, aggregate: Aggregate, out: &mut [f64]) -> Result<()> {
    if k == 0 || r.len() != out.len() * k {
        return Err(Error::Shape(format!("{} outcome scores do not make {} actions x {k} outcomes", r.len(), out.len())));
    }
    let ones = vec![1.0; k];
    if let Some(w) = weights {
        if w.len() != r.len() {
            return Err(Error::Shape(format!(
                "weights have {} values, expected {} actions x {k} outcomes",
                w.len(),
                out.len()
            )));
        }
    }
    for (a, o) in out.iter_mut().enumerate() {
        let w = weights.map_or(&ones[..], |w| &w[a * k..(a + 1) * k]);
        *o = aggregate.combine(&r[a * k..(a + 1) * k], w).map_err(|e| match e {
            Error::InvalidArgument(m) => Error::InvalidArgument(format!("action {a}: {m}")),
            other => other,
        })?;
    }
    Ok(())
}

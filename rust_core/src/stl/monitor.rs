//! The online monitor: the robustness at time 0 of the trace so far, updated
//! one sample at a time, and `peek` at the robustness of the trace extended by
//! candidate next states without changing anything.
//!
//! A spec is robustness *at time 0*, so the monitor only needs the signals of
//! the sub-formulas under the top-level temporal operators. It compiles the
//! formula into an [`Anchor`] tree over the evaluation graph:
//!
//! * boolean operators at the top stay booleans of anchors;
//! * `G`, `F`, `U`, `W` at the top over sub-formulas of bounded horizon
//!   (state formulas, past-time formulas, bounded windows) keep a running
//!   aggregate of their children's final values plus the provisional tail:
//!   O(1) per step plus the horizon;
//! * `G` over a disjunction of a past-time part `L` and an unbounded `G B`
//!   is rewritten with `G (L or G B) = G (B or H L)` (and its dual for `F`),
//!   until only past-time formulas remain. This is exact: it only regroups
//!   `min` and `max`, which never round. It covers nested safety specs such
//!   as no_return, `G (R0 -> G (not R0 -> G not R0))`;
//! * anything else is evaluated at index 0 of its full signal: exact, with a
//!   per-step cost linear in the trace length.
//!
//! [`Monitor::is_incremental`] says which case a spec is in.

use std::sync::Arc;

use super::ast::{Formula, Interval};
use super::graph::{Graph, NodeId};
use super::kernels::Agg;
use super::spec::Spec;
use super::state::iff;
use crate::error::{Error, Result};

#[derive(Debug, Clone)]
enum Anchor {
    Not(Box<Anchor>),
    And(Vec<Anchor>),
    Or(Vec<Anchor>),
    Implies(Box<Anchor>, Box<Anchor>),
    Iff(Box<Anchor>, Box<Anchor>),
    /// A node's value at index 0, cached once final.
    AtStart { node: NodeId, first: Option<f64> },
    /// `G[lo,hi]` / `F[lo,hi]` at 0: `acc` folds the final child values of
    /// indices below `consumed`.
    Window { agg: Agg, lo: usize, hi: usize, node: NodeId, acc: f64, consumed: usize },
    /// `p U[lo,hi] q` at 0: `p_min` is min p over `[0, consumed)`, `best` the
    /// max over final t' of min(q(t'), min p[0, t')).
    Until { lo: usize, hi: usize, p: NodeId, q: NodeId, p_min: f64, best: f64, consumed: usize },
}

/// The longest window (in steps, ahead plus back) of a sub-formula the
/// monitor evaluates at every step for which it still counts as
/// incremental: the design's budget compares episodes of 100 and 10,000
/// steps, and a longer window keeps the per-step cost growing over every
/// episode that budget speaks of.
pub const MAX_INCREMENTAL_WINDOW: usize = 10_000;

/// Format tag of [`Monitor::snapshot`].
const SNAPSHOT_VERSION: f64 = 1.0;

fn clamp(steps: Option<u64>) -> usize {
    steps.map_or(usize::MAX, |s| s.min(1 << 40) as usize)
}

fn compile(f: &Formula, graph: &mut Graph) -> Anchor {
    use Formula::*;
    match f {
        Not(p) => Anchor::Not(Box::new(compile(p, graph))),
        And(p, q) => Anchor::And(vec![compile(p, graph), compile(q, graph)]),
        Or(p, q) => Anchor::Or(vec![compile(p, graph), compile(q, graph)]),
        Implies(p, q) => Anchor::Implies(Box::new(compile(p, graph)), Box::new(compile(q, graph))),
        Iff(p, q) => Anchor::Iff(Box::new(compile(p, graph)), Box::new(compile(q, graph))),
        Always(i, p) | Eventually(i, p) => {
            let agg = if matches!(f, Always(..)) { Agg::Min } else { Agg::Max };
            if p.future_horizon().is_some() {
                return window(agg, i, graph.add(p));
            }
            if i.is_unbounded() && i.lo == 0 {
                if let Some(anchor) = pastify(agg, p, graph) {
                    return anchor;
                }
            }
            at_start(f, graph)
        }
        Until(i, p, q) if p.future_horizon().is_some() && q.future_horizon().is_some() => {
            let (p, q) = (graph.add(p), graph.add(q));
            // The anchor folds indices that are final in both operands, so the
            // one with the shorter horizon must keep its values back to where
            // the other's become final.
            if let (Some(hp), Some(hq)) = (graph.horizon(p), graph.horizon(q)) {
                let h = hp.max(hq);
                graph.retain_at_least(p, h - hp + 1);
                graph.retain_at_least(q, h - hq + 1);
            }
            Anchor::Until {
                lo: i.lo.min(1 << 40) as usize,
                hi: clamp(i.hi),
                p,
                q,
                p_min: f64::INFINITY,
                best: f64::NEG_INFINITY,
                consumed: 0,
            }
        }
        Unless(i, p, q) => {
            let always = Always(Interval { lo: 0, hi: i.hi }, p.clone());
            let until = Until(*i, p.clone(), q.clone());
            Anchor::Or(vec![compile(&always, graph), compile(&until, graph)])
        }
        _ => at_start(f, graph),
    }
}

fn at_start(f: &Formula, graph: &mut Graph) -> Anchor {
    Anchor::AtStart { node: graph.add(f), first: None }
}

fn window(agg: Agg, i: &Interval, node: NodeId) -> Anchor {
    Anchor::Window {
        agg,
        lo: i.lo.min(1 << 40) as usize,
        hi: clamp(i.hi),
        node,
        acc: agg.identity(),
        consumed: 0,
    }
}

/// Rewrites `G body` (`agg = Min`) or `F body` (`Max`) over `[0, inf)` whose
/// body has an unbounded horizon into anchors over past-time formulas.
fn pastify(agg: Agg, body: &Formula, graph: &mut Graph) -> Option<Anchor> {
    use Formula::*;
    let wrap = |g: Formula| match agg {
        Agg::Min => Always(Interval::UNBOUNDED, Arc::new(g)),
        Agg::Max => Eventually(Interval::UNBOUNDED, Arc::new(g)),
    };
    // G distributes over and, F over or.
    match (agg, body) {
        (Agg::Min, And(p, q)) | (Agg::Max, Or(p, q)) => {
            let parts = vec![compile(&wrap((**p).clone()), graph), compile(&wrap((**q).clone()), graph)];
            return Some(match agg {
                Agg::Min => Anchor::And(parts),
                Agg::Max => Anchor::Or(parts),
            });
        }
        _ => {}
    }
    // Split the body into the operands of or (for G) / and (for F).
    let mut parts = Vec::new();
    split(agg, body, &mut parts);
    let (past, rest): (Vec<Formula>, Vec<Formula>) = parts.into_iter().partition(|g| g.is_past_time());
    let [inner] = rest.as_slice() else { return None };
    let inner_body = match (agg, inner) {
        (Agg::Min, Always(i, b)) | (Agg::Max, Eventually(i, b)) if *i == Interval::UNBOUNDED => (**b).clone(),
        _ => return None,
    };
    if past.is_empty() {
        // G G b = G b and F F b = F b at time 0.
        return Some(compile(&wrap(inner_body), graph));
    }
    let join = |items: Vec<Formula>| Formula::balanced(agg == Agg::Max, items);
    // G (L or G B) = G (B or H L);  F (P and F B) = F (B and O P).
    let memory = match agg {
        Agg::Min => Historically(Interval::UNBOUNDED, Arc::new(join(past))),
        Agg::Max => Once(Interval::UNBOUNDED, Arc::new(join(past))),
    };
    let new_body = match agg {
        Agg::Min => Or(Arc::new(inner_body), Arc::new(memory)),
        Agg::Max => And(Arc::new(inner_body), Arc::new(memory)),
    };
    Some(compile(&wrap(new_body), graph))
}

/// Operands of the top-level `or` (`Min`, with `p -> q` read as `not p or q`)
/// or `and` (`Max`).
fn split(agg: Agg, f: &Formula, out: &mut Vec<Formula>) {
    use Formula::*;
    match (agg, f) {
        (Agg::Min, Or(p, q)) | (Agg::Max, And(p, q)) => {
            split(agg, p, out);
            split(agg, q, out);
        }
        (Agg::Min, Implies(p, q)) => {
            out.push(Not(p.clone()));
            split(agg, q, out);
        }
        _ => out.push(f.clone()),
    }
}

impl Anchor {
    /// `[lower, upper]` of the robustness at 0 over every continuation,
    /// after an interval evaluation on `m` known samples that computed the
    /// bounds [`needs`](Anchor::needs) asked for (a side not asked for is
    /// garbage).
    fn bounds(&self, graph: &Graph, m: usize) -> [f64; 2] {
        match self {
            Anchor::Not(a) => {
                let [l, u] = a.bounds(graph, m);
                [-u, -l]
            }
            Anchor::And(parts) => parts.iter().fold([f64::INFINITY; 2], |[l, u], a| {
                let [al, au] = a.bounds(graph, m);
                [l.min(al), u.min(au)]
            }),
            Anchor::Or(parts) => parts.iter().fold([f64::NEG_INFINITY; 2], |[l, u], a| {
                let [al, au] = a.bounds(graph, m);
                [l.max(al), u.max(au)]
            }),
            Anchor::Implies(p, q) => {
                let ([pl, pu], [ql, qu]) = (p.bounds(graph, m), q.bounds(graph, m));
                [(-pu).max(ql), (-pl).max(qu)]
            }
            Anchor::Iff(p, q) => {
                // iff(p, q) = min(max(-p, q), max(-q, p)), bounded term by term
                let ([pl, pu], [ql, qu]) = (p.bounds(graph, m), q.bounds(graph, m));
                [(-pu).max(ql).min((-qu).max(pl)), (-pl).max(qu).min((-ql).max(pu))]
            }
            Anchor::AtStart { node, first } => match first {
                Some(v) => [*v; 2],
                None => graph.bounds(*node, 0),
            },
            Anchor::Window { agg, lo, hi, node, acc, consumed } => {
                // indices from `last` on have the bounds of `last`
                let last = m + graph.ext(*node) - 1;
                let start = (*consumed).max(*lo);
                let stop = (last + 1).min(hi.saturating_add(1));
                let mut b = [*acc; 2];
                let mut take = |t: usize| {
                    let [l, u] = graph.bounds(*node, t);
                    b = [agg.combine(b[0], l), agg.combine(b[1], u)];
                };
                (start..stop).for_each(&mut take);
                if start > last && start <= *hi {
                    // the window opens after the last kept index: all of it is that index's bounds
                    take(last);
                }
                b
            }
            Anchor::Until { lo, hi, p, q, p_min, best, consumed } => {
                let (mut p_min, mut best) = ([*p_min; 2], [*best; 2]);
                // past the last kept index p and q are constant: later t only lower the minimum over p
                let last = m + graph.ext(*p).max(graph.ext(*q)) - 1;
                let stop = (last + 1).min(hi.saturating_add(1));
                let mut at = |t: usize, p_min: [f64; 2]| {
                    let [ql, qu] = graph.bounds(*q, t);
                    best = [best[0].max(ql.min(p_min[0])), best[1].max(qu.min(p_min[1]))];
                };
                for t in *consumed..stop {
                    if t >= *lo {
                        at(t, p_min);
                    }
                    let [pl, pu] = graph.bounds(*p, t);
                    p_min = [p_min[0].min(pl), p_min[1].min(pu)];
                }
                if *lo > last && *lo <= *hi {
                    // the window opens after the last kept index, which p_min has already taken in
                    at(last, p_min);
                }
                best
            }
        }
    }

    /// Whether the upper bound over continuations is the clipped prefix
    /// value capped by a constant ([`upper_value`](Self::upper_value)):
    /// `G` (from any time on) over a state formula (capped by its upper
    /// bound at an unknown sample) or over a past-time body whose value at
    /// an unknown sample can be `+inf`, and `and`/`or` of such. The minimum
    /// over the future is the minimum over what is known and the cap.
    fn upper_is_value(&self, graph: &Graph) -> bool {
        match self {
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter().all(|a| a.upper_is_value(graph)),
            Anchor::Window { agg: Agg::Min, node, .. } => {
                graph.horizon(*node) == Some(0) && (graph.is_state(*node) || graph.unknown_upper_unbounded(*node))
            }
            _ => false,
        }
    }

    /// The upper bound over continuations after a point evaluation on `m`
    /// samples, when [`upper_is_value`](Self::upper_is_value).
    fn upper_value(&self, graph: &Graph, m: usize) -> f64 {
        match self {
            Anchor::And(parts) => parts.iter().fold(f64::INFINITY, |acc, a| acc.min(a.upper_value(graph, m))),
            Anchor::Or(parts) => parts.iter().fold(f64::NEG_INFINITY, |acc, a| acc.max(a.upper_value(graph, m))),
            Anchor::Window { node, hi, .. } => {
                let value = self.value(graph, m);
                // the window reaches unknown samples, whose upper bound is the state formula's cap
                if *hi >= m && graph.is_state(*node) {
                    value.min(graph.unknown_upper(*node))
                } else {
                    value
                }
            }
            _ => unreachable!("only anchors with upper_is_value"),
        }
    }

    /// The graph nodes and bounds that [`bounds`](Self::bounds) on `sides` reads.
    fn needs(&self, sides: [bool; 2], out: &mut Vec<(NodeId, [bool; 2])>) {
        let flip = [sides[1], sides[0]];
        match self {
            Anchor::Not(a) => a.needs(flip, out),
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter().for_each(|a| a.needs(sides, out)),
            Anchor::Implies(p, q) => {
                p.needs(flip, out);
                q.needs(sides, out);
            }
            Anchor::Iff(p, q) => {
                let both = [sides[0] || sides[1]; 2];
                p.needs(both, out);
                q.needs(both, out);
            }
            Anchor::AtStart { node, .. } | Anchor::Window { node, .. } => out.push((*node, sides)),
            Anchor::Until { p, q, .. } => out.extend([(*p, sides), (*q, sides)]),
        }
    }

    /// Robustness at 0 of the last evaluation, on `m` samples.
    fn value(&self, graph: &Graph, m: usize) -> f64 {
        match self {
            Anchor::Not(a) => -a.value(graph, m),
            Anchor::And(parts) => parts.iter().fold(f64::INFINITY, |acc, a| acc.min(a.value(graph, m))),
            Anchor::Or(parts) => parts.iter().fold(f64::NEG_INFINITY, |acc, a| acc.max(a.value(graph, m))),
            Anchor::Implies(p, q) => (-p.value(graph, m)).max(q.value(graph, m)),
            Anchor::Iff(p, q) => iff(p.value(graph, m), q.value(graph, m)),
            Anchor::AtStart { node, first } => first.unwrap_or_else(|| graph.value(*node, 0)),
            Anchor::Window { agg, lo, hi, node, acc, consumed } => {
                let end = m.min(hi.saturating_add(1));
                ((*consumed).max(*lo)..end).fold(*acc, |acc, t| agg.combine(acc, graph.value(*node, t)))
            }
            Anchor::Until { lo, hi, p, q, p_min, best, consumed } => {
                let (mut p_min, mut best) = (*p_min, *best);
                let end = m.min(hi.saturating_add(1));
                for t in *consumed..end {
                    if t >= *lo {
                        best = best.max(graph.value(*q, t).min(p_min));
                    }
                    p_min = p_min.min(graph.value(*p, t));
                }
                best
            }
        }
    }

    /// Folds the children's newly final values into the running state
    /// (after `graph.commit`).
    fn commit(&mut self, graph: &Graph) {
        match self {
            Anchor::Not(a) => a.commit(graph),
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter_mut().for_each(|a| a.commit(graph)),
            Anchor::Implies(p, q) | Anchor::Iff(p, q) => {
                p.commit(graph);
                q.commit(graph);
            }
            Anchor::AtStart { node, first } => {
                if first.is_none() && graph.n_final(*node) > 0 {
                    *first = Some(graph.value(*node, 0));
                }
            }
            Anchor::Window { agg, lo, hi, node, acc, consumed } => {
                let final_end = graph.n_final(*node);
                let end = final_end.min(hi.saturating_add(1));
                for t in (*consumed).max(*lo)..end {
                    *acc = agg.combine(*acc, graph.value(*node, t));
                }
                *consumed = (*consumed).max(final_end);
            }
            Anchor::Until { lo, hi, p, q, p_min, best, consumed } => {
                let final_end = graph.n_final(*p).min(graph.n_final(*q));
                let end = final_end.min(hi.saturating_add(1));
                for t in *consumed..end {
                    if t >= *lo {
                        *best = best.max(graph.value(*q, t).min(*p_min));
                    }
                    *p_min = p_min.min(graph.value(*p, t));
                }
                *consumed = (*consumed).max(end);
            }
        }
    }

    fn reset(&mut self) {
        match self {
            Anchor::Not(a) => a.reset(),
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter_mut().for_each(Anchor::reset),
            Anchor::Implies(p, q) | Anchor::Iff(p, q) => {
                p.reset();
                q.reset();
            }
            Anchor::AtStart { first, .. } => *first = None,
            Anchor::Window { agg, acc, consumed, .. } => {
                *acc = agg.identity();
                *consumed = 0;
            }
            Anchor::Until { p_min, best, consumed, .. } => {
                *p_min = f64::INFINITY;
                *best = f64::NEG_INFINITY;
                *consumed = 0;
            }
        }
    }

    fn snapshot(&self, out: &mut Vec<f64>) {
        match self {
            Anchor::Not(a) => a.snapshot(out),
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter().for_each(|a| a.snapshot(out)),
            Anchor::Implies(p, q) | Anchor::Iff(p, q) => {
                p.snapshot(out);
                q.snapshot(out);
            }
            Anchor::AtStart { first, .. } => out.extend([first.is_some() as u8 as f64, first.unwrap_or(0.0)]),
            Anchor::Window { acc, consumed, .. } => out.extend([*acc, *consumed as f64]),
            Anchor::Until { p_min, best, consumed, .. } => out.extend([*p_min, *best, *consumed as f64]),
        }
    }

    /// Loads what `snapshot` wrote, checking it is what `commit` leaves
    /// over `graph`'s restored final values: the folds have consumed
    /// exactly the final indices, nothing is NaN, a flag is 0 or 1, and a
    /// fold over nothing is its identity.
    fn restore(&mut self, data: &[f64], at: &mut usize, graph: &Graph) -> Option<()> {
        let mut take = |k: usize| -> Option<&[f64]> {
            let slice = data.get(*at..at.checked_add(k)?)?;
            *at += k;
            slice.iter().all(|v| !v.is_nan()).then_some(slice)
        };
        let count = |v: f64| (v >= 0.0 && v.fract() == 0.0 && v < 9e15).then_some(v as usize);
        let check = |ok: bool| ok.then_some(());
        match self {
            Anchor::Not(a) => a.restore(data, at, graph)?,
            Anchor::And(parts) | Anchor::Or(parts) => {
                for a in parts {
                    a.restore(data, at, graph)?;
                }
            }
            Anchor::Implies(p, q) | Anchor::Iff(p, q) => {
                p.restore(data, at, graph)?;
                q.restore(data, at, graph)?;
            }
            Anchor::AtStart { node, first } => {
                let v = take(2)?;
                let has = graph.n_final(*node) > 0;
                check(v[0] == has as u8 as f64 && (has || v[1] == 0.0))?;
                *first = has.then_some(v[1]);
            }
            Anchor::Window { agg, lo, hi, node, acc, consumed } => {
                let v = take(2)?;
                (*acc, *consumed) = (v[0], count(v[1])?);
                let folded = (*consumed).min(hi.saturating_add(1)) > *lo;
                check(*consumed == graph.n_final(*node) && (folded || *acc == agg.identity()))?;
            }
            Anchor::Until { lo, hi, p, q, p_min, best, consumed } => {
                let v = take(3)?;
                (*p_min, *best, *consumed) = (v[0], v[1], count(v[2])?);
                let end = graph.n_final(*p).min(graph.n_final(*q)).min(hi.saturating_add(1));
                check(*consumed == end && (end > 0 || *p_min == f64::INFINITY) && (end > *lo || *best == f64::NEG_INFINITY))?;
            }
        }
        Some(())
    }

    fn nodes(&self, out: &mut Vec<NodeId>) {
        match self {
            Anchor::Not(a) => a.nodes(out),
            Anchor::And(parts) | Anchor::Or(parts) => parts.iter().for_each(|a| a.nodes(out)),
            Anchor::Implies(p, q) | Anchor::Iff(p, q) => {
                p.nodes(out);
                q.nodes(out);
            }
            Anchor::AtStart { node, .. } | Anchor::Window { node, .. } => out.push(*node),
            Anchor::Until { p, q, .. } => out.extend([*p, *q]),
        }
    }
}

/// Online robustness of a spec over a growing trace.
///
/// `robustness()` after `k` pushes equals the offline robustness of those `k`
/// samples; `peek` equals the offline robustness of the prefix extended by
/// each candidate.
#[derive(Debug, Clone)]
pub struct Monitor {
    spec: Arc<Spec>,
    graph: Graph,
    anchor: Anchor,
    len: usize,
    current: Option<f64>,
    /// The bounds each graph node must compute for the lower bound, the
    /// upper bound and both (`Graph::bound_needs`), fixed by the spec.
    needs: Arc<[Vec<[bool; 2]>; 3]>,
    /// The upper bound is the prefix value capped by constants
    /// (`Anchor::upper_is_value`), so the one-sided upper peek is the point
    /// peek.
    upper_is_value: bool,
    /// The first pushed state outside the spec's declared ranges this
    /// episode, as a sentence, until [`take_range_warning`](Self::take_range_warning).
    range_warning: Option<String>,
    /// Whether this episode has had a state outside the ranges (one warning an episode).
    range_warned: bool,
}

impl Monitor {
    pub fn new(spec: Arc<Spec>) -> Monitor {
        let mut graph = Graph::new();
        let anchor = compile(spec.formula(), &mut graph);
        graph.declare_ranges(&spec.variable_ranges(), spec.context());
        let needs = [[true, false], [false, true], [true, true]].map(|sides| {
            let mut roots = Vec::new();
            anchor.needs(sides, &mut roots);
            graph.bound_needs(&roots)
        });
        let upper_is_value = anchor.upper_is_value(&graph);
        Monitor { spec, graph, anchor, len: 0, current: None, needs: Arc::new(needs), upper_is_value, range_warning: None, range_warned: false }
    }

    pub fn spec(&self) -> &Arc<Spec> {
        &self.spec
    }

    /// Number of samples pushed.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Length of one state vector.
    pub fn dim(&self) -> usize {
        self.spec.dim()
    }

    /// Whether push and peek cost O(1) in the trace length: every
    /// sub-formula the monitor evaluates looks a bounded number of steps
    /// ahead and back, and no more than [`MAX_INCREMENTAL_WINDOW`] (a
    /// longer window re-evaluates up to that many samples at every step, so
    /// over any episode shorter than it the cost grows with the trace as an
    /// unbounded one does). [`cost::linear_cost`](super::cost::linear_cost)
    /// names what makes a spec not incremental.
    pub fn is_incremental(&self) -> bool {
        let mut nodes = Vec::new();
        self.anchor.nodes(&mut nodes);
        nodes.iter().all(|&n| self.graph.horizon(n).is_some())
            && self.graph.largest_window().is_some_and(|(w, _)| w <= MAX_INCREMENTAL_WINDOW)
    }

    /// The longest window the monitor evaluates at each step, in samples,
    /// and the sub-formula that has it (`None`: one is unbounded).
    pub fn largest_window(&self) -> Option<(usize, Option<&Formula>)> {
        self.graph.largest_window().map(|(w, id)| (w, self.graph.formula(id)))
    }

    /// Appends one state and returns the robustness of the new prefix.
    pub fn push(&mut self, state: &[f64]) -> Result<f64> {
        self.spec.check_states(state, 1, "state")?;
        if !self.range_warned && self.spec.ranges().is_some() {
            self.range_warning = self.spec.out_of_range(state);
            self.range_warned = self.range_warning.is_some();
        }
        self.graph.evaluate(self.len, state, self.dim(), self.spec.context())?;
        let m = self.len + 1;
        let value = self.anchor.value(&self.graph, m);
        self.graph.finalize(m);
        self.anchor.commit(&self.graph);
        self.graph.trim();
        self.len = m;
        self.current = Some(value);
        Ok(value)
    }

    /// The first pushed state of this episode outside the spec's declared
    /// ranges, as a warning sentence, once: the state is used as observed,
    /// and the intervals still assume that later samples stay within the
    /// ranges (docs/design/intervals.md). The bindings issue it as a
    /// `RangeWarning`.
    pub fn take_range_warning(&mut self) -> Option<String> {
        self.range_warning.take()
    }

    /// Robustness of the prefix pushed so far.
    pub fn robustness(&self) -> Result<f64> {
        self.current.ok_or_else(|| {
            Error::EmptyTrace("the monitor has no samples yet; push a state first (or use peek)".into())
        })
    }

    /// Robustness of the prefix extended by each candidate state, into `out`
    /// (one value per row of `candidates`, `dim` values a row). The monitor
    /// is unchanged.
    pub fn peek(&mut self, candidates: &[f64], out: &mut [f64]) -> Result<()> {
        self.peek_sequences(candidates, 1, out)
    }

    /// The robust satisfaction interval of the prefix extended by each
    /// candidate state: `lower[a]` and `upper[a]` bound the robustness of
    /// every continuation of it (the samples after it unknown, each state
    /// formula ranging independently over its values on the spec's declared
    /// variable ranges: unbounded where none is declared, unless the
    /// formula bounds itself, like a constant or `in(R)`). `upper < 0`:
    /// violated whatever happens next; `lower > 0`: satisfied whatever
    /// happens next. The monitor is unchanged. See `docs/design/intervals.md`
    /// for the definition and when it is tight.
    pub fn peek_bounds(&mut self, candidates: &[f64], lower: &mut [f64], upper: &mut [f64]) -> Result<()> {
        self.peek_sequences_bounds(candidates, 1, lower, upper)
    }

    /// [`peek_bounds`](Self::peek_bounds) for candidate sequences of
    /// `horizon` states (row-major `(A, horizon, dim)`).
    pub fn peek_sequences_bounds(&mut self, candidates: &[f64], horizon: usize, lower: &mut [f64], upper: &mut [f64]) -> Result<()> {
        let dim = self.dim();
        if horizon == 0 {
            return Err(Error::InvalidArgument("a candidate sequence needs at least one state (horizon >= 1)".into()));
        }
        if lower.len() != upper.len() {
            return Err(Error::Shape(format!("{} lower bounds but {} upper bounds", lower.len(), upper.len())));
        }
        let count = lower.len();
        self.spec.check_states(candidates, count * horizon, "candidates")?;
        let (anchor, m, needs) = (&self.anchor, self.len + horizon, &self.needs[2]);
        self.graph.evaluate_bounds_each(self.len, candidates, horizon, dim, self.spec.context(), needs, |a, graph| {
            [lower[a], upper[a]] = anchor.bounds(graph, m);
        })
    }

    /// One side of [`peek_sequences_bounds`](Self::peek_sequences_bounds)
    /// (`upper`: the upper bound, else the lower), computing only what it
    /// reads (about half the work for most specs).
    pub fn peek_sequences_bound(&mut self, candidates: &[f64], horizon: usize, upper: bool, out: &mut [f64]) -> Result<()> {
        let dim = self.dim();
        if horizon == 0 {
            return Err(Error::InvalidArgument("a candidate sequence needs at least one state (horizon >= 1)".into()));
        }
        self.spec.check_states(candidates, out.len() * horizon, "candidates")?;
        let (anchor, m) = (&self.anchor, self.len + horizon);
        if upper && self.upper_is_value {
            return self.graph.evaluate_each(self.len, candidates, horizon, dim, self.spec.context(), |a, graph| {
                out[a] = anchor.upper_value(graph, m);
            });
        }
        let side = upper as usize;
        let needs = &self.needs[side];
        self.graph.evaluate_bounds_each(self.len, candidates, horizon, dim, self.spec.context(), needs, |a, graph| {
            out[a] = anchor.bounds(graph, m)[side];
        })
    }

    /// The robust satisfaction interval of the prefix pushed so far (before
    /// any push: of the empty prefix, every trace possible).
    pub fn bounds(&mut self) -> Result<(f64, f64)> {
        let (anchor, m, needs) = (&self.anchor, self.len, &self.needs[2]);
        let mut out = (f64::NEG_INFINITY, f64::INFINITY);
        self.graph.evaluate_bounds_each(self.len, &[], 0, self.dim(), self.spec.context(), needs, |_, graph| {
            let [l, u] = anchor.bounds(graph, m);
            out = (l, u);
        })?;
        Ok(out)
    }

    /// The upper side of [`bounds`](Self::bounds), computing only what it
    /// reads: below 0, the prefix pushed so far is violated whatever happens
    /// next (when the safety cost charges a violation, docs/design/cost.md).
    pub fn upper_bound(&mut self) -> Result<f64> {
        let (anchor, m, needs) = (&self.anchor, self.len, &self.needs[1]);
        let mut out = f64::INFINITY;
        self.graph.evaluate_bounds_each(self.len, &[], 0, self.dim(), self.spec.context(), needs, |_, graph| {
            out = anchor.bounds(graph, m)[1];
        })?;
        Ok(out)
    }

    /// Robustness of the prefix extended by each of `out.len()` candidate
    /// sequences of `horizon` states (row-major `(A, horizon, dim)`).
    pub fn peek_sequences(&mut self, candidates: &[f64], horizon: usize, out: &mut [f64]) -> Result<()> {
        let dim = self.dim();
        if horizon == 0 {
            return Err(Error::InvalidArgument("a candidate sequence needs at least one state (horizon >= 1)".into()));
        }
        let count = out.len();
        self.spec.check_states(candidates, count * horizon, "candidates")?;
        let (anchor, m) = (&self.anchor, self.len + horizon);
        self.graph.evaluate_each(self.len, candidates, horizon, dim, self.spec.context(), |a, graph| {
            out[a] = anchor.value(graph, m);
        })
    }

    /// Numbers the monitor stores for its trace: bounded by the spec's
    /// windows when [`Monitor::is_incremental`], else growing with the trace.
    pub fn stored_values(&self) -> usize {
        self.graph.stored_values()
    }

    /// The trace-dependent state as numbers: with the spec, all
    /// [`Monitor::restore`] needs to continue exactly where this one is,
    /// without replaying the trace (which the monitor does not keep).
    pub fn snapshot(&self) -> Vec<f64> {
        let mut out = vec![SNAPSHOT_VERSION, self.len as f64, self.current.is_some() as u8 as f64, self.current.unwrap_or(0.0)];
        self.graph.snapshot(&mut out);
        self.anchor.snapshot(&mut out);
        out
    }

    /// A monitor of `spec` in the state `snapshot` describes.
    pub fn restore(spec: Arc<Spec>, snapshot: &[f64]) -> Result<Monitor> {
        let mut monitor = Monitor::new(spec);
        let bad = || Error::InvalidArgument("the monitor snapshot does not belong to this spec (or is damaged)".into());
        let [version, len, has_current, current] = snapshot.get(..4).ok_or_else(bad)? else { unreachable!() };
        if *version != SNAPSHOT_VERSION || !(*len >= 0.0 && len.fract() == 0.0 && *len < 9e15) {
            return Err(bad());
        }
        if let Some(i) = snapshot.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite(format!(
                "the monitor snapshot has NaN at position {i}; a monitor's state never holds NaN, so it is damaged"
            )));
        }
        monitor.len = *len as usize;
        let has = monitor.len > 0;
        if *has_current != has as u8 as f64 || !(has || *current == 0.0) {
            return Err(bad());
        }
        monitor.current = has.then_some(*current);
        let mut at = 4;
        monitor.graph.restore(snapshot, &mut at, monitor.len).ok_or_else(bad)?;
        let Monitor { anchor, graph, .. } = &mut monitor;
        anchor.restore(snapshot, &mut at, graph).ok_or_else(bad)?;
        if at != snapshot.len() {
            return Err(bad());
        }
        Ok(monitor)
    }

    /// Forgets the trace and frees its memory; the compiled spec stays.
    pub fn reset(&mut self) {
        self.graph.reset();
        self.anchor.reset();
        self.len = 0;
        self.current = None;
        self.range_warning = None;
        self.range_warned = false;
    }
}

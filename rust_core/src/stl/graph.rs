//! The evaluation graph: a formula as a DAG of operator nodes that compute
//! robustness signals incrementally.
//!
//! Offline evaluation and the online monitor both run this one graph. Each
//! node keeps the values that can no longer change (`hist`, indices below
//! `n_final`) and recomputes only its provisional tail `[n_final, m)` when the
//! trace grows to `m` samples. A node whose value at `t` looks at most `h`
//! steps ahead (its horizon) has final values up to `m - 1 - h`, so its tail
//! is `h + 1` long and the per-step cost does not depend on the trace length.
//! Nodes with an unbounded horizon recompute their whole signal: exact, but
//! linear in the trace (the monitor avoids them where it can; see `monitor`).

use std::collections::HashMap;
use std::hash::{Hash, Hasher};

use super::ast::{Formula, Interval};
use super::kernels::{self, Agg};
use super::state::{iff, Context, Lanes, StateProgram};
use crate::error::Result;

#[derive(Debug, Clone, PartialEq)]
enum Op {
    State(StateProgram),
    Not(usize),
    And(Vec<usize>),
    Or(Vec<usize>),
    Implies(usize, usize),
    Iff(usize, usize),
    /// Weak next: +inf at the last index (rtamt's convention).
    Next(usize),
    /// `value(t) = child(t - k)`, `fill` before the trace start.
    Delay { k: usize, fill: f64, child: usize },
    Future { agg: Agg, lo: u64, hi: Option<u64>, child: usize },
    /// Bounded past window.
    PastWindow { agg: Agg, lo: u64, hi: u64, child: usize },
    /// `agg child[0 ..= t - lo]`, by recurrence on the node's own last value.
    PastRunning { agg: Agg, lo: usize, child: usize },
    Until { lo: u64, hi: Option<u64>, p: usize, q: usize },
    /// Bounded since.
    SinceWindow { lo: u64, hi: u64, p: usize, q: usize },
    /// `p S q` over `[0, inf)`, by recurrence on the node's own last value.
    SinceRunning { p: usize, q: usize },
}

#[derive(Debug, Clone)]
struct Node {
    op: Op,
    /// Steps ahead the value at t may look; `None` = unbounded.
    horizon: Option<usize>,
    /// How many final values before `n_final` readers still need.
    retain: usize,
    /// Final values for indices `hist_start ..= n_final - 1`.
    hist: Vec<f64>,
    hist_start: usize,
    n_final: usize,
    /// Provisional values for indices `n_final .. m` of the last evaluation.
    tail: Vec<f64>,
    /// Interval evaluation (`evaluate_bounds_each`): how many indices past
    /// the trace end the node's bounds are kept, the last one standing for
    /// every later index (the bounds are constant from there on).
    ext: usize,
    /// `[lower, upper]` over every continuation, for indices
    /// `n_final .. m + ext` of the last interval evaluation.
    bounds: Vec<[f64; 2]>,
    /// A state node's `[lower, upper]` at an unknown sample (its range
    /// over the declared variable ranges; `Graph::declare_ranges`).
    unknown: [f64; 2],
}

/// Compiled graph; `Clone` copies only the retained window of each signal.
#[derive(Debug, Clone)]
pub struct Graph {
    nodes: Vec<Node>,
    /// The formula of each node, `None` for internal helper nodes.
    formulas: Vec<Option<Formula>>,
    /// Nodes by the hash of their formula, to share equal sub-formulas
    /// without comparing against every node (chains of 10^5 terms).
    by_hash: HashMap<u64, Vec<NodeId>>,
    scratch: Scratch,
}

/// Reused buffers of `evaluate_each`, so the hot path never allocates.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Window kernels' inputs and output.
    windows: [Vec<f64>; 3],
    /// Every state node's values on every candidate sample.
    states: Vec<f64>,
    lanes: Vec<Lanes>,
}

/// Node id inside a graph.
pub type NodeId = usize;

const RETAIN_ALL: usize = usize::MAX;

impl Graph {
    pub fn new() -> Self {
        Graph { nodes: Vec::new(), formulas: Vec::new(), by_hash: HashMap::new(), scratch: Scratch::default() }
    }

    /// Adds `f` (sharing structurally equal sub-formulas) and returns its node.
    pub fn add(&mut self, f: &Formula) -> NodeId {
        let hash = {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            f.hash(&mut h);
            h.finish()
        };
        if let Some(ids) = self.by_hash.get(&hash) {
            if let Some(&id) = ids.iter().find(|&&id| self.formulas[id].as_ref() == Some(f)) {
                return id;
            }
        }
        let op = if f.is_state_formula() {
            Op::State(StateProgram::compile(f))
        } else {
            self.lower(f)
        };
        let id = self.push(op, Some(f.clone()));
        self.by_hash.entry(hash).or_default().push(id);
        id
    }

    fn lower(&mut self, f: &Formula) -> Op {
        use Formula::*;
        match f {
            Not(p) => Op::Not(self.add(p)),
            And(..) => {
                let mut parts = Vec::new();
                flatten(f, &|g| matches!(g, And(..)), &mut parts);
                Op::And(parts.iter().map(|g| self.add(g)).collect())
            }
            Or(..) => {
                let mut parts = Vec::new();
                flatten(f, &|g| matches!(g, Or(..)), &mut parts);
                Op::Or(parts.iter().map(|g| self.add(g)).collect())
            }
            Implies(p, q) => Op::Implies(self.add(p), self.add(q)),
            Iff(p, q) => Op::Iff(self.add(p), self.add(q)),
            Next(p) => Op::Next(self.add(p)),
            Prev(p) => Op::Delay { k: 1, fill: f64::INFINITY, child: self.add(p) },
            Always(i, p) => Op::Future { agg: Agg::Min, lo: i.lo, hi: i.hi, child: self.add(p) },
            Eventually(i, p) => Op::Future { agg: Agg::Max, lo: i.lo, hi: i.hi, child: self.add(p) },
            Until(i, p, q) => Op::Until { lo: i.lo, hi: i.hi, p: self.add(p), q: self.add(q) },
            Unless(i, p, q) => {
                // p W[a,b] q = G[0,b] p or p U[a,b] q
                let always = Always(Interval { lo: 0, hi: i.hi }, p.clone());
                let until = Until(*i, p.clone(), q.clone());
                Op::Or(vec![self.add(&always), self.add(&until)])
            }
            Historically(i, p) | Once(i, p) => {
                let agg = if matches!(f, Historically(..)) { Agg::Min } else { Agg::Max };
                let child = self.add(p);
                match i.hi {
                    Some(hi) => Op::PastWindow { agg, lo: i.lo, hi, child },
                    None => Op::PastRunning { agg, lo: clamp_steps(i.lo), child },
                }
            }
            Since(i, p, q) => match (i.lo, i.hi) {
                (lo, Some(hi)) => Op::SinceWindow { lo, hi, p: self.add(p), q: self.add(q) },
                (0, None) => Op::SinceRunning { p: self.add(p), q: self.add(q) },
                (lo, None) => {
                    // p S[a,inf) q = H[0,a-1] p and (p S q) delayed by a.
                    let recent = Historically(Interval { lo: 0, hi: Some(lo - 1) }, p.clone());
                    let recent = self.add(&recent);
                    let since = self.add(&Since(Interval::UNBOUNDED, p.clone(), q.clone()));
                    let delayed = self.push(
                        Op::Delay { k: clamp_steps(lo), fill: f64::NEG_INFINITY, child: since },
                        None,
                    );
                    Op::And(vec![recent, delayed])
                }
            },
            True | False | Cmp(..) | In(_) => unreachable!("state formulas are handled by add"),
        }
    }

    fn push(&mut self, op: Op, formula: Option<Formula>) -> NodeId {
        let horizon = self.horizon_of(&op);
        let ext = self.ext_of(&op);
        self.nodes.push(Node {
            op,
            horizon,
            retain: 0,
            hist: Vec::new(),
            hist_start: 0,
            n_final: 0,
            tail: Vec::new(),
            ext,
            bounds: Vec::new(),
            unknown: [f64::NEG_INFINITY, f64::INFINITY],
        });
        self.formulas.push(formula);
        let id = self.nodes.len() - 1;
        self.update_retain(id);
        id
    }

    fn horizon_of(&self, op: &Op) -> Option<usize> {
        let h = |id: &usize| self.nodes[*id].horizon;
        let max = |ids: &[usize]| ids.iter().try_fold(0usize, |acc, id| h(id).map(|x| acc.max(x)));
        match op {
            Op::State(_) => Some(0),
            Op::Not(c) | Op::Delay { child: c, .. } | Op::PastWindow { child: c, .. } | Op::PastRunning { child: c, .. } => h(c),
            Op::And(cs) | Op::Or(cs) => max(cs),
            Op::Implies(a, b) | Op::Iff(a, b) | Op::SinceWindow { p: a, q: b, .. } | Op::SinceRunning { p: a, q: b } => max(&[*a, *b]),
            Op::Next(c) => h(c).and_then(|x| x.checked_add(1)),
            Op::Future { hi, child, .. } => h(child).zip(*hi).and_then(|(x, hi)| x.checked_add(clamp_steps(hi))),
            Op::Until { hi, p, q, .. } => max(&[*p, *q]).zip(*hi).and_then(|(x, hi)| x.checked_add(clamp_steps(hi))),
        }
    }

    /// Children of a new node must keep the history the node will read.
    fn update_retain(&mut self, id: NodeId) {
        let node = &self.nodes[id];
        let (children, lookback): (Vec<usize>, usize) = match &node.op {
            Op::State(_) => (vec![], 0),
            Op::Not(c) | Op::Next(c) | Op::Future { child: c, .. } => (vec![*c], 0),
            Op::And(cs) | Op::Or(cs) => (cs.clone(), 0),
            Op::Implies(a, b) | Op::Iff(a, b) | Op::Until { p: a, q: b, .. } | Op::SinceRunning { p: a, q: b } => (vec![*a, *b], 0),
            Op::Delay { k, child, .. } => (vec![*child], *k),
            Op::PastWindow { hi, child, .. } => (vec![*child], clamp_steps(*hi)),
            Op::PastRunning { lo, child, .. } => (vec![*child], *lo),
            Op::SinceWindow { hi, p, q, .. } => (vec![*p, *q], clamp_steps(*hi)),
        };
        let own_horizon = node.horizon;
        let recurrent = matches!(node.op, Op::PastRunning { .. } | Op::SinceRunning { .. });
        for c in children {
            let need = match (own_horizon, self.nodes[c].horizon) {
                (Some(hp), Some(hc)) => (hp - hc).saturating_add(lookback).saturating_add(1),
                _ => RETAIN_ALL,
            };
            self.nodes[c].retain = self.nodes[c].retain.max(need);
        }
        if recurrent {
            self.nodes[id].retain = self.nodes[id].retain.max(1);
        }
    }

    /// A reader outside the graph (a monitor anchor) reads `id` from
    /// `back` indices before its `n_final` on, so trimming must keep them.
    pub fn retain_at_least(&mut self, id: NodeId, back: usize) {
        let node = &mut self.nodes[id];
        node.retain = node.retain.max(back);
    }

    pub fn horizon(&self, id: NodeId) -> Option<usize> {
        self.nodes[id].horizon
    }

    /// The most samples any node re-evaluates or reads back at each step:
    /// its horizon (the provisional tail every evaluation recomputes) plus
    /// how far back it reads its operand (a past window's length, a delay),
    /// with the node (the first, innermost, one to reach it); `None` if a
    /// node's horizon is unbounded. Every step costs this much per node,
    /// whatever the trace length, once the trace is longer than it.
    pub fn largest_window(&self) -> Option<(usize, NodeId)> {
        let mut largest = (0, 0);
        for (id, node) in self.nodes.iter().enumerate() {
            let lookback = match &node.op {
                Op::Delay { k, .. } => *k,
                Op::PastWindow { hi, .. } | Op::SinceWindow { hi, .. } => clamp_steps(*hi),
                Op::PastRunning { lo, .. } => *lo,
                _ => 0,
            };
            let window = node.horizon?.saturating_add(lookback);
            if window > largest.0 {
                largest = (window, id);
            }
        }
        Some(largest)
    }

    /// The formula of node `id` (`None` for a helper node the graph made).
    pub fn formula(&self, id: NodeId) -> Option<&Formula> {
        self.formulas[id].as_ref()
    }

    pub fn n_final(&self, id: NodeId) -> usize {
        self.nodes[id].n_final
    }

    /// Value of node `id` at index `t` (final or from the last evaluation).
    #[inline]
    pub fn value(&self, id: NodeId, t: usize) -> f64 {
        value_of(&self.nodes[id], t)
    }

    /// Values of `id` over the last evaluation's indices `n_final .. m`.
    pub fn tail(&self, id: NodeId) -> &[f64] {
        &self.nodes[id].tail
    }

    /// Evaluates every node on the committed prefix of length `committed`
    /// extended by `extra` (row-major samples of `dim` values).
    pub fn evaluate(&mut self, committed: usize, extra: &[f64], dim: usize, ctx: &Context) -> Result<()> {
        self.evaluate_each(committed, extra, extra.len() / dim, dim, ctx, |_, _| ())
    }

    /// Evaluates every node on the committed prefix extended by each
    /// candidate sequence of `horizon` samples in turn (row-major
    /// `(count, horizon, dim)`), calling `each(a, graph)` after candidate `a`.
    /// The state nodes first score every candidate sample in one batched
    /// pass; the temporal nodes then run once per candidate on their tails.
    pub fn evaluate_each(
        &mut self,
        committed: usize,
        candidates: &[f64],
        horizon: usize,
        dim: usize,
        ctx: &Context,
        each: impl FnMut(usize, &Graph),
    ) -> Result<()> {
        let m = committed + horizon;
        // Each node's tail grows to its provisional values (the whole trace
        // for unbounded horizons); reserving first turns an impossible size
        // into an error instead of an abort.
        for node in &mut self.nodes {
            let more = m.saturating_sub(node.n_final).saturating_sub(node.tail.len());
            crate::error::try_reserve(&mut node.tail, more, "evaluating the trace")?;
        }
        debug_assert!(
            self.nodes.iter().all(|n| !matches!(n.op, Op::State(_)) || n.n_final == committed),
            "state nodes are final up to the committed prefix"
        );
        let mut values = 0;
        let result = self.for_each_candidate(
            candidates,
            horizon,
            dim,
            ctx,
            |g, id, own, windows| values += g.evaluate_node(id, m, own, windows),
            each,
        );
        crate::work::add(values);
        result
    }

    /// The candidate loop shared by point and interval evaluation: the state
    /// nodes score every candidate sample in one batched pass, then, for each
    /// candidate `a`, `visit(graph, id, own, windows)` runs on every node in
    /// order (`own`: a state node's batched values of that candidate, empty
    /// for the others) and `each(a, graph)` follows.
    fn for_each_candidate(
        &mut self,
        candidates: &[f64],
        horizon: usize,
        dim: usize,
        ctx: &Context,
        mut visit: impl FnMut(&mut Graph, NodeId, &[f64], &mut [Vec<f64>; 3]),
        mut each: impl FnMut(usize, &Graph),
    ) -> Result<()> {
        let count = candidates.len().checked_div(horizon * dim).unwrap_or(1);
        let mut scratch = std::mem::take(&mut self.scratch);
        let result = (|| {
            let Scratch { windows, states, lanes } = &mut scratch;
            states.clear();
            for node in &self.nodes {
                if let Op::State(program) = &node.op {
                    program.eval_batch(candidates, dim, ctx, states, lanes)?;
                }
            }
            for a in 0..count {
                let mut state_index = 0;
                for id in 0..self.nodes.len() {
                    let own = if matches!(self.nodes[id].op, Op::State(_)) {
                        let start = (state_index * count + a) * horizon;
                        state_index += 1;
                        &states[start..start + horizon]
                    } else {
                        &[]
                    };
                    visit(self, id, own, windows);
                }
                each(a, self);
            }
            Ok(())
        })();
        self.scratch = scratch;
        result
    }

    /// Recomputes the tail of node `id` for a trace of `m` samples; a state
    /// node takes its tail from `state` (its batched values). Returns how
    /// many values it read and wrote (its work, for `crate::work`).
    fn evaluate_node(&mut self, id: NodeId, m: usize, state: &[f64], [a, b, out]: &mut [Vec<f64>; 3]) -> usize {
        let (before, rest) = self.nodes.split_at_mut(id);
        let node = &mut rest[0];
        let lo = node.n_final;
        let mut tail = std::mem::take(&mut node.tail);
        tail.clear();
        let v = |c: usize, t: usize| value_of(&before[c], t);
        match &node.op {
            Op::State(_) => tail.extend_from_slice(state),
            Op::Not(c) => tail.extend((lo..m).map(|t| -v(*c, t))),
            Op::And(cs) => tail.extend((lo..m).map(|t| cs.iter().fold(f64::INFINITY, |acc, c| acc.min(v(*c, t))))),
            Op::Or(cs) => tail.extend((lo..m).map(|t| cs.iter().fold(f64::NEG_INFINITY, |acc, c| acc.max(v(*c, t))))),
            Op::Implies(p, q) => tail.extend((lo..m).map(|t| (-v(*p, t)).max(v(*q, t)))),
            Op::Iff(p, q) => tail.extend((lo..m).map(|t| iff(v(*p, t), v(*q, t)))),
            Op::Next(c) => tail.extend((lo..m).map(|t| if t + 1 < m { v(*c, t + 1) } else { f64::INFINITY })),
            Op::Delay { k, fill, child } => tail.extend((lo..m).map(|t| if t >= *k { v(*child, t - k) } else { *fill })),
            Op::Future { agg, lo: a_lo, hi, child } => {
                gather(&before[*child], lo, m, a);
                kernels::future_window(a, *a_lo, *hi, *agg, out);
                tail.extend_from_slice(out);
            }
            Op::PastWindow { agg, lo: a_lo, hi, child } => {
                let start = lo.saturating_sub(clamp_steps(*hi));
                gather(&before[*child], start, m, a);
                kernels::past_window(a, *a_lo, Some(*hi), *agg, out);
                tail.extend_from_slice(&out[lo - start..]);
            }
            Op::PastRunning { agg, lo: delay, child } => {
                let mut prev = if lo > 0 { value_of(node, lo - 1) } else { agg.identity() };
                for t in lo..m {
                    prev = if t >= *delay { agg.combine(prev, v(*child, t - delay)) } else { agg.identity() };
                    tail.push(prev);
                }
            }
            Op::Until { lo: u_lo, hi, p, q } => {
                gather(&before[*p], lo, m, a);
                gather(&before[*q], lo, m, b);
                kernels::until(a, b, *u_lo, *hi, out);
                tail.extend_from_slice(out);
            }
            Op::SinceWindow { lo: s_lo, hi, p, q } => {
                let start = lo.saturating_sub(clamp_steps(*hi));
                gather(&before[*p], start, m, a);
                gather(&before[*q], start, m, b);
                kernels::since(a, b, *s_lo, Some(*hi), out);
                tail.extend_from_slice(&out[lo - start..]);
            }
            Op::SinceRunning { p, q } => {
                let mut prev = if lo > 0 { value_of(node, lo - 1) } else { f64::NEG_INFINITY };
                for t in lo..m {
                    prev = v(*q, t).max(v(*p, t).min(prev));
                    tail.push(prev);
                }
            }
        }
        let work = match &node.op {
            Op::Future { .. } | Op::PastWindow { .. } => a.len(),
            Op::Until { .. } | Op::SinceWindow { .. } => a.len() + b.len(),
            _ => 0,
        } + tail.len();
        node.tail = tail;
        work
    }

    /// Makes the last evaluation (on `m` samples) the committed prefix: the
    /// values that can no longer change move from each tail into its history.
    /// Values that just became final stay readable until `trim`.
    pub fn finalize(&mut self, m: usize) {
        for node in &mut self.nodes {
            let Some(h) = node.horizon else { continue };
            let new_final = m.saturating_sub(h).max(node.n_final);
            let moved = new_final - node.n_final;
            node.hist.extend_from_slice(&node.tail[..moved]);
            node.tail.drain(..moved);
            node.n_final = new_final;
        }
    }

    /// Drops final values no node will read again, in batches so the cost is
    /// amortised; callers that fold final values (the monitor's anchors) do so
    /// between `finalize` and `trim`.
    pub fn trim(&mut self) {
        for node in &mut self.nodes {
            if node.retain != RETAIN_ALL && node.hist.len() > 2 * node.retain + 64 {
                let drop = node.hist.len() - node.retain;
                node.hist.drain(..drop);
                node.hist_start += drop;
            }
        }
    }

    /// Forgets every sample (the compiled structure stays) and frees the
    /// signals' memory.
    pub fn reset(&mut self) {
        for node in &mut self.nodes {
            node.hist = Vec::new();
            node.hist_start = 0;
            node.n_final = 0;
            node.tail = Vec::new();
        }
        self.scratch = Scratch::default();
    }

    /// Numbers stored for the trace: the retained final values and the tails.
    pub fn stored_values(&self) -> usize {
        self.nodes.iter().map(|n| n.hist.len() + n.tail.len()).sum()
    }

    /// The trace-dependent state, appended to `out` (see `Monitor::snapshot`):
    /// the final values; tails are recomputed by every evaluation before
    /// anything reads them, so they are left out.
    pub fn snapshot(&self, out: &mut Vec<f64>) {
        for node in &self.nodes {
            out.extend([node.hist_start as f64, node.n_final as f64, node.hist.len() as f64]);
            out.extend_from_slice(&node.hist);
        }
    }

    /// Loads what `snapshot` wrote for a graph of the same formula after `len`
    /// samples, from `data[*at..]`; `None` if the data do not fit.
    pub fn restore(&mut self, data: &[f64], at: &mut usize, len: usize) -> Option<()> {
        let mut take = |k: usize| -> Option<&[f64]> {
            let slice = data.get(*at..at.checked_add(k)?)?;
            *at += k;
            Some(slice)
        };
        let count = |v: f64| (v >= 0.0 && v.fract() == 0.0 && v < 9e15).then_some(v as usize);
        for node in &mut self.nodes {
            let head = take(3)?;
            let (start, n_final, h) = (count(head[0])?, count(head[1])?, count(head[2])?);
            if start.checked_add(h)? != n_final || n_final > len {
                return None;
            }
            // What `finalize` and `trim` leave after `len` pushes, exactly:
            // the values older than the horizon are final; at least the
            // readers' `retain` of them are kept, and trimming keeps no
            // more than twice that plus its batch.
            if n_final != node.horizon.map_or(0, |horizon| len.saturating_sub(horizon)) {
                return None;
            }
            let kept_enough = h >= n_final.min(node.retain);
            let trimmed = if node.retain == RETAIN_ALL { start == 0 } else { h <= node.retain.saturating_mul(2).saturating_add(64) };
            if !(kept_enough && trimmed) {
                return None;
            }
            let values = take(h)?;
            if values.iter().any(|v| v.is_nan()) {
                return None;
            }
            node.hist = values.to_vec();
            node.tail = Vec::new();
            (node.hist_start, node.n_final) = (start, n_final);
        }
        Some(())
    }
}

impl Default for Graph {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn value_of(node: &Node, t: usize) -> f64 {
    if t < node.n_final {
        node.hist[t - node.hist_start]
    } else {
        node.tail[t - node.n_final]
    }
}

fn gather(node: &Node, start: usize, end: usize, into: &mut Vec<f64>) {
    into.clear();
    into.extend((start..end).map(|t| value_of(node, t)));
}

fn flatten<'f>(f: &'f Formula, same: &dyn Fn(&Formula) -> bool, out: &mut Vec<&'f Formula>) {
    if same(f) {
        for c in f.children() {
            flatten(c, same, out);
        }
    } else {
        out.push(f);
    }
}

/// Interval bounds beyond any trace a machine can hold behave as infinite;
/// clamping keeps index arithmetic from overflowing.
fn clamp_steps(steps: u64) -> usize {
    steps.min(1 << 40) as usize
}

// ---------------------------------------------------------------- intervals
//
// Robust satisfaction intervals (docs/design/intervals.md): the bounds of
// each node's value over every continuation of the trace, where every
// sample after the trace end is unknown and each state formula's value at an
// unknown sample ranges independently over its range (its values over the
// declared variable ranges: unbounded unless the spec declares ranges or the
// formula is bounded by itself, like a constant or `in(R)`). Bounds
// propagate through the operators, which are monotone in each argument
// (negation and implication flip the bounds; `iff` is bounded by interval
// arithmetic on its min/max form). Values before `n_final` are final, so
// they are their own bounds: only the provisional tail is recomputed, plus
// `ext` indices past the end, after which every bound is constant (all its
// inputs are unknown), so the last kept index stands for all later ones.
// Both bounds of an index are computed together (`[lower, upper]` pairs):
// one pass over the operators serves both, which is what keeps the
// two-sided interval within twice the point peek.

/// Lower or upper bound.
const LO: usize = 0;
const HI: usize = 1;

/// A value whose bounds are not asked for (a window side nobody reads).
const STALE: f64 = f64::NAN;

impl Graph {
    /// Indices past the trace end a node keeps so that its last one is
    /// constant from there on (see the section comment).
    fn ext_of(&self, op: &Op) -> usize {
        let e = |c: &usize| self.nodes[*c].ext;
        let max = |cs: &[usize]| cs.iter().map(e).max().unwrap_or(1);
        match op {
            Op::State(_) => 1,
            Op::Not(c) => e(c),
            Op::And(cs) | Op::Or(cs) => max(cs),
            Op::Implies(a, b) | Op::Iff(a, b) | Op::Until { p: a, q: b, .. } => max(&[*a, *b]),
            Op::Next(c) => e(c).saturating_sub(1).max(1),
            Op::Delay { k, child, .. } => e(child).saturating_add(*k),
            Op::Future { lo, child, .. } => e(child).saturating_sub(clamp_steps(*lo)).max(1),
            Op::PastWindow { hi, child, .. } => e(child).saturating_add(clamp_steps(*hi)),
            Op::PastRunning { lo, child, .. } => e(child).saturating_add(*lo),
            Op::SinceWindow { hi, p, q, .. } => max(&[*p, *q]).saturating_add(clamp_steps(*hi)),
            // v(t) = max(q, min(p, v(t-1))) is a fixed point once p and q are constant
            Op::SinceRunning { p, q } => max(&[*p, *q]),
        }
    }

    /// Sets every state node's range at an unknown sample from the
    /// variables' ranges (`(-inf, inf)` for an undeclared one).
    pub fn declare_ranges(&mut self, ranges: &[(f64, f64)], ctx: &Context) {
        for node in &mut self.nodes {
            if let Op::State(program) = &node.op {
                let (lo, hi) = program.range(ranges, ctx);
                node.unknown = [lo, hi];
            }
        }
    }

    /// Indices past the end of a trace of `m` samples through which node
    /// `id`'s bounds vary; from `m + ext(id) - 1` on they are constant.
    pub fn ext(&self, id: NodeId) -> usize {
        self.nodes[id].ext
    }

    /// One bound (`side` 0: lower, 1: upper) of node `id` at index `t` after
    /// the last interval evaluation: final values are exact; an index past
    /// the kept bounds has the last kept (constant) bounds.
    #[inline]
    pub fn bound(&self, id: NodeId, side: usize, t: usize) -> f64 {
        bound_of(&self.nodes[id], t)[side]
    }

    /// Both bounds `[lower, upper]` of node `id` at `t` (see [`bound`](Self::bound)).
    #[inline]
    pub fn bounds(&self, id: NodeId, t: usize) -> [f64; 2] {
        bound_of(&self.nodes[id], t)
    }

    /// The upper bound of a state node at an unknown sample.
    pub fn unknown_upper(&self, id: NodeId) -> f64 {
        self.nodes[id].unknown[HI]
    }

    /// Whether node `id` is a state formula.
    pub fn is_state(&self, id: NodeId) -> bool {
        matches!(self.nodes[id].op, Op::State(_))
    }

    /// Interval evaluation of every node on the committed prefix extended by
    /// each candidate sequence (as [`evaluate_each`](Self::evaluate_each)),
    /// followed by an unknown continuation; calls `each(a, graph)` after
    /// candidate `a`, when [`bounds`](Self::bounds) holds its intervals.
    ///
    /// `needs[id]` says which bounds of node `id` are read (see
    /// [`bound_needs`](Self::bound_needs)): a node nobody reads is skipped,
    /// and a window kernel runs only for the sides read; the other sides are
    /// left stale and must not be read.
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate_bounds_each(
        &mut self,
        committed: usize,
        candidates: &[f64],
        horizon: usize,
        dim: usize,
        ctx: &Context,
        needs: &[[bool; 2]],
        each: impl FnMut(usize, &Graph),
    ) -> Result<()> {
        let m = committed + horizon;
        for node in &mut self.nodes {
            let more = (m + node.ext).saturating_sub(node.n_final).saturating_sub(node.bounds.len());
            crate::error::try_reserve(&mut node.bounds, more, "evaluating the trace's bounds")?;
        }
        self.for_each_candidate(
            candidates,
            horizon,
            dim,
            ctx,
            |g, id, own, windows| {
                if needs[id] != [false, false] {
                    g.bound_node(id, m, own, windows, needs[id]);
                }
            },
            each,
        )?;
        let count = candidates.len().checked_div(horizon * dim).unwrap_or(1);
        crate::work::add(count * self.nodes.iter().map(|n| n.bounds.len()).sum::<usize>());
        Ok(())
    }

    /// Which bounds of every node the bounds `roots` (node, [lower, upper])
    /// read: a child needs the bounds its parent needs, flipped under
    /// negation (and both under `iff`), so a one-sided question (the
    /// shield's upper bound) runs each window kernel for one side only.
    pub fn bound_needs(&self, roots: &[(NodeId, [bool; 2])]) -> Vec<[bool; 2]> {
        let mut need = vec![[false; 2]; self.nodes.len()];
        for &(id, sides) in roots {
            need[id][0] |= sides[0];
            need[id][1] |= sides[1];
        }
        for id in (0..self.nodes.len()).rev() {
            let [l, u] = need[id];
            if !(l || u) {
                continue;
            }
            let both = [l || u, l || u];
            let mut give = |c: usize, s: [bool; 2]| {
                need[c][0] |= s[0];
                need[c][1] |= s[1];
            };
            match &self.nodes[id].op {
                Op::State(_) => {}
                Op::Not(c) => give(*c, [u, l]),
                Op::Implies(p, q) => {
                    give(*p, [u, l]);
                    give(*q, [l, u]);
                }
                Op::Iff(p, q) => {
                    give(*p, both);
                    give(*q, both);
                }
                Op::And(cs) | Op::Or(cs) => cs.iter().for_each(|c| give(*c, [l, u])),
                Op::Next(c) | Op::Delay { child: c, .. } | Op::Future { child: c, .. } | Op::PastWindow { child: c, .. } | Op::PastRunning { child: c, .. } => {
                    give(*c, [l, u])
                }
                Op::Until { p, q, .. } | Op::SinceWindow { p, q, .. } | Op::SinceRunning { p, q } => {
                    give(*p, [l, u]);
                    give(*q, [l, u]);
                }
            }
        }
        need
    }

    /// Whether node `id`'s value at a sample after the trace end can be
    /// `+inf` whatever came before (every bound of it is unbounded above
    /// there): true of a state formula whose range is unbounded above, and
    /// of a past-time formula whose value at an unknown sample can be its
    /// current state part's `+inf`, checked structurally.
    pub fn unknown_upper_unbounded(&self, id: NodeId) -> bool {
        let state_hi = |c: usize| matches!(self.nodes[c].op, Op::State(_)) && self.nodes[c].unknown[HI] == f64::INFINITY;
        let state_lo = |c: usize| matches!(self.nodes[c].op, Op::State(_)) && self.nodes[c].unknown[LO] == f64::NEG_INFINITY;
        match &self.nodes[id].op {
            Op::State(_) => state_hi(id),
            Op::Or(cs) => cs.iter().any(|c| self.unknown_upper_unbounded(*c)),
            Op::And(cs) => cs.iter().all(|c| self.unknown_upper_unbounded(*c)),
            Op::Not(c) => state_lo(*c),
            Op::Implies(p, q) => self.unknown_upper_unbounded(*q) || state_lo(*p),
            _ => false,
        }
    }

    /// Recomputes node `id`'s bounds over `n_final .. m + ext` for a trace
    /// of `m` known samples (`state`: a state node's values on the candidate).
    fn bound_node(&mut self, id: NodeId, m: usize, state: &[f64], [a, b, out]: &mut [Vec<f64>; 3], sides: [bool; 2]) {
        let (before, rest) = self.nodes.split_at_mut(id);
        let node = &mut rest[0];
        let lo = node.n_final;
        let end = m + node.ext;
        let mut bounds = std::mem::take(&mut node.bounds);
        bounds.clear();
        let v = |c: usize, t: usize| bound_of(&before[c], t);
        match &node.op {
            Op::State(_) => {
                bounds.extend(state.iter().map(|&x| [x, x]));
                bounds.push(node.unknown);
            }
            Op::Not(c) => bounds.extend((lo..end).map(|t| {
                let [l, u] = v(*c, t);
                [-u, -l]
            })),
            Op::And(cs) => bounds.extend((lo..end).map(|t| {
                cs.iter().fold([f64::INFINITY; 2], |[l, u], c| {
                    let [cl, cu] = v(*c, t);
                    [l.min(cl), u.min(cu)]
                })
            })),
            Op::Or(cs) => bounds.extend((lo..end).map(|t| {
                cs.iter().fold([f64::NEG_INFINITY; 2], |[l, u], c| {
                    let [cl, cu] = v(*c, t);
                    [l.max(cl), u.max(cu)]
                })
            })),
            Op::Implies(p, q) => bounds.extend((lo..end).map(|t| {
                let ([pl, pu], [ql, qu]) = (v(*p, t), v(*q, t));
                [(-pu).max(ql), (-pl).max(qu)]
            })),
            Op::Iff(p, q) => bounds.extend((lo..end).map(|t| {
                // iff(p, q) = min(max(-p, q), max(-q, p)), bounded term by term
                let ([pl, pu], [ql, qu]) = (v(*p, t), v(*q, t));
                [(-pu).max(ql).min((-qu).max(pl)), (-pl).max(qu).min((-ql).max(pu))]
            })),
            Op::Next(c) => bounds.extend((lo..end).map(|t| v(*c, t + 1))),
            Op::Delay { k, fill, child } => bounds.extend((lo..end).map(|t| if t >= *k { v(*child, t - k) } else { [*fill; 2] })),
            Op::Future { agg, lo: a_lo, hi, child } if before[*child].horizon == Some(0) && before[*child].ext == 1 => {
                // The child's bounds are its values up to the trace end and one
                // constant pair after it (a state or past-time formula): a
                // window's bounds are the aggregate of the known part of it
                // (the clipped point value, one kernel for both sides) with
                // that pair if the window reaches past the end.
                let c = &before[*child];
                let side = if sides[HI] { HI } else { LO };
                gather_bounds(c, side, lo, m, a);
                kernels::future_window(a, *a_lo, *hi, *agg, out);
                let [cl, cu] = bound_of(c, m);
                let hi = hi.map_or(usize::MAX, clamp_steps);
                bounds.extend((lo..end).map(|t| {
                    let known = if t < m { out[t - lo] } else { agg.identity() };
                    if t.saturating_add(hi) >= m {
                        [agg.combine(known, cl), agg.combine(known, cu)]
                    } else {
                        [known; 2]
                    }
                }));
            }
            Op::Future { agg, lo: a_lo, hi, child } => {
                // far enough that every output window reaches the child's constant part
                let reach = end.saturating_add(clamp_steps(*a_lo)).max(m + before[*child].ext);
                bounds.resize(end - lo, [STALE; 2]);
                for side in [LO, HI].into_iter().filter(|&s| sides[s]) {
                    gather_bounds(&before[*child], side, lo, reach, a);
                    kernels::future_window(a, *a_lo, *hi, *agg, out);
                    scatter(&out[..end - lo], side, &mut bounds);
                }
            }
            Op::PastWindow { agg, lo: a_lo, hi, child } => {
                let start = lo.saturating_sub(clamp_steps(*hi));
                bounds.resize(end - lo, [STALE; 2]);
                for side in [LO, HI].into_iter().filter(|&s| sides[s]) {
                    gather_bounds(&before[*child], side, start, end, a);
                    kernels::past_window(a, *a_lo, Some(*hi), *agg, out);
                    scatter(&out[lo - start..], side, &mut bounds);
                }
            }
            Op::PastRunning { agg, lo: delay, child } => {
                let first = if lo > 0 { value_of(node, lo - 1) } else { agg.identity() };
                let mut prev = [first; 2];
                for t in lo..end {
                    prev = if t >= *delay {
                        let [cl, cu] = v(*child, t - delay);
                        [agg.combine(prev[LO], cl), agg.combine(prev[HI], cu)]
                    } else {
                        [agg.identity(); 2]
                    };
                    bounds.push(prev);
                }
            }
            Op::Until { lo: u_lo, hi, p, q } => {
                let reach = end.saturating_add(clamp_steps(*u_lo)).max(m + before[*p].ext).max(m + before[*q].ext);
                bounds.resize(end - lo, [STALE; 2]);
                for side in [LO, HI].into_iter().filter(|&s| sides[s]) {
                    gather_bounds(&before[*p], side, lo, reach, a);
                    gather_bounds(&before[*q], side, lo, reach, b);
                    kernels::until(a, b, *u_lo, *hi, out);
                    scatter(&out[..end - lo], side, &mut bounds);
                }
            }
            Op::SinceWindow { lo: s_lo, hi, p, q } => {
                let start = lo.saturating_sub(clamp_steps(*hi));
                bounds.resize(end - lo, [STALE; 2]);
                for side in [LO, HI].into_iter().filter(|&s| sides[s]) {
                    gather_bounds(&before[*p], side, start, end, a);
                    gather_bounds(&before[*q], side, start, end, b);
                    kernels::since(a, b, *s_lo, Some(*hi), out);
                    scatter(&out[lo - start..], side, &mut bounds);
                }
            }
            Op::SinceRunning { p, q } => {
                let first = if lo > 0 { value_of(node, lo - 1) } else { f64::NEG_INFINITY };
                let mut prev = [first; 2];
                for t in lo..end {
                    let ([pl, pu], [ql, qu]) = (v(*p, t), v(*q, t));
                    prev = [ql.max(pl.min(prev[LO])), qu.max(pu.min(prev[HI]))];
                    bounds.push(prev);
                }
            }
        }
        node.bounds = bounds;
    }
}

/// Both bounds of `node` at `t`: final values are exact, past the kept
/// bounds the last ones (constant from there on).
#[inline]
fn bound_of(node: &Node, t: usize) -> [f64; 2] {
    if t < node.n_final {
        let v = node.hist[t - node.hist_start];
        return [v, v];
    }
    let b = &node.bounds;
    b[(t - node.n_final).min(b.len() - 1)]
}

fn gather_bounds(node: &Node, side: usize, start: usize, end: usize, into: &mut Vec<f64>) {
    into.clear();
    into.extend((start..end).map(|t| bound_of(node, t)[side]));
}

fn scatter(values: &[f64], side: usize, into: &mut [[f64; 2]]) {
    for (pair, &v) in into.iter_mut().zip(values) {
        pair[side] = v;
    }
}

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

// Interval evaluation (docs/design/intervals.md) lives in its own file.
mod bounds;

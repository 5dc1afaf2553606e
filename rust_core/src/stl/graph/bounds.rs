//! Robust satisfaction intervals (docs/design/intervals.md): the bounds of
//! each node's value over every continuation of the trace, where every
//! sample after the trace end is unknown and each state formula's value at an
//! unknown sample ranges independently over its range (its values over the
//! declared variable ranges: unbounded unless the spec declares ranges or the
//! formula is bounded by itself, like a constant or `in(R)`). Bounds
//! propagate through the operators, which are monotone in each argument
//! (negation and implication flip the bounds; `iff` is bounded by interval
//! arithmetic on its min/max form). Values before `n_final` are final, so
//! they are their own bounds: only the provisional tail is recomputed, plus
//! `ext` indices past the end, after which every bound is constant (all its
//! inputs are unknown), so the last kept index stands for all later ones.
//! Both bounds of an index are computed together (`[lower, upper]` pairs):
//! one pass over the operators serves both, which is what keeps the
//! two-sided interval within twice the point peek.

use super::*;

/// Lower or upper bound.
const LO: usize = 0;
const HI: usize = 1;

/// A value whose bounds are not asked for (a window side nobody reads).
const STALE: f64 = f64::NAN;

impl Graph {
    /// Indices past the trace end a node keeps so that its last one is
    /// constant from there on (see the section comment).
    pub(super) fn ext_of(&self, op: &Op) -> usize {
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

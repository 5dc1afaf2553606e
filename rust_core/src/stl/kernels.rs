//! Streaming window algorithms over one robustness signal, each linear in the
//! signal's length and independent of the window's width.
//!
//! Every kernel reads its input slices as a whole finite trace (index 0 is the
//! trace's start, the last index its end) and writes one value per index.
//! Windows are clipped at both ends; a window left empty gives the identity of
//! its aggregate (+inf for min, -inf for max), as in rtamt.
//! Only `min`, `max` and negation touch the values, so the results are the
//! very floats of the inputs, whatever the order of evaluation.

use std::collections::VecDeque;

/// The aggregate of a window: `Min` for G/H, `Max` for F/O.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agg {
    Min,
    Max,
}

impl Agg {
    #[inline]
    pub fn identity(self) -> f64 {
        match self {
            Agg::Min => f64::INFINITY,
            Agg::Max => f64::NEG_INFINITY,
        }
    }

    #[inline]
    pub fn combine(self, a: f64, b: f64) -> f64 {
        match self {
            Agg::Min => a.min(b),
            Agg::Max => a.max(b),
        }
    }

    /// `a` is at least as good as `b` for this aggregate (so `b` can never
    /// be the answer of a window that also holds `a` and outlives `b`).
    #[inline]
    fn dominates(self, a: f64, b: f64) -> bool {
        match self {
            Agg::Min => a <= b,
            Agg::Max => a >= b,
        }
    }
}

/// Sliding-window aggregate (Lemire's monotone deque) over windows that move
/// by one index per output.
struct Window {
    agg: Agg,
    deque: VecDeque<(usize, f64)>,
}

impl Window {
    fn new(agg: Agg) -> Self {
        Window { agg, deque: VecDeque::new() }
    }

    fn push(&mut self, index: usize, value: f64) {
        while let Some(&(_, back)) = self.deque.back() {
            if self.agg.dominates(value, back) {
                self.deque.pop_back();
            } else {
                break;
            }
        }
        self.deque.push_back((index, value));
    }

    /// Drops the entries for which `expired(index)` holds, oldest first.
    fn expire(&mut self, expired: impl Fn(usize) -> bool) {
        while let Some(&(i, _)) = self.deque.front() {
            if expired(i) {
                self.deque.pop_front();
            } else {
                break;
            }
        }
    }

    fn value(&self) -> f64 {
        self.deque.front().map_or(self.agg.identity(), |&(_, v)| v)
    }

    /// Caps every entry of a `Max` window by `cap` (`v = min(v, cap)`) in
    /// amortised O(1): the entries at or above the cap collapse into the
    /// longest-lived of them. Bounded until and since are built on it.
    fn cap(&mut self, cap: f64) {
        debug_assert_eq!(self.agg, Agg::Max);
        let mut survivor = None;
        while let Some(&(i, v)) = self.deque.front() {
            if v >= cap {
                survivor = Some(i);
                self.deque.pop_front();
            } else {
                break;
            }
        }
        if let Some(i) = survivor {
            self.deque.push_front((i, cap));
        }
    }
}

/// `out[t] = agg c[t+lo ..= min(t+hi, n-1)]` (future operators G, F).
pub fn future_window(c: &[f64], lo: u64, hi: Option<u64>, agg: Agg, out: &mut Vec<f64>) {
    let n = c.len();
    out.clear();
    out.resize(n, agg.identity());
    if n == 0 {
        return;
    }
    let lo = lo.min(n as u64) as usize;
    match hi {
        None => {
            // Suffix aggregate shifted by lo.
            let mut acc = agg.identity();
            for s in (0..n).rev() {
                acc = agg.combine(acc, c[s]);
                if s >= lo {
                    out[s - lo] = acc;
                }
            }
        }
        Some(hi) => {
            let width = (hi as usize).saturating_sub(lo).min(n) + 1;
            // out[s] = agg c[s ..= min(s + width - 1, n - 1)], then shifted by lo
            blocked_windows(c, width, agg, out);
            out.copy_within(lo.., 0);
            out[n - lo..].fill(agg.identity());
        }
    }
}

/// `out[s] = agg c[s ..= min(s + width - 1, n - 1)]` for every s, by van
/// Herk and Gil-Werman's blocks: cut the signal into blocks of `width`;
/// a window is the suffix of the block it starts in and the prefix of the
/// next up to its end, so one backward pass (suffixes, into `out`) and one
/// forward pass (running prefixes) give every window with two combines an
/// index, no queue and no allocation. The streaming deque (`Window`) stays
/// for until and since, whose windows are capped as they slide.
fn blocked_windows(c: &[f64], width: usize, agg: Agg, out: &mut [f64]) {
    match agg {
        Agg::Min => blocked(c, width, f64::INFINITY, f64::min, out),
        Agg::Max => blocked(c, width, f64::NEG_INFINITY, f64::max, out),
    }
}

#[inline(always)]
fn blocked(c: &[f64], width: usize, identity: f64, combine: impl Fn(f64, f64) -> f64, out: &mut [f64]) {
    let n = c.len();
    debug_assert!(width >= 1 && out.len() == n);
    // the suffix of each block, from s to the block's end (or the signal's)
    for (cb, ob) in c.chunks(width).zip(out.chunks_mut(width)) {
        let mut acc = identity;
        for (o, &v) in ob.iter_mut().zip(cb).rev() {
            acc = combine(acc, v);
            *o = acc;
        }
    }
    // a window starting at offset i > 0 of block k - 1 (a full block) ends
    // at offset i - 1 of block k, or at the signal's end if that comes first
    for k in 1..n.div_ceil(width) {
        let block = &c[k * width..n.min((k + 1) * width)];
        let starts = &mut out[(k - 1) * width..k * width];
        let mut prefix = identity;
        for (i, o) in starts.iter_mut().enumerate().skip(1) {
            if let Some(&v) = block.get(i - 1) {
                prefix = combine(prefix, v);
            }
            *o = combine(*o, prefix);
        }
    }
}

/// `out[t] = agg c[max(t-hi, 0) ..= t-lo]` (past operators H, O).
pub fn past_window(c: &[f64], lo: u64, hi: Option<u64>, agg: Agg, out: &mut Vec<f64>) {
    let n = c.len();
    out.clear();
    out.resize(n, agg.identity());
    let lo = lo.min(n as u64) as usize;
    match hi {
        None => {
            let mut acc = agg.identity();
            for e in 0..n {
                acc = agg.combine(acc, c[e]);
                if e + lo < n {
                    out[e + lo] = acc;
                }
            }
        }
        Some(hi) => {
            let width = (hi as usize).saturating_sub(lo).min(n) + 1;
            let mut window = Window::new(agg);
            // Window ends e = t - lo slide from 0 up to n-1.
            for e in 0..n {
                window.push(e, c[e]);
                window.expire(|i| i + width <= e);
                if e + lo < n {
                    out[e + lo] = window.value();
                }
            }
        }
    }
}

/// `p U[lo,hi] q`: `out[t] = max over t' in [t+lo, min(t+hi, n-1)] of
/// min(q[t'], min p[t .. t'))`, -inf when the window is empty.
///
/// With `lo > 0` the value is `min(G[0,lo-1] p, (p U[0,hi-lo] q) shifted by
/// lo)`, since every t' of the window sees p on `[t, t+lo)`.
pub fn until(p: &[f64], q: &[f64], lo: u64, hi: Option<u64>, out: &mut Vec<f64>) {
    let n = p.len();
    debug_assert_eq!(n, q.len());
    out.clear();
    out.resize(n, f64::NEG_INFINITY);
    if n == 0 {
        return;
    }
    // u[s] = p U[0, hi-lo] q at s.
    let mut u = vec![f64::NEG_INFINITY; n];
    match hi.map(|h| h - lo) {
        None => {
            let mut next = f64::NEG_INFINITY;
            for s in (0..n).rev() {
                next = q[s].max(p[s].min(next));
                u[s] = next;
            }
        }
        Some(width) => {
            let width = width.min(n as u64) as usize;
            let mut window = Window::new(Agg::Max);
            for s in (0..n).rev() {
                window.cap(p[s]);
                window.push(s, q[s]);
                window.expire(|i| i > s + width);
                u[s] = window.value();
            }
        }
    }
    if lo == 0 {
        out.copy_from_slice(&u);
        return;
    }
    let lo = lo.min(n as u64) as usize;
    let mut prefix_p = Vec::new();
    future_window(p, 0, Some(lo as u64 - 1), Agg::Min, &mut prefix_p);
    for t in 0..n.saturating_sub(lo) {
        out[t] = prefix_p[t].min(u[t + lo]);
    }
}

/// `p S[lo,hi] q`: `out[t] = max over t' in [max(t-hi, 0), t-lo] of
/// min(q[t'], min p(t', t])`, -inf when the window is empty (the mirror of
/// `until`).
pub fn since(p: &[f64], q: &[f64], lo: u64, hi: Option<u64>, out: &mut Vec<f64>) {
    let n = p.len();
    debug_assert_eq!(n, q.len());
    out.clear();
    out.resize(n, f64::NEG_INFINITY);
    if n == 0 {
        return;
    }
    let mut s0 = vec![f64::NEG_INFINITY; n];
    match hi.map(|h| h - lo) {
        None => {
            let mut prev = f64::NEG_INFINITY;
            for s in 0..n {
                prev = q[s].max(p[s].min(prev));
                s0[s] = prev;
            }
        }
        Some(width) => {
            let width = width.min(n as u64) as usize;
            let mut window = Window::new(Agg::Max);
            for s in 0..n {
                window.cap(p[s]);
                window.push(s, q[s]);
                window.expire(|i| i + width < s);
                s0[s] = window.value();
            }
        }
    }
    if lo == 0 {
        out.copy_from_slice(&s0);
        return;
    }
    let lo = lo.min(n as u64) as usize;
    let mut recent_p = Vec::new();
    past_window(p, 0, Some(lo as u64 - 1), Agg::Min, &mut recent_p);
    for t in lo..n {
        out[t] = recent_p[t].min(s0[t - lo]);
    }
}

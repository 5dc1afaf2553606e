//! Robustness of state formulas (no temporal operator): one number per
//! sample, for a batch of samples at a time. These are the leaves every
//! temporal evaluation stands on.
//! A comparison whose value is NaN (e.g. `0/0`, `inf - inf`) is an error:
//! min and max would silently drop it and let it decide.

use super::ast::{BinOp, CmpOp, Expr, Formula};
use crate::error::{Error, Result};
use crate::geometry::Regions;

/// What a state formula needs besides the sample: the regions and where the
/// planar position sits in the state vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Context {
    pub regions: Regions,
    /// Indices of the `x` and `y` variables, when the state has both.
    pub position: Option<(usize, usize)>,
}

/// `p <-> q` as `(p -> q) and (q -> p)`: `min(max(-p, q), max(-q, p))`.
/// rtamt uses `-|p - q|` instead, which is never positive and is NaN for equal
/// infinities; see the spec-language docs.
#[inline]
pub fn iff(p: f64, q: f64) -> f64 {
    (-p).max(q).min((-q).max(p))
}

/// Samples one pass of a [`StateProgram`] evaluates together: each
/// instruction is dispatched once for all of them, so scoring the candidate
/// next states of a peek costs one interpretation, not one per candidate.
pub const LANES: usize = 8;

/// One value per lane.
pub type Lanes = [f64; LANES];

/// A state formula compiled to postfix code over a stack of [`Lanes`]: the
/// hot path of every peek, so it avoids recursion, folds `and`/`or` chains
/// into one n-ary step and runs up to [`LANES`] samples per dispatch. Every
/// lane computes exactly the scalar operations of the formula, in the same
/// order, so batching never changes a bit of the result.
#[derive(Debug, Clone, PartialEq)]
pub struct StateProgram {
    code: Vec<Instr>,
    depth: usize,
    uses_position: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Instr {
    Const(f64),
    Var(usize),
    Neg,
    Abs,
    Add,
    Sub,
    Mul,
    Div,
    Dist(usize),
    In(usize),
    /// `not in(R)`, fused: the paper's avoid spec is a conjunction of these.
    NotIn(usize),
    /// `left - right`, refusing NaN.
    Greater,
    /// `right - left`, refusing NaN.
    Less,
    Min(usize),
    Max(usize),
    Implies,
    Iff,
}

impl StateProgram {
    pub fn compile(f: &Formula) -> StateProgram {
        let mut code = Vec::new();
        emit_formula(f, &mut code);
        // Stack depth needed, by simulation.
        let (mut depth, mut max) = (0usize, 0usize);
        for i in &code {
            let (pops, pushes) = match i {
                Instr::Const(_) | Instr::Var(_) | Instr::Dist(_) | Instr::In(_) | Instr::NotIn(_) => (0, 1),
                Instr::Neg | Instr::Abs => (1, 1),
                Instr::Min(k) | Instr::Max(k) => (*k, 1),
                _ => (2, 1),
            };
            depth = depth - pops + pushes;
            max = max.max(depth);
        }
        let uses_position = code.iter().any(|i| matches!(i, Instr::Dist(_) | Instr::In(_) | Instr::NotIn(_)));
        StateProgram { code, depth: max, uses_position }
    }

    /// Robustness at each sample of `samples` (row-major, `dim` values a
    /// sample), appended to `out`. `stack` is scratch, grown as needed.
    pub fn eval_batch(
        &self,
        samples: &[f64],
        dim: usize,
        ctx: &Context,
        out: &mut Vec<f64>,
        stack: &mut Vec<Lanes>,
    ) -> Result<()> {
        if stack.len() < self.depth {
            stack.resize(self.depth, [0.0; LANES]);
        }
        for chunk in samples.chunks(LANES * dim) {
            let n = chunk.len() / dim;
            let (mut xs, mut ys) = ([0.0; LANES], [0.0; LANES]);
            if self.uses_position {
                // Checked when the spec was built: specs with regions have a position.
                let (ix, iy) = ctx.position.expect("spec with regions has x and y");
                for (k, sample) in chunk.chunks_exact(dim).enumerate() {
                    (xs[k], ys[k]) = (sample[ix], sample[iy]);
                }
            }
            self.run(chunk, n, dim, (&xs[..n], &ys[..n]), ctx, stack)?;
            out.extend_from_slice(&stack[0][..n]);
        }
        Ok(())
    }

    /// One pass over `n <= LANES` samples; the result is in `stack[0][..n]`.
    #[inline]
    fn run(
        &self,
        chunk: &[f64],
        n: usize,
        dim: usize,
        (xs, ys): (&[f64], &[f64]),
        ctx: &Context,
        stack: &mut [Lanes],
    ) -> Result<()> {
        // `sp` is the number of occupied stack slots; leaves write slot `sp`.
        let mut sp = 0usize;
        for instr in &self.code {
            match *instr {
                Instr::Const(_) | Instr::Var(_) | Instr::In(_) | Instr::NotIn(_) | Instr::Dist(_) => {
                    let top = &mut stack[sp][..n];
                    match *instr {
                        Instr::Const(c) => top.fill(c),
                        Instr::Var(i) => top.iter_mut().zip(chunk.chunks_exact(dim)).for_each(|(v, s)| *v = s[i]),
                        Instr::In(r) => ctx.regions.region(r).signed_distances_with(xs, ys, top, |d| d),
                        Instr::NotIn(r) => ctx.regions.region(r).signed_distances_with(xs, ys, top, |d| -d),
                        Instr::Dist(r) => ctx.regions.region(r).signed_distances_with(xs, ys, top, |d| (-d).max(0.0)),
                        _ => unreachable!("leaves only"),
                    }
                    sp += 1;
                }
                Instr::Neg => stack[sp - 1][..n].iter_mut().for_each(|v| *v = -*v),
                Instr::Abs => stack[sp - 1][..n].iter_mut().for_each(|v| *v = v.abs()),
                Instr::Min(k) | Instr::Max(k) => {
                    let is_min = matches!(instr, Instr::Min(_));
                    let mut acc = [if is_min { f64::INFINITY } else { f64::NEG_INFINITY }; LANES];
                    for part in &stack[sp - k..sp] {
                        for (a, &v) in acc[..n].iter_mut().zip(&part[..n]) {
                            *a = if is_min { a.min(v) } else { a.max(v) };
                        }
                    }
                    sp -= k;
                    stack[sp] = acc;
                    sp += 1;
                }
                binary => {
                    sp -= 1;
                    let right = stack[sp];
                    let left = &mut stack[sp - 1][..n];
                    let pairs = left.iter_mut().zip(&right[..n]);
                    match binary {
                        Instr::Add => pairs.for_each(|(l, r)| *l += r),
                        Instr::Sub => pairs.for_each(|(l, r)| *l -= r),
                        Instr::Mul => pairs.for_each(|(l, r)| *l *= r),
                        Instr::Div => pairs.for_each(|(l, r)| *l /= r),
                        Instr::Greater | Instr::Less => {
                            let greater = binary == Instr::Greater;
                            for (l, &r) in pairs {
                                let v = if greater { *l - r } else { r - *l };
                                if v.is_nan() {
                                    return Err(Error::NonFinite(format!(
                                        "a comparison evaluated to NaN (its sides were {l} and {r}); check divisions by zero and infinite terms in the spec"
                                    )));
                                }
                                *l = v;
                            }
                        }
                        Instr::Implies => pairs.for_each(|(l, &r)| *l = (-*l).max(r)),
                        Instr::Iff => pairs.for_each(|(l, &r)| *l = iff(*l, r)),
                        _ => unreachable!("all unary and leaf instructions are matched above"),
                    }
                }
            }
        }
        Ok(())
    }
}

impl StateProgram {
    /// Bounds `(lo, hi)` of the formula's robustness over every sample whose
    /// variable `i` lies in `ranges[i]` (sides may be infinite), by interval
    /// arithmetic on the same code (docs/design/intervals.md, declared
    /// ranges). Each operation is monotone in each argument (or, for `*`,
    /// `/`, `abs`, has its extremes at the arguments' ends), and rounding is
    /// monotone, so the bounds contain every value `eval_batch` can give; they
    /// are the exact range when each variable occurs once and regions are
    /// boxes or circles. A result that would be NaN (`inf - inf`) widens
    /// to the whole line.
    pub fn range(&self, ranges: &[(f64, f64)], ctx: &Context) -> (f64, f64) {
        let whole = (f64::NEG_INFINITY, f64::INFINITY);
        let fix = |(lo, hi): (f64, f64)| (if lo.is_nan() { f64::NEG_INFINITY } else { lo }, if hi.is_nan() { f64::INFINITY } else { hi });
        let position = ctx.position.map(|(ix, iy)| (ranges[ix], ranges[iy])).unwrap_or((whole, whole));
        let region = |r: usize| ctx.regions.region(r).signed_distance_range(position.0, position.1);
        // products and quotients of the ends, with 0 * inf = 0: a finite sample times 0 is 0
        let times = |a: f64, b: f64| if a == 0.0 || b == 0.0 { 0.0 } else { a * b };
        let extremes = |v: [f64; 4]| {
            if v.iter().any(|x| x.is_nan()) {
                whole
            } else {
                (v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            }
        };
        let mut stack: Vec<(f64, f64)> = Vec::with_capacity(self.depth);
        for instr in &self.code {
            let value = match *instr {
                Instr::Const(c) => (c, c),
                Instr::Var(i) => ranges[i],
                Instr::In(r) => region(r),
                Instr::NotIn(r) => {
                    let (lo, hi) = region(r);
                    (-hi, -lo)
                }
                Instr::Dist(r) => {
                    let (lo, hi) = region(r);
                    ((-hi).max(0.0), (-lo).max(0.0))
                }
                Instr::Neg => {
                    let (lo, hi) = stack.pop().expect("compiled code is balanced");
                    (-hi, -lo)
                }
                Instr::Abs => {
                    let (lo, hi) = stack.pop().expect("compiled code is balanced");
                    if lo >= 0.0 {
                        (lo, hi)
                    } else if hi <= 0.0 {
                        (-hi, -lo)
                    } else {
                        (0.0, hi.max(-lo))
                    }
                }
                Instr::Min(k) | Instr::Max(k) => {
                    let parts = stack.split_off(stack.len() - k);
                    let pick = |f: fn(f64, f64) -> f64, init: f64| {
                        (parts.iter().fold(init, |a, p| f(a, p.0)), parts.iter().fold(init, |a, p| f(a, p.1)))
                    };
                    if matches!(instr, Instr::Min(_)) {
                        pick(f64::min, f64::INFINITY)
                    } else {
                        pick(f64::max, f64::NEG_INFINITY)
                    }
                }
                binary => {
                    let (r0, r1) = stack.pop().expect("compiled code is balanced");
                    let (l0, l1) = stack.pop().expect("compiled code is balanced");
                    match binary {
                        Instr::Add => (l0 + r0, l1 + r1),
                        Instr::Sub => (l0 - r1, l1 - r0),
                        Instr::Greater => (l0 - r1, l1 - r0),
                        Instr::Less => (r0 - l1, r1 - l0),
                        Instr::Mul => extremes([times(l0, r0), times(l0, r1), times(l1, r0), times(l1, r1)]),
                        Instr::Div if r0 > 0.0 || r1 < 0.0 => extremes([l0 / r0, l0 / r1, l1 / r0, l1 / r1]),
                        // a divisor that may be 0 makes the quotient unbounded (or NaN, which the point evaluation refuses)
                        Instr::Div => whole,
                        // max(-p, q) and min(max(-p, q), max(-q, p)), bounded term by term
                        Instr::Implies => ((-l1).max(r0), (-l0).max(r1)),
                        Instr::Iff => ((-l1).max(r0).min((-r1).max(l0)), (-l0).max(r1).min((-r0).max(l1))),
                        _ => unreachable!("all unary and leaf instructions are matched above"),
                    }
                }
            };
            stack.push(fix(value));
        }
        stack.pop().expect("a compiled formula leaves one value")
    }
}

fn emit_expr(e: &Expr, code: &mut Vec<Instr>) {
    match e {
        Expr::Const(c) => code.push(Instr::Const(*c)),
        Expr::Var(i) => code.push(Instr::Var(*i)),
        Expr::Dist(r) => code.push(Instr::Dist(*r)),
        Expr::Neg(a) => {
            emit_expr(a, code);
            code.push(Instr::Neg);
        }
        Expr::Abs(a) => {
            emit_expr(a, code);
            code.push(Instr::Abs);
        }
        Expr::Bin(op, a, b) => {
            emit_expr(a, code);
            emit_expr(b, code);
            code.push(match op {
                BinOp::Add => Instr::Add,
                BinOp::Sub => Instr::Sub,
                BinOp::Mul => Instr::Mul,
                BinOp::Div => Instr::Div,
            });
        }
    }
}

fn emit_formula(f: &Formula, code: &mut Vec<Instr>) {
    match f {
        Formula::True => code.push(Instr::Const(f64::INFINITY)),
        Formula::False => code.push(Instr::Const(f64::NEG_INFINITY)),
        Formula::Cmp(op, l, r) => {
            emit_expr(l, code);
            emit_expr(r, code);
            code.push(match op {
                CmpOp::Gt | CmpOp::Ge => Instr::Greater,
                CmpOp::Lt | CmpOp::Le => Instr::Less,
            });
        }
        Formula::In(r) => code.push(Instr::In(*r)),
        Formula::Not(p) => match **p {
            Formula::In(r) => code.push(Instr::NotIn(r)),
            _ => {
                emit_formula(p, code);
                code.push(Instr::Neg);
            }
        },
        Formula::And(..) | Formula::Or(..) => {
            let is_and = matches!(f, Formula::And(..));
            let mut count = 0;
            emit_chain(f, is_and, code, &mut count);
            code.push(if is_and { Instr::Min(count) } else { Instr::Max(count) });
        }
        Formula::Implies(p, q) => {
            emit_formula(p, code);
            emit_formula(q, code);
            code.push(Instr::Implies);
        }
        Formula::Iff(p, q) => {
            emit_formula(p, code);
            emit_formula(q, code);
            code.push(Instr::Iff);
        }
        _ => unreachable!("only state formulas are compiled"),
    }
}

fn emit_chain(f: &Formula, is_and: bool, code: &mut Vec<Instr>, count: &mut usize) {
    match f {
        Formula::And(p, q) if is_and => {
            emit_chain(p, is_and, code, count);
            emit_chain(q, is_and, code, count);
        }
        Formula::Or(p, q) if !is_and => {
            emit_chain(p, is_and, code, count);
            emit_chain(q, is_and, code, count);
        }
        other => {
            emit_formula(other, code);
            *count += 1;
        }
    }
}

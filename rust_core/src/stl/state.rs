//! Robustness of state formulas (no temporal operator): one number per
//! sample, for a batch of samples at a time. These are the leaves every
//! temporal evaluation stands on.
//! A comparison whose value is NaN (e.g. `0/0`, `inf - inf`) is an error:
//! min and max would silently drop it and let it decide.

use super::ast::{BinOp, CmpOp, Expr, Formula, Func};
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
    /// A one-argument function of the spec language, refusing a domain error.
    Call1(Func),
    /// `min`, `max` or `pow`, refusing a domain error.
    Call2(Func),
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
                Instr::Neg | Instr::Abs | Instr::Call1(_) => (1, 1),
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
                Instr::Call1(f) => {
                    for v in stack[sp - 1][..n].iter_mut() {
                        let value = apply1(f, *v);
                        if value.is_nan() && !v.is_nan() {
                            return Err(domain_error(f, &[*v]));
                        }
                        *v = value;
                    }
                }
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
                        Instr::Call2(f) => {
                            for (l, &r) in pairs {
                                let value = apply2(f, *l, r);
                                if value.is_nan() && !l.is_nan() && !r.is_nan() {
                                    return Err(domain_error(f, &[*l, r]));
                                }
                                *l = value;
                            }
                        }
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
                Instr::Call1(f) => call1_range(f, stack.pop().expect("compiled code is balanced")),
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
                        Instr::Call2(Func::Min) => (l0.min(r0), l1.min(r1)),
                        Instr::Call2(Func::Max) => (l0.max(r0), l1.max(r1)),
                        Instr::Call2(_) => pow_range((l0, l1), (r0, r1)),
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
        Expr::Call(f, args) => {
            args.iter().for_each(|a| emit_expr(a, code));
            code.push(if args.len() == 1 { Instr::Call1(*f) } else { Instr::Call2(*f) });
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

/// `f(x)` for a one-argument function: NaN outside its domain (`run`
/// refuses it there). Each is the platform's libm function, the one Python's
/// `math` module calls, so values agree with rtamt's bit for bit.
fn apply1(f: Func, x: f64) -> f64 {
    match f {
        Func::Sin => x.sin(),
        Func::Cos => x.cos(),
        Func::Tan => x.tan(),
        Func::Sqrt => x.sqrt(),
        Func::Exp => x.exp(),
        Func::Log => x.ln(),
        Func::Min | Func::Max | Func::Pow => unreachable!("two-argument functions are Call2"),
    }
}

/// `f(a, b)` for `min`, `max` and `pow`. A NaN argument gives NaN: IEEE's
/// `min`, `max` and `pow(1, NaN) = 1` would drop it, and a NaN must reach
/// the comparison that refuses it.
fn apply2(f: Func, a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        return f64::NAN;
    }
    match f {
        Func::Min => a.min(b),
        Func::Max => a.max(b),
        Func::Pow => a.powf(b),
        _ => unreachable!("one-argument functions are Call1"),
    }
}

fn domain_error(f: Func, args: &[f64]) -> Error {
    let call = format!("{}({})", f.name(), args.iter().map(|a| a.to_string()).collect::<Vec<_>>().join(", "));
    let why = match f {
        Func::Sqrt => "sqrt needs an argument >= 0",
        Func::Log => "log needs an argument >= 0 (log(0) is -inf)",
        Func::Pow => "a negative base needs a whole exponent",
        _ => "the argument must be finite",
    };
    Error::NonFinite(format!(
        "{call} is undefined: {why}; keep the term inside the function's domain (e.g. sqrt(abs(x)), log(max(x, 1e-9)))"
    ))
}

/// One unit in the last place outward: libm's transcendental functions are
/// faithfully rounded, not guaranteed monotone, so their value at an end of
/// a range may sit one ulp inside a value at an interior point.
fn widened((lo, hi): (f64, f64)) -> (f64, f64) {
    (lo.next_down(), hi.next_up())
}

/// Beyond this magnitude the distance of an argument to the nearest multiple
/// of pi/2 is not worth resolving: the range is the function's whole range.
const TRIG_RESOLVED: f64 = 1e6;
/// How close (in units of pi) a critical point may come to a range's end
/// and still count as inside it: covers the rounding of `x / pi`.
const TRIG_SLACK: f64 = 1e-8;

/// Whether `[lo, hi]` contains (within the slack) a point `offset + k pi`
/// with `k` of the given parity (`None`: any `k`).
fn contains_multiple(lo: f64, hi: f64, offset: f64, parity: Option<i64>) -> bool {
    let pi = std::f64::consts::PI;
    let first = ((lo - offset) / pi - TRIG_SLACK).ceil() as i64;
    let last = ((hi - offset) / pi + TRIG_SLACK).floor() as i64;
    (first..=last).any(|k| parity.is_none_or(|p| k.rem_euclid(2) == p))
}

/// Bounds of `f(x)` over `x` in `[lo, hi]`, for the one-argument functions.
fn call1_range(f: Func, (lo, hi): (f64, f64)) -> (f64, f64) {
    let whole = (f64::NEG_INFINITY, f64::INFINITY);
    match f {
        // a range wholly outside the domain: every sample is refused, nothing to bound
        Func::Sqrt | Func::Log if hi < 0.0 => whole,
        // correctly rounded (IEEE 754), so monotone: the ends are exact
        Func::Sqrt => (lo.max(0.0).sqrt(), hi.sqrt()),
        Func::Log => widened((lo.max(0.0).ln(), hi.ln())),
        Func::Exp => {
            let (l, h) = widened((lo.exp(), hi.exp()));
            (l.max(0.0), h)
        }
        Func::Sin | Func::Cos => {
            let bounded = lo.is_finite() && hi.is_finite() && lo.abs().max(hi.abs()) < TRIG_RESOLVED;
            if !bounded || hi - lo >= 2.0 * std::f64::consts::PI {
                return (-1.0, 1.0);
            }
            // sin peaks at pi/2 + 2k pi and dips at pi/2 + (2k+1) pi; cos at 2k pi and (2k+1) pi
            let offset = if f == Func::Sin { std::f64::consts::FRAC_PI_2 } else { 0.0 };
            let value = |x: f64| apply1(f, x);
            let (a, b) = (value(lo), value(hi));
            let (l, h) = widened((a.min(b), a.max(b)));
            let l = if contains_multiple(lo, hi, offset, Some(1)) { -1.0 } else { l.max(-1.0) };
            let h = if contains_multiple(lo, hi, offset, Some(0)) { 1.0 } else { h.min(1.0) };
            (l, h)
        }
        Func::Tan => {
            let bounded = lo.is_finite() && hi.is_finite() && lo.abs().max(hi.abs()) < TRIG_RESOLVED;
            if !bounded || hi - lo >= std::f64::consts::PI || contains_multiple(lo, hi, std::f64::consts::FRAC_PI_2, None) {
                return whole;
            }
            // increasing between its poles
            widened((lo.tan(), hi.tan()))
        }
        Func::Min | Func::Max | Func::Pow => unreachable!("two-argument functions have their own ranges"),
    }
}

/// Bounds of `pow(a, b)` over `a` in `[l0, l1]`, `b` in `[r0, r1]`. For
/// `a >= 0` the power is monotone in each argument (the direction set by the
/// other), so its extremes over the box are at the corners; a negative base
/// is bounded only under one whole exponent `n`, where `a^n` is monotone on
/// each side of 0. A zero base under a negative exponent may be `-0`, whose
/// odd negative powers are `-inf`.
fn pow_range((l0, l1): (f64, f64), (r0, r1): (f64, f64)) -> (f64, f64) {
    let whole = (f64::NEG_INFINITY, f64::INFINITY);
    let ends = |v: &[f64]| -> (f64, f64) {
        if v.iter().any(|x| x.is_nan()) {
            return whole;
        }
        widened((v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
    };
    let zero_under_negative = l0 <= 0.0 && l1 >= 0.0 && r0 < 0.0;
    if l0 >= 0.0 {
        let (lo, hi) = ends(&[l0.powf(r0), l0.powf(r1), l1.powf(r0), l1.powf(r1)]);
        return (if zero_under_negative { f64::NEG_INFINITY } else { lo }, hi);
    }
    let whole_exponent = r0 == r1 && r0.is_finite() && r0.fract() == 0.0;
    if !whole_exponent || zero_under_negative {
        return whole;
    }
    let n = r0;
    let (at_l0, at_l1) = (l0.powf(n), l1.powf(n));
    if l1 <= 0.0 || n == 0.0 {
        return ends(&[at_l0, at_l1]);
    }
    // the base crosses 0 under a positive whole exponent
    if n % 2.0 == 0.0 {
        let (_, hi) = ends(&[at_l0, at_l1]);
        (0.0, hi)
    } else {
        ends(&[at_l0, at_l1])
    }
}

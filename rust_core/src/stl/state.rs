//! Robustness of state formulas (no temporal operator): one sample in, one
//! number out. These are the leaves every temporal evaluation stands on.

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

impl Context {
    #[inline]
    fn xy(&self, sample: &[f64]) -> (f64, f64) {
        // Checked when the spec was built: specs with regions have a position.
        let (ix, iy) = self.position.expect("spec with regions has x and y");
        (sample[ix], sample[iy])
    }
}

#[inline]
pub fn eval_expr(e: &Expr, sample: &[f64], ctx: &Context) -> f64 {
    match e {
        Expr::Const(c) => *c,
        Expr::Var(i) => sample[*i],
        Expr::Neg(inner) => -eval_expr(inner, sample, ctx),
        Expr::Abs(inner) => eval_expr(inner, sample, ctx).abs(),
        Expr::Bin(op, l, r) => {
            let (l, r) = (eval_expr(l, sample, ctx), eval_expr(r, sample, ctx));
            match op {
                BinOp::Add => l + r,
                BinOp::Sub => l - r,
                BinOp::Mul => l * r,
                BinOp::Div => l / r,
            }
        }
        Expr::Dist(region) => {
            let (x, y) = ctx.xy(sample);
            ctx.regions.shape(*region).distance(x, y)
        }
    }
}

/// Robustness of a state formula at one sample. A comparison whose value is
/// NaN (e.g. `0/0`, `inf - inf`) is an error: min and max would silently
/// drop it and let it decide.
pub fn eval_state(f: &Formula, sample: &[f64], ctx: &Context) -> Result<f64> {
    Ok(match f {
        Formula::True => f64::INFINITY,
        Formula::False => f64::NEG_INFINITY,
        Formula::Cmp(op, l, r) => {
            let (l, r) = (eval_expr(l, sample, ctx), eval_expr(r, sample, ctx));
            let v = match op {
                CmpOp::Gt | CmpOp::Ge => l - r,
                CmpOp::Lt | CmpOp::Le => r - l,
            };
            if v.is_nan() {
                return Err(Error::NonFinite(format!(
                    "a comparison evaluated to NaN (its sides were {l} and {r}); check divisions by zero and infinite terms in the spec"
                )));
            }
            v
        }
        Formula::In(region) => {
            let (x, y) = ctx.xy(sample);
            ctx.regions.shape(*region).signed_distance(x, y)
        }
        Formula::Not(p) => -eval_state(p, sample, ctx)?,
        Formula::And(p, q) => eval_state(p, sample, ctx)?.min(eval_state(q, sample, ctx)?),
        Formula::Or(p, q) => eval_state(p, sample, ctx)?.max(eval_state(q, sample, ctx)?),
        Formula::Implies(p, q) => (-eval_state(p, sample, ctx)?).max(eval_state(q, sample, ctx)?),
        Formula::Iff(p, q) => {
            let (p, q) = (eval_state(p, sample, ctx)?, eval_state(q, sample, ctx)?);
            iff(p, q)
        }
        _ => unreachable!("eval_state is only called on state formulas"),
    })
}

/// `p <-> q` as `(p -> q) and (q -> p)`: `min(max(-p, q), max(-q, p))`.
/// rtamt uses `-|p - q|` instead, which is never positive and is NaN for equal
/// infinities; see the spec-language docs.
#[inline]
pub fn iff(p: f64, q: f64) -> f64 {
    (-p).max(q).min((-q).max(p))
}

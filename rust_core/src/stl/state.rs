//! Robustness of state formulas (no temporal operator): one sample in, one
//! number out. These are the leaves every temporal evaluation stands on.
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

impl Context {
    #[inline]
    fn xy(&self, sample: &[f64]) -> (f64, f64) {
        // Checked when the spec was built: specs with regions have a position.
        let (ix, iy) = self.position.expect("spec with regions has x and y");
        (sample[ix], sample[iy])
    }
}

/// `p <-> q` as `(p -> q) and (q -> p)`: `min(max(-p, q), max(-q, p))`.
/// rtamt uses `-|p - q|` instead, which is never positive and is NaN for equal
/// infinities; see the spec-language docs.
#[inline]
pub fn iff(p: f64, q: f64) -> f64 {
    (-p).max(q).min((-q).max(p))
}

/// A state formula compiled to postfix code over a value stack: the hot path
/// of every peek, so it avoids recursion and folds `and`/`or` chains into one
/// n-ary step. Evaluates to exactly what `eval_state` gives.
#[derive(Debug, Clone, PartialEq)]
pub struct StateProgram {
    code: Vec<Instr>,
    depth: usize,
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
        StateProgram { code, depth: max }
    }

    /// Robustness at one sample. `spill` is scratch for programs deeper than
    /// the on-stack buffer (never touched for ordinary specs).
    #[inline]
    pub fn eval(&self, sample: &[f64], ctx: &Context, spill: &mut Vec<f64>) -> Result<f64> {
        let mut local = [0.0f64; 24];
        let stack: &mut [f64] = if self.depth <= local.len() {
            &mut local
        } else {
            spill.clear();
            spill.resize(self.depth, 0.0);
            spill
        };
        let mut sp = 0usize;
        for instr in &self.code {
            let v = match *instr {
                Instr::Const(c) => c,
                Instr::Var(i) => sample[i],
                Instr::Dist(r) => {
                    let (x, y) = ctx.xy(sample);
                    ctx.regions.region(r).distance(x, y)
                }
                Instr::In(r) => {
                    let (x, y) = ctx.xy(sample);
                    ctx.regions.region(r).signed_distance(x, y)
                }
                Instr::NotIn(r) => {
                    let (x, y) = ctx.xy(sample);
                    -ctx.regions.region(r).signed_distance(x, y)
                }
                Instr::Neg => {
                    sp -= 1;
                    -stack[sp]
                }
                Instr::Abs => {
                    sp -= 1;
                    stack[sp].abs()
                }
                Instr::Min(k) => {
                    sp -= k;
                    stack[sp..sp + k].iter().fold(f64::INFINITY, |a, &b| a.min(b))
                }
                Instr::Max(k) => {
                    sp -= k;
                    stack[sp..sp + k].iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
                }
                binary => {
                    sp -= 2;
                    let (l, r) = (stack[sp], stack[sp + 1]);
                    match binary {
                        Instr::Add => l + r,
                        Instr::Sub => l - r,
                        Instr::Mul => l * r,
                        Instr::Div => l / r,
                        Instr::Greater | Instr::Less => {
                            let v = if binary == Instr::Greater { l - r } else { r - l };
                            if v.is_nan() {
                                return Err(Error::NonFinite(format!(
                                    "a comparison evaluated to NaN (its sides were {l} and {r}); check divisions by zero and infinite terms in the spec"
                                )));
                            }
                            v
                        }
                        Instr::Implies => (-l).max(r),
                        Instr::Iff => iff(l, r),
                        _ => unreachable!("all unary and leaf instructions are matched above"),
                    }
                }
            };
            stack[sp] = v;
            sp += 1;
        }
        Ok(stack[0])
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

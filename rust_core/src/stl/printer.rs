//! `Formula` back to spec text: the normalised form that `str(spec)` shows.
//! It re-parses to the same tree (property-tested), using only the parentheses
//! that precedence needs plus those around comparisons under prefix operators,
//! which readers expect.

use std::fmt::{self, Write};

use super::ast::{BinOp, CmpOp, Expr, Formula, Interval};

/// Spec text of `formula`, with names from `variables` and `regions`.
pub fn print(formula: &Formula, variables: &[String], regions: &[String]) -> String {
    let printer = Printer { variables, regions };
    let mut out = String::new();
    printer.formula(formula, &mut out).expect("writing to a String cannot fail");
    out
}

struct Printer<'a> {
    variables: &'a [String],
    regions: &'a [String],
}

/// Binding power of a binary formula operator, as in the parser.
fn power(formula: &Formula) -> Option<u8> {
    use Formula::*;
    Some(match formula {
        Until(..) => 12,
        Unless(..) => 11,
        Since(..) => 10,
        And(..) => 9,
        Or(..) => 8,
        Implies(..) => 7,
        Iff(..) => 6,
        _ => return None,
    })
}

fn interval(i: &Interval) -> String {
    match (i.lo, i.hi) {
        (0, None) => String::new(),
        (lo, None) => format!("[{lo},inf)"),
        (lo, Some(hi)) => format!("[{lo},{hi}]"),
    }
}

impl Printer<'_> {
    fn formula(&self, f: &Formula, out: &mut String) -> fmt::Result {
        use Formula::*;
        match f {
            True => out.push_str("true"),
            False => out.push_str("false"),
            Cmp(op, l, r) => {
                self.expr(l, 0, out)?;
                out.push_str(match op {
                    CmpOp::Lt => " < ",
                    CmpOp::Le => " <= ",
                    CmpOp::Gt => " > ",
                    CmpOp::Ge => " >= ",
                });
                self.expr(r, 0, out)?;
            }
            In(region) => write!(out, "in({})", self.regions[*region])?,
            Not(p) => self.prefix("not ", p, out)?,
            Next(p) => self.prefix("X ", p, out)?,
            Prev(p) => self.prefix("Y ", p, out)?,
            Always(i, p) => self.prefix(&format!("G{} ", interval(i)), p, out)?,
            Eventually(i, p) => self.prefix(&format!("F{} ", interval(i)), p, out)?,
            Historically(i, p) => self.prefix(&format!("H{} ", interval(i)), p, out)?,
            Once(i, p) => self.prefix(&format!("O{} ", interval(i)), p, out)?,
            And(..) => self.chain(f, " and ", out)?,
            Or(..) => self.chain(f, " or ", out)?,
            Implies(p, q) => self.binary(f, " -> ", p, q, out)?,
            Iff(p, q) => self.binary(f, " <-> ", p, q, out)?,
            Until(i, p, q) => self.binary(f, &format!(" U{} ", interval(i)), p, q, out)?,
            Unless(i, p, q) => self.binary(f, &format!(" W{} ", interval(i)), p, q, out)?,
            Since(i, p, q) => self.binary(f, &format!(" S{} ", interval(i)), p, q, out)?,
        }
        Ok(())
    }

    fn prefix(&self, op: &str, operand: &Formula, out: &mut String) -> fmt::Result {
        out.push_str(op);
        let bare = matches!(
            operand,
            Formula::True | Formula::False | Formula::In(_)
        ) || (power(operand).is_none() && !matches!(operand, Formula::Cmp(..)));
        self.wrapped(operand, !bare, out)
    }

    fn binary(&self, node: &Formula, op: &str, left: &Formula, right: &Formula, out: &mut String) -> fmt::Result {
        let p = power(node).expect("binary node");
        // Left-associative: an equal power needs parentheses only on the right.
        // U, W and S under a boolean operator get them too: that they bind
        // tighter than `and` (as in rtamt) surprises readers.
        let temporal_under_boolean = |child: &Formula| p < 10 && power(child).is_some_and(|c| c >= 10);
        self.wrapped(left, power(left).is_some_and(|l| l < p) || temporal_under_boolean(left), out)?;
        out.push_str(op);
        self.wrapped(right, power(right).is_some_and(|r| r <= p) || temporal_under_boolean(right), out)
    }

    /// An `and` / `or` chain, however it is grouped, as its operands joined
    /// by `op` (the parser regroups it; see `Formula::balanced`).
    fn chain(&self, node: &Formula, op: &str, out: &mut String) -> fmt::Result {
        let p = power(node).expect("binary node");
        let same = |f: &Formula| std::mem::discriminant(f) == std::mem::discriminant(node);
        let mut pending = vec![node];
        let mut first = true;
        while let Some(f) = pending.pop() {
            if same(f) {
                let kids = f.children();
                pending.push(kids[1]);
                pending.push(kids[0]);
                continue;
            }
            if !first {
                out.push_str(op);
            }
            first = false;
            // As in `binary`: looser operands and U, W, S get parentheses.
            self.wrapped(f, power(f).is_some_and(|c| c < p || c >= 10), out)?;
        }
        Ok(())
    }

    fn wrapped(&self, f: &Formula, parens: bool, out: &mut String) -> fmt::Result {
        if parens {
            out.push('(');
            self.formula(f, out)?;
            out.push(')');
        } else {
            self.formula(f, out)?;
        }
        Ok(())
    }

    fn expr(&self, e: &Expr, min_power: u8, out: &mut String) -> fmt::Result {
        match e {
            Expr::Const(c) => {
                // Both print the shortest digits that parse back to the same
                // float; Display avoids exponents and trailing `.0`.
                let text = if *c == 0.0 || (1e-4..1e15).contains(&c.abs()) { format!("{c}") } else { format!("{c:?}") };
                if min_power > 0 && c.is_sign_negative() {
                    write!(out, "({text})")?;
                } else {
                    out.push_str(&text);
                }
            }
            Expr::Var(i) => out.push_str(&self.variables[*i]),
            Expr::Dist(r) => write!(out, "dist({})", self.regions[*r])?,
            Expr::Abs(inner) => {
                out.push_str("abs(");
                self.expr(inner, 0, out)?;
                out.push(')');
            }
            Expr::Call(f, args) => {
                out.push_str(f.name());
                out.push('(');
                for (k, arg) in args.iter().enumerate() {
                    if k > 0 {
                        out.push_str(", ");
                    }
                    self.expr(arg, 0, out)?;
                }
                out.push(')');
            }
            Expr::Neg(inner) => {
                out.push('-');
                let parens = matches!(**inner, Expr::Bin(..) | Expr::Const(_));
                if parens {
                    out.push('(');
                }
                self.expr(inner, if parens { 0 } else { 3 }, out)?;
                if parens {
                    out.push(')');
                }
            }
            Expr::Bin(op, l, r) => {
                let (p, sym) = match op {
                    BinOp::Add => (1, " + "),
                    BinOp::Sub => (1, " - "),
                    BinOp::Mul => (2, " * "),
                    BinOp::Div => (2, " / "),
                };
                let parens = p < min_power;
                if parens {
                    out.push('(');
                }
                self.expr(l, p, out)?;
                out.push_str(sym);
                self.expr(r, p + 1, out)?;
                if parens {
                    out.push(')');
                }
            }
        }
        Ok(())
    }
}

/// The syntax tree, one node a line, children indented under their operator;
/// atoms print as spec text.
pub fn print_tree(formula: &Formula, variables: &[String], regions: &[String]) -> String {
    let printer = Printer { variables, regions };
    let mut out = String::new();
    printer.tree(formula, 0, &mut out);
    out
}

impl Printer<'_> {
    fn tree(&self, f: &Formula, depth: usize, out: &mut String) {
        use Formula::*;
        let label = match f {
            True | False | Cmp(..) | In(_) => {
                let mut atom = String::new();
                self.formula(f, &mut atom).expect("writing to a String cannot fail");
                atom
            }
            Not(_) => "not".into(),
            And(..) => "and".into(),
            Or(..) => "or".into(),
            Implies(..) => "->".into(),
            Iff(..) => "<->".into(),
            Next(_) => "X".into(),
            Prev(_) => "Y".into(),
            Always(i, _) => format!("G{}", interval_label(i)),
            Eventually(i, _) => format!("F{}", interval_label(i)),
            Historically(i, _) => format!("H{}", interval_label(i)),
            Once(i, _) => format!("O{}", interval_label(i)),
            Until(i, ..) => format!("U{}", interval_label(i)),
            Unless(i, ..) => format!("W{}", interval_label(i)),
            Since(i, ..) => format!("S{}", interval_label(i)),
        };
        out.push_str(&"  ".repeat(depth));
        out.push_str(&label);
        out.push('\n');
        // A chain of `and` (`or`) shows as one node over all its operands.
        let mut pending: Vec<&Formula> = f.children().into_iter().rev().map(|c| &**c).collect();
        while let Some(c) = pending.pop() {
            if matches!((f, c), (And(..), And(..)) | (Or(..), Or(..))) {
                pending.extend(c.children().into_iter().rev().map(|g| &**g));
            } else {
                self.tree(c, depth + 1, out);
            }
        }
    }
}

fn interval_label(i: &Interval) -> String {
    match i.hi {
        None => format!("[{},inf)", i.lo),
        Some(hi) => format!("[{},{hi}]", i.lo),
    }
}

//! The syntax tree of a spec. Names are resolved at parse time: variables and
//! regions are indices into the spec's variable list and region table, so an
//! AST that exists is well-scoped.

use std::sync::Arc;

/// A discrete-time interval `[lo, hi]` in steps; `hi == None` is `inf`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Interval {
    pub lo: u64,
    pub hi: Option<u64>,
}

impl Interval {
    /// `[0, inf)`, the interval of an operator written without one.
    pub const UNBOUNDED: Interval = Interval { lo: 0, hi: None };

    pub fn is_unbounded(&self) -> bool {
        self.hi.is_none()
    }

    /// `hi` with `inf` as `u64::MAX`, for window arithmetic that saturates.
    pub fn hi_or_max(&self) -> u64 {
        self.hi.unwrap_or(u64::MAX)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

/// Real-valued terms over one state.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    Const(f64),
    /// Index into the spec's variables.
    Var(usize),
    Neg(Box<Expr>),
    Abs(Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// Unsigned Euclidean distance from (x, y) to a region (0 inside).
    Dist(usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CmpOp {
    Lt,
    Le,
    Gt,
    Ge,
}

/// An STL formula. Children are `Arc` so specs and compiled monitors share
/// sub-trees cheaply.
#[derive(Debug, Clone, PartialEq)]
pub enum Formula {
    True,
    False,
    Cmp(CmpOp, Expr, Expr),
    /// Signed distance to a region's boundary, positive inside.
    In(usize),
    Not(Arc<Formula>),
    And(Arc<Formula>, Arc<Formula>),
    Or(Arc<Formula>, Arc<Formula>),
    Implies(Arc<Formula>, Arc<Formula>),
    Iff(Arc<Formula>, Arc<Formula>),
    Next(Arc<Formula>),
    Prev(Arc<Formula>),
    Always(Interval, Arc<Formula>),
    Eventually(Interval, Arc<Formula>),
    Until(Interval, Arc<Formula>, Arc<Formula>),
    Unless(Interval, Arc<Formula>, Arc<Formula>),
    Historically(Interval, Arc<Formula>),
    Once(Interval, Arc<Formula>),
    Since(Interval, Arc<Formula>, Arc<Formula>),
}

impl Formula {
    /// The direct sub-formulas, left to right.
    pub fn children(&self) -> Vec<&Arc<Formula>> {
        use Formula::*;
        match self {
            True | False | Cmp(..) | In(_) => vec![],
            Not(p) | Next(p) | Prev(p) | Always(_, p) | Eventually(_, p) | Historically(_, p)
            | Once(_, p) => vec![p],
            And(p, q) | Or(p, q) | Implies(p, q) | Iff(p, q) | Until(_, p, q)
            | Unless(_, p, q) | Since(_, p, q) => vec![p, q],
        }
    }

    /// No temporal operator anywhere below: the value at t depends on w_t only.
    pub fn is_state_formula(&self) -> bool {
        use Formula::*;
        match self {
            True | False | Cmp(..) | In(_) => true,
            Not(_) | And(..) | Or(..) | Implies(..) | Iff(..) => {
                self.children().iter().all(|c| c.is_state_formula())
            }
            _ => false,
        }
    }

    /// Only past-time operators (and none of the future ones) below.
    pub fn is_past_time(&self) -> bool {
        use Formula::*;
        match self {
            Next(_) | Always(..) | Eventually(..) | Until(..) | Unless(..) => false,
            _ => self.children().iter().all(|c| c.is_past_time()),
        }
    }

    /// How many steps past t the value at t can look (`None` = unbounded).
    pub fn future_horizon(&self) -> Option<u64> {
        use Formula::*;
        let kids = || -> Option<u64> {
            self.children()
                .iter()
                .map(|c| c.future_horizon())
                .try_fold(0u64, |acc, h| h.map(|h| acc.max(h)))
        };
        match self {
            True | False | Cmp(..) | In(_) => Some(0),
            Next(_) => kids().and_then(|h| h.checked_add(1)),
            Always(i, _) | Eventually(i, _) | Until(i, ..) | Unless(i, ..) => {
                let hi = i.hi?;
                kids().and_then(|h| h.checked_add(hi))
            }
            _ => kids(),
        }
    }

    /// Number of nodes, for sizing and for shrinking in property tests.
    pub fn size(&self) -> usize {
        1 + self.children().iter().map(|c| c.size()).sum::<usize>()
    }
}

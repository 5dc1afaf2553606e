//! The syntax tree of a spec. Names are resolved at parse time: variables and
//! regions are indices into the spec's variable list and region table, so an
//! AST that exists is well-scoped.

use std::hash::{Hash, Hasher};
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

/// The functions a term may call: `abs` aside (its own variant), every
/// function of the spec language, with its name and number of arguments in
/// one table the parser and printer share.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Sqrt,
    Exp,
    Log,
    Min,
    Max,
    Pow,
}

impl Func {
    pub const ALL: [Func; 9] =
        [Func::Sin, Func::Cos, Func::Tan, Func::Sqrt, Func::Exp, Func::Log, Func::Min, Func::Max, Func::Pow];

    /// How the function is spelled in a spec.
    pub fn name(&self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Sqrt => "sqrt",
            Func::Exp => "exp",
            Func::Log => "log",
            Func::Min => "min",
            Func::Max => "max",
            Func::Pow => "pow",
        }
    }

    /// Its arguments, as the error for a wrong count names them.
    pub fn parameters(&self) -> &'static [&'static str] {
        match self {
            Func::Min | Func::Max => &["a", "b"],
            Func::Pow => &["base", "exponent"],
            _ => &["x"],
        }
    }

    pub fn arity(&self) -> usize {
        self.parameters().len()
    }

    pub fn from_name(name: &str) -> Option<Func> {
        Func::ALL.into_iter().find(|f| f.name() == name)
    }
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
    /// A function of [`Func`] applied to its [`arity`](Func::arity) arguments.
    Call(Func, Vec<Expr>),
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

    /// Levels of the tree, the terms of comparisons included: what every
    /// recursive walk over the formula needs in stack frames.
    pub fn depth(&self) -> usize {
        match self {
            Formula::Cmp(_, l, r) => 1 + l.depth().max(r.depth()),
            _ => 1 + self.children().iter().map(|c| c.depth()).max().unwrap_or(0),
        }
    }

    /// `parts` joined by `and` (`conjunction`) or `or`, as a balanced tree
    /// whose leaves are the parts' own operands of that operator, left to
    /// right. `min` and `max` are associative without rounding, so the value
    /// is that of any grouping; balancing keeps the depth of a chain of n
    /// terms at log2(n), which is what lets chains of 10^5 terms through the
    /// recursive walks. The parser builds every chain this way.
    pub fn balanced(conjunction: bool, parts: Vec<Formula>) -> Formula {
        let same = |f: &Formula| if conjunction { matches!(f, Formula::And(..)) } else { matches!(f, Formula::Or(..)) };
        let mut leaves: Vec<Arc<Formula>> = Vec::with_capacity(parts.len());
        let mut pending: Vec<Arc<Formula>> = parts.into_iter().rev().map(Arc::new).collect();
        while let Some(f) = pending.pop() {
            if same(&f) {
                let kids = f.children();
                pending.push(kids[1].clone());
                pending.push(kids[0].clone());
            } else {
                leaves.push(f);
            }
        }
        fn build(conjunction: bool, leaves: &[Arc<Formula>]) -> Arc<Formula> {
            if leaves.len() == 1 {
                return leaves[0].clone();
            }
            let (l, r) = leaves.split_at(leaves.len() / 2);
            let (l, r) = (build(conjunction, l), build(conjunction, r));
            Arc::new(if conjunction { Formula::And(l, r) } else { Formula::Or(l, r) })
        }
        assert!(!leaves.is_empty(), "balanced: no parts");
        Arc::unwrap_or_clone(build(conjunction, &leaves))
    }

    /// The tree the parser gives for this formula's printed text: every
    /// `and` / `or` chain balanced (see [`Formula::balanced`]).
    pub fn canonical(&self) -> Formula {
        use Formula::*;
        let c = |p: &Arc<Formula>| Arc::new(p.canonical());
        match self {
            True | False | Cmp(..) | In(_) => self.clone(),
            And(..) | Or(..) => {
                let conjunction = matches!(self, And(..));
                let same = |f: &Formula| if conjunction { matches!(f, And(..)) } else { matches!(f, Or(..)) };
                let mut leaves = Vec::new();
                let mut pending = vec![self];
                while let Some(f) = pending.pop() {
                    if same(f) {
                        let kids = f.children();
                        pending.push(kids[1]);
                        pending.push(kids[0]);
                    } else {
                        leaves.push(f.canonical());
                    }
                }
                Formula::balanced(conjunction, leaves)
            }
            Not(p) => Not(c(p)),
            Implies(p, q) => Implies(c(p), c(q)),
            Iff(p, q) => Iff(c(p), c(q)),
            Next(p) => Next(c(p)),
            Prev(p) => Prev(c(p)),
            Always(i, p) => Always(*i, c(p)),
            Eventually(i, p) => Eventually(*i, c(p)),
            Historically(i, p) => Historically(*i, c(p)),
            Once(i, p) => Once(*i, c(p)),
            Until(i, p, q) => Until(*i, c(p), c(q)),
            Unless(i, p, q) => Unless(*i, c(p), c(q)),
            Since(i, p, q) => Since(*i, c(p), c(q)),
        }
    }
}

impl Expr {
    /// Levels of the term tree.
    pub fn depth(&self) -> usize {
        match self {
            Expr::Const(_) | Expr::Var(_) | Expr::Dist(_) => 1,
            Expr::Neg(a) | Expr::Abs(a) => 1 + a.depth(),
            Expr::Bin(_, a, b) => 1 + a.depth().max(b.depth()),
            Expr::Call(_, args) => 1 + args.iter().map(Expr::depth).max().unwrap_or(0),
        }
    }
}

/// Hashing agrees with `==` (equal formulas hash alike: constants hash by
/// value with both zeros alike), so formulas can key hash maps, e.g. the
/// evaluation graph's sharing of equal sub-formulas.
impl Hash for Expr {
    fn hash<H: Hasher>(&self, state: &mut H) {
        std::mem::discriminant(self).hash(state);
        match self {
            Expr::Const(c) => (if *c == 0.0 { 0 } else { c.to_bits() }).hash(state),
            Expr::Var(i) | Expr::Dist(i) => i.hash(state),
            Expr::Neg(a) | Expr::Abs(a) => a.hash(state),
            Expr::Bin(op, a, b) => {
                op.hash(state);
                a.hash(state);
                b.hash(state);
            }
            Expr::Call(f, args) => {
                f.hash(state);
                args.hash(state);
            }
        }
    }
}

impl Hash for Formula {
    fn hash<H: Hasher>(&self, state: &mut H) {
        use Formula::*;
        std::mem::discriminant(self).hash(state);
        match self {
            Cmp(op, l, r) => {
                op.hash(state);
                l.hash(state);
                r.hash(state);
            }
            In(r) => r.hash(state),
            Always(i, _) | Eventually(i, _) | Historically(i, _) | Once(i, _) | Until(i, ..) | Unless(i, ..)
            | Since(i, ..) => i.hash(state),
            _ => {}
        }
        for c in self.children() {
            c.hash(state);
        }
    }
}

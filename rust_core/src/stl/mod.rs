//! Signal Temporal Logic: spec text to robustness, offline and online.
//!
//! `lexer` and `parser` turn text into the `ast`, `printer` turns it back;
//! `state` evaluates state formulas on one sample, `kernels` are the
//! streaming window algorithms, `graph` the incremental evaluation both
//! `semantics` (offline) and `monitor` (online) run; `named` holds the
//! paper's specs.

pub mod ast;
pub mod cost;
pub mod graph;
pub mod kernels;
pub mod lexer;
pub mod monitor;
pub mod named;
pub mod parser;
pub mod printer;
pub mod semantics;
pub mod spec;
pub mod state;

pub use ast::{BinOp, CmpOp, Expr, Formula, Func, Interval};
pub use cost::{linear_cost, LinearCost};
pub use monitor::{Monitor, MAX_INCREMENTAL_WINDOW};
pub use named::{NamedSpec, NAMED_SPECS};
pub use spec::{Spec, DEFAULT_VARIABLES};

//! The one error type of the core. Each variant maps to one Python exception
//! class in the bindings (`safedec_env._core`), so the variants are the
//! project's error vocabulary: add one only when a user must be able to catch
//! it separately.

use std::fmt;

/// A position in spec text, 1-based line and column (columns count chars).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Position {
    pub line: usize,
    pub column: usize,
}

impl fmt::Display for Position {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// Every way a call into the core can fail.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// Spec text that is not in the spec language; `excerpt` is the offending
    /// line with a caret under `at`.
    #[error("{message} at {at}\n{excerpt}")]
    Syntax {
        message: String,
        at: Position,
        excerpt: String,
    },

    /// A spec names a state variable that the spec's variable list does not have.
    #[error("unknown variable `{name}` at {at}; known variables: {known}\n{excerpt}")]
    UnknownVariable {
        name: String,
        known: String,
        at: Position,
        excerpt: String,
    },

    /// A spec names a region (`in(R)`, `dist(R)`) that was not given with it.
    #[error("unknown region `{name}` at {at}; known regions: {known}\n{excerpt}")]
    UnknownRegion {
        name: String,
        known: String,
        at: Position,
        excerpt: String,
    },

    /// A temporal interval that is empty or inverted (`[5,2]`), or not in whole steps.
    #[error("{message} at {at}\n{excerpt}")]
    Interval {
        message: String,
        at: Position,
        excerpt: String,
    },

    /// A region whose geometry is unusable: a non-convex or degenerate
    /// polygon, a box with min > max, a negative radius, a non-finite coordinate,
    /// or a spec that uses regions over a state without `x` and `y`.
    #[error("region `{name}`: {message}")]
    Region { name: String, message: String },

    /// An array whose shape does not match what the call needs (the message
    /// says the expected and the received shape).
    #[error("{0}")]
    Shape(String),

    /// A NaN or infinite number where a finite one is required (a state, a
    /// logit, a parameter); the message says where it was found.
    #[error("{0}")]
    NonFinite(String),

    /// Robustness asked of an empty trace or an empty monitor.
    #[error("{0}")]
    EmptyTrace(String),

    /// An input so large that the memory to evaluate it cannot be had; a
    /// separate variant because Python users catch it as `MemoryError`.
    #[error("{0}")]
    OutOfMemory(String),

    /// An argument out of its domain (an unknown mode, a negative horizon, an
    /// action table with no actions, ...); the message says the allowed values.
    #[error("{0}")]
    InvalidArgument(String),

    /// A structured argument (a dict of ranges, an action table) whose value
    /// is of the wrong kind; Python users catch it as `TypeError`.
    #[error("{0}")]
    WrongType(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// Reserves room for `additional` more items in `v`, or says how much memory
/// `what` needed: huge inputs raise instead of aborting the process.
pub fn try_reserve<T>(v: &mut Vec<T>, additional: usize, what: &str) -> Result<()> {
    v.try_reserve(additional).map_err(|_| {
        Error::OutOfMemory(format!(
            "{what}: cannot allocate {} numbers ({:.1} GB)",
            additional,
            additional as f64 * std::mem::size_of::<T>() as f64 / 1e9
        ))
    })
}

//! One Python exception class per `safedec_core::Error` variant, under two
//! bases: `SafeDecError(ValueError)` for everything and `SpecError` for what is
//! wrong with spec text, so `except sd.SpecError` catches every spec mistake.

use pyo3::create_exception;
use pyo3::exceptions::{PyMemoryError, PyValueError};
use pyo3::prelude::*;
use safedec_core::Error;

create_exception!(safedec_env._core, SafeDecError, PyValueError, "Base class of every error raised by safedec_env's core.");
create_exception!(safedec_env._core, SpecError, SafeDecError, "The spec text is wrong: syntax, unknown names, bad intervals.");
create_exception!(safedec_env._core, SpecSyntaxError, SpecError, "Spec text that is not in the spec language (line, column and a caret in the message).");
create_exception!(safedec_env._core, UnknownVariableError, SpecError, "The spec names a state variable it was not given (the message lists the known ones).");
create_exception!(safedec_env._core, UnknownRegionError, SpecError, "The spec names a region it was not given (the message lists the known ones).");
create_exception!(safedec_env._core, IntervalError, SpecError, "An empty or inverted temporal interval.");
create_exception!(safedec_env._core, RegionError, SafeDecError, "A region whose geometry is unusable (non-convex polygon, negative radius, ...).");
create_exception!(safedec_env._core, ShapeError, SafeDecError, "An array of the wrong shape (the message gives expected and received).");
create_exception!(safedec_env._core, NonFiniteError, SafeDecError, "A NaN or infinite number where a finite one is required.");
create_exception!(safedec_env._core, EmptyTraceError, SafeDecError, "Robustness asked of an empty trace or monitor.");
create_exception!(safedec_env._core, InvalidArgumentError, SafeDecError, "An argument out of its domain (the message says the allowed values).");
create_exception!(safedec_env._core, InternalError, SafeDecError, "A bug in safedec_env's core (a Rust panic caught at the boundary); please report it with the input.");

/// The core's error as the matching Python exception.
pub fn to_py(err: Error) -> PyErr {
    let msg = err.to_string();
    match err {
        Error::Syntax { .. } => SpecSyntaxError::new_err(msg),
        Error::UnknownVariable { .. } => UnknownVariableError::new_err(msg),
        Error::UnknownRegion { .. } => UnknownRegionError::new_err(msg),
        Error::Interval { .. } => IntervalError::new_err(msg),
        Error::Region { .. } => RegionError::new_err(msg),
        Error::Shape(_) => ShapeError::new_err(msg),
        Error::NonFinite(_) => NonFiniteError::new_err(msg),
        Error::EmptyTrace(_) => EmptyTraceError::new_err(msg),
        Error::InvalidArgument(_) => InvalidArgumentError::new_err(msg),
        Error::WrongType(_) => pyo3::exceptions::PyTypeError::new_err(msg),
        Error::OutOfMemory(_) => PyMemoryError::new_err(msg),
    }
}

/// Runs `f`, turning a panic into `InternalError`: the last line of defence
/// so that no panic crosses into Python as `PanicException` (a
/// `BaseException`, which `except Exception` misses). Panics are bugs; the
/// causes are fixed in the core, this only keeps the interpreter sane.
pub fn guarded<T>(f: impl FnOnce() -> safedec_core::Result<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(result) => result.map_err(to_py),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(InternalError::new_err(format!(
                "internal error in safedec_env's core: {what}; please report it with the spec and the input"
            )))
        }
    }
}

/// `?`-friendly conversion for binding functions.
pub trait IntoPyResult<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPyResult<T> for safedec_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// The known name closest to `name` (the core's "did you mean" rule,
/// `safedec_core::suggest`), or None when none is close.
///
/// >>> from safedec_env._core import suggest
/// >>> suggest("hdc", ["unconstrained", "filter", "hcd", "rcd"])
/// 'hcd'
#[pyfunction]
fn suggest(name: &str, known: Vec<String>) -> Option<String> {
    safedec_core::suggest::suggest(name, known.iter().map(String::as_str)).map(str::to_string)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(suggest, m)?)?;
    m.add("SafeDecError", py.get_type::<SafeDecError>())?;
    m.add("SpecError", py.get_type::<SpecError>())?;
    m.add("SpecSyntaxError", py.get_type::<SpecSyntaxError>())?;
    m.add("UnknownVariableError", py.get_type::<UnknownVariableError>())?;
    m.add("UnknownRegionError", py.get_type::<UnknownRegionError>())?;
    m.add("IntervalError", py.get_type::<IntervalError>())?;
    m.add("RegionError", py.get_type::<RegionError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("EmptyTraceError", py.get_type::<EmptyTraceError>())?;
    m.add("InvalidArgumentError", py.get_type::<InvalidArgumentError>())?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    Ok(())
}

//! Numeric arrays from Python: refuse what would convert to floats silently
//! wrong (complex, datetime, strings), and copy with a checked allocation so
//! a huge (e.g. broadcast) array raises `MemoryError` instead of aborting.

use numpy::ndarray::{ArrayView, Dimension};
use numpy::{AllowTypeChange, PyArrayDescrMethods, PyArrayLike, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use safedec_core::Error;

use crate::errors::to_py;

/// `obj` as a float64 array of dimension `D`, after checking that its values
/// are real numbers (bool, integer or float dtypes, or lists of them).
pub fn real_array<'py, D: Dimension + 'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyArrayLike<'py, f64, D, AllowTypeChange>> {
    let array = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        // Lists and scalars: let numpy infer their dtype first, so complex
        // numbers inside a list are caught too.
        Err(_) => obj.py().import("numpy")?.getattr("asarray")?.call1((obj,))?.cast_into::<PyUntypedArray>()?,
    };
    let kind = array.dtype().kind() as char;
    let refuse = |why: &str| to_py(Error::InvalidArgument(format!("{what}: {why}")));
    match kind {
        'b' | 'i' | 'u' | 'f' | 'O' => {}
        'c' => return Err(refuse("complex numbers are not states; pass the real part (`a.real`) if that is what you mean")),
        'M' | 'm' => return Err(refuse("datetime/timedelta values are not numbers; convert them (e.g. to seconds as floats) first")),
        'U' | 'S' => return Err(refuse("text is not a number; convert it with float() first")),
        other => return Err(refuse(&format!("arrays of dtype kind `{other}` cannot be read as numbers"))),
    }
    array.into_any().extract()
}

/// A row-major copy of `view`, allocated with a check.
pub fn copy<D: Dimension>(view: ArrayView<'_, f64, D>, what: &str) -> PyResult<Vec<f64>> {
    let mut out = Vec::new();
    safedec_core::error::try_reserve(&mut out, view.len(), what).map_err(to_py)?;
    match view.as_slice() {
        Some(s) => out.extend_from_slice(s),
        None => out.extend(view.iter().copied()),
    }
    Ok(out)
}

/// `count` zeros, allocated with a check.
pub fn zeros(count: usize, what: &str) -> PyResult<Vec<f64>> {
    let mut out = Vec::new();
    safedec_core::error::try_reserve(&mut out, count, what).map_err(to_py)?;
    out.resize(count, 0.0);
    Ok(out)
}

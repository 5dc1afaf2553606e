//! Numeric arrays from Python, shared by the binding modules: refuse what
//! would convert to floats silently wrong (complex, datetime, strings), copy
//! with a checked allocation so a huge (e.g. broadcast) array raises
//! `MemoryError` instead of aborting, and a `ShapeError` (not a `TypeError`)
//! when the rank is wrong.

use numpy::ndarray::{ArrayD, ArrayView, Dimension, IxDyn};
use numpy::{
    AllowTypeChange, PyArrayDescrMethods, PyArrayDyn, PyArrayLike, PyArrayLikeDyn, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use safedec_core::Error;

use crate::errors::to_py;

/// A shape as Python prints it: `(3,)`, `(2, 5)`.
pub(crate) fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// Why values of numpy dtype kind `kind` cannot be read as real numbers, if they cannot.
fn dtype_problem(kind: char) -> Option<String> {
    match kind {
        'b' | 'i' | 'u' | 'f' | 'O' => None,
        'c' => Some("complex numbers are not real numbers; pass the real part (`a.real`) if that is what you mean".into()),
        'M' | 'm' => Some("datetime/timedelta values are not numbers; convert them (e.g. to seconds as floats) first".into()),
        'U' | 'S' => Some("text is not a number; convert it with float() first".into()),
        other => Some(format!("arrays of dtype kind `{other}` cannot be read as numbers")),
    }
}

/// `obj` as a float64 array of dimension `D`, after checking that its values
/// are real numbers (bool, integer or float dtypes, or lists of them).
pub fn real_array<'py, D: Dimension + 'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<PyArrayLike<'py, f64, D, AllowTypeChange>> {
    let array = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        // Lists and scalars: let numpy infer their dtype first, so complex
        // numbers inside a list are caught too.
        Err(_) => obj.py().import("numpy")?.getattr("asarray")?.call1((obj,))?.cast_into::<PyUntypedArray>()?,
    };
    if let Some(why) = dtype_problem(array.dtype().kind() as char) {
        return Err(to_py(Error::InvalidArgument(format!("{what}: {why}"))));
    }
    if let Some(axes) = D::NDIM.filter(|&axes| axes != array.ndim()) {
        // numpy's own error ("dimensionality mismatch: from=2, to=1") names neither
        return Err(to_py(Error::Shape(format!(
            "{what} must be an array with {axes} {}, got one of shape ({}{})",
            if axes == 1 { "axis" } else { "axes" },
            array.shape().iter().map(usize::to_string).collect::<Vec<_>>().join(", "),
            if array.ndim() == 1 { "," } else { "" }
        ))));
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

/// `(data, shape)` of a real array-like whose rank is in `ranks`.
pub(crate) fn read_obj(name: &str, obj: &Bound<'_, PyAny>, ranks: &[usize]) -> PyResult<(Vec<f64>, Vec<usize>)> {
    // The common case, a contiguous float64 ndarray, is copied directly: the
    // per-step path reads a state, candidates and logits this way.
    if let Ok(array) = obj.cast::<PyArrayDyn<f64>>() {
        if ranks.contains(&array.ndim()) && array.is_c_contiguous() {
            // SAFETY: the GIL is held and the data are copied at once; no Rust
            // code of this crate keeps a borrow of a Python array across calls.
            if let Ok(data) = unsafe { array.as_slice() } {
                let mut out = Vec::new();
                safedec_core::error::try_reserve(&mut out, data.len(), name).map_err(to_py)?;
                out.extend_from_slice(data);
                return Ok((out, array.shape().to_vec()));
            }
        }
    }
    // float32 too (Gymnasium's Box default: CartPole's observation): widened exactly, as numpy's astype would
    if let Ok(array) = obj.cast::<PyArrayDyn<f32>>() {
        if ranks.contains(&array.ndim()) && array.is_c_contiguous() {
            // SAFETY: as above
            if let Ok(data) = unsafe { array.as_slice() } {
                let mut out = Vec::new();
                safedec_core::error::try_reserve(&mut out, data.len(), name).map_err(to_py)?;
                out.extend(data.iter().map(|&v| v as f64));
                return Ok((out, array.shape().to_vec()));
            }
        }
    }
    let array: PyArrayLikeDyn<'_, f64, AllowTypeChange> = real_array(obj, name)?;
    read(name, &array, ranks)
}

/// `(data, shape)` of an extracted float array-like whose rank is in `ranks`.
pub(crate) fn read(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>, ranks: &[usize]) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let view = array.as_array();
    if !ranks.contains(&view.ndim()) {
        let want: Vec<String> = ranks.iter().map(|r| format!("{r}-D")).collect();
        let hint = if view.ndim() == 0 { " (a scalar; wrap it in a list)" } else { "" };
        return Err(to_py(Error::Shape(format!(
            "{name} must be a {} array, got shape {}{hint}",
            want.join(" or "),
            shape_str(view.shape())
        ))));
    }
    let shape = view.shape().to_vec();
    Ok((copy(view, name)?, shape))
}

/// A new numpy array of `shape` holding `data` (row-major).
pub(crate) fn write<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> Bound<'py, PyArrayDyn<f64>> {
    let array = ArrayD::from_shape_vec(IxDyn(shape), data).expect("the core filled shape's element count");
    PyArrayDyn::from_owned_array(py, array)
}

/// The `horizon` argument: a whole number of steps, at least 1. A negative
/// or enormous int is a clear error naming the range (PyO3's own
/// conversion to `usize` raises a bare `OverflowError`); a float stays a
/// `TypeError`, as every integer argument's.
pub(crate) fn horizon_arg(obj: &Bound<'_, PyAny>) -> PyResult<usize> {
    match obj.extract::<usize>() {
        Ok(steps) => Ok(steps),
        Err(e) if e.is_instance_of::<pyo3::exceptions::PyOverflowError>(obj.py()) => Err(to_py(Error::InvalidArgument(format!(
            "horizon must be a whole number of steps from 1 to {}, got {}",
            usize::MAX,
            obj.str().map(|s| s.to_string()).unwrap_or_default()
        )))),
        Err(e) => Err(e),
    }
}

//! Array conversions shared by the binding modules: any real array-like in,
//! a contiguous `Vec<f64>` and its shape out; a `ShapeError` (not a
//! `TypeError`) when the rank is wrong, and a clear error instead of a silent
//! cast for complex, datetime and object arrays.

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{AllowTypeChange, PyArrayDescrMethods, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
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

/// Refuse numpy arrays whose values are not real numbers: numpy would cast
/// complex to float by dropping the imaginary part and datetimes to their
/// raw integers, a silently wrong number.
pub(crate) fn check_real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
    if let Ok(array) = obj.cast::<PyUntypedArray>() {
        let kind = array.dtype().kind() as char;
        if !matches!(kind, 'f' | 'i' | 'u' | 'b') {
            let dtype = array.dtype().str()?.to_string();
            return Err(PyTypeError::new_err(format!(
                "{name} has dtype {dtype}; give real numbers (a float or int array), e.g. np.asarray(x, dtype=float) \
                 after taking x.real or converting times to seconds yourself"
            )));
        }
    }
    Ok(())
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
                return Ok((data.to_vec(), array.shape().to_vec()));
            }
        }
    }
    check_real(name, obj)?;
    let array: PyArrayLikeDyn<'_, f64, AllowTypeChange> = obj
        .extract()
        .map_err(|e| PyTypeError::new_err(format!("{name} must be an array of numbers: {e}")))?;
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
    let data = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    Ok((data, view.shape().to_vec()))
}

/// A new numpy array of `shape` holding `data` (row-major).
pub(crate) fn write<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> Bound<'py, PyArrayDyn<f64>> {
    let array = ArrayD::from_shape_vec(IxDyn(shape), data).expect("the core filled shape's element count");
    PyArrayDyn::from_owned_array(py, array)
}

//! The one conversion of the core's serde records to Python: structs and
//! maps as dicts, lists of numbers or bools as numpy arrays, other lists as
//! lists; [`columns`] stacks the records of a batch field by field
//! (`(B,)` and `(B, A)` arrays), as the vector wrappers publish them.

use std::borrow::Cow;
use std::sync::Mutex;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyDict, PyList, PyString};
use serde::Serialize;

use safedec_core::tree::{to_tree, Tree};

fn tree_of<T: Serialize + ?Sized>(value: &T) -> PyResult<Tree> {
    to_tree(value).map_err(|e| PyTypeError::new_err(format!("internal error converting a record: {e}")))
}

/// `value` as a Python object (see the module docs).
pub(crate) fn to_python<'py, T: Serialize + ?Sized>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let tree = tree_of(value)?;
    with_keys(py, |keys| convert(py, keys, &tree))
}

/// The records `rows` of a batch as one object of the same keys whose leaves are stacked along a first axis.
pub(crate) fn columns<'py, T: Serialize>(py: Python<'py>, rows: &[T]) -> PyResult<Bound<'py, PyAny>> {
    let trees = rows.iter().map(tree_of).collect::<PyResult<Vec<_>>>()?;
    with_keys(py, |keys| stack(py, keys, &trees.iter().collect::<Vec<_>>()))
}

/// The keys of records as Python strings, each made once: records are written every step, and
/// making (and interning) their keys anew was most of their cost. A struct's field names are
/// `&'static str`, found by address and length; a struct's dict starts as a copy of a template
/// holding its keys, which skips the resizes of filling an empty dict.
#[derive(Default)]
struct KeyCache {
    fields: Vec<((usize, usize), Py<PyString>)>,
    /// Per struct (the addresses of its field names, in order), a dict of its keys and the keys.
    templates: Vec<(Vec<(usize, usize)>, Py<PyDict>, Vec<Py<PyString>>)>,
}

/// Locked once per conversion.
fn with_keys<R>(py: Python<'_>, f: impl FnOnce(&mut KeyCache) -> R) -> R {
    static KEYS: PyOnceLock<Mutex<KeyCache>> = PyOnceLock::new();
    let cache = KEYS.get_or_init(py, || Mutex::new(KeyCache::default()));
    // try_lock: a conversion re-entered from Python (a finalizer run by an allocation) makes its keys afresh
    match cache.try_lock() {
        Ok(mut keys) => f(&mut keys),
        Err(_) => f(&mut KeyCache::default()),
    }
}

const CACHED: usize = 1024;

fn key<'py>(py: Python<'py>, keys: &mut KeyCache, k: &Cow<'static, str>) -> Bound<'py, PyString> {
    let Cow::Borrowed(name) = k else { return PyString::intern(py, k) };
    let address = (name.as_ptr() as usize, name.len());
    if let Some((_, s)) = keys.fields.iter().find(|(a, _)| *a == address) {
        return s.bind(py).clone();
    }
    let s = PyString::intern(py, name);
    if keys.fields.len() < CACHED {
        keys.fields.push((address, s.clone().unbind()));
    }
    s
}

/// The template of the struct whose fields are `entries` (made on first sight; None for a map of owned keys).
fn template(py: Python<'_>, keys: &mut KeyCache, entries: &[(Cow<'static, str>, Tree)]) -> PyResult<Option<usize>> {
    let address = |k: &Cow<'static, str>| if let Cow::Borrowed(name) = k { Some((name.as_ptr() as usize, name.len())) } else { None };
    let same = |id: &[(usize, usize)]| id.len() == entries.len() && id.iter().zip(entries).all(|(a, (k, _))| address(k) == Some(*a));
    if let Some(i) = keys.templates.iter().position(|(id, ..)| same(id)) {
        return Ok(Some(i));
    }
    let Some(id) = entries.iter().map(|(k, _)| address(k)).collect::<Option<Vec<_>>>().filter(|id| !id.is_empty()) else { return Ok(None) };
    if keys.templates.len() >= CACHED {
        return Ok(None);
    }
    let (template, names) = (PyDict::new(py), entries.iter().map(|(k, _)| key(py, keys, k).unbind()).collect::<Vec<_>>());
    for name in &names {
        template.set_item(name.bind(py), py.None())?;
    }
    keys.templates.push((id, template.unbind(), names));
    Ok(Some(keys.templates.len() - 1))
}

/// The fields of `value` (a struct) set into `dict`, as a wrapper writes its record into the env's info.
pub(crate) fn write_into<T: Serialize + ?Sized>(py: Python<'_>, value: &T, dict: &Bound<'_, PyDict>) -> PyResult<()> {
    let Tree::Map(entries) = tree_of(value)? else {
        return Err(PyTypeError::new_err("internal error: a record that is not a struct"));
    };
    with_keys(py, |keys| {
        for (k, v) in &entries {
            dict.set_item(key(py, keys, k), convert(py, keys, v)?)?;
        }
        Ok(())
    })
}

fn convert<'py>(py: Python<'py>, keys: &mut KeyCache, t: &Tree) -> PyResult<Bound<'py, PyAny>> {
    Ok(match t {
        Tree::None => py.None().into_bound(py),
        Tree::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Tree::Int(i) => i.into_pyobject(py)?.into_any(),
        Tree::Float(v) => v.into_pyobject(py)?.into_any(),
        Tree::Str(s) => PyString::new(py, s).into_any(),
        Tree::List(items) => match array(py, items.iter(), &[items.len()])? {
            Some(a) => a,
            None => PyList::new(py, items.iter().map(|i| convert(py, keys, i)).collect::<PyResult<Vec<_>>>()?)?.into_any(),
        },
        Tree::Map(entries) => {
            let values = entries.iter().map(|(_, v)| convert(py, keys, v)).collect::<PyResult<Vec<_>>>()?;
            match template(py, keys, entries)? {
                Some(i) => {
                    let (_, dict, names) = &keys.templates[i];
                    let d = dict.bind(py).copy()?;
                    for (name, v) in names.iter().zip(values) {
                        d.set_item(name.bind(py), v)?;
                    }
                    d.into_any()
                }
                None => {
                    let d = PyDict::new(py);
                    for ((k, _), v) in entries.iter().zip(values) {
                        d.set_item(key(py, keys, k), v)?;
                    }
                    d.into_any()
                }
            }
        }
    })
}

/// Leaves of one kind (all floats, all bools or all ints) as an array of `shape`; None otherwise.
fn array<'a, 'py>(py: Python<'py>, leaves: impl Iterator<Item = &'a Tree> + Clone, shape: &[usize]) -> PyResult<Option<Bound<'py, PyAny>>> {
    macro_rules! of {
        ($variant:ident) => {{
            let values: Option<Vec<_>> = leaves.clone().map(|t| if let Tree::$variant(v) = t { Some(*v) } else { None }).collect();
            // copied into numpy's own memory: handing numpy the Vec (`from_vec`) costs a capsule object per array
            match values {
                Some(v) if shape.len() == 1 => Some(PyArray1::from_slice(py, &v).into_any()),
                Some(v) => Some(PyArray1::from_slice(py, &v).reshape(shape)?.into_any()),
                None => None,
            }
        }};
    }
    Ok(match leaves.clone().next() {
        Some(Tree::Float(_)) => of!(Float),
        Some(Tree::Bool(_)) => of!(Bool),
        Some(Tree::Int(_)) => of!(Int),
        _ => None,
    })
}

fn stack<'py>(py: Python<'py>, keys: &mut KeyCache, rows: &[&Tree]) -> PyResult<Bound<'py, PyAny>> {
    match rows.first() {
        Some(Tree::Map(first)) => {
            let d = PyDict::new(py);
            for (i, (k, _)) in first.iter().enumerate() {
                let column = rows
                    .iter()
                    .map(|r| match r {
                        Tree::Map(e) if e.get(i).is_some_and(|(key, _)| key == k) => Ok(&e[i].1),
                        _ => Err(PyTypeError::new_err(format!("internal error: the batch's records differ at `{k}`"))),
                    })
                    .collect::<PyResult<Vec<_>>>()?;
                d.set_item(key(py, keys, k), stack(py, keys, &column)?)?;
            }
            Ok(d.into_any())
        }
        Some(Tree::List(first)) => {
            let width = first.len();
            let leaves: Option<Vec<&Tree>> =
                rows.iter().map(|r| match r { Tree::List(l) if l.len() == width => Some(l.iter()), _ => None }).try_fold(Vec::new(), |mut acc, l| {
                    acc.extend(l?);
                    Some(acc)
                });
            if let Some(a) = leaves.map(|l| array(py, l.iter().copied(), &[rows.len(), width])).transpose()?.flatten() {
                return Ok(a);
            }
            Ok(PyList::new(py, rows.iter().map(|r| convert(py, keys, r)).collect::<PyResult<Vec<_>>>()?)?.into_any())
        }
        _ => match array(py, rows.iter().copied(), &[rows.len()])? {
            Some(a) => Ok(a),
            None => Ok(PyList::new(py, rows.iter().map(|r| convert(py, keys, r)).collect::<PyResult<Vec<_>>>()?)?.into_any()),
        },
    }
}

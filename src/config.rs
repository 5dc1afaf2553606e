//! Python classes `ShieldConfig` and `Pose` over `safedec_core::shield::ShieldConfig`
//! and `safedec_core::model::Pose`: the one conversion of a shield's settings
//! from and to Python (through the schema's JSON form; numbers that JSON
//! cannot hold, inf and NaN, travel as the strings the schema reads).

use pyo3::exceptions::{PyAttributeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::{Map, Number, Value};

use safedec_core::floats;
use safedec_core::model::Pose;
use safedec_core::shield::ShieldConfig;

use crate::errors::IntoPyResult;

/// A Python value as JSON: None, bool, int, float (inf/NaN as "inf"/"-inf"/"nan"),
/// str, dicts with str keys, and sequences (lists, tuples, arrays).
pub(crate) fn to_json(obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut m = Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| PyTypeError::new_err(format!("dict keys must be strings, got {k}")))?;
            m.insert(key, to_json(&v)?);
        }
        return Ok(Value::Object(m));
    }
    // the common exact types first: a failed hasattr below raises (and clears) an AttributeError
    if obj.is_exact_instance_of::<PyFloat>() {
        return Ok(float(obj.extract()?));
    }
    if let Ok(items) = obj.cast::<PyList>() {
        return Ok(Value::Array(items.iter().map(|i| to_json(&i)).collect::<PyResult<_>>()?));
    }
    if obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")? && !obj.hasattr("__len__")? {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::Number(i.into()));
        }
    }
    if obj.is_instance_of::<PyFloat>() || obj.hasattr("__float__")? && !obj.hasattr("__len__")? {
        return Ok(float(obj.extract()?));
    }
    if let Ok(items) = obj.try_iter() {
        return Ok(Value::Array(items.map(|i| to_json(&i?)).collect::<PyResult<_>>()?));
    }
    Err(PyTypeError::new_err(format!("expected a number, a string, a bool, None, a list or a dict; got {}", obj.get_type().name()?)))
}

/// A number as JSON (inf and NaN as the strings the schema reads).
fn float(v: f64) -> Value {
    match floats::encode(v) {
        Ok(x) => Number::from_f64(x).map_or(Value::Null, Value::Number),
        Err(text) => Value::String(text.into()),
    }
}

/// JSON as a Python value (the strings "inf", "-inf", "nan" as floats: the schema has no text setting of those values).
pub(crate) fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match n.as_i64() {
            Some(i) => i.into_pyobject(py)?.into_any(),
            None => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => match floats::from_text(s) {
            Some(v) => v.into_pyobject(py)?.into_any(),
            None => PyString::new(py, s).into_any(),
        },
        Value::Array(items) => PyList::new(py, items.iter().map(|i| to_py(py, i)).collect::<PyResult<Vec<_>>>()?)?.into_any(),
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, v) in m {
                d.set_item(k, to_py(py, v)?)?;
            }
            d.into_any()
        }
    })
}

/// A shield's settings: `ShieldConfig(mode="hcd", **options)`, the one
/// schema `Shield`, `VectorShield`, the wrappers and `safedec eval` take.
///
/// `mode`: "unconstrained", "filter", "hcd", "rcd", or a preset ("hcd_keep"
/// = hcd + keep_mass, "hcd_novel" = hcd + keep_mass + novelty=1,
/// "rcd_bounded" = rcd + bias="bounded", "rcd_keep" = rcd + bias="bounded" +
/// keep_mass + novelty=1). Options: `keep_mass`, `keep`, `novelty`,
/// `novelty_cell`, `bias`, `margin`, `alpha`, `beta`, `horizon`, `fallback`,
/// `in_place`, `enforce`, `aggregate`, `max_sequences`, `budget_ms`, `rule`,
/// `cost`, `ranges`, `margins`, `fault`; an option the mode does not use is
/// refused. `to_dict()` gives every field (the preset expanded).
///
/// >>> import safedec_env as sd
/// >>> sd.ShieldConfig(mode="hcd_novel").to_dict()["novelty"]
/// 1.0
#[pyclass(module = "safedec_env._core", name = "ShieldConfig", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyShieldConfig {
    pub(crate) inner: ShieldConfig,
}

impl PyShieldConfig {
    /// The settings of `config` (if any) updated by `options` (a dict of keyword arguments), checked by the core.
    pub(crate) fn merged(config: Option<&PyShieldConfig>, options: Option<&Bound<'_, PyDict>>) -> PyResult<ShieldConfig> {
        let mut map = config.map(|c| c.inner.to_options()).unwrap_or_default();
        if let Some(o) = options {
            if config.is_some() && o.contains("mode")? {
                // a preset given beside a config sets its options afresh
                map = Map::new();
                map.extend(config.map(|c| c.inner.to_options()).unwrap_or_default().into_iter().filter(|(k, _)| !matches!(k.as_str(), "mode" | "keep_mass" | "novelty" | "bias")));
            }
            for (k, v) in o.iter() {
                let key: String = k.extract().map_err(|_| PyTypeError::new_err(format!("setting names are strings, got {k}")))?;
                let value = if key == "ranges" && !v.is_none() {
                    // the spec's own reading of ranges (its errors say what to fix); None bounds are unbounded
                    let ranges = crate::spec::ranges_from(Some(&v))?.unwrap_or_default();
                    Value::Object(ranges.into_iter().map(|(name, lo, hi)| (name, Value::Array(vec![float(lo), float(hi)]))).collect())
                } else if key == "horizon" && !v.is_none() {
                    Value::Number(crate::arrays::horizon_arg(&v)?.into())
                } else {
                    to_json(&v)?
                };
                map.insert(key, value);
            }
        }
        ShieldConfig::from_options(map).py()
    }
}

#[pymethods]
impl PyShieldConfig {
    #[new]
    #[pyo3(signature = (**options))]
    fn new(options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let inner = Self::merged(None, options)?;
        inner.decoding().validate().py()?;
        Ok(PyShieldConfig { inner })
    }

    /// Every setting as a dict (presets expanded into mode and options).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = to_py(py, &Value::Object(self.inner.to_options()))?;
        // ranges as the spec writes them: name -> (lo, hi)
        if let Some(ranges) = d.get_item("ranges")?.cast::<PyDict>().ok() {
            for (name, pair) in ranges.iter() {
                ranges.set_item(name, PyTuple::new(py, pair.try_iter()?.collect::<PyResult<Vec<_>>>()?)?)?;
            }
        }
        Ok(d)
    }

    /// A copy with `options` changed.
    #[pyo3(signature = (**options))]
    fn replace(&self, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(PyShieldConfig { inner: Self::merged(Some(self), options)? })
    }

    /// Raises what `Shield(spec, n_actions=n_actions, pose=pose, config=self)` would of these settings
    /// (the checks that need no spec): a wrapper refuses bad settings before its first episode's spec exists.
    #[pyo3(signature = (n_actions, pose=None))]
    fn validate(&self, n_actions: usize, pose: Option<PyRef<'_, PyPose>>) -> PyResult<()> {
        self.inner.validate(n_actions, pose.as_deref().map(|p| &p.inner)).py()
    }

    /// A setting by name (`config.margin`), as `to_dict()` gives it.
    fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let values = self.to_dict(py)?.cast_into::<PyDict>()?;
        values.get_item(name)?.ok_or_else(|| {
            let names = self.inner.to_options().keys().cloned().collect::<Vec<_>>();
            PyAttributeError::new_err(format!(
                "ShieldConfig has no setting `{name}`{}",
                safedec_core::suggest::did_you_mean(name, names.iter().map(String::as_str))
            ))
        })
    }

    /// The mode with its options, as tables name it ("hcd_novel", "rcd", ...).
    #[getter]
    fn label(&self) -> String {
        self.inner.label()
    }

    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.mode.as_str()
    }

    /// Only the settings that differ from the defaults, as `ShieldConfig(...)` would be written.
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let defaults = ShieldConfig::default().to_options();
        let mut parts = vec![format!("mode='{}'", self.inner.mode.as_str())];
        let values = self.to_dict(py)?;
        for (k, v) in self.inner.to_options() {
            if k != "mode" && defaults.get(&k) != Some(&v) {
                parts.push(format!("{k}={}", values.get_item(&k)?.repr()?));
            }
        }
        Ok(format!("ShieldConfig({})", parts.join(", ")))
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let options = slf.get().to_dict(py)?;
        let build = py.import("safedec_env._core")?.getattr("_config_from_dict")?;
        (build, (options,)).into_pyobject(py)
    }
}

/// Rebuilds a pickled `ShieldConfig`.
#[pyfunction]
fn _config_from_dict(options: &Bound<'_, PyDict>) -> PyResult<PyShieldConfig> {
    Ok(PyShieldConfig { inner: PyShieldConfig::merged(None, Some(options))? })
}

/// Which state components are a position and which one is a heading that
/// wraps (radians): what the novelty term and the fault rule need of a
/// model. The Unicycle declares its own; pass one with any other model,
/// `Shield(spec, n_actions=A, pose=sd.Pose(position=(0, 1), heading=2))`.
#[pyclass(module = "safedec_env._core", name = "Pose", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyPose {
    pub(crate) inner: Pose,
}

#[pymethods]
impl PyPose {
    #[new]
    #[pyo3(signature = (position, heading=None))]
    fn new(position: Vec<usize>, heading: Option<usize>) -> PyResult<Self> {
        Ok(PyPose { inner: Pose::new(position, heading).py()? })
    }
    #[getter]
    fn position(&self) -> Vec<usize> {
        self.inner.position.clone()
    }
    #[getter]
    fn heading(&self) -> Option<usize> {
        self.inner.heading
    }
    fn __repr__(&self) -> String {
        let heading = self.inner.heading.map_or("None".to_string(), |h| h.to_string());
        format!("Pose(position={:?}, heading={heading})", self.inner.position)
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let p = &slf.get().inner;
        (slf.get_type(), (p.position.clone(), p.heading)).into_pyobject(py)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyShieldConfig>()?;
    m.add_class::<PyPose>()?;
    m.add_function(wrap_pyfunction!(_config_from_dict, m)?)?;
    Ok(())
}

//! Python values to TOML (scene sections) and JSON (BSSRDF queries), and JSON (reports) to Python.
//!
//! Numbers keep their kind: Python `bool`, `int` and `float` become TOML booleans, integers and floats,
//! so that the scene's own checks see what a TOML file would give them ("`camera.width` = 0 must be at
//! least 1", "invalid type: floating point `64.5`, expected i64"). numpy arrays and scalars (and
//! anything else with a `tolist()`, such as JAX arrays) are converted through `tolist()` first.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;

/// The Python value as TOML; `key` (`section.key`) names it in messages.
pub fn toml_value(obj: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    let bad = |what: &str| {
        PyValueError::new_err(format!("invalid scene: `{key}` = {}: {what}", repr(obj)))
    };
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        let i: i64 = obj
            .extract()
            .map_err(|_| bad("an integer beyond the 64-bit range"))?;
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(toml::Value::Float(f.value()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(toml::Value::String(s.extract::<String>()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(d, Some(key))?));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<toml::Value>> = obj
            .try_iter()?
            .map(|item| toml_value(&item?, key))
            .collect();
        return Ok(toml::Value::Array(items?));
    }
    if obj.hasattr("tolist")? {
        return toml_value(&obj.call_method0("tolist")?, key);
    }
    Err(bad("expected a number, a string, a list or a table"))
}

/// A Python dict of TOML keys as a TOML table (`prefix` is the table's own key, for messages).
pub fn toml_table(dict: &Bound<'_, PyDict>, prefix: Option<&str>) -> PyResult<toml::Table> {
    let mut table = toml::Table::new();
    for (k, v) in dict.iter() {
        let name: String = k.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "invalid scene: the key {} is not a string",
                repr(&k)
            ))
        })?;
        let key = match prefix {
            Some(p) => format!("{p}.{name}"),
            None => name.clone(),
        };
        table.insert(name, toml_value(&v, &key)?);
    }
    Ok(table)
}

/// A Python value that has no JSON equivalent.
pub enum NotJson {
    /// A float that is NaN or infinite.
    NonFinite(f64),
    /// Another kind of object (its `repr`).
    Other(String),
}

/// The Python value as JSON (for the parser of the queries file, which then checks every field).
pub fn json_value(obj: &Bound<'_, PyAny>) -> Result<Value, NotJson> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        // An integer beyond 64 bits: as the float it is closest to (JSON numbers have no size).
        let x: f64 = obj.extract().map_err(|_| NotJson::Other(repr(obj)))?;
        return finite_json(x);
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return finite_json(f.value());
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| NotJson::Other(repr(&k)))?;
            map.insert(key, json_value(&v)?);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let iter = obj.try_iter().map_err(|_| NotJson::Other(repr(obj)))?;
        let mut items = Vec::new();
        for item in iter {
            items.push(json_value(&item.map_err(|_| NotJson::Other(repr(obj)))?)?);
        }
        return Ok(Value::Array(items));
    }
    if obj.hasattr("tolist").unwrap_or(false)
        && let Ok(list) = obj.call_method0("tolist")
    {
        return json_value(&list);
    }
    Err(NotJson::Other(repr(obj)))
}

fn finite_json(x: f64) -> Result<Value, NotJson> {
    serde_json::Number::from_f64(x)
        .map(Value::Number)
        .ok_or(NotJson::NonFinite(x))
}

/// A JSON value (a serialised report) as Python objects: objects as dicts, arrays as lists.
pub fn py_value<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => PyFloat::new(py, n.as_f64().unwrap_or(f64::NAN)).into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(py_value(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, py_value(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// A serialisable value (a report) as Python objects, through its JSON form.
pub fn to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let json = serde_json::to_value(value)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("cannot encode: {e}")))?;
    py_value(py, &json)
}

/// `repr(obj)`, or a placeholder if even that fails.
pub fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<object>".into())
}

//! `bssrdf`: a model and its derivatives at a list of queries (the command line's `sssfit bssrdf`).

use crate::convert::{NotJson, json_value};
use crate::errors::{self, parse};
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde_json::Value;
use sssfit::models::BssrdfKind;
use sssfit::models::queries::{QueryError, QueryResult, evaluate, parse_queries};

/// One query as JSON; a value with no JSON form is reported as the queries parser reports a bad
/// field (`query 3: field `sigma_a`: NaN is not a finite number`).
fn query_json(index: usize, item: &Bound<'_, PyAny>) -> PyResult<Value> {
    let invalid = |field: String, problem: String| {
        errors::input(QueryError::Invalid {
            index,
            field,
            problem,
        })
    };
    let problem = |e: NotJson| match e {
        NotJson::NonFinite(x) => format!("{x} is not a finite number"),
        NotJson::Other(repr) => format!("expected a number or an array of 3 numbers, found {repr}"),
    };
    match item.cast::<PyDict>() {
        Ok(dict) => {
            let mut map = serde_json::Map::new();
            for (k, v) in dict.iter() {
                let field: String = k
                    .extract()
                    .map_err(|_| invalid("-".into(), "a key is not a string".into()))?;
                let value = json_value(&v).map_err(|e| invalid(field.clone(), problem(e)))?;
                map.insert(field, value);
            }
            Ok(Value::Object(map))
        }
        // Not a dict: the parser says so ("the query is not a JSON object").
        Err(_) => Ok(json_value(item).unwrap_or(Value::Null)),
    }
}

/// Evaluate `model` (`"directional"` or `"dipole"`) at every query: a sequence of dicts with the
/// numbers `sigma_a`, `sigma_s` (mm^-1), `g`, `eta` and the 3-vectors `xi`, `ni`, `wi`, `xo`, `no`,
/// `wo` (the format of `sssfit bssrdf --queries`). Returns a dict of arrays, one value per query:
/// `sd`, `s`, `dsd_dsigma_a`, `dsd_dsigma_s`, `ds_dsigma_a`, `ds_dsigma_s`.
#[pyfunction]
pub fn bssrdf<'py>(
    py: Python<'py>,
    model: &str,
    queries: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    // 1. Every query, checked by the command line's parser.
    let model: BssrdfKind = parse(model)?;
    let json = match queries.try_iter() {
        Ok(items) if !queries.is_instance_of::<PyDict>() => {
            let mut json = Vec::new();
            for (index, item) in items.enumerate() {
                json.push(query_json(index, &item?)?);
            }
            Value::Array(json)
        }
        _ => Value::Null,
    };
    let queries = parse_queries(&json.to_string()).map_err(errors::input)?;
    // 2. The evaluation, in parallel without the GIL: the command line's, the same bytes.
    let results: Vec<QueryResult> = py.detach(|| evaluate(model, &queries));
    // 3. One array per output field.
    let column = |f: &dyn Fn(&QueryResult) -> f64| -> Bound<'py, PyArray1<f64>> {
        results.iter().map(f).collect::<Vec<f64>>().into_pyarray(py)
    };
    let d = PyDict::new(py);
    d.set_item("sd", column(&|r| r.sd))?;
    d.set_item("s", column(&|r| r.s))?;
    d.set_item("dsd_dsigma_a", column(&|r| r.dsd_dsigma_a))?;
    d.set_item("dsd_dsigma_s", column(&|r| r.dsd_dsigma_s))?;
    d.set_item("ds_dsigma_a", column(&|r| r.ds_dsigma_a))?;
    d.set_item("ds_dsigma_s", column(&|r| r.ds_dsigma_s))?;
    Ok(d)
}

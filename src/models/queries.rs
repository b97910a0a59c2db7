//! The queries format of `sssfit bssrdf --queries` (and of Python's `bssrdf`): a JSON array of objects
//! with the numbers `sigma_a`, `sigma_s` (mm^-1), `g`, `eta` and the 3-arrays `xi`, `ni`, `wi`, `xo`,
//! `no`, `wo` (mm; outward normals; `wi` from `x_i` toward the light, `wo` from `x_o` toward the
//! camera; directions and normals normalised on input), each checked with the index and field of a bad
//! one; and their evaluation with derivatives.

use super::{BssrdfKind, ClassicDipole, DirectionalDipole, Query, bssrdf_wrt_sigma_many};
use crate::lanes::Kernel;
use crate::material::Material;
use glam::DVec3;
use serde_json::{Map, Value};

/// One validated query: the material and the geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialQuery {
    /// The material.
    pub material: Material,
    /// The geometry (normals and directions normalised).
    pub query: Query,
}

/// A query of a queries file that is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// The file is not valid JSON (the message has the line and column).
    #[error("not valid JSON: {0}")]
    Malformed(String),
    /// The file is valid JSON but not an array.
    #[error("the queries are not a JSON array of objects")]
    NotAnArray,
    /// A query is invalid; `index` is its 0-based position in the array.
    #[error("query {index}: field `{field}`: {problem}")]
    Invalid {
        /// 0-based index of the query.
        index: usize,
        /// The offending field (`-` for the query as a whole).
        field: String,
        /// What is wrong.
        problem: String,
    },
}

const FIELDS: [&str; 10] = [
    "sigma_a", "sigma_s", "g", "eta", "xi", "ni", "wi", "xo", "no", "wo",
];

/// Parse and validate a queries file (the format of `sssfit bssrdf --queries`).
pub fn parse_queries(text: &str) -> Result<Vec<MaterialQuery>, QueryError> {
    let value: Value =
        serde_json::from_str(text).map_err(|e| QueryError::Malformed(e.to_string()))?;
    let Value::Array(items) = value else {
        return Err(QueryError::NotAnArray);
    };
    items
        .iter()
        .enumerate()
        .map(|(index, item)| parse_query(index, item))
        .collect()
}

fn parse_query(index: usize, item: &Value) -> Result<MaterialQuery, QueryError> {
    let invalid = |field: &str, problem: String| QueryError::Invalid {
        index,
        field: field.to_string(),
        problem,
    };
    let Value::Object(map) = item else {
        return Err(invalid("-", "the query is not a JSON object".into()));
    };
    if let Some(unknown) = map.keys().find(|k| !FIELDS.contains(&k.as_str())) {
        return Err(invalid(
            unknown,
            format!("unknown field (expected: {})", FIELDS.join(", ")),
        ));
    }
    let number = |field: &str| number_field(map, field).map_err(|p| invalid(field, p));
    let vector =
        |field: &str, unit: bool| vector_field(map, field, unit).map_err(|p| invalid(field, p));
    let (sigma_a, sigma_s, g, eta) = (
        number("sigma_a")?,
        number("sigma_s")?,
        number("g")?,
        number("eta")?,
    );
    let material = Material::new(sigma_a, sigma_s, g, eta).map_err(|e| match e {
        crate::material::MaterialError::NotFinite { field, .. }
        | crate::material::MaterialError::OutOfRange { field, .. } => invalid(field, e.to_string()),
    })?;
    let query = Query {
        xi: vector("xi", false)?,
        ni: vector("ni", true)?,
        wi: vector("wi", true)?,
        xo: vector("xo", false)?,
        no: vector("no", true)?,
        wo: vector("wo", true)?,
    };
    Ok(MaterialQuery { material, query })
}

fn number_field(map: &Map<String, Value>, field: &str) -> Result<f64, String> {
    match map.get(field) {
        None => Err("missing".into()),
        Some(v) => to_finite(v),
    }
}

fn to_finite(v: &Value) -> Result<f64, String> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        Some(x) => Err(format!("{x} is not a finite number")),
        None => Err(format!("expected a number, found {v}")),
    }
}

fn vector_field(map: &Map<String, Value>, field: &str, unit: bool) -> Result<DVec3, String> {
    let v = map.get(field).ok_or("missing")?;
    let items = v
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(|| format!("expected an array of 3 numbers, found {v}"))?;
    let mut xyz = [0.0; 3];
    for (slot, item) in xyz.iter_mut().zip(items) {
        *slot = to_finite(item)?;
    }
    let vector = DVec3::from_array(xyz);
    if unit {
        // Directions and normals are normalised; one of zero length (or too small to normalise) has no
        // direction.
        let n = vector.try_normalize();
        n.ok_or_else(|| format!("{vector} has zero length and no direction"))
    } else {
        Ok(vector)
    }
}

/// The results for one query, in the order and with the names of the output format.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct QueryResult {
    /// The spatial part: the directional dipole's clamped `S_d`, or the classic dipole's `R_d / pi`.
    pub sd: f64,
    /// The full BSSRDF `T12 S_d T21`.
    pub s: f64,
    /// `dS_d / dsigma_a`.
    pub dsd_dsigma_a: f64,
    /// `dS_d / dsigma_s`.
    pub dsd_dsigma_s: f64,
    /// `dS / dsigma_a`.
    pub ds_dsigma_a: f64,
    /// `dS / dsigma_s`.
    pub ds_dsigma_s: f64,
}

/// Evaluate `model` at every query: `S_d`, `S` and their derivatives with respect to sigma, in lanes
/// on the best instruction set of this CPU (agreeing with the one-at-a-time evaluation to rounding).
pub fn evaluate(model: BssrdfKind, queries: &[MaterialQuery]) -> Vec<QueryResult> {
    let cases: Vec<(Material, Query)> = queries.iter().map(|mq| (mq.material, mq.query)).collect();
    let kernel = Kernel::best();
    let results = match model {
        BssrdfKind::Directional => bssrdf_wrt_sigma_many(&DirectionalDipole, &cases, kernel),
        BssrdfKind::Dipole => bssrdf_wrt_sigma_many(&ClassicDipole, &cases, kernel),
    };
    results
        .into_iter()
        .map(|(sd, s)| QueryResult {
            sd: sd.value,
            s: s.value,
            dsd_dsigma_a: sd.gradient[0],
            dsd_dsigma_s: sd.gradient[1],
            ds_dsigma_a: s.gradient[0],
            ds_dsigma_s: s.gradient[1],
        })
        .collect()
}

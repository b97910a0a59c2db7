//! `sssfit bssrdf`: evaluate a model and its derivatives at the queries of a JSON file.

use super::CliError;
use crate::lanes::Kernel;
use crate::material::Material;
use crate::models::{ClassicDipole, DirectionalDipole, ModelKind, Query, bssrdf_wrt_sigma_many};
use glam::DVec3;
use serde_json::{Map, Value};
use std::path::PathBuf;

/// Arguments of `sssfit bssrdf`.
#[derive(Debug, clap::Args)]
pub struct BssrdfArgs {
    /// The model: `directional` (Frisvad et al. 2014) or `dipole` (Jensen et al. 2001).
    #[arg(long)]
    pub model: ModelKind,
    /// A JSON array of queries: objects with the numbers `sigma_a`, `sigma_s` (mm^-1), `g`, `eta` and
    /// the 3-arrays `xi`, `ni`, `wi`, `xo`, `no`, `wo` (mm; outward normals; `wi` toward the light, `wo`
    /// toward the camera).
    #[arg(long)]
    pub queries: PathBuf,
    /// Where to write the JSON results (default: standard output).
    #[arg(long)]
    pub output: Option<PathBuf>,
}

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
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct QueryResult {
    sd: f64,
    s: f64,
    dsd_dsigma_a: f64,
    dsd_dsigma_s: f64,
    ds_dsigma_a: f64,
    ds_dsigma_s: f64,
}

/// Evaluate `model` at every query: `S_d`, `S` and their derivatives with respect to sigma, in lanes
/// on the best instruction set of this CPU (agreeing with the one-at-a-time evaluation to rounding).
fn evaluate(model: ModelKind, queries: &[MaterialQuery]) -> Vec<QueryResult> {
    let cases: Vec<(Material, Query)> = queries.iter().map(|mq| (mq.material, mq.query)).collect();
    let kernel = Kernel::best();
    let results = match model {
        ModelKind::Directional => bssrdf_wrt_sigma_many(&DirectionalDipole, &cases, kernel),
        ModelKind::Dipole => bssrdf_wrt_sigma_many(&ClassicDipole, &cases, kernel),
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

pub(super) fn run(args: &BssrdfArgs) -> Result<(), CliError> {
    let text = std::fs::read_to_string(&args.queries).map_err(|e| {
        CliError::Input(format!(
            "cannot read the queries file {}: {e}",
            args.queries.display()
        ))
    })?;
    let queries = parse_queries(&text)
        .map_err(|e| CliError::Input(format!("{}: {e}", args.queries.display())))?;
    let results = evaluate(args.model, &queries);
    let mut json = serde_json::to_string_pretty(&results)
        .map_err(|e| CliError::Failure(format!("cannot encode the results: {e}")))?;
    json.push('\n');
    match &args.output {
        Some(path) => crate::io::write_bytes_atomic(path, json.as_bytes())?,
        None => {
            use std::io::Write;
            std::io::stdout()
                .lock()
                .write_all(json.as_bytes())
                .map_err(|e| CliError::Failure(format!("cannot write to standard output: {e}")))?;
        }
    }
    Ok(())
}

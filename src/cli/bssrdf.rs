//! `sssfit bssrdf`: evaluate a model and its derivatives at the queries of a JSON file.

use super::CliError;
use crate::models::BssrdfKind;
use crate::models::queries::{evaluate, parse_queries};
use std::path::PathBuf;

/// Arguments of `sssfit bssrdf`.
#[derive(Debug, clap::Args)]
pub struct BssrdfArgs {
    /// The model: `directional` (Frisvad et al. 2014) or `dipole` (Jensen et al. 2001).
    #[arg(long)]
    pub model: BssrdfKind,
    /// A JSON array of queries: objects with the numbers `sigma_a`, `sigma_s` (mm^-1), `g`, `eta` and
    /// the 3-arrays `xi`, `ni`, `wi`, `xo`, `no`, `wo` (mm; outward normals; `wi` toward the light, `wo`
    /// toward the camera).
    #[arg(long)]
    pub queries: PathBuf,
    /// Where to write the JSON results (default: standard output).
    #[arg(long)]
    pub output: Option<PathBuf>,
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

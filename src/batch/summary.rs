//! The summary of a batch: every job of the manifest with its status, wall time and error, and for a
//! fit its estimates and standard errors (from its JSON report), read from the jobs' records alone.

use super::read_record;
use super::{BatchError, DONE_MARKER, Manifest, SUMMARY_FILES, Status, failure_path, last_line};
use std::path::Path;

/// The estimates of one channel of a fit, as its report gives them.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The channel (`R,G,B` when the three were equal and fitted once).
    pub channel: String,
    /// `sigma_a` (mm^-1).
    pub sigma_a: f64,
    /// Its standard error (mm^-1); `None` where the report has none.
    pub stderr_sigma_a: Option<f64>,
    /// `sigma_s` (mm^-1).
    pub sigma_s: f64,
    /// Its standard error (mm^-1); `None` where the report has none.
    pub stderr_sigma_s: Option<f64>,
    /// Whether the fit converged.
    pub converged: bool,
}

/// One job of the summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SummaryRow {
    /// The job's name.
    pub name: String,
    /// Its command.
    pub command: String,
    /// `done`, `failed`, or `pending` (not run, or changed since it ran).
    pub status: Status,
    /// Its wall time (s), if it ran.
    pub seconds: Option<f64>,
    /// The child's exit code, if it ran and exited.
    pub exit_code: Option<i32>,
    /// What went wrong: a failure's standard error, or a finished fit's unreadable report.
    pub error: Option<String>,
    /// A fit's estimates, one per fitted channel (empty for other commands).
    pub estimates: Vec<Estimate>,
}

/// The summary of every job of a manifest, in its order.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// The jobs.
    pub jobs: Vec<SummaryRow>,
}

impl Summary {
    /// The summary of `manifest`'s jobs from their records in `out`: a job is done if its folder's done
    /// marker is that of the job as the manifest now gives it, failed if its failure's record is, and
    /// pending otherwise.
    pub fn read(manifest: &Manifest, out: &Path) -> Summary {
        let jobs = manifest
            .jobs
            .iter()
            .zip(&manifest.reports)
            .map(|(job, report)| {
                let folder = out.join(&job.name);
                let done = read_record(&folder.join(DONE_MARKER));
                let failed = read_record(&failure_path(out, &job.name));
                let record = [failed, done].into_iter().flatten().find(|r| r.job == *job);
                let mut row = SummaryRow {
                    name: job.name.clone(),
                    command: job.command.clone(),
                    status: record.as_ref().map_or(Status::Pending, |r| r.status),
                    seconds: record.as_ref().map(|r| r.seconds),
                    exit_code: record.as_ref().and_then(|r| r.exit_code),
                    error: record.and_then(|r| r.error),
                    estimates: Vec::new(),
                };
                if let (Status::Done, Some(report)) = (row.status, report) {
                    let path = folder.join(report);
                    match estimates(&path) {
                        Ok(e) => row.estimates = e,
                        Err(e) => row.error = Some(format!("{}: {e}", path.display())),
                    }
                }
                row
            })
            .collect();
        Summary { jobs }
    }

    /// How many jobs have `status`.
    pub fn count(&self, status: Status) -> usize {
        self.jobs.iter().filter(|r| r.status == status).count()
    }

    /// Write `OUT/summary.csv` (one line per job, or per channel of a fit) and `OUT/summary.json`.
    pub fn write(&self, out: &Path) -> Result<(), BatchError> {
        let json = serde_json::to_string_pretty(self).expect("a summary serialises");
        crate::io::write_bytes_atomic(&out.join(SUMMARY_FILES[1]), json.as_bytes())?;
        crate::io::write_bytes_atomic(&out.join(SUMMARY_FILES[0]), self.csv().as_bytes())?;
        Ok(())
    }

    /// The CSV table: `name,command,status,seconds,exit_code,channel,sigma_a,stderr_sigma_a,sigma_s,
    /// stderr_sigma_s,converged,error` (the error's last line).
    pub fn csv(&self) -> String {
        let mut text = String::from(
            "name,command,status,seconds,exit_code,channel,sigma_a,stderr_sigma_a,sigma_s,\
             stderr_sigma_s,converged,error\n",
        );
        let number = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:e}"));
        for row in &self.jobs {
            let head = [
                quote(&row.name),
                quote(&row.command),
                row.status.name().to_string(),
                row.seconds.map_or(String::new(), |s| format!("{s:.3}")),
                row.exit_code.map_or(String::new(), |c| c.to_string()),
            ]
            .join(",");
            let error = quote(last_line(row.error.as_deref().unwrap_or("")));
            if row.estimates.is_empty() {
                text += &format!("{head},,,,,,,{error}\n");
            }
            for e in &row.estimates {
                text += &format!(
                    "{head},{},{},{},{},{},{},{error}\n",
                    quote(&e.channel),
                    number(Some(e.sigma_a)),
                    number(e.stderr_sigma_a),
                    number(Some(e.sigma_s)),
                    number(e.stderr_sigma_s),
                    e.converged
                );
            }
        }
        text
    }
}

/// A CSV field, quoted where it holds a comma, a quote or a line break.
fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

/// The estimates of every channel of the fit report at `path`.
fn estimates(path: &Path) -> Result<Vec<Estimate>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let channels = report["channels"]
        .as_array()
        .ok_or("the report has no `channels`")?;
    channels
        .iter()
        .map(|c| {
            let number = |key: &str| c[key].as_f64();
            Ok(Estimate {
                channel: c["name"].as_str().unwrap_or("").to_string(),
                sigma_a: number("sigma_a").ok_or("a channel without `sigma_a`")?,
                stderr_sigma_a: number("stderr_sigma_a"),
                sigma_s: number("sigma_s").ok_or("a channel without `sigma_s`")?,
                stderr_sigma_s: number("stderr_sigma_s"),
                converged: c["converged"].as_bool().unwrap_or(false),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_with_commas_and_quotes_are_quoted() {
        assert_eq!(quote("plain"), "plain");
        assert_eq!(quote("a,b"), "\"a,b\"");
        assert_eq!(quote("say \"x\""), "\"say \"\"x\"\"\"");
    }
}

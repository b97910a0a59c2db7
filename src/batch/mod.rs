//! Many runs of the command line from one manifest (`sssfit batch`, docs/batch.md).
//!
//! A manifest is a TOML file of `[[job]]` tables, each a `name`, a `command` of the command line and its
//! `args` as on the command line. Every job runs as a child process of the command line (the
//! [`Runner`]) in a temporary folder beside its destination, which is renamed to `OUT/NAME/` only when the
//! job succeeds: a job that fails or dies half-way leaves no `OUT/NAME/`. A finished job's folder holds
//! its done marker `job.json` (the job as the manifest gave it, its wall time), so that a rerun skips it
//! while the job is unchanged and runs it again once it changed. A failed job's record (its exit status
//! and standard error) is `OUT/.failed/NAME.json`, until it succeeds. The summary
//! (`OUT/summary.csv`, `OUT/summary.json`) is read from these records alone, so it is the same whether
//! the jobs ran in one process or one per task of a job array (`--index`).
//!
//! | file | what it holds |
//! |---|---|
//! | `mod.rs` | the jobs, their records, the errors, the batch run |
//! | `manifest.rs` | reading and validating a manifest; telling a job's inputs from its outputs |
//! | `job.rs` | one job: its temporary folder, the child process, the rename, the records |
//! | `summary.rs` | the summary table of every job, with the estimates of the fits |

mod job;
mod manifest;
mod summary;

use crate::progress::Progress;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use summary::{Estimate, Summary, SummaryRow};

/// The done marker of a finished job, in its folder.
pub const DONE_MARKER: &str = "job.json";
/// The standard output of a job, in its folder.
pub const STDOUT_FILE: &str = "stdout.txt";
/// The standard error of a job, in its folder.
pub const STDERR_FILE: &str = "stderr.txt";
/// The folder of the failed jobs' records, in the output folder.
pub const FAILED_FOLDER: &str = ".failed";
/// The names of the summary files, in the output folder.
pub const SUMMARY_FILES: [&str; 2] = ["summary.csv", "summary.json"];

/// A batch could not be read or run.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The manifest is malformed (nothing was run or written).
    #[error("manifest {}: {message}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong, naming the job.
        message: String,
    },
    /// A setting of the batch itself is wrong (`--index` out of range).
    #[error("{0}")]
    Setting(String),
    /// A file or folder of the batch could not be read, written or renamed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// A record could not be written.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
}

impl BatchError {
    /// The error of an I/O failure on `path`.
    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BatchError + '_ {
        move |source| BatchError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// One job of a manifest, as the manifest gives it: this is also the spec its done marker keeps.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Job {
    /// The name: the job's folder `OUT/NAME/`.
    pub name: String,
    /// The command of the command line (`fit`, `render`, ...).
    pub command: String,
    /// The command's own arguments, as on the command line.
    pub args: Vec<String>,
}

/// The path options of one command, by their long names without `--`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CommandPaths {
    /// Files or folders the command reads: relative to the manifest's folder.
    pub inputs: Vec<String>,
    /// Files or folders the command writes: relative to the job's folder, which they may not leave.
    pub outputs: Vec<String>,
}

/// What a batch needs to know of the command line: its commands and their path options, and how each
/// parses its arguments.
pub trait Commands {
    /// The path options of `command`, or `None` if it is not a command a job may run.
    fn paths(&self, command: &str) -> Option<&CommandPaths>;
    /// Check `args` as `command` parses them (before anything runs); the message on failure.
    fn check(&self, command: &str, args: &[String]) -> Result<(), String>;
}

impl Commands for BTreeMap<String, CommandPaths> {
    fn paths(&self, command: &str) -> Option<&CommandPaths> {
        self.get(command)
    }

    fn check(&self, _command: &str, _args: &[String]) -> Result<(), String> {
        Ok(())
    }
}

/// A validated manifest: its jobs with their arguments resolved.
#[derive(Debug, Clone)]
pub struct Manifest {
    /// The manifest file.
    pub path: PathBuf,
    /// The jobs, in the manifest's order.
    pub jobs: Vec<Job>,
    /// Per job, the arguments of its child process: inputs made absolute (from the manifest's
    /// folder), outputs left relative (the child runs in the job's folder).
    pub resolved: Vec<Vec<String>>,
    /// Per job, its output paths, relative to its folder.
    pub outputs: Vec<Vec<PathBuf>>,
    /// Per job, its fit report (the value of `--report` of a `fit`), relative to its folder.
    pub reports: Vec<Option<PathBuf>>,
}

/// How a job's command runs: the command line's executable, as a child process.
#[derive(Debug, Clone)]
pub struct Runner {
    /// The `sssfit` executable (the running one: `std::env::current_exe`).
    pub executable: PathBuf,
}

/// How a job ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// It succeeded: its folder and done marker exist.
    Done,
    /// It failed: its record is in `OUT/.failed/`.
    Failed,
    /// It has not run (only in a summary).
    Pending,
}

impl Status {
    /// The status in words, as the summary writes it.
    pub fn name(self) -> &'static str {
        match self {
            Status::Done => "done",
            Status::Failed => "failed",
            Status::Pending => "pending",
        }
    }
}

/// The record of a job that ran: its done marker, or its failure's record.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Record {
    /// The job as the manifest gave it.
    pub job: Job,
    /// How it ended (`done` or `failed`).
    pub status: Status,
    /// Its wall time (s).
    pub seconds: f64,
    /// The child's exit code (`None` if it was killed by a signal or did not start).
    pub exit_code: Option<i32>,
    /// What went wrong (the child's standard error, or why it could not run); `None` when done.
    pub error: Option<String>,
}

/// What one job did in this run.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Skipped: it had finished, unchanged, in an earlier run.
    Skipped,
    /// It ran, with this record.
    Ran(Record),
}

/// Run the jobs of `manifest` into the folder `out` (created if missing): every job, or only the one
/// at `index` (from 0). Finished, unchanged jobs are skipped; a failed job is recorded and the others
/// go on. Returns every selected job's outcome, in order. Errors only where the batch itself cannot go
/// on (its folder cannot be made, a record cannot be written).
pub fn run(
    manifest: &Manifest,
    out: &Path,
    index: Option<usize>,
    runner: &Runner,
    quiet: bool,
) -> Result<Vec<(usize, Outcome)>, BatchError> {
    let selected: Vec<usize> = match index {
        Some(i) if i >= manifest.jobs.len() => {
            return Err(BatchError::Setting(format!(
                "--index {i}: the manifest has {} jobs (0 to {})",
                manifest.jobs.len(),
                manifest.jobs.len() - 1
            )));
        }
        Some(i) => vec![i],
        None => (0..manifest.jobs.len()).collect(),
    };
    std::fs::create_dir_all(out).map_err(BatchError::io(out))?;
    let progress = Progress::new(selected.len() as u64, "batch", quiet);
    let mut outcomes = Vec::with_capacity(selected.len());
    for &i in &selected {
        let job = &manifest.jobs[i];
        let outcome = job::run(manifest, i, out, runner)?;
        let line = match &outcome {
            Outcome::Skipped => "skipped: finished in an earlier run".to_string(),
            Outcome::Ran(r) if r.status == Status::Done => format!("done in {:.1} s", r.seconds),
            Outcome::Ran(r) => format!(
                "failed after {:.1} s: {}",
                r.seconds,
                last_line(r.error.as_deref().unwrap_or(""))
            ),
        };
        progress.println(&format!(
            "job {} of {} `{}` ({}): {line}",
            i + 1,
            manifest.jobs.len(),
            job.name,
            job.command
        ));
        progress.inc(1);
        outcomes.push((i, outcome));
    }
    progress.finish();
    Ok(outcomes)
}

/// Read the record at `path`, if there is a readable one.
fn read_record(path: &Path) -> Option<Record> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The record of the failed job `name` in the output folder `out`.
fn failure_path(out: &Path, name: &str) -> PathBuf {
    out.join(FAILED_FOLDER).join(format!("{name}.json"))
}

/// The last non-empty line of a message (a child's standard error ends with its error).
pub fn last_line(message: &str) -> &str {
    message
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
}

//! `sssfit batch`: the jobs of a manifest, each a command of this command line run as a child process
//! of this executable in its own folder, resumably; one job alone with `--index` (a task of a job
//! array), and the summary of every job (docs/batch.md).

use super::{Cli, CliError};
use crate::batch::{self, BatchError, CommandPaths, Commands, Manifest, Outcome, Runner, Status};
use crate::batch::{SUMMARY_FILES, Summary};
use std::any::TypeId;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `sssfit batch`.
#[derive(Debug, clap::Args)]
pub struct BatchArgs {
    /// The manifest: a TOML file of `[[job]]` tables, each with `name`, `command` and `args` (the
    /// command's arguments as on the command line; input paths relative to the manifest, outputs to
    /// the job's folder `OUT/NAME/`; docs/batch.md).
    pub manifest: PathBuf,
    /// The output folder (created if missing): a folder per finished job, `summary.csv` and
    /// `summary.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Run job I alone (from 0; a task of a job array: `--index $SLURM_ARRAY_TASK_ID`), writing no
    /// summary (make it with `--summary` once the tasks are done).
    #[arg(long, conflicts_with = "summary")]
    pub index: Option<usize>,
    /// Run nothing: write the summary from the jobs' records (after the tasks of a job array); the exit
    /// status is 1 unless every job is done.
    #[arg(long)]
    pub summary: bool,
}

/// The output options of every command a job may run (their long names): every other option whose
/// value is a path is an input. Every command but `batch` is here.
const OUTPUTS: &[(&str, &[&str])] = &[
    ("bssrdf", &["output"]),
    ("predict", &["out", "error-map"]),
    ("fit", &["report", "prediction"]),
    ("export-samples", &["out"]),
    ("sensitivity", &["out"]),
    ("design", &["out"]),
    ("coverage", &["out"]),
    ("reproduce", &["out"]),
    ("render", &["out", "unscattered"]),
    ("photograph", &["out"]),
    ("locate", &["out", "report", "crop", "mask"]),
];

/// The commands of this command line, as a batch sees them.
#[derive(Debug)]
pub struct CliCommands {
    paths: BTreeMap<String, CommandPaths>,
}

impl CliCommands {
    /// The path options of every command, read from the command line's own definition: those of the
    /// table of output options (docs/batch.md) are outputs, every other option that takes a path an
    /// input.
    pub fn new() -> Self {
        let cli = <Cli as clap::CommandFactory>::command();
        let mut paths = BTreeMap::new();
        for (name, outputs) in OUTPUTS {
            let sub = cli.find_subcommand(name).expect("a command of the table");
            let mut these = CommandPaths::default();
            for arg in sub.get_arguments() {
                let Some(long) = arg.get_long() else { continue };
                if arg.get_value_parser().type_id() != TypeId::of::<PathBuf>() {
                    continue;
                }
                match outputs.contains(&long) {
                    true => these.outputs.push(long.to_string()),
                    false => these.inputs.push(long.to_string()),
                }
            }
            paths.insert(name.to_string(), these);
        }
        Self { paths }
    }
}

impl Default for CliCommands {
    fn default() -> Self {
        Self::new()
    }
}

impl Commands for CliCommands {
    fn paths(&self, command: &str) -> Option<&CommandPaths> {
        self.paths.get(command)
    }

    fn check(&self, command: &str, args: &[String]) -> Result<(), String> {
        let words = ["sssfit", command]
            .into_iter()
            .chain(args.iter().map(|s| &s[..]));
        match <Cli as clap::Parser>::try_parse_from(words) {
            Ok(_) => Ok(()),
            Err(e) => {
                let text = e.render().to_string();
                let first = text.split("\n\n").next().unwrap_or("").trim();
                Err(first.strip_prefix("error: ").unwrap_or(first).to_string())
            }
        }
    }
}

/// A batch's error as the command line's: a bad manifest or setting is bad input.
fn cli_error(e: BatchError) -> CliError {
    match e {
        BatchError::Manifest { .. } | BatchError::Setting(_) => CliError::Input(e.to_string()),
        BatchError::Io { .. } | BatchError::Write(_) => CliError::Failure(e.to_string()),
    }
}

pub(super) fn run(args: &BatchArgs, quiet: bool) -> Result<(), CliError> {
    // 1. The manifest and the settings, checked before anything is written.
    let manifest = Manifest::read(&args.manifest, &CliCommands::new()).map_err(cli_error)?;
    let n = manifest.jobs.len();
    if let Some(i) = args.index.filter(|&i| i >= n) {
        return Err(CliError::Input(format!(
            "--index {i}: the manifest has {n} jobs (0 to {})",
            n - 1
        )));
    }
    if args.summary {
        if !args.out.is_dir() {
            return Err(CliError::Input(format!(
                "--out {}: no such folder (run the jobs first)",
                args.out.display()
            )));
        }
        return write_summary(&manifest, args);
    }
    // 2. The jobs, each a child process of this executable.
    let executable = std::env::current_exe()
        .map_err(|e| CliError::Failure(format!("cannot find the sssfit executable: {e}")))?;
    let outcomes = batch::run(
        &manifest,
        &args.out,
        args.index,
        &Runner { executable },
        quiet,
    )
    .map_err(cli_error)?;
    let ran = |s: Status| {
        outcomes
            .iter()
            .filter(|(_, o)| matches!(o, Outcome::Ran(r) if r.status == s))
            .count()
    };
    let (done, failed) = (ran(Status::Done), ran(Status::Failed));
    let skipped = outcomes.len() - done - failed;
    println!("batch: {done} done, {skipped} skipped (finished before), {failed} failed");
    // 3. The summary, unless this is one task of a job array (the tasks run at once).
    if args.index.is_none() {
        return write_summary(&manifest, args);
    }
    match (failed, args.index) {
        (0, _) | (_, None) => Ok(()),
        (_, Some(i)) => {
            let name = &manifest.jobs[i].name;
            Err(CliError::Failure(format!(
                "job {i} (`{name}`) failed: see {}",
                args.out
                    .join(batch::FAILED_FOLDER)
                    .join(format!("{name}.json"))
                    .display()
            )))
        }
    }
}

/// Write the summary of every job, and fail unless every job is done.
fn write_summary(manifest: &Manifest, args: &BatchArgs) -> Result<(), CliError> {
    let summary = Summary::read(manifest, &args.out);
    summary.write(&args.out).map_err(cli_error)?;
    let out = |k: usize| args.out.join(SUMMARY_FILES[k]).display().to_string();
    println!("wrote {} and {}", out(0), out(1));
    let (failed, pending) = (
        summary.count(Status::Failed),
        summary.count(Status::Pending),
    );
    if failed + pending == 0 {
        return Ok(());
    }
    Err(CliError::Failure(format!(
        "{failed} of {} jobs failed{} (see {})",
        manifest.jobs.len(),
        match pending {
            0 => String::new(),
            p => format!(", {p} not run"),
        },
        out(0)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_is_classified_and_every_output_is_a_path_option() {
        let commands = CliCommands::new();
        let cli = <Cli as clap::CommandFactory>::command();
        for sub in cli.get_subcommands() {
            let name = sub.get_name();
            if name == "batch" {
                assert!(commands.paths(name).is_none());
                continue;
            }
            assert!(commands.paths(name).is_some(), "{name} is not in OUTPUTS");
        }
        for (name, outputs) in OUTPUTS {
            let mut found = commands.paths(name).unwrap().outputs.clone();
            let mut listed: Vec<String> = outputs.iter().map(|o| o.to_string()).collect();
            found.sort();
            listed.sort();
            assert_eq!(found, listed, "{name}: an output that takes no path");
        }
        assert_eq!(
            commands.paths("fit").unwrap().inputs,
            ["scene", "observed", "manifest", "mask"]
        );
    }
}

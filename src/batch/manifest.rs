//! Reading a manifest: its `[[job]]` tables checked (names, commands, arguments) before anything runs,
//! and every path argument resolved, inputs from the manifest's folder, outputs inside the job's folder.

use super::{BatchError, CommandPaths, Commands, DONE_MARKER, FAILED_FOLDER, Job, Manifest};
use super::{STDERR_FILE, STDOUT_FILE, SUMMARY_FILES};
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

/// The manifest file as written.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawManifest {
    #[serde(default)]
    job: Vec<RawJob>,
}

/// One `[[job]]` table as written: every field optional here, so that a missing one is named with its
/// job.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJob {
    name: Option<String>,
    command: Option<String>,
    args: Option<Vec<String>>,
}

/// The longest name of a job (its folder's name).
const MAX_NAME: usize = 100;

impl Manifest {
    /// Read and validate the manifest at `path`: every job named, of a known command, with arguments
    /// that command parses, outputs inside the job's folder; no two jobs of one name.
    pub fn read(path: &Path, commands: &dyn Commands) -> Result<Manifest, BatchError> {
        let error = |message: String| BatchError::Manifest {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
        let raw: RawManifest = toml::from_str(&text).map_err(|e| error(e.to_string()))?;
        if raw.job.is_empty() {
            return Err(error("no [[job]] tables".into()));
        }
        // Inputs are made absolute, so that the child can run in the job's own folder.
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let folder = std::path::absolute(&folder).map_err(|e| error(e.to_string()))?;
        let mut manifest = Manifest {
            path: path.to_path_buf(),
            jobs: Vec::new(),
            resolved: Vec::new(),
            outputs: Vec::new(),
            reports: Vec::new(),
        };
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        for (k, raw) in raw.job.into_iter().enumerate() {
            let job = check_job(k, raw, commands).map_err(&error)?;
            // Case-insensitive file systems would make `A` and `a` one folder.
            if let Some(first) = seen.insert(job.name.to_lowercase(), k) {
                return Err(error(format!(
                    "job {} (`{}`): the name of job {} again (names are folders, compared \
                     without case)",
                    k + 1,
                    job.name,
                    first + 1
                )));
            }
            let paths = commands.paths(&job.command).expect("checked");
            let (resolved, outputs) = resolve(&job, paths, &folder)
                .map_err(|m| error(format!("job {} (`{}`): {m}", k + 1, job.name)))?;
            let report = (job.command == "fit")
                .then(|| outputs.iter().find(|(o, _)| o == "report"))
                .flatten()
                .map(|(_, p)| p.clone());
            manifest.jobs.push(job);
            manifest.resolved.push(resolved);
            manifest
                .outputs
                .push(outputs.into_iter().map(|(_, p)| p).collect());
            manifest.reports.push(report);
        }
        Ok(manifest)
    }
}

/// Job `k` (from 0) checked: its fields present, its name a safe folder name, its command known and its
/// arguments parsed by it.
fn check_job(k: usize, raw: RawJob, commands: &dyn Commands) -> Result<Job, String> {
    let Some(name) = raw.name else {
        return Err(format!("job {}: no `name`", k + 1));
    };
    let at = |m: String| format!("job {} (`{name}`): {m}", k + 1);
    check_name(&name).map_err(at)?;
    let Some(command) = raw.command else {
        return Err(at("no `command`".into()));
    };
    let Some(args) = raw.args else {
        return Err(at(
            "no `args` (a list of strings: the command's arguments)".into()
        ));
    };
    if commands.paths(&command).is_none() {
        return Err(at(format!(
            "unknown command `{command}` (a command of the command line other than batch)"
        )));
    }
    commands
        .check(&command, &args)
        .map_err(|m| at(format!("{command}: {m}")))?;
    Ok(Job {
        name,
        command,
        args,
    })
}

/// A job's name must be a plain folder name: letters, digits, `-`, `_` and `.`, not starting with a dot
/// (no `..`, no hidden folder next to the batch's own `.failed`), at most [`MAX_NAME`] characters, and
/// not a file of the batch's own.
fn check_name(name: &str) -> Result<(), String> {
    let safe = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    if name.is_empty() || name.len() > MAX_NAME || name.starts_with('.') || !name.chars().all(safe)
    {
        return Err(format!(
            "the name `{name}` is not a safe folder name (1 to {MAX_NAME} letters, digits, `-`, `_` \
             or `.`, not starting with `.`)"
        ));
    }
    if SUMMARY_FILES.contains(&name) || name == FAILED_FOLDER {
        return Err(format!("the name `{name}` is a file of the batch's own"));
    }
    Ok(())
}

/// The child's arguments of `job`: every input path made absolute from the manifest's `folder`, every
/// output path checked to stay inside the job's folder; and the outputs, with their options.
type Resolved = (Vec<String>, Vec<(String, PathBuf)>);

fn resolve(job: &Job, paths: &CommandPaths, folder: &Path) -> Result<Resolved, String> {
    let mut out = Vec::with_capacity(job.args.len());
    let mut outputs = Vec::new();
    let mut args = job.args.iter();
    while let Some(arg) = args.next() {
        let Some(long) = arg.strip_prefix("--") else {
            out.push(arg.clone());
            continue;
        };
        let (option, inline) = match long.split_once('=') {
            Some((o, v)) => (o, Some(v.to_string())),
            None => (long, None),
        };
        let input = paths.inputs.iter().any(|o| o == option);
        let output = paths.outputs.iter().any(|o| o == option);
        if !input && !output {
            out.push(arg.clone());
            continue;
        }
        let value = match inline {
            Some(v) => v,
            None => args
                .next()
                .ok_or_else(|| format!("--{option} has no value"))?
                .clone(),
        };
        let value = if input {
            let p = Path::new(&value);
            if p.is_absolute() {
                value
            } else {
                folder.join(p).to_string_lossy().into_owned()
            }
        } else {
            check_output(option, &value)?;
            outputs.push((option.to_string(), PathBuf::from(&value)));
            value
        };
        out.push(format!("--{option}"));
        out.push(value);
    }
    Ok((out, outputs))
}

/// An output path must be relative and stay inside the job's folder (no `..`, no root), and not be one
/// of the job's own files.
fn check_output(option: &str, value: &str) -> Result<(), String> {
    let path = Path::new(value);
    let inside = !value.is_empty()
        && path
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    if !inside {
        return Err(format!(
            "--{option} {value}: an output must be a relative path inside the job's folder (no `..`, \
             not absolute)"
        ));
    }
    let own = [DONE_MARKER, STDOUT_FILE, STDERR_FILE];
    let top: Vec<_> = path
        .components()
        .filter(|c| !matches!(c, Component::CurDir))
        .collect();
    if let [Component::Normal(name)] = top[..]
        && own.iter().any(|o| name == *o)
    {
        return Err(format!(
            "--{option} {value}: `{value}` is a file of the batch's own in the job's folder"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_that_could_leave_the_folder_are_refused() {
        for bad in [
            "",
            "..",
            "../x",
            "a/b",
            ".hidden",
            "a b",
            "summary.csv",
            ".failed",
        ] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        for good in ["a", "fit-R1_2.5", "A.b"] {
            assert!(check_name(good).is_ok(), "{good}");
        }
    }

    #[test]
    fn outputs_stay_inside_the_job_folder() {
        for bad in [
            "../x.exr",
            "/tmp/x.exr",
            "a/../../x",
            "",
            "job.json",
            "./stdout.txt",
        ] {
            assert!(check_output("out", bad).is_err(), "{bad}");
        }
        for good in ["x.exr", "sub/x.exr", ".", "./a.json", "sub/job.json"] {
            assert!(check_output("out", good).is_ok(), "{good}");
        }
    }

    #[test]
    fn inputs_are_made_absolute_and_outputs_kept() {
        let paths = CommandPaths {
            inputs: vec!["scene".into(), "observed".into()],
            outputs: vec!["report".into()],
        };
        let job = Job {
            name: "a".into(),
            command: "fit".into(),
            args: [
                "--scene",
                "s.toml",
                "--observed=/abs/o.exr",
                "--model",
                "dipole",
            ]
            .into_iter()
            .chain(["--report", "r.json"])
            .map(String::from)
            .collect(),
        };
        let (args, outputs) = resolve(&job, &paths, Path::new("/m")).unwrap();
        assert_eq!(
            args,
            [
                "--scene",
                "/m/s.toml",
                "--observed",
                "/abs/o.exr",
                "--model",
                "dipole",
                "--report",
                "r.json"
            ]
        );
        assert_eq!(outputs, [("report".to_string(), PathBuf::from("r.json"))]);
    }
}

//! One job of a batch: skipped if it finished unchanged; else run as a child process in a temporary
//! folder beside its destination, renamed to `OUT/NAME/` with its done marker once it succeeded, or
//! its failure recorded in `OUT/.failed/NAME.json`.

use super::{
    BatchError, DONE_MARKER, FAILED_FOLDER, Job, Manifest, Outcome, Record, Runner, Status,
};
use super::{STDERR_FILE, STDOUT_FILE};
use super::{failure_path, read_record};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// The most of a failed child's standard error that its record keeps (its end, where the error is).
const MAX_ERROR: usize = 16 * 1024;

/// Run job `i` of `manifest` into `out` (see the module's documentation).
pub(super) fn run(
    manifest: &Manifest,
    i: usize,
    out: &Path,
    runner: &Runner,
) -> Result<Outcome, BatchError> {
    let job = &manifest.jobs[i];
    let dest = out.join(&job.name);
    if dest.exists() {
        match read_record(&dest.join(DONE_MARKER)) {
            Some(r) if r.job == *job && r.status == Status::Done => return Ok(Outcome::Skipped),
            // Changed since: run again, replacing the folder once it succeeds.
            Some(_) => {}
            None => {
                let message = format!(
                    "{} exists and is not the folder of a finished job (no readable {DONE_MARKER}): \
                     remove it to run the job",
                    dest.display()
                );
                return fail(out, job, 0.0, None, message).map(Outcome::Ran);
            }
        }
    }
    // 1. The temporary folder, beside the destination so that the rename stays on one file system.
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{}.", job.name))
        .tempdir_in(out)
        .map_err(BatchError::io(out))?;
    let start = Instant::now();
    // 2. The child, quiet (the batch shows the progress), in the temporary folder.
    let status = child(
        job,
        &manifest.resolved[i],
        &manifest.outputs[i],
        tmp.path(),
        runner,
    );
    let seconds = start.elapsed().as_secs_f64();
    let stderr = std::fs::read_to_string(tmp.path().join(STDERR_FILE)).unwrap_or_default();
    let (code, message) = match status {
        Ok(s) if s.success() => {
            let record = Record {
                job: job.clone(),
                status: Status::Done,
                seconds,
                exit_code: s.code(),
                error: None,
            };
            let json = serde_json::to_string_pretty(&record).expect("a record serialises");
            crate::io::write_bytes_atomic(&tmp.path().join(DONE_MARKER), json.as_bytes())?;
            publish(tmp.keep(), &dest)?;
            let failed = failure_path(out, &job.name);
            if failed.exists() {
                std::fs::remove_file(&failed).map_err(BatchError::io(&failed))?;
            }
            return Ok(Outcome::Ran(record));
        }
        Ok(s) => (s.code(), exit_words(s, &stderr)),
        Err(e) => (
            None,
            format!("cannot run {}: {e}", runner.executable.display()),
        ),
    };
    fail(out, job, seconds, code, message).map(Outcome::Ran)
}

/// Run the child process of `job` with its resolved arguments `args` (writing `outputs`) in `folder`,
/// its standard output and error into the folder's files; its exit status.
fn child(
    job: &Job,
    args: &[String],
    outputs: &[PathBuf],
    folder: &Path,
    runner: &Runner,
) -> std::io::Result<std::process::ExitStatus> {
    // The outputs' subfolders, which the commands expect to exist.
    for output in outputs {
        if let Some(parent) = output.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(folder.join(parent))?;
        }
    }
    let stdout = std::fs::File::create(folder.join(STDOUT_FILE))?;
    let stderr = std::fs::File::create(folder.join(STDERR_FILE))?;
    Command::new(&runner.executable)
        .arg("--quiet")
        .arg(&job.command)
        .args(args)
        .current_dir(folder)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .status()
}

/// A failed child's status and standard error in words (its end, at most [`MAX_ERROR`] bytes).
fn exit_words(status: std::process::ExitStatus, stderr: &str) -> String {
    let mut tail = stderr.trim_end();
    if tail.len() > MAX_ERROR {
        let mut cut = tail.len() - MAX_ERROR;
        while !tail.is_char_boundary(cut) {
            cut += 1;
        }
        tail = &tail[cut..];
    }
    let how = match status.code() {
        Some(c) => format!("exit status {c}"),
        None => "killed by a signal".to_string(),
    };
    if tail.is_empty() {
        how
    } else {
        format!("{how}: {tail}")
    }
}

/// Record the failure of `job` in `OUT/.failed/NAME.json` and return its record.
fn fail(
    out: &Path,
    job: &Job,
    seconds: f64,
    exit_code: Option<i32>,
    message: String,
) -> Result<Record, BatchError> {
    let record = Record {
        job: job.clone(),
        status: Status::Failed,
        seconds,
        exit_code,
        error: Some(message),
    };
    let path = failure_path(out, &job.name);
    let folder = out.join(FAILED_FOLDER);
    std::fs::create_dir_all(&folder).map_err(BatchError::io(&folder))?;
    let json = serde_json::to_string_pretty(&record).expect("a record serialises");
    crate::io::write_bytes_atomic(&path, json.as_bytes())?;
    Ok(record)
}

/// Rename the finished temporary folder `tmp` to `dest`, replacing the folder of an earlier version of
/// the job if there is one (moved aside first, removed after).
fn publish(tmp: PathBuf, dest: &Path) -> Result<(), BatchError> {
    // A temporary folder is private (0700); the job's folder gets the usual permissions of a new one.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o755))
            .map_err(BatchError::io(&tmp))?;
    }
    let old = dest.exists().then(|| {
        let mut name = tmp.as_os_str().to_owned();
        name.push(".old");
        PathBuf::from(name)
    });
    if let Some(old) = &old {
        std::fs::rename(dest, old).map_err(BatchError::io(dest))?;
    }
    std::fs::rename(&tmp, dest).map_err(BatchError::io(dest))?;
    if let Some(old) = &old {
        std::fs::remove_dir_all(old).map_err(BatchError::io(old))?;
    }
    Ok(())
}

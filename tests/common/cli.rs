//! Running the `sssfit` binary in the command-line tests.

use std::process::{Command, Output};

/// Run the `sssfit` binary with `args`.
pub fn sssfit(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sssfit"))
        .args(args)
        .output()
        .expect("the sssfit binary runs")
}

/// Assert that a run of the binary succeeded, with its stderr in the message where it did not.
#[track_caller]
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

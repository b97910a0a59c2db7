//! Running the `sssfit` binary in the command-line tests.

use std::path::Path;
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

/// `sssfit -q predict` of the directional dipole at `sigma_a = 0.02`, `sigma_s = 0.6` mm^-1 for the scene
/// file `scene`, into `out`, with the further arguments `extra`: the observation the command-line tests
/// fit and check.
pub fn predict_observation(scene: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "-q",
        "predict",
        "--scene",
        scene,
        "--model",
        "directional",
        "--sigma-a",
        "0.02",
        "--sigma-s",
        "0.6",
        "--out",
        out.to_str().expect("a UTF-8 path"),
    ];
    args.extend_from_slice(extra);
    sssfit(&args)
}

//! `sssfit sensitivity`: Cramer-Rao bounds of the coefficients against the sphere's curvature.

use super::CliError;
use crate::fit::describe::finite_or;
use crate::forward::{IntegratorConfig, IntegratorKind};
use crate::models::BssrdfKind;
use crate::plot::{LinePlot, Series, write_line_plot};
use crate::progress::Progress;
use crate::sensitivity::{Sensitivity, SetSensitivity, check_sweep, joint_sets, sweep};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `sssfit sensitivity`.
#[derive(Debug, clap::Args)]
pub struct SensitivityArgs {
    /// The radii (mm), comma-separated, each the paper's default scene.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,5,10,20,50,100",
        allow_hyphen_values = true
    )]
    pub radii: Vec<f64>,
    /// `sigma_a` at which the image's Jacobian is taken (mm^-1).
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// `sigma_s` at which the image's Jacobian is taken (mm^-1).
    #[arg(long, default_value_t = 0.3, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// The pixel noise: standard deviation as a fraction of the image's largest pixel value.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub noise: f64,
    /// Also evaluate the set of all the radii as one joint measurement (the sum of their Fisher
    /// information): sensitivity_joint.md and .json.
    #[arg(long)]
    pub joint: bool,
    /// The output folder: sensitivity.md, .csv, .json and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// The quadrature's error control at this relative tolerance per pixel of the images and Jacobians
    /// (value; gradients 10 times it); the default, at 1e-3, unless `--samples` asks for a fixed rule.
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// The quadrature's fixed rule of this many points per pixel instead of the error control.
    #[arg(long)]
    pub samples: Option<usize>,
    /// `free`: the exposure of every image estimated with the coefficients (an uncalibrated camera);
    /// `known` (the default): calibrated images.
    #[arg(long, default_value = "known")]
    pub exposure: super::ExposureRole,
}

pub(super) fn run(args: &SensitivityArgs, quiet: bool) -> Result<(), CliError> {
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    // 1. Every input before any work (the sweep checks the radii and the noise).
    let first = crate::scene::Scene::paper_default(args.radii.first().copied().unwrap_or(1.0))
        .map_err(|e| input(&e))?;
    super::scene_material(&first, args.sigma_a, args.sigma_s)?;
    let config =
        IntegratorConfig::chosen(IntegratorKind::Quadrature, args.samples, args.tolerance, 1)
            .map_err(|e| input(&e))?;
    let sigma = [args.sigma_a, args.sigma_s];
    check_sweep(&args.radii, args.noise).map_err(|e| input(&e))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failure(format!("cannot create {}: {e}", args.out.display())))?;
    // 2. The analyses.
    let progress = Progress::new((args.radii.len() * 2) as u64, "sensitivity", quiet);
    let rows = sweep(
        &args.radii,
        &BssrdfKind::ALL,
        sigma,
        args.noise,
        config,
        args.exposure == super::ExposureRole::Free,
        || progress.inc(1),
    )
    .map_err(|e| input(&e))?;
    progress.finish();
    // 3. The outputs.
    write_outputs(&args.out, &rows, args.noise).map_err(CliError::Failure)?;
    print!("{}", table(&rows, args.noise));
    if args.joint {
        let sets = joint_sets(&rows, args.noise).map_err(|e| CliError::Failure(e.to_string()))?;
        let text = joint_table(&sets);
        let mut json =
            serde_json::to_string_pretty(&sets).map_err(|e| CliError::Failure(e.to_string()))?;
        json.push('\n');
        crate::io::write_bytes_atomic(&args.out.join("sensitivity_joint.md"), text.as_bytes())?;
        crate::io::write_bytes_atomic(&args.out.join("sensitivity_joint.json"), json.as_bytes())?;
        print!("\n{text}");
    }
    Ok(())
}

/// A bound in scientific notation with `digits` decimals, or `unbounded` where the Fisher information
/// is singular (the data do not determine the coefficients).
fn unbounded(x: f64, digits: usize) -> String {
    finite_or(x, "unbounded", |x| format!("{x:.digits$e}"))
}

/// A number of a CSV row, or an empty field where it is undefined.
pub(super) fn csv_number(x: f64) -> String {
    finite_or(x, "", |x| x.to_string())
}

/// The six cells of a row of bounds, joined by ` | `: the standard deviations of `sigma_a` and
/// `sigma_s` (mm^-1), each followed by its relative value, their correlation and the condition number.
fn bound_cells(crb: [f64; 2], relative: [f64; 2], correlation: f64, condition: f64) -> String {
    format!(
        "{} | {} | {} | {} | {} | {}",
        unbounded(crb[0], 3),
        unbounded(relative[0], 2),
        unbounded(crb[1], 3),
        unbounded(relative[1], 2),
        finite_or(correlation, "undefined", |x| format!("{x:+.4}")),
        finite_or(condition, "singular", |x| format!("{x:.3e}"))
    )
}

/// The Markdown table of the joint sets.
fn joint_table(sets: &[SetSensitivity]) -> String {
    let mut s = String::from(
        "All radii as one measurement (Fisher information summed)\n\n| model | images | std sigma_a (mm^-1) | relative | std sigma_s (mm^-1) | relative | correlation | condition (log space) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in sets {
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            r.model,
            r.members.join(" + "),
            bound_cells(
                [r.crb_sigma_a, r.crb_sigma_s],
                r.relative_crb,
                r.correlation,
                r.condition_number
            )
        );
    }
    s
}

/// The Markdown table of a sweep.
pub fn table(rows: &[Sensitivity], noise: f64) -> String {
    let mut s = format!(
        "Cramer-Rao bounds for pixel noise {noise} x the image maximum, at sigma_a = {}, sigma_s = {} mm^-1{}\n\n",
        rows.first().map_or(0.0, |r| r.sigma_a),
        rows.first().map_or(0.0, |r| r.sigma_s),
        if rows.first().is_some_and(|r| r.exposure == "free") {
            ", the exposure of every image estimated with them"
        } else {
            ""
        }
    );
    s += "| R (mm) | 1/R (mm^-1) | model | pixels | std sigma_a (mm^-1) | relative | std sigma_s (mm^-1) | relative | correlation | condition (log space) |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {:.4} | {} | {} | {} |",
            r.radius,
            r.curvature,
            r.model,
            r.pixels,
            bound_cells(
                [r.crb_sigma_a, r.crb_sigma_s],
                r.relative_crb,
                r.correlation,
                r.condition_number
            )
        );
    }
    s
}

/// Write the outputs of a sweep into `dir`:
///
/// 1. The Markdown table `sensitivity.md` ([`table`]).
/// 2. The CSV `sensitivity.csv` ([`csv`]) and the JSON `sensitivity.json` of the rows.
/// 3. The plots against the curvature: the relative bounds ([`write_crb_plot`]), the correlation
///    ([`write_correlation_plot`]) and the condition number ([`write_condition_plot`]).
fn write_outputs(dir: &Path, rows: &[Sensitivity], noise: f64) -> Result<(), String> {
    // 1. The table.
    write_text(dir, "sensitivity.md", &table(rows, noise))?;
    // 2. The rows as CSV and JSON.
    write_text(dir, "sensitivity.csv", &csv(rows))?;
    let mut json = serde_json::to_string_pretty(rows).map_err(|e| e.to_string())?;
    json.push('\n');
    write_text(dir, "sensitivity.json", &json)?;
    // 3. Plots against the curvature.
    write_crb_plot(dir, rows)?;
    write_correlation_plot(dir, rows)?;
    write_condition_plot(dir, rows)
}

/// Write `text` to the file `name` of `dir` (atomically).
fn write_text(dir: &Path, name: &str, text: &str) -> Result<(), String> {
    crate::io::write_bytes_atomic(&dir.join(name), text.as_bytes()).map_err(|e| e.to_string())
}

/// The rows of a sweep as CSV; undefined bounds, correlations and condition numbers are empty fields.
fn csv(rows: &[Sensitivity]) -> String {
    let mut csv = String::from(
        "radius_mm,curvature_per_mm,model,pixels,sigma_a,sigma_s,noise,crb_sigma_a,crb_sigma_s,relative_crb_sigma_a,relative_crb_sigma_s,correlation,condition_number\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.radius,
            r.curvature,
            r.model,
            r.pixels,
            r.sigma_a,
            r.sigma_s,
            r.noise,
            csv_number(r.crb_sigma_a),
            csv_number(r.crb_sigma_s),
            csv_number(r.relative_crb[0]),
            csv_number(r.relative_crb[1]),
            csv_number(r.correlation),
            csv_number(r.condition_number)
        );
    }
    csv
}

/// The series `(curvature, f(row))` of the rows of one model, with its label and colour.
fn curvature_series(
    rows: &[Sensitivity],
    f: &dyn Fn(&Sensitivity) -> f64,
    model: BssrdfKind,
    label: &str,
    color: usize,
) -> Series {
    Series::new(
        label,
        rows.iter()
            .filter(|r| r.model == model)
            .map(|r| (r.curvature, f(r)))
            .collect(),
        color,
    )
}

/// `crb_vs_curvature.png`: the relative bounds of `sigma_a` and `sigma_s` against the curvature, on
/// logarithmic axes (the directional dipole's solid, the classic dipole's dashed).
fn write_crb_plot(dir: &Path, rows: &[Sensitivity]) -> Result<(), String> {
    let mut crb = LinePlot::new(
        "Cramer-Rao bound on the relative error against curvature",
        "curvature 1/R (mm^-1)",
        "relative standard deviation",
    );
    crb.log_x = true;
    crb.log_y = true;
    crb.series.push(curvature_series(
        rows,
        &|r| r.relative_crb[0],
        BssrdfKind::Directional,
        "sigma_a, directional dipole",
        0,
    ));
    crb.series.push(curvature_series(
        rows,
        &|r| r.relative_crb[1],
        BssrdfKind::Directional,
        "sigma_s, directional dipole",
        1,
    ));
    let mut dashed = curvature_series(
        rows,
        &|r| r.relative_crb[0],
        BssrdfKind::Dipole,
        "sigma_a, classic dipole",
        0,
    );
    dashed.dashed = true;
    crb.series.push(dashed);
    let mut dashed = curvature_series(
        rows,
        &|r| r.relative_crb[1],
        BssrdfKind::Dipole,
        "sigma_s, classic dipole",
        1,
    );
    dashed.dashed = true;
    crb.series.push(dashed);
    write_line_plot(&dir.join("crb_vs_curvature.png"), &crb).map_err(|e| e.to_string())
}

/// `correlation_vs_curvature.png`: the correlation of the estimates of each model against the
/// curvature (logarithmic curvature axis).
fn write_correlation_plot(dir: &Path, rows: &[Sensitivity]) -> Result<(), String> {
    let mut corr = LinePlot::new(
        "Correlation of the estimates against curvature",
        "curvature 1/R (mm^-1)",
        "correlation of sigma_a and sigma_s",
    );
    corr.log_x = true;
    corr.series.push(curvature_series(
        rows,
        &|r| r.correlation,
        BssrdfKind::Directional,
        "directional dipole",
        0,
    ));
    corr.series.push(curvature_series(
        rows,
        &|r| r.correlation,
        BssrdfKind::Dipole,
        "classic dipole",
        1,
    ));
    write_line_plot(&dir.join("correlation_vs_curvature.png"), &corr).map_err(|e| e.to_string())
}

/// `condition_vs_curvature.png`: the condition number of the Fisher information (log space) of each
/// model against the curvature, on logarithmic axes.
fn write_condition_plot(dir: &Path, rows: &[Sensitivity]) -> Result<(), String> {
    let mut cond = LinePlot::new(
        "Condition number of the Fisher information (log space)",
        "curvature 1/R (mm^-1)",
        "condition number",
    );
    cond.log_x = true;
    cond.log_y = true;
    cond.series.push(curvature_series(
        rows,
        &|r| r.condition_number,
        BssrdfKind::Directional,
        "directional dipole",
        0,
    ));
    cond.series.push(curvature_series(
        rows,
        &|r| r.condition_number,
        BssrdfKind::Dipole,
        "classic dipole",
        1,
    ));
    write_line_plot(&dir.join("condition_vs_curvature.png"), &cond).map_err(|e| e.to_string())
}

//! `sssfit design`: which images to take. Every set of a few images from a candidate list (radii of
//! the paper's scene, and scene files for other views or light directions) ranked by the worst
//! relative Cramer-Rao bound over a range of materials, at a stated pixel noise.

use super::CliError;
use super::sensitivity::csv_number;
use crate::fit::describe::finite_or;
use crate::models::BssrdfKind;
use crate::plot::{LinePlot, Series, write_line_plot};
use crate::progress::Progress;
use crate::scene::Scene;
use crate::sensitivity::{Candidate, Design, DesignSearch, design_report, design_search};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `sssfit design`.
#[derive(Debug, clap::Args)]
pub struct DesignArgs {
    /// Candidate radii (mm), comma-separated, each the paper's default scene at `--size` pixels.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,5,10,20,50,100",
        allow_hyphen_values = true
    )]
    pub radii: Vec<f64>,
    /// A candidate scene TOML (another view or light direction), in addition to the radii; repeat for
    /// several.
    #[arg(long = "scene")]
    pub scenes: Vec<PathBuf>,
    /// Image width and height of the radius candidates (pixels; the paper's is 128).
    #[arg(long, default_value_t = 128)]
    pub size: usize,
    /// The numbers of images per design, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub sizes: Vec<usize>,
    /// The materials' sigma_a (mm^-1), comma-separated: every pair with --sigma-s is a material.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.001,0.01",
        allow_hyphen_values = true
    )]
    pub sigma_a: Vec<f64>,
    /// The materials' sigma_s (mm^-1), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.3",
        allow_hyphen_values = true
    )]
    pub sigma_s: Vec<f64>,
    /// The pixel noise: standard deviation as a fraction of each image's largest pixel value.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub noise: f64,
    /// The model whose Jacobian is used: `directional` or `dipole`.
    #[arg(long, default_value = "directional")]
    pub model: BssrdfKind,
    /// Quadrature points per pixel of the forward model.
    #[arg(long, default_value_t = 256)]
    pub samples: usize,
    /// Designs listed per size in the table.
    #[arg(long, default_value_t = 5)]
    pub top: usize,
    /// The output folder: design.md, design.csv, design.json and design.png.
    #[arg(long)]
    pub out: PathBuf,
    /// `free`: every image's exposure estimated with the coefficients (photographs of an uncalibrated
    /// camera); `known` (the default): calibrated images.
    #[arg(long, default_value = "known")]
    pub exposure: super::ExposureRole,
}

/// The candidates: the radii at `--size` pixels, then the scene files.
fn candidates(args: &DesignArgs) -> Result<Vec<Candidate>, CliError> {
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    let mut out = Vec::new();
    for &r in &args.radii {
        out.push(Candidate::paper(r, args.size).map_err(|e| input(&e))?);
    }
    for path in &args.scenes {
        let scene = Scene::from_file(path).map_err(|e| input(&e))?;
        let label = path.file_stem().map_or_else(
            || path.display().to_string(),
            |s| s.to_string_lossy().into(),
        );
        out.push(
            Candidate::new(label, scene)
                .map_err(|e| CliError::Input(format!("{}: {e}", path.display())))?,
        );
    }
    Ok(out)
}

pub(super) fn run(args: &DesignArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input before any work ([`DesignSearch::new`] checks the search).
    let materials: Vec<[f64; 2]> = args
        .sigma_a
        .iter()
        .flat_map(|&a| args.sigma_s.iter().map(move |&s| [a, s]))
        .collect();
    let search = DesignSearch::new(
        candidates(args)?,
        args.sizes.clone(),
        materials,
        args.noise,
        args.model,
        args.samples,
        args.exposure == super::ExposureRole::Free,
    )
    .map_err(|e| CliError::Input(e.to_string()))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failure(format!("cannot create {}: {e}", args.out.display())))?;
    // 2. The search.
    let progress = Progress::new(search.candidates.len() as u64, "design", quiet);
    let designs =
        design_search(&search, || progress.inc(1)).map_err(|e| CliError::Input(e.to_string()))?;
    progress.finish();
    // 3. The outputs.
    let text = table(&search, &designs, args.top);
    write_outputs(&args.out, &search, &designs, &text).map_err(CliError::Failure)?;
    print!("{text}");
    Ok(())
}

fn percent(x: f64) -> String {
    finite_or(x, "unbounded", |x| format!("{:.3}%", 100.0 * x))
}

/// The Markdown table: the best design of each size, then the `top` best of each size with their
/// bounds at every material.
pub fn table(search: &DesignSearch, designs: &[Design], top: usize) -> String {
    let mut s = format!(
        "Designs ranked by the worst relative Cramer-Rao bound over {} material{}, {} model, pixel noise {} x each image's maximum\n\n",
        search.materials.len(),
        if search.materials.len() == 1 { "" } else { "s" },
        search.model,
        search.noise_fraction
    );
    s += "| images | design | worst relative bound | at (sigma_a, sigma_s) |";
    for m in &search.materials {
        let _ = write!(
            s,
            " ({}, {}): sigma_a | sigma_s | correlation |",
            m[0], m[1]
        );
    }
    s += "\n|---|---|---|---|";
    s += &"---|---|---|".repeat(search.materials.len());
    s += "\n";
    for &k in &search.sizes {
        for d in designs.iter().filter(|d| d.members.len() == k).take(top) {
            let _ = write!(
                s,
                "| {k} | {} | {} | ({}, {}) |",
                d.labels.join(" + "),
                percent(d.worst_relative_crb),
                d.worst_material[0],
                d.worst_material[1]
            );
            for m in &d.materials {
                let _ = write!(
                    s,
                    " {} | {} | {} |",
                    percent(m.relative_crb[0]),
                    percent(m.relative_crb[1]),
                    finite_or(m.correlation, "undefined", |x| format!("{x:+.3}"))
                );
            }
            s += "\n";
        }
    }
    s
}

fn write_outputs(
    dir: &Path,
    search: &DesignSearch,
    designs: &[Design],
    text: &str,
) -> Result<(), String> {
    let write = |name: &str, bytes: &[u8]| {
        crate::io::write_bytes_atomic(&dir.join(name), bytes).map_err(|e| e.to_string())
    };
    write("design.md", text.as_bytes())?;
    let mut csv = String::from("images,design,worst_relative_crb,worst_sigma_a,worst_sigma_s");
    for m in &search.materials {
        let _ = write!(
            csv,
            ",rel_crb_sigma_a@{a}/{s},rel_crb_sigma_s@{a}/{s},correlation@{a}/{s}",
            a = m[0],
            s = m[1]
        );
    }
    csv += "\n";
    for d in designs {
        let _ = write!(
            csv,
            "{},{},{},{},{}",
            d.members.len(),
            d.labels.join("+"),
            csv_number(d.worst_relative_crb),
            d.worst_material[0],
            d.worst_material[1]
        );
        for m in &d.materials {
            let _ = write!(
                csv,
                ",{},{},{}",
                csv_number(m.relative_crb[0]),
                csv_number(m.relative_crb[1]),
                csv_number(m.correlation)
            );
        }
        csv += "\n";
    }
    write("design.csv", csv.as_bytes())?;
    let mut json =
        serde_json::to_string_pretty(&design_report(search, designs)).map_err(|e| e.to_string())?;
    json.push('\n');
    write("design.json", json.as_bytes())?;
    // The bound against the design: each size's designs in rank order.
    let mut plot = LinePlot::new(
        "Worst relative Cramer-Rao bound of every design",
        "rank among the designs of its size",
        "worst relative standard deviation",
    );
    plot.log_y = true;
    for (color, &k) in search.sizes.iter().enumerate() {
        let points: Vec<(f64, f64)> = designs
            .iter()
            .filter(|d| d.members.len() == k && d.worst_relative_crb.is_finite())
            .enumerate()
            .map(|(i, d)| ((i + 1) as f64, d.worst_relative_crb))
            .collect();
        if !points.is_empty() {
            plot.series.push(Series::new(
                format!("{k} image{}", if k == 1 { "" } else { "s" }),
                points,
                color,
            ));
        }
    }
    write_line_plot(&dir.join("design.png"), &plot).map_err(|e| e.to_string())
}

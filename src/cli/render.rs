//! `sssfit render`: the ground-truth image of a scene by volumetric path tracing, with per-pixel
//! standard errors.

use super::{CliError, SceneArgs, scene_material};
use crate::image::{Image, attribute, channel, preview_path, write_exr_with, write_png_preview};
use crate::render::{RenderSettings, Rendered, Renderer};
use crate::scene::Body;
use crate::setting::{Key, threads, time_limit};
use std::path::{Path, PathBuf};

/// Arguments of `sssfit render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Absorption coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// Scattering coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// Samples per pixel in total (a multiple of --batches).
    #[arg(long, default_value_t = 256)]
    pub spp: u64,
    /// Independent batches; the standard errors come from the spread of their means (at least 2).
    #[arg(long, default_value_t = 16)]
    pub batches: u64,
    /// Seed of the random streams (the image depends on it, not on the number of threads).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop making samples by this many seconds and write what has been rendered: every batch then
    /// holds the same, smaller number of samples (at least one), and the report says how many.
    #[arg(long, allow_negative_numbers = true)]
    pub time_limit: Option<f64>,
    /// Average each pixel over its square instead of taking the radiance along its centre ray.
    #[arg(long)]
    pub jitter: bool,
    /// Score only light scattered at most this many times (1: single scattering).
    #[arg(long)]
    pub max_order: Option<u32>,
    /// Also write the unscattered light (glint and straight-through; constant light only) to this
    /// OpenEXR file.
    #[arg(long)]
    pub unscattered: Option<PathBuf>,
    /// Also estimate the derivatives of the image with respect to sigma_a and sigma_s from the same paths
    /// (channels `dL/dsigma_a`, `dL/dsigma_s` and their standard errors `dL/dsigma_a.stderr`,
    /// `dL/dsigma_s.stderr`).
    #[arg(long)]
    pub gradients: bool,
    /// Where the scene has a mirror plane (light and camera in a plane through the sphere's centre),
    /// trace one pixel of each mirror pair and copy it to the other: half the time. The file says so
    /// (header attribute `sssfit:mirror`), and a fit then uses each pair once.
    #[arg(long)]
    pub mirror: bool,
    /// Worker threads (default: one per core). The image does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// The output OpenEXR file (channels R, G, B and stderr); a PNG preview is written beside it.
    #[arg(long)]
    pub out: PathBuf,
}

/// Check that `path` can be an output image: an `.exr` file in an existing folder.
fn check_output(path: &Path, option: &str) -> Result<(), CliError> {
    let bad = |problem: String| CliError::Input(format!("{option} {}: {problem}", path.display()));
    if path.extension().and_then(|e| e.to_str()) != Some("exr") {
        return Err(bad(
            "must end in .exr (the PNG preview is written beside it)".into(),
        ));
    }
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !folder.is_dir() {
        return Err(bad(format!(
            "the folder {} does not exist",
            folder.display()
        )));
    }
    if path.is_dir() {
        return Err(bad("is a folder".into()));
    }
    Ok(())
}

/// Every input, validated: the renderer and its settings.
fn prepare(args: &RenderArgs) -> Result<(Renderer, RenderSettings), CliError> {
    let scene = args.scene.load()?;
    let material = scene_material(&scene, args.sigma_a, args.sigma_s)?;
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    let time_limit = time_limit(Key("time_limit"), args.time_limit).map_err(|e| input(&e))?;
    threads(Key("threads"), args.threads.map(|n| n as i64)).map_err(|e| input(&e))?;
    check_output(&args.out, "--out")?;
    if let Some(u) = &args.unscattered {
        check_output(u, "--unscattered")?;
        if u == &args.out {
            return Err(CliError::Input(
                "--unscattered must be another file than --out".into(),
            ));
        }
    }
    let settings = RenderSettings {
        spp: args.spp,
        batches: args.batches,
        seed: args.seed,
        jitter: args.jitter,
        time_limit,
        max_order: args.max_order,
        unscattered: args.unscattered.is_some(),
        gradients: args.gradients,
        mirror: args.mirror,
        reweight_sigma_a: None,
    };
    settings.validate().map_err(|e| input(&e))?;
    settings.check_light(&scene).map_err(|e| input(&e))?;
    let renderer = Renderer::new(&scene, &material).map_err(|e| CliError::Input(e.to_string()))?;
    Ok((renderer, settings))
}

pub(super) fn run(args: &RenderArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Validate every input before any work.
    let (renderer, settings) = prepare(args)?;
    let scene = renderer.scene();
    let object_pixels = scene.object_mask().iter().filter(|m| **m).count();
    let body = match &scene.body {
        Body::Sphere(sphere) => format!("{object_pixels} on the sphere), R = {} mm", sphere.radius),
        Body::Mesh(m) => format!(
            "{object_pixels} on the mesh), mesh {} ({} triangles)",
            m.path.display(),
            m.mesh.triangles().len()
        ),
    };
    println!(
        "render: {} x {} pixels ({body}, sigma_a = {}, sigma_s = {} mm^-1, eta = {}, g = {}",
        scene.camera.width, scene.camera.height, args.sigma_a, args.sigma_s, scene.eta, scene.g
    );
    match renderer.truncation() {
        Some(t) => println!(
            "beam: K = {} internal reflections kept; dropped fraction of the beam's interaction power D_K = {:.2e}",
            t.k, t.dropped
        ),
        None if scene.directional_light().is_some() => {
            println!("light: directional, through an index-matched mesh (shadow rays, no beam)")
        }
        None => println!("light: constant environment (no beam)"),
    }
    match scene.mirror() {
        _ if !args.mirror => {}
        Some(m) => println!(
            "mirror: one pixel of each mirror pair ({}) traced, copied to the other",
            m.name()
        ),
        None => println!(
            "mirror: the scene has no mirror plane that maps pixels onto pixels; every pixel is traced"
        ),
    }
    // 2. The render, in the requested number of threads.
    let rendered = match args.threads {
        None => renderer.render(&settings, quiet),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| CliError::Failure(format!("cannot start {n} threads: {e}")))?
            .install(|| renderer.render(&settings, quiet)),
    }
    .map_err(|e| CliError::Input(e.to_string()))?;
    report(&rendered, &settings);
    // 3. The files.
    let derivatives = rendered.gradients.as_ref().map(|[a, s]| {
        [
            (channel::D_SIGMA_A, &a.0.values[..]),
            (channel::STDERR_D_SIGMA_A, &a.1[..]),
            (channel::D_SIGMA_S, &s.0.values[..]),
            (channel::STDERR_D_SIGMA_S, &s.1[..]),
        ]
    });
    let mirror = rendered.mirror.map(|m| (attribute::MIRROR, m.name()));
    write(
        &args.out,
        &rendered.radiance,
        &rendered.stderr,
        derivatives.as_ref().map_or(&[][..], |d| &d[..]),
        mirror.as_slice(),
    )?;
    println!(
        "wrote {} (R, G, B, stderr{}) and {}",
        args.out.display(),
        if derivatives.is_some() {
            ", dL/dsigma_a, dL/dsigma_s and their standard errors"
        } else {
            ""
        },
        preview_path(&args.out).display()
    );
    if let (Some(path), Some((image, se))) = (&args.unscattered, &rendered.unscattered) {
        write(path, image, se, &[], mirror.as_slice())?;
        println!("wrote {} (unscattered light)", path.display());
    }
    Ok(())
}

/// Print the statistics of a render: samples, speed, standard errors and the firefly detector.
fn report(r: &Rendered, settings: &RenderSettings) {
    let secs = r.elapsed.as_secs_f64();
    println!(
        "done: {} samples per pixel ({} in each of {} batches){}, {:.1} s ({:.3e} paths/s, {:.1} scattering vertices per path)",
        r.spp,
        r.spp / r.batches,
        r.batches,
        if r.time_limited {
            format!(" of {} asked: time limit reached", settings.spp)
        } else {
            String::new()
        },
        secs,
        r.paths as f64 / secs.max(1e-9),
        r.vertices as f64 / (r.paths as f64).max(1.0)
    );
    let img = &r.radiance;
    let mut relative: Vec<f64> = (0..img.values.len())
        .filter(|&p| img.mask[p] && img.values[p] > 0.0)
        .map(|p| r.stderr[p] / img.values[p])
        .collect();
    relative.sort_by(f64::total_cmp);
    if !relative.is_empty() {
        let pct = |q: f64| 100.0 * relative[((relative.len() - 1) as f64 * q) as usize];
        println!(
            "relative standard error over the object's pixels: median {:.2}%, 90th percentile {:.2}%, max {:.2}%",
            pct(0.5),
            pct(0.9),
            pct(1.0)
        );
    }
    let worst = (0..img.values.len())
        .filter(|&p| img.mask[p])
        .max_by(|&a, &b| r.max_share[a].total_cmp(&r.max_share[b]));
    if let Some(p) = worst {
        println!(
            "largest single sample: {:.3} of its pixel's sum, at row {} column {}",
            r.max_share[p],
            p / img.width,
            p % img.width
        );
    }
}

/// Write an image with its standard error as OpenEXR (R = G = B, stderr, any `extra` channels and the
/// header's text `attributes`) and its PNG preview.
fn write(
    path: &Path,
    image: &Image,
    stderr: &[f64],
    extra: &[(&str, &[f64])],
    attributes: &[(&str, &str)],
) -> Result<(), CliError> {
    let v = &image.values;
    let mut channels: Vec<(&str, &[f64])> = vec![
        (channel::R, v),
        (channel::G, v),
        (channel::B, v),
        (channel::STDERR, stderr),
    ];
    channels.extend_from_slice(extra);
    write_exr_with(path, image.width, image.height, &channels, attributes)
        .map_err(|e| CliError::Failure(e.to_string()))?;
    write_png_preview(&preview_path(path), image).map_err(|e| CliError::Failure(e.to_string()))?;
    Ok(())
}

//! `sssfit locate`: a camera image's sphere, light and window found, and the scene that describes it
//! written ([`crate::locate`]).

use super::CliError;
use crate::image::{read_image, write_exr, write_png_gray};
use crate::locate::{Lens, LightGiven, LocateOptions, Location, locate};
use std::path::PathBuf;

/// The camera's projection (`--camera`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraKind {
    /// Parallel rays (a long lens far away).
    Orthographic,
    /// A pinhole camera of field of view `--fov-deg`.
    Pinhole,
}

/// Arguments of `sssfit locate`.
#[derive(Debug, clap::Args)]
pub struct LocateArgs {
    /// The camera image (OpenEXR: R, G, B, or one channel; linear radiance).
    #[arg(long)]
    pub observed: PathBuf,
    /// The sphere's radius (mm).
    #[arg(long, allow_negative_numbers = true)]
    pub radius: f64,
    /// The camera's projection (default: pinhole with --fov-deg, otherwise orthographic).
    #[arg(long, value_enum)]
    pub camera: Option<CameraKind>,
    /// A pinhole camera's horizontal field of view across the whole image (degrees).
    #[arg(long, allow_negative_numbers = true)]
    pub fov_deg: Option<f64>,
    /// The lamp's angle from the camera in the image's horizontal plane (degrees; positive: the lamp
    /// on the left). Without it or --light-direction, the light is found from the lamp's glint.
    #[arg(
        long,
        allow_negative_numbers = true,
        conflicts_with = "light_direction"
    )]
    pub light_angle: Option<f64>,
    /// The direction toward the lamp in the camera's frame: x to the right of the image, y up, z
    /// toward the camera.
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 3,
        allow_negative_numbers = true
    )]
    pub light_direction: Option<Vec<f64>>,
    /// The material's relative index of refraction (for the scene).
    #[arg(long, default_value_t = 1.33, allow_negative_numbers = true)]
    pub eta: f64,
    /// The mean cosine of the material's phase function (for the scene).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub g: f64,
    /// Write the observation cropped to the sphere (and binned with --bin) here; the scene is then
    /// that of the crop.
    #[arg(long)]
    pub crop: Option<PathBuf>,
    /// Bin N x N pixels of the image into one of the crop (needs --crop).
    #[arg(long, requires = "crop")]
    pub bin: Option<usize>,
    /// The level at which the camera clips (a little below its white level): a binned pixel of the
    /// crop that holds a pixel at or above it is written at it, for the fit's --saturation to leave
    /// out (needs --crop).
    #[arg(long, requires = "crop", allow_negative_numbers = true)]
    pub saturation: Option<f64>,
    /// Write the mask of the pixels to fit (PNG, 255 = fit; for `sssfit fit --mask`) of the crop, or
    /// of the whole image: all but a band of a pixel about the sphere's outline (where a pixel's light
    /// changes fastest with the located geometry) and the glint's neighbourhood.
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// The scene file to write (TOML, docs/scene-format.md).
    #[arg(long)]
    pub out: PathBuf,
    /// A JSON report of what was found, with standard errors.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// How a PNG or TIFF image is read.
    #[command(flatten)]
    pub decoding: super::DecodingArgs,
}

/// The options of the library from the arguments.
fn options(args: &LocateArgs) -> Result<LocateOptions, CliError> {
    let lens = match (args.camera, args.fov_deg) {
        (Some(CameraKind::Orthographic), Some(_)) => {
            return Err(CliError::Input(
                "--fov-deg is for a pinhole camera, not --camera orthographic".into(),
            ));
        }
        (Some(CameraKind::Pinhole), None) => {
            return Err(CliError::Input(
                "--camera pinhole needs its field of view: --fov-deg".into(),
            ));
        }
        (_, Some(fov_deg)) => Lens::Pinhole { fov_deg },
        (_, None) => Lens::Orthographic,
    };
    let light = match (&args.light_angle, &args.light_direction) {
        (Some(a), _) => LightGiven::Angle(*a),
        (None, Some(d)) => LightGiven::Direction([d[0], d[1], d[2]]),
        (None, None) => LightGiven::Glint,
    };
    if let Some(level) = args.saturation
        && !level.is_finite()
    {
        return Err(CliError::Input(format!(
            "--saturation {level}: must be a finite number"
        )));
    }
    let options = LocateOptions {
        radius: args.radius,
        lens,
        light,
        eta: args.eta,
        g: args.g,
        bin: args.crop.as_ref().map(|_| args.bin.unwrap_or(1)),
    };
    options
        .validate()
        .map_err(|e| CliError::Input(e.to_string()))?;
    Ok(options)
}

/// What the command prints.
fn summary(name: &str, l: &Location) -> String {
    let mut s = format!(
        "sphere in {name} ({} x {} pixels, {}): centre ({:.3} +- {:.2e}, {:.3} +- {:.2e}) px, \
         radius {:.3} +- {:.2e} px\n",
        l.frame.0,
        l.frame.1,
        l.camera,
        l.center_px[0],
        l.stderr_center_px[0],
        l.center_px[1],
        l.stderr_center_px[1],
        l.radius_px,
        l.stderr_radius_px
    );
    let what = if l.camera == "orthographic" {
        "extent (the image's width)"
    } else {
        "distance of the eye"
    };
    s += &format!(
        "  {what} = {:.6} +- {:.2e} mm; {} edge points ({} left out), {:.3} px rms from the outline; \
         pixels {}\n",
        l.scale_mm,
        l.stderr_scale_mm,
        l.edge_points,
        l.rejected_points,
        l.rms_px,
        match l.sampling {
            crate::locate::Sampling::Centre => "sampled at their centres",
            crate::locate::Sampling::Area => "averaged over their area",
        }
    );
    let d = l.light.direction;
    s += &format!(
        "  light toward [{:.5}, {:.5}, {:.5}], {:.3} degrees from the camera",
        d[0], d[1], d[2], l.light.angle_deg
    );
    match (l.light.glint, l.light.stderr_deg) {
        (Some([x, y]), Some(se)) => {
            s += &format!(
                " +- {se:.2} (from the glint at ({x:.2}, {y:.2}) px: leave it out of a fit)\n"
            )
        }
        _ => s += " (given)\n",
    }
    if let Some(w) = &l.window {
        s += &format!(
            "  crop: {} x {} pixels of {} x {} from the image's column {}, row {}",
            w.size.0, w.size.1, w.bin, w.bin, w.crop.0, w.crop.1
        );
        if w.bin > 1 {
            s += &format!(
                "; a noise model var = A s + B of the image is (A s + B) / {} of the crop",
                w.bin * w.bin
            );
        }
        s += "\n";
    }
    s
}

pub(super) fn run(args: &LocateArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input before any work.
    let options = options(args)?;
    let exr = read_image(&args.observed, args.decoding.decoding(quiet))
        .map_err(|e| CliError::Input(e.to_string()))?;
    let name = args.observed.display().to_string();
    // 2. The sphere, the light, the window and the scene.
    let location = locate(&exr, &name, &options).map_err(|e| CliError::Input(e.to_string()))?;
    let crop = location.window.map(|w| w.apply(&exr, args.saturation));
    let mut report = serde_json::to_string_pretty(&location)
        .map_err(|e| CliError::Failure(format!("cannot encode the report: {e}")))?;
    report.push('\n');
    // 3. The outputs, each written whole.
    if let (Some(path), Some(crop)) = (&args.crop, &crop) {
        let channels: Vec<(String, Vec<f64>)> = crop
            .channels
            .iter()
            .map(|(n, v)| (n.clone(), v.iter().map(|&x| x as f64).collect()))
            .collect();
        let refs: Vec<(&str, &[f64])> = channels
            .iter()
            .map(|(n, v)| (n.as_str(), v.as_slice()))
            .collect();
        write_exr(path, crop.width, crop.height, &refs)
            .map_err(|e| CliError::Failure(e.to_string()))?;
    }
    if let Some(path) = &args.mask {
        let (w, h, fit) = location.fit_mask();
        let bytes: Vec<u8> = fit.iter().map(|&f| if f { 255 } else { 0 }).collect();
        write_png_gray(path, w, h, &bytes).map_err(|e| CliError::Failure(e.to_string()))?;
    }
    if let Some(path) = &args.report {
        crate::io::write_bytes_atomic(path, report.as_bytes())?;
    }
    crate::io::write_bytes_atomic(&args.out, location.scene.to_toml().as_bytes())?;
    print!("{}", summary(&name, &location));
    Ok(())
}

//! From a camera image to a scene: the sphere found in the frame, its apparent size, the light, and
//! the window of the frame to fit.
//!
//! | step | what | where |
//! |---|---|---|
//! | 1 | the background's level and noise (the frame's border), the bright regions above it; refused where there is none, or two, or the sphere reaches the frame's edge | `outline.rs` |
//! | 2 | sub-pixel edge points, where the rows and columns step onto the sphere | `outline.rs` |
//! | 3 | a robust circle (orthographic) or cone of rays (pinhole) through them; refused where the outline is not round | `circle.rs` |
//! | 4 | the scene: `extent` (`W R / rho`) or the eye's distance (`R / sin alpha`), the point the camera looks at, the light | here |
//! | 5 | the light from the lamp's glint, where the image shows one: its position on the sphere gives the normal that halves the directions to camera and lamp | `glint.rs` |
//! | 6 | optionally the window of the frame around the sphere, binned; the scene says what its pixels hold (a frame pixel's centre ray, or its square's mean, as the edges show) | `window.rs` |
//!
//! The scene is written in the camera's frame: x to the right of the image, y up, z toward the camera
//! (`direction = [0, 0, 1]` for an orthographic camera), the sphere at the origin, the light as given or
//! as the glint says.
//!
//! | parameter | meaning | units |
//! |---|---|---|
//! | `radius` | the sphere's radius (calipers) | mm |
//! | `lens` | orthographic, or a pinhole of horizontal field of view `fov_deg` across the frame | degrees |
//! | `light` | an angle in the image's horizontal plane (the lamp on the left for positive angles; the paper's scene is 45), a direction in the camera's frame, or from the glint | degrees, unit vector |
//! | `bin` | crop to the sphere and bin `bin x bin` pixels (none: the whole frame) | pixels |

mod circle;
mod glint;
mod outline;
mod window;

pub use outline::Sampling;
pub use window::Window;

use crate::image::ExrImage;
use crate::scene::{Scene, SceneError};
use crate::setting::{Key, SettingError};
use glam::DVec3;
use outline::{Background, EdgeRule, Frame};

/// Why a sphere cannot be located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocateError {
    /// The image holds no radiance channel.
    #[error("{0} has no R, G, B channels nor a single radiance channel")]
    Channels(String),
    /// Pixels that are not finite numbers.
    #[error(
        "{0} has {1} pixels that are not finite numbers (NaN or infinite): a camera image has none"
    )]
    NonFinite(String, usize),
    /// The frame is too small to hold a sphere with a background around it.
    #[error("the image is {0} x {1} pixels: too small to locate a sphere in (at least 8 x 8)")]
    TooSmall(usize, usize),
    /// Nothing stands out of the background.
    #[error("no sphere in the image: nothing is brighter than the background ({0})")]
    NoSphere(String),
    /// More than one object.
    #[error(
        "two objects in the image ({0} and {1} pixels): crop it to one sphere, or mask the other"
    )]
    TwoObjects(usize, usize),
    /// The sphere reaches the frame's edge.
    #[error("the sphere touches the edge of the frame: its outline is cut; frame it whole")]
    TouchesFrame,
    /// Too few points of the outline.
    #[error("the sphere's outline has {0} usable edge points: too few for a circle (at least 8)")]
    FewEdges(usize),
    /// The outline is not a circle.
    #[error(
        "the object is not round: its outline deviates from the best circle by {rms:.2} pixels rms \
         ({rejected} of {points} edge points off it)"
    )]
    NotRound {
        /// The rms deviation of the points kept (pixels).
        rms: f64,
        /// The points left out.
        rejected: usize,
        /// All the edge points.
        points: usize,
    },
    /// The light is not given and the image shows no glint.
    #[error(
        "no glint of the lamp on the sphere: give the light (--light-angle or --light-direction)"
    )]
    NoGlint,
    /// A setting out of its domain.
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// The scene the location describes is not valid.
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// The camera's projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lens {
    /// Parallel rays (a long lens far away).
    Orthographic,
    /// A pinhole of horizontal field of view `fov_deg` (degrees) across the frame.
    Pinhole {
        /// The field of view across the frame's width (degrees).
        fov_deg: f64,
    },
}

/// The light, as the user gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LightGiven {
    /// `angle` degrees from the direction of the camera as the sphere sees it, turned toward the
    /// image's left for positive angles: `(-sin a, 0, cos a)` in the camera's frame for an
    /// orthographic camera; for a pinhole one aimed past the sphere, turned from the direction toward
    /// the eye in the plane it makes with the image's horizontal axis.
    Angle(f64),
    /// A direction toward the lamp in the camera's frame (x right, y up, z toward the camera).
    Direction([f64; 3]),
    /// From the lamp's glint on the sphere.
    Glint,
}

/// What to locate and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocateOptions {
    /// The sphere's radius (mm).
    pub radius: f64,
    /// The camera's projection.
    pub lens: Lens,
    /// The light.
    pub light: LightGiven,
    /// The material's relative index of refraction (for the scene).
    pub eta: f64,
    /// The mean cosine of its phase function (for the scene).
    pub g: f64,
    /// Crop to the sphere and bin so many pixels each way (`None`: the whole frame).
    pub bin: Option<usize>,
}

/// The light of a located scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LocatedLight {
    /// The unit vector toward the lamp in the camera's frame.
    pub direction: [f64; 3],
    /// `given` or `glint`.
    pub from: &'static str,
    /// The angle between the lamp and the camera, as the sphere sees them (degrees).
    pub angle_deg: f64,
    /// The direction's standard error (degrees) where it is estimated.
    pub stderr_deg: Option<f64>,
    /// The glint's centroid in the frame (pixels), where it is estimated.
    pub glint: Option<[f64; 2]>,
    /// The glint's pixels in the frame (row-major indices), to leave out of a fit.
    #[serde(skip)]
    pub glint_pixels: Vec<usize>,
}

/// The sphere located in a frame (the report of `sssfit locate`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Location {
    /// The frame's width and height (pixels).
    pub frame: (usize, usize),
    /// `orthographic` or `pinhole`.
    pub camera: &'static str,
    /// Where the sphere's centre is seen in the frame (pixels, x right, y down from the top-left
    /// corner), and its standard errors.
    pub center_px: [f64; 2],
    /// The centre's standard errors (pixels).
    pub stderr_center_px: [f64; 2],
    /// The sphere's apparent radius (pixels; for a pinhole camera at the frame's centre) and its
    /// standard error.
    pub radius_px: f64,
    /// The apparent radius's standard error (pixels).
    pub stderr_radius_px: f64,
    /// Orthographic: the frame's width in mm (`extent`); pinhole: the eye's distance from the
    /// sphere's centre (mm).
    pub scale_mm: f64,
    /// Its standard error (mm).
    pub stderr_scale_mm: f64,
    /// The edge points the fit kept and left out, and their rms deviation from the outline (pixels).
    pub edge_points: usize,
    /// The edge points left out as outliers.
    pub rejected_points: usize,
    /// The kept points' rms deviation (pixels).
    pub rms_px: f64,
    /// How the pixels sample the radiance, as the edges show: `centre` (a render's) or `area` (a
    /// camera's).
    pub sampling: Sampling,
    /// The light.
    pub light: LocatedLight,
    /// The window the observation was cropped and binned to, if any.
    pub window: Option<Window>,
    /// The scene of the observation (the window's, or the whole frame's).
    #[serde(skip)]
    pub scene: Scene,
}

/// The luminance of the image: the mean of its R, G and B channels (or its one channel).
fn luminance(exr: &ExrImage, name: &str) -> Result<Vec<f64>, LocateError> {
    let [r, g, b] = exr
        .radiance_channels()
        .ok_or_else(|| LocateError::Channels(name.into()))?;
    Ok((0..r.len())
        .map(|k| (r[k] as f64 + g[k] as f64 + b[k] as f64) / 3.0)
        .collect())
}

/// The sphere's pixels: the largest region above the background, checked to be one whole object.
/// The threshold is the background plus 6 of its standard deviations, or 2% of the way to the
/// brightest pixels where the background has no noise (a render), so that the sphere's dim side,
/// not only its lit part, is in the region.
fn sphere_region(frame: &Frame, background: &Background) -> Result<Vec<bool>, LocateError> {
    let mut sorted = frame.values.to_vec();
    sorted.sort_by(f64::total_cmp);
    // The brightest pixels but a glint's: the 99.9th percentile.
    let peak = sorted[(sorted.len() as f64 * 0.999) as usize];
    let contrast = peak - background.level;
    if !(contrast > 10.0 * background.spread && contrast > 0.0) {
        return Err(LocateError::NoSphere(format!(
            "its brightest pixels are {:.3e} above the background level {:.3e}, whose noise is {:.3e}",
            contrast, background.level, background.spread
        )));
    }
    let threshold = background.level + (6.0 * background.spread).max(0.02 * contrast);
    let regions = outline::regions(frame, threshold);
    let first = &regions[0];
    // A speck of noise is not an object: 1% of the sphere's pixels, and 10.
    if let Some(second) = regions.get(1)
        && second.pixels.len() >= (first.pixels.len() / 100).max(10)
    {
        return Err(LocateError::TwoObjects(
            first.pixels.len(),
            second.pixels.len(),
        ));
    }
    if first.touches_edge {
        return Err(LocateError::TouchesFrame);
    }
    let mut member = vec![false; frame.values.len()];
    for &k in &first.pixels {
        member[k] = true;
    }
    Ok(member)
}

/// The edge points of the sphere `member`, from the region's centroid as the first guess of the
/// centre. An edge must step by 20 background standard deviations, or 1% of the sphere's median
/// level above the background where there is no noise.
fn edges(frame: &Frame, member: &[bool], background: Background) -> (Vec<(f64, f64)>, Sampling) {
    let w = frame.width;
    let ks: Vec<usize> = (0..member.len()).filter(|&k| member[k]).collect();
    let n = ks.len() as f64;
    let guess = (
        ks.iter().map(|&k| (k % w) as f64 + 0.5).sum::<f64>() / n,
        ks.iter().map(|&k| (k / w) as f64 + 0.5).sum::<f64>() / n,
    );
    let mut inside: Vec<f64> = ks.iter().map(|&k| frame.values[k]).collect();
    let level = outline::median(&mut inside) - background.level;
    let rule = EdgeRule {
        background,
        contrast: (20.0 * background.spread).max(0.01 * level),
    };
    outline::edge_points(frame, member, &rule, guess)
}

/// The deviation from the outline beyond which an object is not round: half a pixel rms (a render's
/// centre samples scatter the edge points by 0.29 pixels rms), or 1% of the radius.
fn round_enough(fit: &circle::Fit, radius_px: f64, points: usize) -> Result<(), LocateError> {
    if fit.rms > 0.5f64.max(0.01 * radius_px) || fit.rejected * 4 > points {
        return Err(LocateError::NotRound {
            rms: fit.rms,
            rejected: fit.rejected,
            points,
        });
    }
    Ok(())
}

/// The unit ray of the frame's point `(u, v)` in the camera's frame, for a pinhole of horizontal
/// field of view `fov_deg` (the mapping of docs/scene-format.md).
fn pinhole_ray(u: f64, v: f64, frame: (usize, usize), fov_deg: f64) -> DVec3 {
    let (w, h) = (frame.0 as f64, frame.1 as f64);
    let t = 2.0 * (0.5 * fov_deg.to_radians()).tan();
    DVec3::new(t * (u / w - 0.5), t * (0.5 - v / h) * (h / w), -1.0).normalize()
}

/// The frame's point `(u, v)` through which a pinhole camera sees the direction `d` (camera frame).
fn pinhole_pixel(d: DVec3, frame: (usize, usize), fov_deg: f64) -> (f64, f64) {
    let (w, h) = (frame.0 as f64, frame.1 as f64);
    let t = 2.0 * (0.5 * fov_deg.to_radians()).tan();
    let (sx, sy) = (d.x / (-d.z) / t, d.y / (-d.z) / t);
    ((sx + 0.5) * w, (0.5 - sy * (w / h)) * h)
}

/// The sphere's outline in the frame, in the projection's own terms.
#[derive(Debug, Clone)]
enum Outline {
    /// A circle: centre and radius (pixels) and the fit.
    Circle { fit: circle::Fit },
    /// A cone: the axis toward the sphere's centre (camera frame), the half-angle, the fit in
    /// `(u, v, alpha)` about `axis0` along `e`.
    Cone {
        axis: DVec3,
        alpha: f64,
        fit: circle::Fit,
        e: [DVec3; 2],
        fov_deg: f64,
    },
}

/// Steps 2 and 3: the outline through the edge points of the sphere `member`, and the sampling the
/// edges show.
fn fit_outline(
    frame: &Frame,
    member: &[bool],
    background: Background,
    lens: Lens,
) -> Result<(Outline, Sampling), LocateError> {
    let (points, sampling) = edges(frame, member, background);
    if points.len() < 8 {
        return Err(LocateError::FewEdges(points.len()));
    }
    let few = || LocateError::FewEdges(points.len());
    match lens {
        Lens::Orthographic => {
            let fit = circle::circle(&points).ok_or_else(few)?;
            round_enough(&fit, fit.p[2], points.len())?;
            Ok((Outline::Circle { fit }, sampling))
        }
        Lens::Pinhole { fov_deg } => {
            let size = (frame.width, frame.height);
            let rays: Vec<DVec3> = points
                .iter()
                .map(|&(u, v)| pinhole_ray(u, v, size, fov_deg))
                .collect();
            let focal = 0.5 * frame.width as f64 / (0.5 * fov_deg.to_radians()).tan();
            let (axis, alpha, fit, e) = circle::cone(&rays, focal).ok_or_else(few)?;
            round_enough(&fit, alpha * focal, points.len())?;
            let cone = Outline::Cone {
                axis,
                alpha,
                fit,
                e,
                fov_deg,
            };
            Ok((cone, sampling))
        }
    }
}

/// The geometry of the outline: the centre's pixel and its standard errors, the apparent radius in
/// pixels and its standard error, the scale (extent or distance, mm) and its standard error.
struct Geometry {
    center: [f64; 2],
    stderr_center: [f64; 2],
    radius_px: f64,
    stderr_radius_px: f64,
    scale: f64,
    stderr_scale: f64,
}

fn geometry(outline: &Outline, frame: (usize, usize), radius: f64) -> Geometry {
    match outline {
        Outline::Circle { fit } => {
            let se = |i: usize| fit.covariance[(i, i)].sqrt();
            let rho = fit.p[2];
            // extent = W R / rho: its relative error is rho's.
            let extent = frame.0 as f64 * radius / rho;
            Geometry {
                center: [fit.p[0], fit.p[1]],
                stderr_center: [se(0), se(1)],
                radius_px: rho,
                stderr_radius_px: se(2),
                scale: extent,
                stderr_scale: extent * se(2) / rho,
            }
        }
        Outline::Cone {
            axis,
            alpha,
            fit,
            e,
            fov_deg,
        } => {
            let se = |i: usize| fit.covariance[(i, i)].sqrt();
            let (u, v) = pinhole_pixel(*axis, frame, *fov_deg);
            // A tilt `(du, dv)` of the axis along `e` moves its pixel by about the focal length times
            // the tilt's component in the image plane.
            let focal = 0.5 * frame.0 as f64 / (0.5 * fov_deg.to_radians()).tan();
            let (su, sv) = (se(0) * focal, se(1) * focal);
            let pixel_se = |a: f64, b: f64| (a * su).hypot(b * sv);
            let distance = radius / alpha.sin();
            Geometry {
                center: [u, v],
                stderr_center: [pixel_se(e[0].x, e[1].x), pixel_se(e[0].y, e[1].y)],
                radius_px: alpha * focal,
                stderr_radius_px: se(2) * focal,
                scale: distance,
                stderr_scale: distance * se(2) / alpha.tan(),
            }
        }
    }
}

/// The mirror direction of the camera `view` (unit, from the surface toward the camera) about the
/// normal `n`: where a lamp must be for its glint to be seen at a point of normal `n`.
fn reflect(n: DVec3, view: DVec3) -> DVec3 {
    (2.0 * n.dot(view) * n - view).normalize()
}

/// The lamp's direction (camera frame) whose glint is seen at the frame's point `(x, y)`, for the
/// outline's geometry; `None` where the point is off the sphere.
fn glint_light(
    outline: &Outline,
    g: &Geometry,
    frame: (usize, usize),
    radius: f64,
    x: f64,
    y: f64,
) -> Option<DVec3> {
    match outline {
        Outline::Circle { .. } => {
            let (px, py) = (
                (x - g.center[0]) / g.radius_px,
                (g.center[1] - y) / g.radius_px,
            );
            let z2 = 1.0 - px * px - py * py;
            (z2 > 0.0).then(|| reflect(DVec3::new(px, py, z2.sqrt()), DVec3::Z))
        }
        Outline::Cone { axis, fov_deg, .. } => {
            let d = pinhole_ray(x, y, frame, *fov_deg);
            let c = *axis * g.scale;
            // The ray from the eye (the origin) to the sphere's near side.
            let b = d.dot(c);
            let disc = b * b - c.length_squared() + radius * radius;
            (disc > 0.0).then(|| {
                let p = (b - disc.sqrt()) * d;
                reflect((p - c) / radius, -d)
            })
        }
    }
}

/// Step 5: the light, as given or from the glint; its standard error from the glint's and the
/// centre's, each moved by its standard error in turn.
fn light(
    frame: &Frame,
    member: &[bool],
    background: &Background,
    outline: &Outline,
    g: &Geometry,
    options: &LocateOptions,
) -> Result<LocatedLight, LocateError> {
    // The direction from the sphere toward the eye, in the camera's frame: +z for an orthographic
    // camera, off the axis for a pinhole one aimed past the sphere.
    let toward = match outline {
        Outline::Circle { .. } => DVec3::Z,
        Outline::Cone { axis, .. } => -*axis,
    };
    let angle = |d: DVec3| d.dot(toward).clamp(-1.0, 1.0).acos().to_degrees();
    let given = |d: DVec3| LocatedLight {
        direction: d.to_array(),
        from: "given",
        angle_deg: angle(d),
        stderr_deg: None,
        glint: None,
        glint_pixels: Vec::new(),
    };
    let d = match options.light {
        LightGiven::Angle(a) => {
            // `a` from the direction toward the eye, turned toward the image's left.
            let left = -DVec3::X + DVec3::X.dot(toward) * toward;
            let (sin, cos) = a.to_radians().sin_cos();
            return Ok(given(cos * toward + sin * left.normalize()));
        }
        LightGiven::Direction(v) => return Ok(given(DVec3::from_array(v).normalize())),
        LightGiven::Glint => glint::find(frame, member, background).ok_or(LocateError::NoGlint)?,
    };
    let size = (frame.width, frame.height);
    let at = |x: f64, y: f64, g: &Geometry| glint_light(outline, g, size, options.radius, x, y);
    let l = at(d.x, d.y, g).ok_or(LocateError::NoGlint)?;
    let moved = |dx: f64, dy: f64, dcx: f64, dcy: f64| {
        let mut h = Geometry {
            center: [g.center[0] + dcx, g.center[1] + dcy],
            ..*g
        };
        h.center = [g.center[0] + dcx, g.center[1] + dcy];
        at(d.x + dx, d.y + dy, &h).map_or(0.0, |m| m.dot(l).clamp(-1.0, 1.0).acos())
    };
    let [scx, scy] = g.stderr_center;
    let variance: f64 = [
        moved(d.stderr, 0.0, 0.0, 0.0),
        moved(0.0, d.stderr, 0.0, 0.0),
        moved(0.0, 0.0, scx, 0.0),
        moved(0.0, 0.0, 0.0, scy),
    ]
    .iter()
    .map(|a| a * a)
    .sum();
    Ok(LocatedLight {
        direction: l.to_array(),
        from: "glint",
        angle_deg: angle(l),
        stderr_deg: Some(variance.sqrt().to_degrees()),
        glint: Some([d.x, d.y]),
        glint_pixels: d.pixels,
    })
}

/// Step 4: the scene in the camera's frame (the sphere at the origin), of the window or the frame.
#[allow(clippy::too_many_arguments)]
fn scene_of(
    outline: &Outline,
    g: &Geometry,
    light: &LocatedLight,
    window: Option<Window>,
    frame: (usize, usize),
    sampling: Sampling,
    options: &LocateOptions,
) -> Result<Scene, LocateError> {
    let v = |x: [f64; 3]| format!("[{:?}, {:?}, {:?}]", x[0], x[1], x[2]);
    let camera = match outline {
        Outline::Circle { .. } => {
            // The sphere's centre is seen at the frame's point `center`: the view's centre is that
            // far the other way.
            let (w, h) = (frame.0 as f64, frame.1 as f64);
            let (sx, sy) = (g.center[0] / w - 0.5, (0.5 - g.center[1] / h) * (h / w));
            format!(
                "kind = \"orthographic\"\nextent = {:?}\ndirection = [0.0, 0.0, 1.0]\nlook_at = {}\n",
                g.scale,
                v([-g.scale * sx, -g.scale * sy, 0.0])
            )
        }
        Outline::Cone { axis, fov_deg, .. } => {
            // The eye at the origin of the camera's frame, the sphere `distance` along `axis`: from
            // the sphere, the eye is at `-distance axis`, and the optical axis is -z.
            let d = g.scale;
            let look = -d * *axis - DVec3::new(0.0, 0.0, d);
            format!(
                "kind = \"pinhole\"\ndistance = {d:?}\nfov_deg = {fov_deg:?}\ndirection = {}\nlook_at = {}\n",
                v((-*axis).to_array()),
                v(look.to_array())
            )
        }
    };
    let pixel = match sampling {
        Sampling::Centre => "",
        Sampling::Area => "pixel = \"area\"\n",
    };
    let (width, height, window_keys) = match window {
        None => (frame.0, frame.1, String::new()),
        Some(win) => (
            win.size.0,
            win.size.1,
            format!(
                "frame = [{}, {}]\ncrop = [{}, {}]\nbin = {}\n",
                frame.0, frame.1, win.crop.0, win.crop.1, win.bin
            ),
        ),
    };
    let text = format!(
        "[sphere]\nradius = {:?}\n\n[light]\ndirection = {}\n\n[camera]\n{camera}up = [0.0, 1.0, 0.0]\n\
         width = {width}\nheight = {height}\n{window_keys}{pixel}\n[material]\neta = {:?}\ng = {:?}\n",
        options.radius,
        v(light.direction),
        options.eta,
        options.g
    );
    Ok(Scene::from_toml(&text)?)
}

impl LocateOptions {
    /// Check every setting: a positive radius, a field of view in (0, 180) degrees, a finite light
    /// angle or a non-zero direction, and a bin from 1 to 4096; `eta` and `g` are the scene's.
    pub fn validate(&self) -> Result<(), SettingError> {
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(SettingError::new(
                Key("radius"),
                self.radius,
                "must be a positive number of mm",
            ));
        }
        if let Lens::Pinhole { fov_deg } = self.lens
            && !(fov_deg > 0.0 && fov_deg < 180.0)
        {
            return Err(SettingError::new(
                Key("fov_deg"),
                fov_deg,
                "must be in (0, 180) degrees",
            ));
        }
        match self.light {
            LightGiven::Angle(a) if !a.is_finite() => {
                return Err(SettingError::new(
                    Key("light_angle"),
                    a,
                    "must be a finite angle in degrees",
                ));
            }
            LightGiven::Direction(d)
                if !(d.iter().all(|x| x.is_finite()) && DVec3::from_array(d).length() > 1e-12) =>
            {
                return Err(SettingError::new(
                    Key("light_direction"),
                    format!("{},{},{}", d[0], d[1], d[2]),
                    "must be a finite, non-zero vector",
                ));
            }
            _ => {}
        }
        if let Some(b) = self.bin
            && !(1..=4096).contains(&b)
        {
            return Err(SettingError::new(Key("bin"), b, "must be from 1 to 4096"));
        }
        Ok(())
    }
}

/// Locate the sphere in the image `exr` (named `name` in messages): steps 1 to 6 of the module's
/// table.
pub fn locate(
    exr: &ExrImage,
    name: &str,
    options: &LocateOptions,
) -> Result<Location, LocateError> {
    options.validate()?;
    let values = luminance(exr, name)?;
    let bad = values.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(LocateError::NonFinite(name.into(), bad));
    }
    let size = (exr.width, exr.height);
    if size.0 < 8 || size.1 < 8 {
        return Err(LocateError::TooSmall(size.0, size.1));
    }
    let frame = Frame {
        values: &values,
        width: size.0,
        height: size.1,
    };
    // 1. The background and the sphere's pixels.
    let background = outline::background(&frame);
    let member = sphere_region(&frame, &background)?;
    // 2, 3. The outline.
    let (outline, sampling) = fit_outline(&frame, &member, background, options.lens)?;
    let g = geometry(&outline, size, options.radius);
    // 5. The light.
    let light = light(&frame, &member, &background, &outline, &g, options)?;
    // 6. The window, about the sphere's centre and holding its whole region.
    let window = options.bin.map(|bin| {
        let w = size.0;
        let reach = (0..member.len())
            .filter(|&k| member[k])
            .map(|k| {
                let (x, y) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
                (x - g.center[0]).abs().max((y - g.center[1]).abs()) + 0.5
            })
            .fold(g.radius_px, f64::max);
        Window::around(g.center[0], g.center[1], reach, size, bin)
    });
    // 4. The scene.
    let scene = scene_of(&outline, &g, &light, window, size, sampling, options)?;
    let fit = match &outline {
        Outline::Circle { fit } | Outline::Cone { fit, .. } => fit,
    };
    Ok(Location {
        frame: size,
        camera: match options.lens {
            Lens::Orthographic => "orthographic",
            Lens::Pinhole { .. } => "pinhole",
        },
        center_px: g.center,
        stderr_center_px: g.stderr_center,
        radius_px: g.radius_px,
        stderr_radius_px: g.stderr_radius_px,
        scale_mm: g.scale,
        stderr_scale_mm: g.stderr_scale,
        edge_points: fit.used,
        rejected_points: fit.rejected,
        rms_px: fit.rms,
        sampling,
        light,
        window,
        scene,
    })
}

/// The band about the outline that a fit leaves out (frame pixels, each way): a pixel there may be on
/// the sphere or off it within the outline's uncertainty, and the light of its grazing rays changes
/// fastest with the geometry (the chord through the sphere, the Fresnel transmission).
const RIM_BAND: f64 = 1.0;

/// The glint's neighbourhood a fit leaves out (frame pixels): the lamp's reflection is not in any
/// model, and its halo spreads past the pixels `locate` saw stand out.
const GLINT_MARGIN: usize = 2;

impl Location {
    /// The mask of the pixels to fit of the observation `locate` describes (the window, or the whole
    /// frame): every pixel but those that meet the band of `RIM_BAND` pixels (and 4 standard errors
    /// of the radius) about the outline, and those within `GLINT_MARGIN` pixels of the glint.
    /// Row-major, `true` = fit. For a pinhole camera the outline is taken as the circle of the apparent
    /// radius about the centre's pixel.
    pub fn fit_mask(&self) -> (usize, usize, Vec<bool>) {
        let window = self.window.unwrap_or(Window {
            crop: (0, 0),
            size: self.frame,
            bin: 1,
        });
        let (w, h) = window.size;
        let b = window.bin as f64;
        let band = RIM_BAND + 4.0 * self.stderr_radius_px;
        let (inner, outer) = (self.radius_px - band, self.radius_px + band);
        let glint = self.glint_mask();
        let [cx, cy] = self.center_px;
        let fit = (0..w * h)
            .map(|k| {
                let (i, j) = (k / w, k % w);
                let (x0, y0) = (
                    window.crop.0 as f64 + j as f64 * b,
                    window.crop.1 as f64 + i as f64 * b,
                );
                // The square's nearest and farthest points from the centre.
                let near = (cx.clamp(x0, x0 + b) - cx).hypot(cy.clamp(y0, y0 + b) - cy);
                let far_x = (x0 - cx).abs().max((x0 + b - cx).abs());
                let far_y = (y0 - cy).abs().max((y0 + b - cy).abs());
                let far = far_x.hypot(far_y);
                let on_rim = near < outer && far > inner;
                let on_glint = window
                    .frame_pixels_in(i, j, self.frame.0)
                    .any(|p| glint.get(p).copied().unwrap_or(false));
                !on_rim && !on_glint
            })
            .collect();
        (w, h, fit)
    }

    /// The frame's pixels within `GLINT_MARGIN` of the glint's.
    fn glint_mask(&self) -> Vec<bool> {
        let (w, h) = self.frame;
        let mut mask = vec![false; w * h];
        let m = GLINT_MARGIN;
        for &k in &self.light.glint_pixels {
            let (r, c) = (k / w, k % w);
            for rr in r.saturating_sub(m)..(r + m + 1).min(h) {
                for cc in c.saturating_sub(m)..(c + m + 1).min(w) {
                    mask[rr * w + cc] = true;
                }
            }
        }
        mask
    }
}

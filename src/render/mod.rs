//! The ground-truth renderer: an unbiased volumetric path tracer of the homogeneous sphere with a smooth
//! dielectric boundary, for observations that the fits can be judged against (`docs/renderer.md`).
//!
//! | part | what it does |
//! |---|---|
//! | [`beam`] | the refracted beam of a directional light and its internal reflections: the beam rays through any interior point, their irradiance, and the truncation `K` |
//! | [`phase`] | the Henyey-Greenstein phase function and its sampling |
//! | [`tracer`] | one camera path: refraction, free flights, the beam connection, Fresnel at the boundary, Russian roulette |
//! | [`Renderer`] | the image: per-pixel samples in independent batches, standard errors from the batch means, seeded streams per (pixel, batch) |
//! | [`RenderPart`] | some of a render's batches rendered alone ([`Renderer::render_batches`]), and the parts merged into the render ([`Renderer::merge`]) |
//!
//! An image holds, per pixel, the radiance along the pixel's centre ray (or its average over the pixel
//! square, with jitter) from light that scattered at least once inside the sphere, and its standard error
//! from the spread of independent batch means. The result depends only on the seed, never on the number of
//! threads: every (pixel, batch) has its own random stream, and sums run in a fixed order.

mod batches;
pub mod beam;
pub mod importance;
pub mod phase;
pub mod shares;
pub mod tracer;

use crate::fresnel;
use crate::image::Image;
use crate::material::Material;
use crate::progress::Progress;
use crate::rng::stream2;
use crate::scene::{Body, Light, Mirror, PixelSampling, Projection, Scene};
use crate::setting::{Front, Key, Message, SettingError};
pub use batches::{PartError, RenderPart};
use beam::{Beam, Truncation};
use glam::DVec3;
use importance::Importance;
use phase::Phase;
use rand::RngExt;
use rayon::prelude::*;
use shares::ChordShares;
use std::time::{Duration, Instant};
pub use tracer::Score;
use tracer::{Medium, MeshBoundary, PathSample, Source, Tracer};

/// The optical radius `sigma_t R` from which the weight window uses the importance proxy.
pub const THICK: f64 = 5.0;

/// The largest `K` for which the local chord probabilities are tabulated (their setup costs grow like
/// `K^2`); beyond it chords are evaluated in turn by Russian roulette.
pub const SHARES_MAX_CHORDS: usize = 40;

/// A render that cannot be made as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// The boundary has `eta < 1`, which the beam geometry does not cover.
    #[error(
        "material.eta = {0} is below 1: the renderer needs eta >= 1 (a sphere optically denser than its surroundings, or index-matched)"
    )]
    EtaBelowOne(f64),
    /// A mesh scene with `eta != 1`: refraction and the Fresnel terms at triangles, and an unbiased
    /// light connection through them, are not implemented.
    #[error(
        "material.eta = {0}: the renderer draws a [mesh] scene only index-matched (eta = 1); refraction at the triangles of a mesh is not yet implemented"
    )]
    MeshEta(f64),
    /// A setting is out of its domain.
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// The unscattered light of a directional light with jittered pixels (not implemented).
    #[error("{}", self.message(Front::Cli))]
    UnscatteredJitter,
}

impl Message for RenderError {
    fn message(&self, front: Front) -> String {
        match self {
            RenderError::Setting(e) => e.message(front),
            RenderError::UnscatteredJitter => format!(
                "{} with a directional light and {}: the glint and the beams leaving the sphere are points of the image, whose pixel-area average is not implemented (along centre rays they are 0)",
                Key("unscattered").name(front),
                Key("jitter").name(front)
            ),
            other => other.to_string(),
        }
    }
}

/// How many samples, in how many batches, with which seed and sampling of the pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Samples per pixel in total (a multiple of `batches`).
    pub spp: u64,
    /// Independent batches; the standard error comes from the spread of their means (at least 2).
    pub batches: u64,
    /// The seed of every random stream.
    pub seed: u64,
    /// Average over the pixel square instead of the centre ray.
    pub jitter: bool,
    /// Stop making samples by this much time: every batch then holds the same, smaller number of
    /// samples (at least one; [`Renderer::render`]).
    pub time_limit: Option<Duration>,
    /// Score only light scattered at most this many times (`None`: all orders).
    pub max_order: Option<u32>,
    /// Also compute the unscattered part (glint and straight-through light) as a separate image.
    pub unscattered: bool,
    /// Also estimate the derivatives of the image with respect to `sigma_a` and `sigma_s`, from the same
    /// paths (docs/renderer.md, "Derivatives").
    pub gradients: bool,
    /// Where the scene has a mirror plane ([`Scene::mirror`]), trace only the primary pixel of each
    /// mirror pair (the path model's rule, [`Mirror::is_primary`]) and copy it to its partner: half the
    /// cost for the same per-pixel standard errors. The copies are perfectly correlated, so the image
    /// file says so ([`crate::image::attribute::MIRROR`]) and a fit uses each pair once; for a fit a
    /// mirrored render holds as much information as an unmirrored one of the same cost (half the
    /// independent pixels at half the variance), hence off by default (docs/renderer.md, "Mirror
    /// symmetry").
    pub mirror: bool,
    /// Also estimate, from the same paths, the image of the material with this absorption
    /// coefficient instead (mm^-1, at least the material's): every contribution
    /// `c = C sigma_s^n exp(-sigma_t l)` ([`tracer::Score`]) reweighted by
    /// `exp(-(sigma_a' - sigma_a) l)`, which is unbiased since the paths' density does not depend on
    /// the image's coefficients, and of bounded variance since the weights are at most 1
    /// (docs/renderer.md, "Another absorption from the same paths"). The image holds the scattered
    /// light only (the unscattered part and the derivatives are of the material's own coefficients).
    pub reweight_sigma_a: Option<f64>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            spp: 256,
            batches: 16,
            seed: 1,
            jitter: false,
            time_limit: None,
            max_order: None,
            unscattered: false,
            gradients: false,
            mirror: false,
            reweight_sigma_a: None,
        }
    }
}

impl RenderSettings {
    /// Check every setting.
    pub fn validate(&self) -> Result<(), RenderError> {
        let setting = |key, value: &dyn std::fmt::Display, problem: &str| {
            Err(RenderError::Setting(SettingError::new(
                Key(key),
                value,
                problem,
            )))
        };
        if self.batches < 2 {
            return setting(
                "batches",
                &self.batches,
                "at least 2 batches are needed for a standard error (16 or more recommended)",
            );
        }
        if self.spp == 0 {
            return setting("spp", &0, "at least one sample per pixel is needed");
        }
        if !self.spp.is_multiple_of(self.batches) {
            return setting(
                "spp",
                &self.spp,
                "must be a multiple of the number of batches",
            );
        }
        if let Some(sigma_a) = self.reweight_sigma_a
            && !(sigma_a.is_finite() && sigma_a >= 0.0)
        {
            return setting(
                "reweight_sigma_a",
                &sigma_a,
                "must be a finite absorption coefficient >= 0 (mm^-1)",
            );
        }
        if self.max_order == Some(0) {
            return setting(
                "max_order",
                &0,
                "must be at least 1 (the image holds light scattered at least once)",
            );
        }
        Ok(())
    }

    /// Check the settings against the scene: the unscattered light of a directional light is points of
    /// the image (the glint, the beams leaving the sphere), whose pixel-area average (`jitter`) is not
    /// implemented.
    pub fn check_light(&self, scene: &Scene) -> Result<(), RenderError> {
        if self.unscattered && self.jitter && matches!(scene.light, Light::Directional { .. }) {
            return Err(RenderError::UnscatteredJitter);
        }
        Ok(())
    }
}

/// A rendered image with its standard errors and statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The radiance per pixel (the mask is that of the centre rays that hit the sphere).
    pub radiance: Image,
    /// The standard error of every pixel, from the spread of the batch means.
    pub stderr: Vec<f64>,
    /// The unscattered part and its standard error, if it was asked for.
    pub unscattered: Option<(Image, Vec<f64>)>,
    /// The derivative images `dL/dsigma_a` and `dL/dsigma_s` with their standard errors, if they were
    /// asked for.
    pub gradients: Option<[(Image, Vec<f64>); 2]>,
    /// The scattered radiance at the absorption coefficient [`RenderSettings::reweight_sigma_a`] and its
    /// standard errors, from the same paths, if it was asked for.
    pub reweighted: Option<(Image, Vec<f64>)>,
    /// Per pixel, the largest single sample as a share of the sum of all its samples (a firefly detector;
    /// 0 where the sum is 0).
    pub max_share: Vec<f64>,
    /// The batches (all of them hold `spp / batches` samples).
    pub batches: u64,
    /// The samples per pixel made (fewer than asked if the time limit was reached).
    pub spp: u64,
    /// Whether the time limit stopped the render before `spp` reached the samples asked for.
    pub time_limited: bool,
    /// The camera paths traced (pixels with samples times samples).
    pub paths: u64,
    /// The scattering vertices of all paths.
    pub vertices: u64,
    /// The time spent rendering.
    pub elapsed: Duration,
    /// The mirror symmetry used ([`RenderSettings::mirror`]): every non-primary pixel is a copy of its
    /// partner (values, standard errors and every other per-pixel figure). `None`: every pixel was
    /// traced.
    pub mirror: Option<Mirror>,
}

/// The renderer of one scene and material.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: Scene,
    tracer: Tracer,
    sigma_t: f64,
    sigma_s: f64,
    sigma_a: f64,
}

/// Per pixel and batch: the sum of the samples, the largest sample, the unscattered sum, the sums of
/// the derivatives and the sum of the samples reweighted to another absorption.
#[derive(Debug, Clone, Copy, Default)]
struct PixelBatch {
    sum: f64,
    max: f64,
    unscattered: f64,
    vertices: u64,
    d_sigma: [f64; 2],
    reweighted: f64,
}

/// One (pixel, batch): its stream, continued from round to round, and its running sums.
#[derive(Debug, Clone)]
struct Cell {
    pixel: usize,
    rng: crate::rng::Rng,
    acc: PixelBatch,
}

/// The share of the time limit that one round takes at most (unless one sample per batch takes
/// longer): the render ends within about this share of the limit.
const ROUND_SHARE: f64 = 1.0 / 50.0;

/// The sizes of the rounds of a render (and of a path record, [`crate::path_model::record`]): how many
/// samples each adds to every (pixel, batch).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rounds {
    limit: Option<Duration>,
    per_batch: u64,
    /// When the first round started (its speed is measured from there).
    first: Duration,
}

impl Rounds {
    /// The rounds of `per_batch` samples in every batch, within `limit` of the start.
    pub(crate) fn new(limit: Option<Duration>, per_batch: u64) -> Self {
        Self {
            limit,
            per_batch,
            first: Duration::ZERO,
        }
    }

    /// The size of the next round after `done` samples per batch at `elapsed`, or `None` to stop: all
    /// that is left without a limit; with one, a first round of 1 sample to measure the speed, then
    /// rounds of at most [`ROUND_SHARE`] of the limit, the last one ending at it.
    pub(crate) fn next(&mut self, done: u64, elapsed: Duration) -> Option<u64> {
        let left = self.per_batch - done;
        let limit = match self.limit {
            _ if left == 0 => return None,
            None => return Some(left),
            Some(limit) => limit.as_secs_f64(),
        };
        if done == 0 {
            self.first = elapsed;
            return Some(1);
        }
        // Seconds per sample in every (pixel, batch); the floor only guards a clock that did not move.
        let rate = ((elapsed - self.first).as_secs_f64() / done as f64).max(1e-9);
        let remaining = limit - elapsed.as_secs_f64();
        let budget = remaining.min((ROUND_SHARE * limit).max(rate));
        // To the nearest: the last round ends within half a round of one sample of the limit.
        let m = (budget / rate).round();
        (m >= 1.0).then(|| (m as u64).min(left))
    }
}

/// A sample's value and its derivatives with respect to the coefficients: the sums of `c`, `n c` and
/// `l c` over its contributions, from which `dL/dsigma_a = -sum l c` and
/// `dL/dsigma_s = sum n c / sigma_s - sum l c` (docs/renderer.md, "Derivatives").
#[derive(Debug, Clone, Copy, Default)]
pub struct GradientSample {
    /// `sum c`: the radiance estimate.
    pub value: f64,
    /// `sum n c`.
    pub n_value: f64,
    /// `sum l c` (mm).
    pub l_value: f64,
}

impl GradientSample {
    /// `(dL/dsigma_a, dL/dsigma_s)` of the sample, at the scattering coefficient `sigma_s` it was traced
    /// with.
    pub fn derivatives(&self, sigma_s: f64) -> [f64; 2] {
        [-self.l_value, self.n_value / sigma_s - self.l_value]
    }
}

impl tracer::Score for GradientSample {
    #[inline]
    fn add(&mut self, c: f64, n: u32, l: f64) {
        self.value += c;
        self.n_value += f64::from(n) * c;
        self.l_value += l * c;
    }
}

/// A sample's value and derivatives ([`GradientSample`]) and its value at the absorption coefficient
/// raised by `delta` (mm^-1): the sum of `c exp(-delta l)`.
#[derive(Debug, Clone, Copy, Default)]
struct ReweightedSample {
    gradient: GradientSample,
    delta: f64,
    reweighted: f64,
}

impl tracer::Score for ReweightedSample {
    #[inline]
    fn add(&mut self, c: f64, n: u32, l: f64) {
        self.gradient.add(c, n, l);
        self.reweighted += c * (-self.delta * l).exp();
    }
}

/// The light and the variance reduction tables of a sphere scene: the source (the refracted beam of a
/// directional light, or the environment), the weight window's importance proxy and the local chord
/// probabilities, each where it pays.
fn sphere_tables(
    scene: &Scene,
    medium: &Medium,
) -> (Source, Option<Importance>, Option<ChordShares>) {
    let (c, r, eta, sigma_t) = (medium.center, medium.radius, medium.eta, medium.sigma_t);
    // The weight window's importance proxy pays off where the beam is absorbed in a thin layer
    // under the lit surface and the image spans orders of magnitude; in thinner spheres the fluence
    // varies little and plain Russian roulette is as good.
    let importance = match (scene.light, sigma_t * r >= THICK) {
        (Light::Directional { direction, .. }, true) => Some(Importance::new(
            c,
            r,
            direction,
            medium.sigma_tr,
            medium.transport_mean_free_path,
            eta,
        )),
        _ => None,
    };
    match scene.light {
        Light::Directional {
            direction,
            irradiance,
        } => {
            let beam = Beam::new(c, r, direction, irradiance, eta, sigma_t);
            // Local chord probabilities where several chords are kept and not attenuated away.
            let k = beam.truncation().k;
            let shares = ((1..=SHARES_MAX_CHORDS).contains(&k) && sigma_t * r < THICK)
                .then(|| ChordShares::new(&beam, c, r, direction));
            (Source::Beam(Box::new(beam)), importance, shares)
        }
        Light::Constant { radiance } => (Source::Environment(radiance), importance, None),
    }
}

/// Running mean and sum of squared deviations of batch means (Welford).
#[derive(Debug, Clone, Copy, Default)]
struct Welford {
    mean: f64,
    m2: f64,
}

impl Welford {
    fn push(&mut self, n: f64, x: f64) {
        let delta = x - self.mean;
        self.mean += delta / n;
        self.m2 += delta * (x - self.mean);
    }

    /// The standard error of the mean of `n` values.
    fn stderr(&self, n: f64) -> f64 {
        // m2 is a sum of squares; the clamp only guards rounding.
        (self.m2.max(0.0) / (n * (n - 1.0))).sqrt()
    }
}

impl Renderer {
    /// The renderer of `scene` with the coefficients of `material` (its `eta` and `g` are the scene's).
    ///
    /// A mesh scene is rendered index-matched only (`eta = 1`, else [`RenderError::MeshEta`]): the
    /// light reaches an interior point along a straight shadow ray ([`Source::Parallel`]), and the
    /// sphere's tables (the weight window's importance proxy, the chord probabilities) are not used.
    pub fn new(scene: &Scene, material: &Material) -> Result<Self, RenderError> {
        let eta = scene.eta;
        if eta < 1.0 {
            return Err(RenderError::EtaBelowOne(eta));
        }
        let sigma_t = material.sigma_a + material.sigma_s;
        let sigma_t_reduced = material.sigma_a + material.sigma_s * (1.0 - scene.g);
        let (center, radius) = (scene.body.origin(), scene.body.bounding_radius());
        let medium = Medium {
            center,
            radius,
            eta,
            sigma_t,
            albedo: material.sigma_s / sigma_t,
            phase: Phase::new(scene.g),
            sigma_tr: (3.0 * material.sigma_a * sigma_t_reduced).sqrt(),
            transport_mean_free_path: 1.0 / sigma_t_reduced,
        };
        let (source, importance, shares, mesh) = match &scene.body {
            Body::Sphere(_) => {
                let (source, importance, shares) = sphere_tables(scene, &medium);
                (source, importance, shares, None)
            }
            Body::Mesh(m) => {
                if eta != 1.0 {
                    return Err(RenderError::MeshEta(eta));
                }
                let source = match scene.light {
                    Light::Directional {
                        direction,
                        irradiance,
                    } => Source::Parallel {
                        direction,
                        irradiance,
                    },
                    Light::Constant { radiance } => Source::Environment(radiance),
                };
                // The importance proxy is the diffusion fluence under a sphere's lit hemisphere, on
                // its meridional half-plane, and the chord probabilities are of the sphere's beam:
                // neither describes a mesh, so a mesh's paths go by plain Russian roulette (every
                // variance reduction is exact in expectation, so the image does not change).
                let boundary = MeshBoundary::new(std::sync::Arc::clone(&m.mesh));
                (source, None, None, Some(boundary))
            }
        };
        Ok(Self {
            scene: scene.clone(),
            tracer: Tracer {
                medium,
                source,
                max_order: u32::MAX,
                importance,
                shares,
                force_below: tracer::FORCE_BELOW,
                connect_threshold: tracer::CONNECT_THRESHOLD,
                // Off: measured at R = 1 mm (docs/benchmarks.md, "Mirror symmetry and beam points"), it
                // lowers the median pixel's variance 6-7% at 6-16% more time per sample, and the
                // worst pixels are single scattering, which it cannot reach.
                beam_points: false,
                mesh,
            },
            sigma_t,
            sigma_s: material.sigma_s,
            sigma_a: material.sigma_a,
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The path tracer.
    pub fn tracer(&self) -> &Tracer {
        &self.tracer
    }

    /// The path tracer, to change its variance-reduction settings (for tests and studies: every setting
    /// gives the same expected image).
    pub fn tracer_mut(&mut self) -> &mut Tracer {
        &mut self.tracer
    }

    /// The truncation of the beam (`None` for a constant environment).
    pub fn truncation(&self) -> Option<Truncation> {
        match &self.tracer.source {
            Source::Beam(beam) => Some(beam.truncation()),
            Source::Environment(_) | Source::Parallel { .. } => None,
        }
    }

    /// One sample of pixel `(row, column)`: the scattered radiance along a ray through one of the
    /// pixel's points (its centre; one of its `bin x bin` frame pixels' centres, uniformly; or with
    /// `jitter` or a scene of pixels that average their area, a uniform point of its square), and the
    /// unscattered radiance (glint plus straight-through light) along the same ray.
    pub fn sample_pixel(
        &self,
        row: usize,
        column: usize,
        jitter: bool,
        rng: &mut crate::rng::Rng,
    ) -> (PathSample, f64) {
        let mut sample = PathSample::default();
        let (vertices, unscattered) = self.trace_pixel(row, column, jitter, rng, &mut sample);
        sample.vertices = vertices;
        (sample, unscattered)
    }

    /// The camera path of [`Renderer::sample_pixel`], with every contribution handed to `score` with its
    /// number of scattering events and its length in the medium ([`tracer::Score`]). Returns the number
    /// of scattering vertices and the unscattered radiance along the ray.
    pub fn trace_pixel<S: tracer::Score>(
        &self,
        row: usize,
        column: usize,
        jitter: bool,
        rng: &mut crate::rng::Rng,
        score: &mut S,
    ) -> (u32, f64) {
        let camera = &self.scene.camera;
        let (dx, dy) = if jitter || camera.pixel == PixelSampling::Area {
            (rng.random::<f64>(), rng.random::<f64>())
        } else if camera.bin > 1 {
            // A pixel of `bin x bin` centre rays: one of them, uniformly.
            let b = camera.bin as u64;
            let point =
                |rng: &mut crate::rng::Rng| (rng.random_range(0..b) as f64 + 0.5) / b as f64;
            (point(rng), point(rng))
        } else {
            (0.5, 0.5)
        };
        match self.scene.view(row, column, dx, dy) {
            None => (0, 0.0),
            Some(v) => {
                let unscattered = match &self.tracer.mesh {
                    None => self.unscattered(v.no.dot(v.wo)),
                    Some(mesh) => self.unscattered_mesh(mesh, v.xo, v.wo),
                };
                (self.tracer.trace(v.xo, v.no, v.wo, rng, score), unscattered)
            }
        }
    }

    /// The scattering coefficient the paths are traced with.
    pub fn sigma_s(&self) -> f64 {
        self.sigma_s
    }

    /// The extinction coefficient the paths are traced with.
    pub fn sigma_t(&self) -> f64 {
        self.sigma_t
    }

    /// The unscattered radiance along a camera ray that meets the sphere at the cosine `cos_o` with the
    /// normal: for a constant environment of radiance `L`, the glint `F L` plus the straight-through light
    /// `(1 - F)^2 exp(-sigma_t l) / (1 - F exp(-sigma_t l)) L` (`l = 2 R cos(theta_t)`; all its internal
    /// reflections summed; `eta^2` cancels between entry and exit). For a directional light the glint and
    /// the beam leaving the sphere are delta functions, 0 along every ray but a set of measure zero.
    pub fn unscattered(&self, cos_o: f64) -> f64 {
        let Source::Environment(radiance) = self.tracer.source else {
            return 0.0;
        };
        let eta = self.scene.eta;
        let f = fresnel::reflectance_external(eta, cos_o);
        // 1 - sin^2/eta^2 >= 1 - 1/eta^2 >= 0 for eta >= 1; the clamp only guards rounding.
        let cos_t = (1.0 - (1.0 - cos_o * cos_o) / (eta * eta)).max(0.0).sqrt();
        let a = (-self.sigma_t * 2.0 * self.tracer.medium.radius * cos_t).exp();
        (f + (1.0 - f) * (1.0 - f) * a / (1.0 - f * a)) * radiance
    }

    /// The unscattered radiance along a camera ray that enters an index-matched mesh at `xo` from the
    /// direction `wo` (toward the camera): for a constant environment of radiance `L`,
    /// `exp(-sigma_t l) L` with `l` the ray's length inside the mesh (all its pieces); 0 for a
    /// directional light, as for the sphere.
    fn unscattered_mesh(&self, mesh: &MeshBoundary, xo: DVec3, wo: DVec3) -> f64 {
        let Source::Environment(radiance) = self.tracer.source else {
            return 0.0;
        };
        (-self.sigma_t * mesh.inside_length(xo, -wo)).exp() * radiance
    }

    /// Whether pixel `(row, column)` can receive samples that hit the sphere.
    fn pixel_needs_samples(&self, row: usize, column: usize, jitter: bool) -> bool {
        if !jitter && self.scene.point_scene().is_none() {
            return self.scene.pixel_view(row, column).is_some();
        }
        match self.scene.camera.projection {
            Projection::Orthographic { extent } => {
                // The pixel square (in the image plane through the centre) meets the sphere's disk: its
                // point nearest to the centre (the centre's coordinates clamped into the square's
                // ranges) is inside the disk.
                let camera = &self.scene.camera;
                let (x0, y0) = camera.image_plane(row, column, 0.0, 1.0);
                let (x1, y1) = camera.image_plane(row, column, 1.0, 0.0);
                let (cx, cy) = camera.center_plane();
                // A mesh lies within its bounding radius: its pixels are a subset of that disk's.
                let r = self.scene.body.bounding_radius() / extent;
                let nx = cx.clamp(x0, x1) - cx;
                let ny = cy.clamp(y0, y1) - cy;
                nx * nx + ny * ny < r * r
            }
            // Rays diverge: trace every pixel (a miss costs one intersection).
            Projection::Pinhole { .. } => true,
        }
    }

    /// Render the image with `settings`, with a progress bar on stderr unless `quiet`.
    ///
    /// The samples are made in rounds: a round adds the same number of samples to every batch of every
    /// pixel, each (pixel, batch) continuing its own stream. Without a time limit there is one round of
    /// `spp / batches` samples. With one, the rounds are sized from the measured speed so that each takes
    /// a small share of the limit and the last one ends at it; the render stops at a round boundary with
    /// every batch holding the same number of samples. Since a (pixel, batch) sums its samples in stream
    /// order whatever the rounds, a limited render is bit-identical to an unlimited one with the
    /// `spp` it reports.
    pub fn render(&self, settings: &RenderSettings, quiet: bool) -> Result<Rendered, RenderError> {
        settings.validate()?;
        self.check_reweight(settings)?;
        let start = Instant::now();
        let mirror = self.scene.mirror().filter(|_| settings.mirror);
        let work = self.work(settings);
        let progress = Progress::new(work.len() as u64 * settings.spp, "render", quiet);
        let mut renderer = self.clone();
        renderer.tracer.max_order = settings.max_order.unwrap_or(u32::MAX);
        // 1. One stream and one running sum per (pixel, batch), pixel-major.
        let mut cells: Vec<Cell> = work
            .iter()
            .flat_map(|&p| {
                (0..settings.batches).map(move |batch| Cell {
                    pixel: p,
                    rng: stream2(settings.seed, p as u64, batch),
                    acc: PixelBatch::default(),
                })
            })
            .collect();
        // 2. Rounds until every batch is full or the next round would end past the time limit.
        let per_batch = settings.spp / settings.batches;
        let mut done = 0u64;
        let mut round = Rounds::new(settings.time_limit, per_batch);
        while let Some(m) = round.next(done, start.elapsed()) {
            cells
                .par_iter_mut()
                .with_min_len(4)
                .for_each(|cell| renderer.advance(cell, m, settings, &progress));
            done += m;
        }
        if done < per_batch {
            progress.println(&format!(
                "time limit reached: stopping after {done} of {per_batch} samples in each of {} batches",
                settings.batches
            ));
        }
        progress.finish();
        let mut rendered = self.fold(&work, &cells, settings, done, start);
        if let Some(m) = mirror {
            rendered.copy_mirror(m);
        }
        Ok(rendered)
    }

    /// The pixels that are traced, in order: those that can receive samples that hit the sphere, and of
    /// a mirrored render only the primary ones (with the same streams as an unmirrored render: its
    /// primary half is bit-identical to this one's).
    fn work(&self, settings: &RenderSettings) -> Vec<usize> {
        let camera = &self.scene.camera;
        let (width, height) = (camera.width, camera.height);
        let mirror = self.scene.mirror().filter(|_| settings.mirror);
        (0..width * height)
            .filter(|&p| {
                let (row, column) = (p / width, p % width);
                mirror.is_none_or(|m: Mirror| m.is_primary(row, column, width, height))
                    && self.pixel_needs_samples(row, column, settings.jitter)
            })
            .collect()
    }

    /// A reweighted absorption below the material's would weigh a path by `exp(+delta l)`, without bound
    /// for the long paths of a thick sphere: its variance may be infinite.
    fn check_reweight(&self, settings: &RenderSettings) -> Result<(), RenderError> {
        match settings.reweight_sigma_a {
            Some(sigma_a) if sigma_a < self.sigma_a => {
                Err(RenderError::Setting(SettingError::new(
                    Key("reweight_sigma_a"),
                    sigma_a,
                    format!(
                        "must be at least the material's sigma_a = {} (a lower absorption weighs long paths without bound)",
                        self.sigma_a
                    ),
                )))
            }
            _ => Ok(()),
        }
    }

    /// Add `m` samples to the batch of `cell`, continuing its stream.
    fn advance(&self, cell: &mut Cell, m: u64, settings: &RenderSettings, progress: &Progress) {
        let width = self.scene.camera.width;
        let (row, column) = (cell.pixel / width, cell.pixel % width);
        let acc = &mut cell.acc;
        let delta = settings.reweight_sigma_a.map(|a| a - self.sigma_a);
        for _ in 0..m {
            let mut sample = GradientSample::default();
            let mut reweighted = 0.0;
            let (jitter, rng) = (settings.jitter, &mut cell.rng);
            // The cheapest sink that keeps what is asked for: an `exp` per contribution only where
            // another absorption is, `n` and `l` only where derivatives or the reweighting need them.
            let (vertices, direct) = match delta {
                Some(delta) => {
                    let mut full = ReweightedSample {
                        delta,
                        ..ReweightedSample::default()
                    };
                    let out = self.trace_pixel(row, column, jitter, rng, &mut full);
                    (sample, reweighted) = (full.gradient, full.reweighted);
                    out
                }
                None if settings.gradients => {
                    self.trace_pixel(row, column, jitter, rng, &mut sample)
                }
                None => {
                    let mut value = PathSample::default();
                    let out = self.trace_pixel(row, column, jitter, rng, &mut value);
                    sample.value = value.value;
                    out
                }
            };
            let d = sample.derivatives(self.sigma_s);
            acc.reweighted += reweighted;
            acc.sum += sample.value;
            acc.max = acc.max.max(sample.value);
            acc.unscattered += direct;
            acc.vertices += u64::from(vertices);
            acc.d_sigma[0] += d[0];
            acc.d_sigma[1] += d[1];
        }
        progress.inc(m);
    }

    /// Fold the batch means of every pixel (`done` samples per batch) into the image and its standard
    /// errors, in pixel order and batch order.
    fn fold(
        &self,
        work: &[usize],
        cells: &[Cell],
        settings: &RenderSettings,
        done: u64,
        start: Instant,
    ) -> Rendered {
        let camera = &self.scene.camera;
        let (width, height) = (camera.width, camera.height);
        let n = width * height;
        let mut scattered = vec![Welford::default(); n];
        let mut unscattered = vec![Welford::default(); n];
        let mut derivatives = [vec![Welford::default(); n], vec![Welford::default(); n]];
        let mut reweighted = vec![Welford::default(); n];
        let mut sums = vec![0.0; n];
        let mut maxima = vec![0.0f64; n];
        let mut vertices = 0u64;
        let batches = settings.batches as usize;
        for (&p, pixel) in work.iter().zip(cells.chunks(batches)) {
            for (b, cell) in pixel.iter().enumerate() {
                let (count, r) = ((b + 1) as f64, &cell.acc);
                scattered[p].push(count, r.sum / done as f64);
                unscattered[p].push(count, r.unscattered / done as f64);
                for (d, sum) in derivatives.iter_mut().zip(r.d_sigma) {
                    d[p].push(count, sum / done as f64);
                }
                reweighted[p].push(count, r.reweighted / done as f64);
                sums[p] += r.sum;
                maxima[p] = maxima[p].max(r.max);
                vertices += r.vertices;
            }
        }
        let count = settings.batches as f64;
        let mask = self.scene.object_mask();
        let image = |stats: &[Welford]| {
            let mut img = Image::zeros(width, height, mask.clone());
            for &p in work {
                img.values[p] = stats[p].mean;
            }
            let se = stats.iter().map(|s| s.stderr(count)).collect::<Vec<f64>>();
            (img, se)
        };
        let (radiance, stderr) = image(&scattered);
        let max_share = (0..n)
            .map(|p| {
                if sums[p] > 0.0 {
                    maxima[p] / sums[p]
                } else {
                    0.0
                }
            })
            .collect();
        Rendered {
            radiance,
            stderr,
            unscattered: settings.unscattered.then(|| image(&unscattered)),
            gradients: settings
                .gradients
                .then(|| [image(&derivatives[0]), image(&derivatives[1])]),
            reweighted: settings.reweight_sigma_a.map(|_| image(&reweighted)),
            max_share,
            batches: settings.batches,
            spp: settings.batches * done,
            time_limited: done < settings.spp / settings.batches,
            paths: work.len() as u64 * settings.batches * done,
            vertices,
            elapsed: start.elapsed(),
            mirror: None,
        }
    }
}

impl Rendered {
    /// Copy every primary pixel of `mirror` to its partner, in every per-pixel figure, and record the
    /// mirror.
    fn copy_mirror(&mut self, mirror: Mirror) {
        let (width, height) = (self.radiance.width, self.radiance.height);
        let copy = |values: &mut [f64]| {
            for p in 0..width * height {
                let (row, column) = (p / width, p % width);
                if !mirror.is_primary(row, column, width, height) {
                    let (r, c) = mirror.partner(row, column, width, height);
                    values[p] = values[r * width + c];
                }
            }
        };
        copy(&mut self.radiance.values);
        copy(&mut self.stderr);
        copy(&mut self.max_share);
        for (image, se) in self
            .unscattered
            .iter_mut()
            .chain(self.gradients.iter_mut().flatten())
            .chain(self.reweighted.iter_mut())
        {
            copy(&mut image.values);
            copy(se);
        }
        self.mirror = Some(mirror);
    }
}

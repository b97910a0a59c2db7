//! The forward model: the predicted image of the sphere (the paper's Eq. 5) and its exact derivatives.
//!
//! ```text
//! L(x_o, w_o) = T21(n_o . w_o) E  integral over the lit cap {n_i . w_L > 0} of
//!               T12(n_i . w_L) S_d(x_i, w_L; x_o) (n_i . w_L) dA(x_i)
//! ```
//!
//! for every pixel whose centre ray hits the sphere, with any [`BssrdfModel`], over any [`Scalar`]:
//! `f64` gives the image, a dual number its derivatives (for example [`ImageIntegral::image_and_jacobian`]
//! with respect to `sigma_a` and `sigma_s`).
//!
//! A [`ImageIntegral`] is built once per scene and integrator: the sample set of every pixel (points of
//! incidence and their weights, which depend on the geometry and a fixed reference material only) is
//! generated then, kept in memory when it fits the budget, and every evaluation is then just the sums of
//! the BSSRDF over it. What the scene does not need is skipped: background pixels have no samples, only
//! the lit cap is sampled, the coefficients are derived once per evaluation, and where the scene has a
//! mirror plane only half of the pixels are computed.

mod bssrdf_image;
mod error_control;
mod integrators;
mod kernels;
mod lane_kernels;
mod mesh_integral;

pub use crate::lanes::{Isa, Kernel};
pub use bssrdf_image::{BSSRDF_TRUST, BssrdfImage};
pub use error_control::{DEFAULT_TOLERANCE, ErrorEstimate, relative_errors};
pub use integrators::{
    Azimuth, GaussRules, IntegratorKind, PixelGeometry, RadialMap, Sample, SamplingContext,
};
pub use lane_kernels::ImageKernels;
pub use mesh_integral::{DEFAULT_MESH_RATIO, MeshIntegral, MeshQuadrature, MeshSample};

use crate::image::Image;
use crate::lanes::{self, Lanes, Widen};
use crate::material::{Coefficients, Material};
use crate::models::{BssrdfKind, BssrdfModel, Query};
use crate::progress::Progress;
use crate::scalar::{Grad2, Scalar, Vector, grad2_from_parts, grad2_parts};
use crate::scene::{Mirror, Scene, SceneError};
use crate::setting::{ConflictError, Front, Key, Message, SettingError};
use kernels::{
    BuildGeometry, ChunkedGeometry, GeometryCache, KeptSum, SampleSum, SampleTerms, query,
};
use rayon::prelude::*;
use std::any::Any;
use std::sync::Arc;

/// A forward model that cannot be built for a scene or a setting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ForwardError {
    /// The light is not directional.
    #[error(
        "the forward model needs a directional light: the BSSRDF models do not cover a `{0}` light (render it with `sssfit render` instead)"
    )]
    UnsupportedLight(&'static str),
    /// An integrator setting is out of range.
    #[error("invalid integrator setting: {0}")]
    Setting(SettingError),
    /// Two integrator settings that exclude each other.
    #[error("invalid integrator setting: {0}")]
    Conflict(ConflictError),
    /// A scene whose pixels are the means of several points (binned, or of area): the image integral
    /// is of one ray per pixel; [`BssrdfImage`] (the fits' and the sensitivity's model) averages it
    /// over the points.
    #[error(
        "the image integral is of one ray per pixel, and this scene's pixels are means of {0} x {0} points (`bin`, `pixel = \"area\"`): fit it, or predict its frame without them"
    )]
    PointPixels(usize),
    /// The scene is not one the image integral covers (a mesh: [`SceneError::NeedsSphere`]).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A mesh that no pixel's centre ray hits ([`MeshIntegral`]).
    #[error(
        "no pixel of the camera sees the mesh: check the camera's direction and extent (or distance) against the mesh's coordinates"
    )]
    MeshNotSeen,
}

/// What the image integral is called in the error of a mesh scene ([`SceneError::NeedsSphere`]).
pub const SPHERE_ONLY: &str = "the dipole models' image integral (directional, dipole)";

impl Message for ForwardError {
    fn message(&self, front: Front) -> String {
        match self {
            ForwardError::Setting(e) => format!("invalid integrator setting: {}", e.message(front)),
            ForwardError::Conflict(e) => {
                format!("invalid integrator setting: {}", e.message(front))
            }
            other => other.to_string(),
        }
    }
}

/// The settings of the image integral.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegratorConfig {
    /// The integrator.
    pub kind: IntegratorKind,
    /// Points of incidence per pixel (approximate for the quadrature, whose pieces are rounded): the
    /// fixed rule of every pixel when `tolerance` is `None` (and always for mc and qmc).
    pub samples: usize,
    /// The quadrature's error control: the relative tolerance per pixel on the value and on both
    /// gradients (a gradient relative to `max(|dL/dsigma|, 1e-3 L / sigma)`). Every pixel gets the
    /// smallest rule of the sequence 64, 128, 256, ... points whose difference from the rule of half as
    /// many points is within it, for the reference material (docs/forward-model.md, "Error control").
    /// `None`: the fixed rule of `samples` points. Ignored by mc and qmc.
    pub tolerance: Option<f64>,
    /// The tolerance of a gradient relative to that of the value (default 10: the issue's goal of 1e-3
    /// on the value and 1e-2 on the gradients at the default; a fit's gradient steers the solver but
    /// does not enter its estimate, whose accuracy is the value's).
    pub gradient_factor: f64,
    /// The most points per pixel the error control may use (default 16384); a pixel that needs more
    /// keeps the largest rule, and its estimate says by how much it misses the tolerance.
    pub max_samples: usize,
    /// Seed of the random streams (mc and qmc).
    pub seed: u64,
    /// Independent batches per pixel for the standard error of qmc (mc uses every sample).
    pub qmc_batches: usize,
    /// Integrate only the lit cap (default `true`; `false` integrates the whole sphere with the unlit
    /// part zero, which is slower and gives the same value).
    pub lit_cap_only: bool,
    /// Compute only half of the pixels where the scene has a mirror plane (default `true`).
    pub use_mirror: bool,
    /// Keep the sample set in memory when it needs at most this many bytes (default 1 GiB); otherwise
    /// it is regenerated, identically, at every evaluation. The same budget applies, separately, to the
    /// geometry the lane kernels keep per model (about 88 bytes per sample for the directional dipole,
    /// 16 for the classic one); over it, the geometry is computed at every evaluation.
    pub cache_bytes: usize,
    /// How the sums are evaluated (default: in lanes on the best instruction set of this CPU,
    /// [`Kernel::best`]). `f64` and [`Grad2`] evaluations take the lane path; other scalar types
    /// (other dual numbers) always take the scalar one.
    pub kernel: Kernel,
}

impl Default for IntegratorConfig {
    /// The default integrator, chosen from the run-time-against-error benchmark (docs/benchmarks.md).
    fn default() -> Self {
        Self {
            kind: IntegratorKind::Quadrature,
            // The points of a fixed rule (`IntegratorConfig::of`, `--samples`), and of mc and qmc.
            samples: 256,
            // The error control at 1e-3: every pixel's rule meets it (value; gradients 1e-2) however
            // dark the pixel, where a fixed rule is blind (docs/forward-model.md, "Error control"); a
            // prediction costs 0.9 to 1.4 times the old default of 256 points on the paper's material
            // (docs/benchmarks.md).
            tolerance: Some(error_control::DEFAULT_TOLERANCE),
            max_samples: 1 << 14,
            gradient_factor: 10.0,
            seed: 1,
            qmc_batches: 8,
            lit_cap_only: true,
            use_mirror: true,
            cache_bytes: 1 << 30,
            kernel: Kernel::best(),
        }
    }
}

impl IntegratorConfig {
    /// The default settings for an integrator with the fixed rule of `samples` points per pixel (no
    /// error control).
    pub fn of(kind: IntegratorKind, samples: usize) -> Self {
        Self {
            kind,
            samples,
            tolerance: None,
            ..Self::default()
        }
    }

    /// The quadrature with error control at the relative tolerance `tolerance`.
    pub fn with_tolerance(tolerance: f64) -> Self {
        Self {
            tolerance: Some(tolerance),
            ..Self::default()
        }
    }

    /// The settings of a choice as the command line and Python take it, checked: the fixed rule of
    /// `samples` points where given (mc and qmc always take a count: `samples`, or their default,
    /// [`IntegratorKind::default_samples`]), the error control at `tolerance` where given (the
    /// quadrature only), and otherwise the quadrature's default, the error control at
    /// [`DEFAULT_TOLERANCE`]; `seed` seeds mc's and qmc's streams. `samples` and `tolerance` exclude
    /// each other.
    pub fn chosen(
        kind: IntegratorKind,
        samples: Option<usize>,
        tolerance: Option<f64>,
        seed: u64,
    ) -> Result<Self, ForwardError> {
        if let (Some(n), Some(t)) = (samples, tolerance) {
            return Err(ForwardError::Conflict(ConflictError {
                first: (Key("samples"), n.to_string()),
                second: (Key("tolerance"), t.to_string()),
                why: "samples is a fixed rule, tolerance the quadrature's error control".into(),
            }));
        }
        if let Some(t) = tolerance
            && kind != IntegratorKind::Quadrature
        {
            return Err(ForwardError::Setting(SettingError::new(
                Key("tolerance"),
                t,
                format!(
                    "applies to the quadrature only; {kind} takes a count of samples (its standard errors are its error estimate)"
                ),
            )));
        }
        let tolerance = match (kind, samples) {
            (IntegratorKind::Quadrature, None) => tolerance.or(Some(DEFAULT_TOLERANCE)),
            (IntegratorKind::Quadrature, Some(_)) => tolerance,
            _ => None,
        };
        let config = Self {
            kind,
            samples: samples.unwrap_or(kind.default_samples()),
            tolerance,
            seed,
            ..Self::default()
        };
        config.validate()?;
        Ok(config)
    }

    /// The tolerance of the error control, where it applies (the quadrature with a tolerance).
    pub fn adaptive_tolerance(&self) -> Option<f64> {
        self.tolerance
            .filter(|_| self.kind == IntegratorKind::Quadrature)
    }

    /// A one-line description: `quadrature, tolerance 1e-3` or `quadrature, 256 samples/pixel`.
    pub fn describe(&self) -> String {
        match self.adaptive_tolerance() {
            Some(t) => format!("{}, tolerance {t:e}", self.kind),
            None => format!("{}, {} samples/pixel", self.kind, self.samples),
        }
    }

    /// Check every setting (as building a [`ImageIntegral`] does), with a message naming the bad one.
    pub fn validate(&self) -> Result<(), ForwardError> {
        let minimum = match self.kind {
            IntegratorKind::Mc => 2,
            IntegratorKind::Qmc => 2 * self.qmc_batches.max(1),
            IntegratorKind::Quadrature => 8,
        };
        let setting = |key, value: &dyn std::fmt::Display, problem: String| {
            Err(ForwardError::Setting(SettingError::new(
                Key(key),
                value,
                problem,
            )))
        };
        if self.samples < minimum || self.samples > 1 << 24 {
            return setting(
                "samples",
                &self.samples,
                format!(
                    "{} needs between {minimum} and {} samples per pixel",
                    self.kind,
                    1 << 24
                ),
            );
        }
        if let Some(t) = self.adaptive_tolerance() {
            // Below 1e-9 the rules' own rounding (about 1e-13 relative per sample, summed over up to
            // 1e4 samples) and the differences of two rules are no longer meaningful.
            if !(t.is_finite() && (1e-9..=0.5).contains(&t)) {
                return setting("tolerance", &t, "must be between 1e-9 and 0.5".into());
            }
            if !(self.gradient_factor.is_finite() && self.gradient_factor >= 1.0) {
                return setting(
                    "gradient_factor",
                    &self.gradient_factor,
                    "the gradients' tolerance factor must be at least 1".into(),
                );
            }
            if self.max_samples < 2 * error_control::FIRST_LEVEL || self.max_samples > 1 << 20 {
                return setting(
                    "max_samples",
                    &self.max_samples,
                    format!(
                        "the error control needs between {} and {} points per pixel at most",
                        2 * error_control::FIRST_LEVEL,
                        1 << 20
                    ),
                );
            }
        }
        if self.kind == IntegratorKind::Qmc && self.qmc_batches < 2 {
            return setting(
                "qmc_batches",
                &self.qmc_batches,
                "qmc needs at least 2 batches for its standard error".into(),
            );
        }
        if !self.kernel.available() {
            return setting(
                "kernel",
                &self.kernel,
                format!(
                    "needs an instruction set this CPU does not have (available: {})",
                    Kernel::available_names()
                ),
            );
        }
        Ok(())
    }

    /// The split of the quadrature's samples into azimuths and radial nodes, `n_phi * n_theta` about
    /// `samples`, for a sphere of optical radius `sigma_t' R` (of the reference material).
    ///
    /// Optically small spheres need more azimuths: the front-lit/back-lit switch of the directional
    /// dipole, a jump of `d_r^2` by `(1/(3 sigma_t))^2`, crosses the cap near the point of emergence and
    /// makes the azimuthal integrand rough, while the radial integrals converge fast. Optically large
    /// ones need more radial nodes for the profile's long tail. Measured (docs/benchmarks.md): the ratio
    /// `n_theta / n_phi = clamp(sigma_t' R, 1, 2)` halves to quarters the worst error of either fixed
    /// ratio over radii 1 to 100 mm.
    fn quadrature_split(&self, optical_radius: f64) -> (usize, usize) {
        quadrature_split(self.samples, optical_radius)
    }
}

/// [`IntegratorConfig::quadrature_split`] of `samples` points.
fn quadrature_split(samples: usize, optical_radius: f64) -> (usize, usize) {
    let ratio = optical_radius.clamp(1.0, 2.0);
    let n_phi = ((samples as f64 / ratio).sqrt().round() as usize).max(2);
    (n_phi, (samples / n_phi).max(4))
}

/// A predicted image and, where asked, its derivative images and standard errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The radiance image.
    pub value: Image,
    /// `dL/dsigma_a` and `dL/dsigma_s`, if derivatives were computed.
    pub jacobian: Option<[Image; 2]>,
    /// The standard error of each pixel of a Monte Carlo estimate (None for the quadrature).
    pub stderr: Option<Image>,
    /// The quadrature's estimate of its relative error per pixel, where asked
    /// ([`ImageIntegral::predict_with_error`]).
    pub error: Option<ErrorEstimate>,
}

/// The forward model of one scene with one integrator and its fixed sample set.
#[derive(Clone)]
pub struct ImageIntegral {
    scene: Scene,
    config: IntegratorConfig,
    context: SamplingContext,
    mask: Vec<bool>,
    /// The computed pixels (one half of the sphere pixels when the mirror is used).
    pixels: Vec<PixelGeometry>,
    /// For every pixel of the image, the index into `pixels` of the pixel whose value it takes.
    source: Vec<Option<usize>>,
    rules: GaussRules,
    /// The sample sets of `pixels`, when they fit the memory budget, one per pixel (as they are built,
    /// in parallel: not copied into one array, which on a 2-core machine was a serial copy of 44 MB
    /// and its page faults at every re-centring of a fit).
    cache: Option<Vec<Vec<Sample>>>,
    /// Where the evaluations report their progress (hidden by default).
    progress: Progress,
    /// `sigma_t' R` of the reference material.
    optical_radius: f64,
    /// The geometry of the sample sets in lanes, per model type, built on first use.
    geometry: GeometryCache,
    /// The reference material the sample set was built for.
    reference: Material,
    /// The quadrature's azimuths of every computed pixel, with the switch points of their lit intervals
    /// (kept with the sample sets, for [`ImageIntegral::recentred`]).
    azimuths: Option<Arc<Vec<Vec<Azimuth>>>>,
    /// The error control's choices, when the quadrature has a tolerance.
    levels: Option<Arc<error_control::Levels>>,
}

impl std::fmt::Debug for ImageIntegral {
    /// A summary: the scene, the settings and the size of the sample set (not the samples).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageIntegral")
            .field("scene", &self.scene)
            .field("config", &self.config)
            .field("map", &self.context.map)
            .field("computed_pixels", &self.pixels.len())
            .field(
                "cached_samples",
                &self
                    .cache
                    .as_ref()
                    .map(|sets| sets.iter().map(Vec::len).sum::<usize>()),
            )
            .finish_non_exhaustive()
    }
}

/// What [`ImageIntegral::build_for`] refuses: invalid settings, no model, and a scene whose pixels are
/// the means of several points (one ray per pixel is what the integral is of).
fn check_build(
    scene: &Scene,
    config: &IntegratorConfig,
    models: &[BssrdfKind],
) -> Result<(), ForwardError> {
    config.validate()?;
    scene.sphere(SPHERE_ONLY)?;
    if scene.point_scene().is_some() {
        return Err(ForwardError::PointPixels(scene.points_per_side()));
    }
    if models.is_empty() {
        return Err(ForwardError::Setting(SettingError::new(
            Key("models"),
            "none",
            "the error control needs at least one model",
        )));
    }
    Ok(())
}

impl ImageIntegral {
    /// Build the forward model of `scene`: the pixel geometry and the sample sets, whose radial map
    /// follows the profile of `reference` (usually the material to be evaluated, or the starting point
    /// of a fit). The sample set does not change afterwards.
    pub fn new(
        scene: &Scene,
        config: IntegratorConfig,
        reference: &Material,
    ) -> Result<Self, ForwardError> {
        Self::build(scene, config, reference, Progress::hidden())
    }

    /// As [`ImageIntegral::new`], reporting the generation of the sample sets, and later every
    /// evaluation, pixel by pixel to `progress`.
    pub fn build(
        scene: &Scene,
        config: IntegratorConfig,
        reference: &Material,
        progress: Progress,
    ) -> Result<Self, ForwardError> {
        Self::build_for(scene, config, reference, progress, &BssrdfKind::ALL)
    }

    /// As [`ImageIntegral::build`], with the error control (if the quadrature has a tolerance) for the
    /// models `models` only (for example the one a fit uses: the other's rules may need more points).
    /// Without error control the models do not matter.
    pub fn build_for(
        scene: &Scene,
        config: IntegratorConfig,
        reference: &Material,
        progress: Progress,
        models: &[BssrdfKind],
    ) -> Result<Self, ForwardError> {
        check_build(scene, &config, models)?;
        let (w_l, irradiance) = scene
            .directional_light()
            .ok_or(ForwardError::UnsupportedLight("constant"))?;
        let sphere = *scene.sphere(SPHERE_ONLY)?;
        let map = RadialMap::for_profile(&reference.coefficients(), sphere.radius);
        let mut context = SamplingContext::new(scene, &sphere, w_l, irradiance, map);
        context.lit_cap_only = config.lit_cap_only;
        context.kernel = config.kernel;
        context.subdivide_pieces = config.adaptive_tolerance().is_some();
        let (width, height) = (scene.camera.width, scene.camera.height);
        let mirror = scene.mirror().filter(|_| config.use_mirror);
        let mask = scene.object_mask();
        let mut pixels = Vec::new();
        let mut primary_slot = vec![None; width * height];
        for row in 0..height {
            for column in 0..width {
                let index = row * width + column;
                let primary =
                    mirror.is_none_or(|m: Mirror| m.is_primary(row, column, width, height));
                if primary && let Some(view) = scene.pixel_view(row, column) {
                    primary_slot[index] = Some(pixels.len());
                    pixels.push(PixelGeometry::new(index, view, scene.eta));
                }
            }
        }
        let source = (0..width * height)
            .map(|index| {
                let (row, column) = (index / width, index % width);
                match mirror {
                    _ if !mask[index] => None,
                    Some(m) if !m.is_primary(row, column, width, height) => {
                        let (r, c) = m.partner(row, column, width, height);
                        primary_slot[r * width + c]
                    }
                    _ => primary_slot[index],
                }
            })
            .collect();
        let optical_radius = reference.coefficients().sigma_t_p * sphere.radius;
        let adaptive = config.adaptive_tolerance();
        let (_, n_theta) = match adaptive {
            Some(_) => quadrature_split(config.top_level(), optical_radius),
            None => config.quadrature_split(optical_radius),
        };
        let mut model = Self {
            scene: scene.clone(),
            config,
            context,
            mask,
            pixels,
            source,
            rules: GaussRules::new(n_theta.max(2) * 2),
            cache: None,
            progress,
            optical_radius,
            geometry: GeometryCache::default(),
            reference: *reference,
            azimuths: None,
            levels: None,
        };
        if let Some(tolerance) = adaptive {
            let (levels, kept) = model.choose_levels(tolerance, models, config.cache_bytes > 0);
            let bytes = levels.total_samples * std::mem::size_of::<Sample>();
            model.levels = Some(Arc::new(levels));
            if let Some((sets, azimuths)) = kept.filter(|_| bytes <= config.cache_bytes) {
                model.keep_sets(sets);
                model.azimuths = Some(Arc::new(azimuths));
            }
            return Ok(model);
        }
        let bytes = model.pixels.len() * config.samples * std::mem::size_of::<Sample>();
        if bytes <= config.cache_bytes {
            if config.kind == IntegratorKind::Quadrature {
                let (n_phi, _) = config.quadrature_split(optical_radius);
                let azimuths: Vec<Vec<Azimuth>> = model
                    .pixels
                    .par_iter()
                    .map(|px| model.context.azimuths(px, n_phi, &model.rules))
                    .collect();
                model.azimuths = Some(Arc::new(azimuths));
            }
            model.keep_samples();
        }
        Ok(model)
    }

    /// The same forward model with its sample sets built around another reference material.
    ///
    /// With the quadrature, the azimuths and the pieces of their lit intervals do not depend on the
    /// material, and finding the pieces' switch points is most of the cost of a build: they are kept,
    /// and only the radial nodes are placed again by the new reference's radial map (unless the new
    /// reference changes the split into azimuths and radial nodes). The switch points' grid does not
    /// depend on the material either, so a build from scratch finds the same points. Otherwise (Monte
    /// Carlo, QMC, sample sets not kept) it is [`ImageIntegral::new`].
    ///
    /// Under error control every pixel keeps the level of its rule as well (`recentre_levels`; where
    /// the sample sets are not kept, the rules are chosen again, [`ImageIntegral::rechosen`]).
    pub fn recentred(&self, reference: &Material) -> Result<Self, ForwardError> {
        if self.levels.is_some() {
            let mut model = self.clone();
            model.recentre(reference)?;
            return Ok(model);
        }
        let optical_radius = reference.coefficients().sigma_t_p * self.context.radius;
        let same_split = self.config.quadrature_split(optical_radius)
            == self.config.quadrature_split(self.optical_radius);
        let Some(azimuths) = self.azimuths.as_ref().filter(|_| same_split) else {
            return Self::build(&self.scene, self.config, reference, self.progress.clone());
        };
        let mut model = self.clone_without_samples();
        model.context.map = RadialMap::for_profile(&reference.coefficients(), self.context.radius);
        model.optical_radius = optical_radius;
        model.reference = *reference;
        model.azimuths = Some(Arc::clone(azimuths));
        model.keep_samples();
        Ok(model)
    }

    /// [`ImageIntegral::recentred`] in place: the new radial nodes and, on first use, the models' kept
    /// geometry are written into the memory of the old ones (fresh memory for the 1.4 million samples
    /// of the default scene, 44 MB and up to 120 MB of geometry, cost its page faults at every
    /// re-centring of a fit). The same sample sets as [`ImageIntegral::recentred`], bit for bit.
    pub fn recentre(&mut self, reference: &Material) -> Result<(), ForwardError> {
        if self.levels.is_some() {
            if !self.recentre_levels(reference) {
                *self = self.rechosen(reference)?;
            }
            return Ok(());
        }
        let optical_radius = reference.coefficients().sigma_t_p * self.context.radius;
        let same_split = self.config.quadrature_split(optical_radius)
            == self.config.quadrature_split(self.optical_radius);
        let in_place = self.levels.is_none() && same_split && self.cache.is_some();
        let Some(azimuths) = self.azimuths.clone().filter(|_| in_place) else {
            *self = self.recentred(reference)?;
            return Ok(());
        };
        self.context.map = RadialMap::for_profile(&reference.coefficients(), self.context.radius);
        self.optical_radius = optical_radius;
        self.reference = *reference;
        self.geometry = std::mem::take(&mut self.geometry).recycled();
        let mut sets = self.cache.take().unwrap_or_default();
        let (_, n_theta) = self.config.quadrature_split(optical_radius);
        self.progress.restart(self.pixels.len() as u64, "samples");
        sets.par_iter_mut()
            .zip(&self.pixels)
            .zip(azimuths.par_iter())
            .for_each(|((out, px), azimuths)| {
                self.progress.inc(1);
                out.clear();
                self.context
                    .radial_quadrature(px, azimuths, n_theta, &self.rules, out);
            });
        self.progress.finish();
        self.keep_sets(sets);
        Ok(())
    }

    /// The same forward model with its rules chosen again at `reference`: under error control every
    /// pixel climbs its levels again there (a build from scratch for the models the control served);
    /// with a fixed rule it is [`ImageIntegral::recentred`].
    pub fn rechosen(&self, reference: &Material) -> Result<Self, ForwardError> {
        match &self.levels {
            Some(levels) => self.rebuilt(self.config, reference, &levels.models),
            None => self.recentred(reference),
        }
    }

    /// The same scene's forward model with other settings, built from scratch at `reference` (under
    /// error control, the rules chosen for `models`), reporting to the same progress.
    pub fn rebuilt(
        &self,
        config: IntegratorConfig,
        reference: &Material,
        models: &[BssrdfKind],
    ) -> Result<Self, ForwardError> {
        Self::build_for(
            &self.scene,
            config,
            reference,
            self.progress.clone(),
            models,
        )
    }

    /// A copy that shares nothing of the sample sets (for [`ImageIntegral::recentred`]).
    fn clone_without_samples(&self) -> Self {
        Self {
            scene: self.scene.clone(),
            config: self.config,
            context: self.context.clone(),
            mask: self.mask.clone(),
            pixels: self.pixels.clone(),
            source: self.source.clone(),
            rules: self.rules.clone(),
            cache: None,
            progress: self.progress.clone(),
            optical_radius: self.optical_radius,
            geometry: GeometryCache::default(),
            reference: self.reference,
            azimuths: None,
            levels: None,
        }
    }

    /// Generate and keep the sample set of every computed pixel (the quadrature's from the kept
    /// azimuths, when there are).
    fn keep_samples(&mut self) {
        self.progress.restart(self.pixels.len() as u64, "samples");
        let sets: Vec<Vec<Sample>> = self
            .pixels
            .par_iter()
            .enumerate()
            .map(|(k, px)| {
                self.progress.inc(1);
                match &self.azimuths {
                    Some(azimuths) => {
                        let (_, n_theta) = self.config.quadrature_split(self.optical_radius);
                        let mut out = Vec::with_capacity(self.config.samples + 16);
                        self.context.radial_quadrature(
                            px,
                            &azimuths[k],
                            n_theta,
                            &self.rules,
                            &mut out,
                        );
                        out
                    }
                    None => self.samples_of(px),
                }
            })
            .collect();
        self.progress.finish();
        self.keep_sets(sets);
    }

    /// Keep the sample sets of the computed pixels, in order.
    fn keep_sets(&mut self, sets: Vec<Vec<Sample>>) {
        self.cache = Some(sets);
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The integrator settings.
    pub fn config(&self) -> &IntegratorConfig {
        &self.config
    }

    /// The reference material the sample set was built for.
    pub fn reference(&self) -> &Material {
        &self.reference
    }

    /// The mask of sphere pixels.
    pub fn mask(&self) -> &[bool] {
        &self.mask
    }

    /// The number of computed pixels (about half the sphere pixels when the mirror is used).
    pub fn computed_pixels(&self) -> usize {
        self.pixels.len()
    }

    /// The total number of points of incidence over the computed pixels.
    pub fn sample_count(&self) -> usize {
        match (&self.cache, &self.levels) {
            (Some(sets), _) => sets.iter().map(Vec::len).sum(),
            (None, Some(levels)) => levels.total_samples,
            (None, None) => self
                .pixels
                .iter()
                .enumerate()
                .map(|(k, px)| self.samples_for(k, px).len())
                .sum(),
        }
    }

    /// The sampling context (light, sphere, radial map).
    pub fn context(&self) -> &SamplingContext {
        &self.context
    }

    /// The computed pixels' geometry and their sample sets, in order (for export and cross-checks).
    pub fn pixel_samples(&self) -> Vec<(PixelGeometry, Vec<Sample>)> {
        self.pixels
            .iter()
            .enumerate()
            .map(|(k, px)| {
                (
                    *px,
                    self.cached(k)
                        .map_or_else(|| self.samples_for(k, px), <[Sample]>::to_vec),
                )
            })
            .collect()
    }

    fn cached(&self, k: usize) -> Option<&[Sample]> {
        self.cache.as_ref().map(|sets| sets[k].as_slice())
    }

    /// Generate the sample set of computed pixel `k` (its rule under error control).
    fn samples_for(&self, k: usize, px: &PixelGeometry) -> Vec<Sample> {
        match self.config.kind {
            IntegratorKind::Quadrature => self.quadrature_samples(px, self.rule_points(k)),
            _ => self.samples_of(px),
        }
    }

    /// Generate the sample set of one pixel with the fixed rule of `samples` points (deterministic:
    /// the same every time).
    fn samples_of(&self, px: &PixelGeometry) -> Vec<Sample> {
        let mut out = Vec::with_capacity(self.config.samples + 16);
        match self.config.kind {
            IntegratorKind::Quadrature => {
                let (n_phi, n_theta) = self.config.quadrature_split(self.optical_radius);
                self.context
                    .quadrature(px, n_phi, n_theta, &self.rules, &mut out);
            }
            IntegratorKind::Mc => {
                self.context
                    .monte_carlo(px, self.config.samples, self.config.seed, &mut out)
            }
            IntegratorKind::Qmc => self.context.quasi_monte_carlo(
                px,
                self.config.samples,
                self.config.qmc_batches,
                self.config.seed,
                &mut out,
            ),
        }
        out
    }

    /// The radiance leaving an arbitrary surface point toward `view.wo`, with this model's integrator
    /// and sample settings (the pixel index only seeds the random streams).
    pub fn radiance_at<T: Scalar, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<T>,
        view: crate::scene::SurfaceView,
        index: usize,
    ) -> T {
        let px = PixelGeometry::new(index, view, self.scene.eta);
        self.pixel_value(model, c, &px, &self.samples_of(&px))
    }

    /// The number of batches the samples of a pixel are split into for the standard error.
    fn batches(&self, len: usize) -> usize {
        match self.config.kind {
            IntegratorKind::Mc => len,
            IntegratorKind::Qmc => self.config.qmc_batches,
            IntegratorKind::Quadrature => 1,
        }
    }

    /// `T21 sum_k weight_k S_d(x_i,k; x_o)` over a sample set, summed in order, one sample at a time
    /// (the scalar kernel: the reference). A lane scalar type gets the same value in every lane.
    #[inline]
    fn pixel_sum<T: Scalar, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<T>,
        px: &PixelGeometry,
        samples: &[Sample],
    ) -> T {
        let mut sum = T::from(0.0);
        for s in samples {
            let q = query(&self.context, px, s);
            let q = Query {
                xi: Vector::splat(q.xi),
                ni: Vector::splat(q.ni),
                wi: Vector::splat(q.wi),
                xo: Vector::splat(q.xo),
                no: Vector::splat(q.no),
                wo: Vector::splat(q.wo),
            };
            sum += model.sd(c, &q) * s.weight;
        }
        sum * px.t21
    }

    /// `f` of the sample set of computed pixel `k` (kept, or generated again).
    fn with_samples<R>(&self, k: usize, px: &PixelGeometry, f: impl FnOnce(&[Sample]) -> R) -> R {
        match self.cached(k) {
            Some(samples) => f(samples),
            None => f(&self.samples_for(k, px)),
        }
    }

    /// The value of every computed pixel, over any scalar type: the generic core of the forward model.
    /// Returns one value per image pixel (background pixels 0), computed in parallel over pixels and
    /// identical whatever the thread count.
    ///
    /// With a lane [`Kernel`] (the default), `f64` and [`Grad2`] are evaluated in lanes
    /// (module `kernels`); every other scalar type, and the [`Kernel::Scalar`] setting, one sample at a
    /// time.
    ///
    /// Under error control, at exactly the reference material (in f64, or with the gradients seeded
    /// as [`crate::derivatives::seed_sigma`] seeds them) a model the control served gets the values the
    /// build computed for its kept rules (to rounding: see `at_reference`).
    pub fn evaluate<T: Scalar, M: BssrdfModel>(&self, model: &M, c: &Coefficients<T>) -> Vec<T> {
        if let Some(values) = self.at_reference(model, c) {
            return values;
        }
        if let Kernel::Lanes(isa) = self.config.kernel {
            let any: &dyn Any = c;
            if let Some(c) = any.downcast_ref::<Coefficients<f64>>() {
                return same_type(lane_kernels::kernels_of(model).evaluate_f64(self, c, isa));
            }
            if let Some(c) = any.downcast_ref::<Coefficients<Grad2>>() {
                return same_type(lane_kernels::kernels_of(model).evaluate_grad2(self, c, isa));
            }
        }
        self.progress.restart(self.pixels.len() as u64, "pixels");
        let computed: Vec<T> = self
            .pixels
            .par_iter()
            .enumerate()
            .map(|(k, px)| {
                self.progress.inc(1);
                self.with_samples(k, px, |samples| self.pixel_sum(model, c, px, samples))
            })
            .collect();
        self.progress.finish();
        self.expand(computed)
    }

    /// The error control's own evaluation of every pixel's kept rule, when `c` is exactly the reference
    /// material's coefficients, in f64 or seeded on `(sigma_a, sigma_s)` ([`crate::derivatives::seed_sigma`]),
    /// for a model the control served: the build evaluated these with both gradients to choose the
    /// rules, so the first prediction of a fit or of `sssfit predict` (both at the reference) costs
    /// nothing. The same sample sets as any other evaluation; the sums were made without the kept
    /// geometry of the lane kernels, so they differ from an evaluation in rounding only (within 1e-13
    /// of the image's largest value and gradients, tested). `None` otherwise.
    fn at_reference<T: Scalar, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<T>,
    ) -> Option<Vec<T>> {
        let levels = self.levels.as_ref()?;
        let m = levels
            .models
            .iter()
            .position(|k| k.name() == model.name())?;
        let stored = levels
            .values
            .get(m)
            .filter(|v| v.len() == self.pixels.len())?;
        let any: &dyn Any = c;
        let computed: Vec<T> = if let Some(c) = any.downcast_ref::<Coefficients<f64>>() {
            (c.material == self.reference)
                .then(|| same_type(stored.iter().map(|v| v[0]).collect::<Vec<f64>>()))?
        } else if let Some(c) = any.downcast_ref::<Coefficients<Grad2>>() {
            (c.material == crate::derivatives::seed_sigma(&self.reference)).then(|| {
                same_type(
                    stored
                        .iter()
                        .map(|v| grad2_from_parts(v[0], [v[1], v[2]]))
                        .collect::<Vec<Grad2>>(),
                )
            })?
        } else {
            return None;
        };
        Some(self.expand(computed))
    }

    /// [`ImageIntegral::evaluate`] in lanes on `isa` (the body of
    /// [`lane_kernels::ImageKernels::evaluate_f64`] and its [`Grad2`] twin).
    pub(crate) fn evaluate_lanes<S: Widen, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<S>,
        isa: Isa,
    ) -> Vec<S> {
        crate::with_width!(isa.width(), W => self.evaluate_width::<S, M, W>(model, c, isa))
    }

    /// [`ImageIntegral::evaluate`] in `W` lanes on `isa`: from the kept geometry where there is one.
    fn evaluate_width<S: Widen, M: BssrdfModel, const W: usize>(
        &self,
        model: &M,
        c: &Coefficients<S>,
        isa: Isa,
    ) -> Vec<S> {
        let wide = c.map(|x| x.widen::<W>());
        let kept = self.kept_geometry::<M, W>(model, c.eta(), isa);
        self.progress.restart(self.pixels.len() as u64, "pixels");
        let computed: Vec<S> = self
            .pixels
            .par_iter()
            .enumerate()
            .map(|(k, px)| {
                self.progress.inc(1);
                let sum = match &kept {
                    Some(g) => lanes::enter(
                        isa,
                        KeptSum {
                            model,
                            c: &wide,
                            chunks: g.pixel(k),
                        },
                    ),
                    None => self.with_samples(k, px, |samples| {
                        lanes::enter(
                            isa,
                            SampleSum::<M, S::Wide<W>, W> {
                                model,
                                c: &wide,
                                ctx: &self.context,
                                px,
                                samples,
                            },
                        )
                    }),
                };
                S::sum_lanes(sum) * px.t21
            })
            .collect();
        self.progress.finish();
        self.expand(computed)
    }

    /// The geometry of model `M` on every kept sample set, in chunks of `W` (built on first use); `None`
    /// when the sample sets are not kept or the geometry would exceed the memory budget.
    fn kept_geometry<M: BssrdfModel, const W: usize>(
        &self,
        model: &M,
        eta: f64,
        isa: Isa,
    ) -> Option<Arc<ChunkedGeometry<M, W>>> {
        let sets = self.cache.as_ref()?;
        self.geometry.get_or_build::<M, W>(eta, |mut buffers| {
            let n_chunks: usize = sets.iter().map(|set| set.len().div_ceil(W)).sum();
            if ChunkedGeometry::<M, W>::bytes(n_chunks) > self.config.cache_bytes {
                return None;
            }
            buffers.resize_with(self.pixels.len(), Vec::new);
            let per_pixel = buffers
                .into_par_iter()
                .zip(&self.pixels)
                .enumerate()
                .map(|(k, (out, px))| {
                    lanes::enter(
                        isa,
                        BuildGeometry::<M, W> {
                            model,
                            eta,
                            ctx: &self.context,
                            px,
                            samples: &sets[k],
                            out,
                        },
                    )
                })
                .collect();
            Some(ChunkedGeometry::new(per_pixel))
        })
    }

    /// `T21 sum_k weight_k S_d,k` of one pixel with this model's kernel (no kept geometry: for the
    /// odd pixel).
    fn pixel_value<T: Scalar, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<T>,
        px: &PixelGeometry,
        samples: &[Sample],
    ) -> T {
        if let Kernel::Lanes(isa) = self.config.kernel {
            let any: &dyn Any = c;
            if let Some(c) = any.downcast_ref::<Coefficients<f64>>() {
                return same_type(
                    lane_kernels::kernels_of(model).pixel_f64(self, c, px, samples, isa),
                );
            }
            if let Some(c) = any.downcast_ref::<Coefficients<Grad2>>() {
                return same_type(
                    lane_kernels::kernels_of(model).pixel_grad2(self, c, px, samples, isa),
                );
            }
        }
        self.pixel_sum(model, c, px, samples)
    }

    /// One pixel's `T21 sum_k weight_k S_d,k` in lanes on `isa` (the body of
    /// [`lane_kernels::ImageKernels::pixel_f64`] and its [`Grad2`] twin).
    pub(crate) fn pixel_lanes<S: Widen, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<S>,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> S {
        crate::with_width!(isa.width(), W => {
            let wide = c.map(|x| x.widen::<W>());
            let task = SampleSum::<M, S::Wide<W>, W> {
                model,
                c: &wide,
                ctx: &self.context,
                px,
                samples,
            };
            S::sum_lanes(lanes::enter(isa, task)) * px.t21
        })
    }

    /// `weight_k S_d,k` of every sample of one pixel, in order, with this model's kernel.
    fn sample_terms<M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients,
        px: &PixelGeometry,
        samples: &[Sample],
    ) -> Vec<f64> {
        match self.config.kernel {
            Kernel::Lanes(isa) => {
                lane_kernels::kernels_of(model).sample_terms(self, c, px, samples, isa)
            }
            Kernel::Scalar => samples
                .iter()
                .map(|s| model.sd(c, &query(&self.context, px, s)) * s.weight)
                .collect(),
        }
    }

    /// [`ImageIntegral::sample_terms`] in lanes on `isa` (the body of
    /// [`lane_kernels::ImageKernels::sample_terms`]).
    pub(crate) fn sample_terms_lanes<M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> Vec<f64> {
        crate::with_width!(isa.width(), W => {
            let wide = c.map(Lanes::<W>::splat);
            lanes::enter(
                isa,
                SampleTerms::<M, W> {
                    model,
                    c: &wide,
                    ctx: &self.context,
                    px,
                    samples,
                },
            )
        })
    }

    fn image_of(&self, values: Vec<f64>) -> Image {
        Image {
            width: self.scene.camera.width,
            height: self.scene.camera.height,
            values,
            mask: self.mask.clone(),
        }
    }

    /// The predicted image for `material` (f64 only: no derivative arithmetic).
    pub fn image<M: BssrdfModel>(&self, model: &M, material: &Material) -> Image {
        self.image_of(self.evaluate(model, &material.coefficients()))
    }

    /// The predicted image and its derivatives with respect to `sigma_a` and `sigma_s`, in one pass
    /// over a 2-gradient dual number.
    pub fn image_and_jacobian<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
    ) -> (Image, [Image; 2]) {
        let c = crate::derivatives::seed_sigma(material).coefficients();
        let values: Vec<Grad2> = self.evaluate(model, &c);
        let parts: Vec<[f64; 2]> = values.iter().map(grad2_parts).collect();
        (
            self.image_of(values.iter().map(|v| v.re).collect()),
            [
                self.image_of(parts.iter().map(|p| p[0]).collect()),
                self.image_of(parts.iter().map(|p| p[1]).collect()),
            ],
        )
    }

    /// The estimate and its standard error for one pixel's sample set, from the spread of its batches
    /// (every sample for mc, the shifted sequences for qmc; `None` for the quadrature).
    fn pixel_statistics<M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients,
        px: &PixelGeometry,
        samples: &[Sample],
    ) -> (f64, Option<f64>) {
        let batches = self.batches(samples.len());
        if batches < 2 {
            return (self.pixel_value(model, c, px, samples), None);
        }
        let per = samples.len() / batches;
        // The batch sums in sample order, as `pixel_sum` would add them.
        let terms = self.sample_terms(model, c, px, samples);
        let means: Vec<f64> = terms
            .chunks(per)
            .map(|chunk| chunk.iter().sum::<f64>() * px.t21 * batches as f64)
            .collect();
        let b = means.len() as f64;
        let mean = means.iter().sum::<f64>() / b;
        let var = means.iter().map(|m| (m - mean) * (m - mean)).sum::<f64>() / (b - 1.0);
        (mean, Some((var / b).sqrt()))
    }

    /// The radiance leaving an arbitrary surface point toward `view.wo` and its standard error (`None`
    /// for the quadrature), with this model's integrator; `index` seeds the random streams.
    pub fn radiance_and_stderr_at<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
        view: crate::scene::SurfaceView,
        index: usize,
    ) -> (f64, Option<f64>) {
        let px = PixelGeometry::new(index, view, self.scene.eta);
        self.pixel_statistics(model, &material.coefficients(), &px, &self.samples_of(&px))
    }

    /// The predicted image and the standard error of every pixel, from the spread of the batches of a
    /// Monte Carlo integrator (`None` for the deterministic quadrature).
    pub fn image_and_stderr<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
    ) -> (Image, Option<Image>) {
        let c = material.coefficients();
        if self.config.kind == IntegratorKind::Quadrature {
            return (self.image_of(self.evaluate(model, &c)), None);
        }
        let computed: Vec<(f64, Option<f64>)> = self
            .pixels
            .par_iter()
            .enumerate()
            .map(|(k, px)| {
                self.with_samples(k, px, |samples| {
                    self.pixel_statistics(model, &c, px, samples)
                })
            })
            .collect();
        let values = self.expand(computed.iter().map(|p| p.0).collect());
        let stderr = self.expand(computed.iter().map(|p| p.1.unwrap_or(0.0)).collect());
        (self.image_of(values), Some(self.image_of(stderr)))
    }

    /// The full image from the values of the computed pixels (mirror copies filled, background 0).
    fn expand<T: Scalar>(&self, computed: Vec<T>) -> Vec<T> {
        self.source
            .iter()
            .map(|s| s.map_or(T::from(0.0), |k| computed[k]))
            .collect()
    }

    /// A full prediction: the image, with derivatives if `gradients`, and standard errors for the Monte
    /// Carlo integrators.
    pub fn predict<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
        gradients: bool,
    ) -> Prediction {
        if !gradients {
            let (value, stderr) = self.image_and_stderr(model, material);
            return Prediction {
                value,
                jacobian: None,
                stderr,
                error: None,
            };
        }
        let (value, jacobian) = self.image_and_jacobian(model, material);
        // The quadrature has no standard error, so its image is the Jacobian's evaluation alone (an
        // image of its own in f64 added about 60% to a prediction: 0.018 s to the Jacobian's 0.030 s
        // at R = 10 mm); mc and qmc evaluate their batches in f64 for the standard errors.
        let stderr = match self.config.kind {
            IntegratorKind::Quadrature => None,
            IntegratorKind::Mc | IntegratorKind::Qmc => self.image_and_stderr(model, material).1,
        };
        Prediction {
            value,
            jacobian: Some(jacobian),
            stderr,
            error: None,
        }
    }
}

/// `a` as the type `B`, which it is (checked at run time: the lane paths are taken for `f64` and
/// [`Grad2`] only, found by their type ids).
fn same_type<A: 'static, B: 'static>(a: A) -> B {
    *(Box::new(a) as Box<dyn Any>)
        .downcast::<B>()
        .unwrap_or_else(|_| unreachable!("the lane path returns the caller's scalar type"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{ClassicDipole, DirectionalDipole};

    /// Under error control an evaluation at the reference material (f64 and with gradients) is the
    /// build's own, and agrees to rounding with an evaluation of the same rules made from scratch
    /// (`refined(1)`: the same levels, nothing kept of the build's values); a model the control did
    /// not serve, and a material one ulp away, are evaluated afresh.
    #[test]
    fn the_default_is_the_error_control_and_a_count_is_a_fixed_rule() {
        use IntegratorKind::*;
        let chosen = |kind, samples, tolerance| {
            let c = IntegratorConfig::chosen(kind, samples, tolerance, 5).unwrap();
            (c.adaptive_tolerance(), c.samples, c.seed)
        };
        assert_eq!(IntegratorConfig::default().adaptive_tolerance(), Some(1e-3));
        assert_eq!(chosen(Quadrature, None, None), (Some(1e-3), 256, 5));
        assert_eq!(chosen(Quadrature, None, Some(1e-4)), (Some(1e-4), 256, 5));
        assert_eq!(chosen(Quadrature, Some(512), None), (None, 512, 5));
        assert_eq!(chosen(Qmc, None, None), (None, 1024, 5));
        assert_eq!(chosen(Mc, Some(64), None), (None, 64, 5));
        // Both a count and a tolerance, a tolerance for mc, a tolerance out of range: refused, in the
        // words of each front end.
        let both = IntegratorConfig::chosen(Quadrature, Some(64), Some(1e-3), 1).unwrap_err();
        assert_eq!(
            both.message(Front::Python),
            "invalid integrator setting: samples = 64 cannot be used with tolerance = 0.001: samples is a fixed rule, tolerance the quadrature's error control"
        );
        let mc = IntegratorConfig::chosen(Mc, None, Some(1e-3), 1).unwrap_err();
        assert!(
            mc.to_string()
                .contains("--tolerance 0.001: applies to the quadrature only"),
            "{mc}"
        );
        assert!(IntegratorConfig::chosen(Quadrature, None, Some(0.7), 1).is_err());
        assert_eq!(
            IntegratorConfig::of(Quadrature, 256).adaptive_tolerance(),
            None
        );
    }

    #[test]
    fn the_build_serves_its_own_evaluation_at_the_reference() {
        let reference = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
        let mut scene = Scene::paper_default(10.0).unwrap();
        scene.camera.width = 24;
        scene.camera.height = 24;
        let config = IntegratorConfig::with_tolerance(1e-3);
        let fm = ImageIntegral::build_for(
            &scene,
            config,
            &reference,
            Progress::hidden(),
            &[BssrdfKind::Directional],
        )
        .unwrap();
        let again = fm.refined(1).unwrap();
        assert_eq!(again.sample_count(), fm.sample_count());
        let seeded = crate::derivatives::seed_sigma(&reference).coefficients();
        let stored = fm.at_reference(&DirectionalDipole, &seeded).unwrap();
        assert!(again.at_reference(&DirectionalDipole, &seeded).is_none());
        assert!(fm.at_reference(&ClassicDipole, &seeded).is_none());
        let fresh: Vec<Grad2> = again.evaluate(&DirectionalDipole, &seeded);
        let scale = fresh.iter().fold(0.0f64, |m, v| m.max(v.re.abs()));
        let gradient_scale = |j: usize| {
            fresh
                .iter()
                .fold(0.0f64, |m, v| m.max(grad2_parts(v)[j].abs()))
        };
        let mut lit = 0;
        for (a, b) in stored.iter().zip(&fresh) {
            assert!((a.re - b.re).abs() <= 1e-13 * scale, "{} vs {}", a.re, b.re);
            for j in 0..2 {
                let (ga, gb) = (grad2_parts(a)[j], grad2_parts(b)[j]);
                assert!((ga - gb).abs() <= 1e-13 * gradient_scale(j), "{ga} vs {gb}");
            }
            lit += usize::from(b.re > 0.0);
        }
        assert!(lit > 100, "{lit} lit pixels");
        // The f64 evaluation is the stored value.
        let values: Vec<f64> = fm.evaluate(&DirectionalDipole, &reference.coefficients());
        assert!(values.iter().zip(&stored).all(|(v, s)| *v == s.re));
        // One ulp away: evaluated afresh.
        let near = Material::new(f64::from_bits(0.01f64.to_bits() + 1), 0.3, 0.0, 1.33).unwrap();
        assert!(
            fm.at_reference(&DirectionalDipole, &near.coefficients())
                .is_none()
        );
    }

    /// A model re-centred on a material (the quadrature's azimuths and switch points kept) against one
    /// built at that material from scratch: the same pixels and sample counts, and images that agree
    /// to rounding; Monte Carlo is rebuilt, identically.
    #[test]
    fn a_recentred_model_matches_one_built_at_its_reference() {
        let first = Material::new(0.01, 0.5, 0.0, 1.33).unwrap();
        let other = Material::new(0.03, 0.25, 0.0, 1.33).unwrap();
        for radius in [1.0, 10.0, 100.0] {
            let mut scene = Scene::paper_default(radius).unwrap();
            scene.camera.width = 24;
            scene.camera.height = 24;
            for kind in [IntegratorKind::Quadrature, IntegratorKind::Mc] {
                let config = IntegratorConfig::of(kind, 128);
                let fresh = ImageIntegral::new(&scene, config, &other).unwrap();
                let moved = ImageIntegral::new(&scene, config, &first)
                    .unwrap()
                    .recentred(&other)
                    .unwrap();
                assert_eq!(moved.reference(), &other);
                assert_eq!(
                    moved.sample_count(),
                    fresh.sample_count(),
                    "R {radius} {kind}"
                );
                let (a, b) = (
                    fresh.image(&DirectionalDipole, &other),
                    moved.image(&DirectionalDipole, &other),
                );
                let max = a.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let worst = a
                    .values
                    .iter()
                    .zip(&b.values)
                    .map(|(x, y)| (x - y).abs() / max)
                    .fold(0.0, f64::max);
                assert!(worst <= 1e-13, "R {radius} {kind}: {worst:e}");
                if kind == IntegratorKind::Mc {
                    assert_eq!(a, b);
                }
            }
        }
    }

    /// An in-place re-centring (the fits' re-centring, which reuses the memory of the sample sets and
    /// of the kept geometry) gives the sample sets and images of [`ImageIntegral::recentred`], bit for
    /// bit, also the second time (when the geometry is written into the first one's memory) and for
    /// a model whose geometry was not built before.
    #[test]
    fn recentring_in_place_is_recentring_bit_for_bit() {
        let first = Material::new(0.01, 0.5, 0.0, 1.33).unwrap();
        let second = Material::new(0.03, 0.25, 0.0, 1.33).unwrap();
        let third = Material::new(0.02, 0.4, 0.0, 1.33).unwrap();
        let mut scene = Scene::paper_default(10.0).unwrap();
        scene.camera.width = 24;
        scene.camera.height = 24;
        let config = IntegratorConfig::of(IntegratorKind::Quadrature, 128);
        let mut in_place = ImageIntegral::new(&scene, config, &first).unwrap();
        let mut copied = ImageIntegral::new(&scene, config, &first).unwrap();
        // Build the directional dipole's geometry before the first re-centring only.
        let _ = in_place.image(&DirectionalDipole, &first);
        for reference in [second, third] {
            in_place.recentre(&reference).unwrap();
            copied = copied.recentred(&reference).unwrap();
            assert_eq!(in_place.reference(), &reference);
            assert_eq!(in_place.pixel_samples(), copied.pixel_samples());
            assert_eq!(
                in_place.image_and_jacobian(&DirectionalDipole, &first),
                copied.image_and_jacobian(&DirectionalDipole, &first)
            );
            assert_eq!(
                in_place.image(&ClassicDipole, &third),
                copied.image(&ClassicDipole, &third)
            );
        }
    }

    /// Under error control a re-centring keeps every pixel's level and places only the radial nodes
    /// again: every kept sample set is, bit for bit, the rule of its level built from scratch at the
    /// new reference (also for the pixels whose split into azimuths and radial nodes changes with the
    /// optical radius, 0.7 to 3.6 here), and the estimates of the old reference are not served.
    #[test]
    fn an_error_controlled_recentring_keeps_the_levels_and_rebuilds_the_radial_nodes() {
        let first = Material::new(0.02, 0.05, 0.0, 1.33).unwrap();
        let second = Material::new(0.06, 0.3, 0.0, 1.33).unwrap();
        let mut scene = Scene::paper_default(10.0).unwrap();
        scene.camera.width = 20;
        scene.camera.height = 20;
        let config = IntegratorConfig::with_tolerance(1e-2);
        let mut model = ImageIntegral::new(&scene, config, &first).unwrap();
        let levels = model.levels.as_ref().unwrap().samples.clone();
        let before = model.pixel_samples();
        let (v, g) = model.reference_error().unwrap();
        assert_eq!(model.chosen_error(), Some((first, [v, g])));
        model.recentre(&second).unwrap();
        assert_eq!(model.reference(), &second);
        assert_eq!(model.levels.as_ref().unwrap().samples, levels);
        // The levels' material and their estimate there are kept; the estimate at the reference is
        // not served any more (it would be the old nodes').
        assert_eq!(model.chosen_error(), Some((first, [v, g])));
        assert_eq!(model.reference_error(), None);
        let (mut split_changed, mut moved) = (0, 0);
        for (k, px) in model.pixels.iter().enumerate() {
            let n = model.rule_points(k);
            let fresh = model.quadrature_samples(px, n);
            assert_eq!(model.cached(k).unwrap(), &fresh[..], "pixel {k}");
            split_changed += usize::from(
                quadrature_split(n, model.optical_radius).0
                    != quadrature_split(n, first.coefficients().sigma_t_p * 10.0).0,
            );
            moved += usize::from(before[k].1 != fresh);
        }
        assert!(split_changed > 10, "{split_changed} pixels changed split");
        assert_eq!(moved, model.pixels.len());
        // The estimate at the new reference is computed, not the old reference's.
        let estimate = model.error_estimate(&DirectionalDipole, &second).unwrap();
        let fresh = model
            .refined(1)
            .unwrap()
            .error_estimate(&DirectionalDipole, &second)
            .unwrap();
        assert_eq!(estimate, fresh);
    }

    /// The error control at a material far from the reference: the pixels whose estimated error
    /// misses the tolerance there climb to a rule that meets it, the others keep theirs; afterwards
    /// every pixel meets it at that material (none reaches the top level here), the levels only grew,
    /// and a second refinement changes nothing.
    #[test]
    fn refining_at_a_material_raises_only_the_pixels_that_miss_it() {
        let reference = Material::new(0.01, 0.5, 0.0, 1.33).unwrap();
        let far = Material::new(0.003, 2.0, 0.0, 1.33).unwrap();
        let mut scene = Scene::paper_default(5.0).unwrap();
        scene.camera.width = 20;
        scene.camera.height = 20;
        let tolerance = 1e-2;
        let mut model = ImageIntegral::new(
            &scene,
            IntegratorConfig::with_tolerance(tolerance),
            &reference,
        )
        .unwrap();
        let before = model.levels.as_ref().unwrap().samples.clone();
        let missed = model.error_estimate(&ClassicDipole, &far).unwrap();
        assert!(model.chosen_error().is_some());
        let (worst, refined) = model.refine_at(&ClassicDipole, &far, tolerance).unwrap();
        // Levels changed by a refinement were chosen at no one material.
        assert_eq!(model.chosen_error(), None);
        assert_eq!(worst, [missed.worst_value(), missed.worst_gradient()]);
        let factor = model.config.gradient_factor;
        assert!(worst[0].max(worst[1] / factor) > tolerance, "{worst:?}");
        let after = model.levels.as_ref().unwrap().samples.clone();
        let grown = before.iter().zip(&after).filter(|(b, a)| a > b).count();
        assert!(before.iter().zip(&after).all(|(b, a)| a >= b));
        assert_eq!(grown, refined);
        assert!(
            refined > 0 && refined < before.len(),
            "{refined} of {}",
            before.len()
        );
        let met = model.error_estimate(&ClassicDipole, &far).unwrap();
        assert!(met.worst_value() <= tolerance, "{}", met.worst_value());
        assert!(
            met.worst_gradient() <= factor * tolerance,
            "{}",
            met.worst_gradient()
        );
        assert!(after.iter().all(|&n| n < model.config.top_level()));
        for (k, px) in model.pixels.iter().enumerate() {
            assert_eq!(
                model.cached(k).unwrap(),
                &model.quadrature_samples(px, after[k])[..]
            );
        }
        assert_eq!(
            model.refine_at(&ClassicDipole, &far, tolerance).unwrap().1,
            0
        );
    }

    /// Every instruction set this CPU has at its own width, and every lane width on the baseline (the
    /// 8-lane code of AVX-512 runs there on narrower registers), against the scalar kernel.
    #[test]
    fn every_lane_width_matches_the_scalar_kernel() {
        let mut scene = Scene::paper_default(10.0).unwrap();
        scene.camera.width = 16;
        scene.camera.height = 16;
        let m = Material::new(0.01, 0.3, scene.g, scene.eta).unwrap();
        let config = IntegratorConfig {
            kernel: Kernel::Scalar,
            ..IntegratorConfig::of(IntegratorKind::Quadrature, 64)
        };
        let fm = ImageIntegral::new(&scene, config, &m).unwrap();
        let c = crate::derivatives::seed_sigma(&m).coefficients();
        let want_d: Vec<Grad2> = fm.evaluate(&DirectionalDipole, &c);
        let want_c: Vec<Grad2> = fm.evaluate(&ClassicDipole, &c);
        let close = |a: &[Grad2], b: &[Grad2]| {
            a.iter().zip(b).all(|(x, y)| {
                let (gx, gy) = (grad2_parts(x), grad2_parts(y));
                (x.re - y.re).abs() <= 1e-13 * y.re.abs()
                    && (0..2).all(|j| (gx[j] - gy[j]).abs() <= 1e-11 * gy[j].abs().max(1e-3 * y.re))
            })
        };
        for isa in Isa::all_available() {
            let d = fm.evaluate_lanes(&DirectionalDipole, &c, isa);
            let c = fm.evaluate_lanes(&ClassicDipole, &c, isa);
            assert!(close(&d, &want_d) && close(&c, &want_c), "{isa}");
        }
        let d1 = fm.evaluate_width::<Grad2, _, 1>(&DirectionalDipole, &c, Isa::Baseline);
        let d4 = fm.evaluate_width::<Grad2, _, 4>(&DirectionalDipole, &c, Isa::Baseline);
        let d8 = fm.evaluate_width::<Grad2, _, 8>(&DirectionalDipole, &c, Isa::Baseline);
        let c8 = fm.evaluate_width::<Grad2, _, 8>(&ClassicDipole, &c, Isa::Baseline);
        assert!(close(&d1, &want_d) && close(&d4, &want_d) && close(&d8, &want_d));
        assert!(close(&c8, &want_c));
    }
}

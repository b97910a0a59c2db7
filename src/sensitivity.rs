//! How much an image says about each coefficient: the Fisher information of the image for a given
//! pixel noise, the Cramer-Rao bounds on `sigma_a` and `sigma_s`, their correlation and the conditioning
//! of the problem, as functions of the sphere's radius (curvature `1/R`).
//!
//! For independent Gaussian pixel noise of standard deviation `sigma_n`, the Fisher information of the
//! parameters `theta` is `I = J^T J / sigma_n^2`, with `J` the Jacobian of the sphere pixels' values with
//! respect to `theta` (exact, from the dual-number forward model). Any unbiased estimator has
//! `cov >= I^-1`, and the least-squares fit attains it asymptotically. The bounds are reported for
//! `theta = (sigma_a, sigma_s)` and, scale-free, for `(ln sigma_a, ln sigma_s)`, whose standard deviations
//! are relative errors and whose condition number is dimensionless.
//!
//! A set of images (several radii, views or light directions of the same material) has independent
//! noises, so its information is the sum of its members' ([`combine`]); [`design_search`] evaluates
//! every set of a few images from a candidate list and ranks them by the worst relative bound over a
//! range of materials.

use crate::forward::{BssrdfImage, ForwardError, IntegratorConfig, IntegratorKind};
use crate::image_model::ImageModel;
use crate::material::{Material, MaterialError};
use crate::models::BssrdfKind;
use crate::scene::{Scene, SceneError};
use crate::setting::{Front, Key, Message, SettingError};
use nalgebra::Matrix2;

/// A sensitivity analysis that cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensitivityError {
    /// The material is invalid.
    #[error(transparent)]
    Material(#[from] MaterialError),
    /// A scene is invalid (a radius <= 0, say).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The forward model cannot be built.
    #[error(transparent)]
    Forward(#[from] ForwardError),
    /// A set or a design search that cannot be formed.
    #[error("design: {0}")]
    Design(String),
    /// A setting is out of range.
    #[error("{0}")]
    Setting(#[from] SettingError),
}

impl Message for SensitivityError {
    fn message(&self, front: Front) -> String {
        match self {
            SensitivityError::Forward(e) => e.message(front),
            SensitivityError::Setting(e) => e.message(front),
            other => other.to_string(),
        }
    }
}

/// A pixel noise must be a positive fraction of the image maximum.
fn noise_check(noise_fraction: f64) -> Result<(), SensitivityError> {
    crate::setting::positive(
        Key("noise"),
        noise_fraction,
        "a positive fraction of the image maximum",
    )?;
    Ok(())
}

/// The information an image carries about the coefficients, at one radius and for one model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sensitivity {
    /// The model.
    pub model: BssrdfKind,
    /// The sphere's radius (mm; a mesh's: the radius about its origin within which it lies).
    pub radius: f64,
    /// The curvature `1/R` (mm^-1; a mesh's: of that bounding sphere, not of its surface).
    pub curvature: f64,
    /// `sigma_a` at which the Jacobian is taken (mm^-1).
    pub sigma_a: f64,
    /// `sigma_s` at which the Jacobian is taken (mm^-1).
    pub sigma_s: f64,
    /// The pixel noise, as a standard deviation.
    pub noise: f64,
    /// The largest pixel value of the image.
    pub image_max: f64,
    /// The number of sphere pixels.
    pub pixels: usize,
    /// The Fisher information for `(sigma_a, sigma_s)`, row-major (mm^2).
    pub fisher: [f64; 4],
    /// The Cramer-Rao lower bound on the standard deviation of `sigma_a` (mm^-1).
    pub crb_sigma_a: f64,
    /// The Cramer-Rao lower bound on the standard deviation of `sigma_s` (mm^-1).
    pub crb_sigma_s: f64,
    /// The bounds relative to the coefficients: the standard deviations of `ln sigma_a`, `ln sigma_s`.
    pub relative_crb: [f64; 2],
    /// The correlation of the two estimates at the bound.
    pub correlation: f64,
    /// The condition number of the Fisher information in log space (largest over smallest eigenvalue).
    pub condition_number: f64,
    /// The exposure: `known` (a calibrated image), or `free` (estimated with the coefficients).
    pub exposure: &'static str,
}

/// The sensitivity of the image of `scene` to `material`'s coefficients under the `model`, for a pixel
/// noise of `noise_fraction` times the image maximum; with `exposure_free`, of an image whose
/// exposure is estimated with the coefficients (a photograph of an uncalibrated camera).
pub fn analyse(
    scene: &Scene,
    model: BssrdfKind,
    material: &Material,
    noise_fraction: f64,
    integrator: IntegratorConfig,
    exposure_free: bool,
) -> Result<Sensitivity, SensitivityError> {
    noise_check(noise_fraction)?;
    let image = BssrdfImage::new(scene, model, integrator, material)?;
    Ok(analyse_model(
        &image,
        model,
        material,
        noise_fraction,
        exposure_free,
    ))
}

/// The sensitivity of the image predicted by any forward model (its exact Jacobian at `material`) for a
/// pixel noise of `noise_fraction` times the image maximum; `model` labels the result. With
/// `exposure_free`, the image is `k L` with `k` estimated too: the information of the coefficients is
/// the Schur complement `I - I_k I_k^T / I_kk` of the whole information in `(sigma_a, sigma_s, ln k)`
/// (`dL/d ln k = L` at `k = 1`), never larger.
pub fn analyse_model<F: ImageModel>(
    forward: &F,
    model: BssrdfKind,
    material: &Material,
    noise_fraction: f64,
    exposure_free: bool,
) -> Sensitivity {
    let (values, jacobian) = forward.value_and_jacobian(material);
    let mask = forward.scene().object_mask();
    let image_max = (0..values.len())
        .filter(|&k| mask[k])
        .fold(0.0f64, |m, k| m.max(values[k]));
    let noise = noise_fraction * image_max;
    // 1. J^T J over the sphere pixels, for (sigma_a, sigma_s).
    let mut jtj = Matrix2::zeros();
    let (mut jl, mut ll) = ([0.0f64; 2], 0.0f64);
    let mut pixels = 0;
    for k in (0..values.len()).filter(|&k| mask[k]) {
        let j = jacobian[k];
        for a in 0..2 {
            for b in 0..2 {
                jtj[(a, b)] += j[a] * j[b];
            }
            jl[a] += j[a] * values[k];
        }
        ll += values[k] * values[k];
        pixels += 1;
    }
    // 2. With the exposure free: less what the exposure explains.
    if exposure_free && ll > 0.0 {
        for a in 0..2 {
            for b in 0..2 {
                jtj[(a, b)] -= jl[a] * jl[b] / ll;
            }
        }
    }
    let fisher = jtj / (noise * noise);
    let b = Bounds::of(&fisher, [material.sigma_a, material.sigma_s]);
    Sensitivity {
        model,
        radius: forward.scene().body.bounding_radius(),
        curvature: 1.0 / forward.scene().body.bounding_radius(),
        sigma_a: material.sigma_a,
        sigma_s: material.sigma_s,
        noise,
        image_max,
        pixels,
        fisher: [
            fisher[(0, 0)],
            fisher[(0, 1)],
            fisher[(1, 0)],
            fisher[(1, 1)],
        ],
        crb_sigma_a: b.crb[0],
        crb_sigma_s: b.crb[1],
        relative_crb: b.relative,
        correlation: b.correlation,
        condition_number: b.condition_number,
        exposure: if exposure_free { "free" } else { "known" },
    }
}

/// The Cramer-Rao bounds of a Fisher information for `(sigma_a, sigma_s)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    /// The bounds on the standard deviations of `sigma_a`, `sigma_s` (infinite where `I` is singular).
    crb: [f64; 2],
    /// Relative to the coefficients (the standard deviations of `ln sigma`).
    relative: [f64; 2],
    /// The correlation at the bound.
    correlation: f64,
    /// The condition number of the information in log space.
    condition_number: f64,
}

impl Bounds {
    /// `cov >= I^-1`, and the condition number of `I_log = D I D`, `D = diag(sigma)`.
    fn of(fisher: &Matrix2<f64>, sigma: [f64; 2]) -> Self {
        // 1. The bounds: the inverse of the Fisher information (infinite where it is singular).
        let (crb, correlation) = match fisher.try_inverse() {
            Some(cov) => {
                // A covariance has non-negative diagonal entries; the clamps only guard rounding.
                let (va, vs) = (cov[(0, 0)].max(0.0), cov[(1, 1)].max(0.0));
                ([va.sqrt(), vs.sqrt()], cov[(0, 1)] / (va * vs).sqrt())
            }
            None => ([f64::INFINITY; 2], f64::NAN),
        };
        // 2. Log space: I_log = D I D with D = diag(sigma).
        let d = Matrix2::new(sigma[0], 0.0, 0.0, sigma[1]);
        let eigen = (d * fisher * d).symmetric_eigenvalues();
        let (lo, hi) = (eigen.min(), eigen.max());
        Self {
            crb,
            relative: [crb[0] / sigma[0], crb[1] / sigma[1]],
            correlation,
            condition_number: if lo > 0.0 { hi / lo } else { f64::INFINITY },
        }
    }
}

/// What a set of images (a design: several radii, views or light directions) says about one material:
/// the images' noises are independent, so the Fisher information of the set is the sum of its
/// members', `I = sum_i J_i^T J_i / sigma_n,i^2`, and its bounds are never worse than the best member's
/// (adding information can only shrink `I^-1`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SetSensitivity {
    /// The members' labels (a radius, or a scene file), in order.
    pub members: Vec<String>,
    /// The model.
    pub model: BssrdfKind,
    /// `sigma_a` at which the Jacobians are taken (mm^-1).
    pub sigma_a: f64,
    /// `sigma_s` (mm^-1).
    pub sigma_s: f64,
    /// The pixel noise of each member, as a fraction of its own image maximum.
    pub noise_fraction: f64,
    /// The summed Fisher information for `(sigma_a, sigma_s)`, row-major (mm^2).
    pub fisher: [f64; 4],
    /// The Cramer-Rao bound on the standard deviation of `sigma_a` (mm^-1).
    pub crb_sigma_a: f64,
    /// The bound on `sigma_s` (mm^-1).
    pub crb_sigma_s: f64,
    /// The bounds relative to the coefficients.
    pub relative_crb: [f64; 2],
    /// The correlation of the two estimates at the bound.
    pub correlation: f64,
    /// The condition number of the information in log space.
    pub condition_number: f64,
    /// The exposure of every member: `known`, or `free` (each its own, estimated).
    pub exposure: &'static str,
}

impl SetSensitivity {
    /// The larger of the two relative bounds.
    pub fn worst_relative_crb(&self) -> f64 {
        self.relative_crb[0].max(self.relative_crb[1])
    }
}

/// The sensitivity of a set of images from its members' ([`analyse`] of each, at the same material,
/// model and noise fraction), labelled `labels`.
pub fn combine(
    members: &[Sensitivity],
    labels: &[String],
    noise_fraction: f64,
) -> Result<SetSensitivity, SensitivityError> {
    let Some(first) = members.first() else {
        return Err(SensitivityError::Design(
            "a set needs at least one image".to_string(),
        ));
    };
    if let Some(m) = members.iter().find(|m| {
        m.model != first.model
            || m.sigma_a != first.sigma_a
            || m.sigma_s != first.sigma_s
            || m.exposure != first.exposure
    }) {
        return Err(SensitivityError::Design(format!(
            "the members of a set must share the model, the material and the exposure's role: {} at ({}, {}), exposure {}, beside {} at ({}, {}), exposure {}",
            m.model,
            m.sigma_a,
            m.sigma_s,
            m.exposure,
            first.model,
            first.sigma_a,
            first.sigma_s,
            first.exposure
        )));
    }
    let mut fisher = Matrix2::zeros();
    for m in members {
        fisher += Matrix2::new(m.fisher[0], m.fisher[1], m.fisher[2], m.fisher[3]);
    }
    let b = Bounds::of(&fisher, [first.sigma_a, first.sigma_s]);
    Ok(SetSensitivity {
        exposure: first.exposure,
        members: labels.to_vec(),
        model: first.model,
        sigma_a: first.sigma_a,
        sigma_s: first.sigma_s,
        noise_fraction,
        fisher: [
            fisher[(0, 0)],
            fisher[(0, 1)],
            fisher[(1, 0)],
            fisher[(1, 1)],
        ],
        crb_sigma_a: b.crb[0],
        crb_sigma_s: b.crb[1],
        relative_crb: b.relative,
        correlation: b.correlation,
        condition_number: b.condition_number,
    })
}

/// One candidate image of a design search (or a member of a set): a label and its scene.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The label in tables (`R10` for a radius, or a scene file's name).
    pub label: String,
    /// The scene (its sphere, camera and light; `eta` and `g` are the material's).
    pub scene: Scene,
}

impl Candidate {
    /// The image of `scene`, labelled `label`: its light must be directional (the BSSRDF models'
    /// forward model).
    pub fn new(label: impl Into<String>, scene: Scene) -> Result<Self, SensitivityError> {
        let label = label.into();
        if scene.directional_light().is_none() {
            return Err(SensitivityError::Design(format!(
                "{label}: the design needs a directional light (the BSSRDF models' forward model)"
            )));
        }
        Ok(Self { label, scene })
    }

    /// The paper's scene of a sphere of radius `radius` (mm) at `size` x `size` pixels, labelled
    /// `R<radius>`.
    pub fn paper(radius: f64, size: usize) -> Result<Self, SensitivityError> {
        if size == 0 {
            return Err(SettingError::new(Key("size"), 0, "must be at least 1 pixel").into());
        }
        let mut scene = Scene::paper_default(radius).map_err(|e| {
            SensitivityError::Setting(SettingError::new(Key("radii"), radius, e.to_string()))
        })?;
        scene.camera.width = size;
        scene.camera.height = size;
        Ok(Self {
            label: format!("R{radius}"),
            scene,
        })
    }
}

/// Check that every candidate describes one material: the same `eta` and `g` in every scene.
fn check_one_material(candidates: &[Candidate]) -> Result<(), SensitivityError> {
    let Some(first) = candidates.first() else {
        return Err(SensitivityError::Design(
            "give at least one candidate image".to_string(),
        ));
    };
    if let Some(c) = candidates
        .iter()
        .find(|c| c.scene.eta != first.scene.eta || c.scene.g != first.scene.g)
    {
        return Err(SensitivityError::Design(format!(
            "candidate {} has eta = {}, g = {} but {} has eta = {}, g = {}: a design measures one material",
            c.label, c.scene.eta, c.scene.g, first.label, first.scene.eta, first.scene.g
        )));
    }
    Ok(())
}

/// The sensitivity of a set of images of one material as one measurement ([`combine`] of
/// [`analyse`] of each, at `sigma` (mm^-1), for a pixel noise of `noise_fraction` times each image's
/// maximum; with `exposure_free`, every image's exposure estimated, one each).
pub fn analyse_set(
    candidates: &[Candidate],
    model: BssrdfKind,
    sigma: [f64; 2],
    noise_fraction: f64,
    integrator: IntegratorConfig,
    exposure_free: bool,
) -> Result<SetSensitivity, SensitivityError> {
    check_one_material(candidates)?;
    let rows = candidates
        .iter()
        .map(|c| {
            let material = Material::new(sigma[0], sigma[1], c.scene.g, c.scene.eta)?;
            analyse(
                &c.scene,
                model,
                &material,
                noise_fraction,
                integrator,
                exposure_free,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let labels: Vec<String> = candidates.iter().map(|c| c.label.clone()).collect();
    combine(&rows, &labels, noise_fraction)
}

/// A design search: every set of `sizes` distinct candidates, evaluated at every material
/// ([`DesignSearch::new`] checks it).
#[derive(Debug, Clone)]
pub struct DesignSearch {
    /// The candidate images.
    pub candidates: Vec<Candidate>,
    /// The numbers of images per design (for example 1, 2, 3).
    pub sizes: Vec<usize>,
    /// The materials `(sigma_a, sigma_s)` (mm^-1) over which the worst bound is taken.
    pub materials: Vec<[f64; 2]>,
    /// The pixel noise of every image, as a fraction of its own maximum.
    pub noise_fraction: f64,
    /// The model whose Jacobian is used.
    pub model: BssrdfKind,
    /// The forward model's integrator.
    pub integrator: IntegratorConfig,
    /// Every image's exposure estimated with the coefficients (photographs of an uncalibrated camera).
    pub exposure_free: bool,
}

impl DesignSearch {
    /// The search of every set of `sizes` of `candidates` (one material), at every material of
    /// `materials` (each valid for the candidates' `eta` and `g`), for a pixel noise of
    /// `noise_fraction` times each image's maximum, with the Jacobians of `model` from the
    /// quadrature's fixed rule of `samples` points; every setting checked.
    pub fn new(
        candidates: Vec<Candidate>,
        sizes: Vec<usize>,
        materials: Vec<[f64; 2]>,
        noise_fraction: f64,
        model: BssrdfKind,
        samples: usize,
        exposure_free: bool,
    ) -> Result<Self, SensitivityError> {
        check_one_material(&candidates)?;
        if let Some(k) = sizes.iter().find(|&&k| k == 0 || k > candidates.len()) {
            return Err(SettingError::new(
                Key("sizes"),
                k,
                format!(
                    "a design of {k} images from {} candidates",
                    candidates.len()
                ),
            )
            .into());
        }
        noise_check(noise_fraction)?;
        if materials.is_empty() {
            return Err(SensitivityError::Design(
                "a design search needs at least one material".to_string(),
            ));
        }
        let scene = &candidates[0].scene;
        for m in &materials {
            Material::new(m[0], m[1], scene.g, scene.eta)?;
        }
        if samples == 0 {
            return Err(SettingError::new(Key("samples"), 0, "must be at least 1").into());
        }
        Ok(Self {
            candidates,
            sizes,
            materials,
            noise_fraction,
            model,
            integrator: IntegratorConfig::of(IntegratorKind::Quadrature, samples),
            exposure_free,
        })
    }
}

/// The object of `design.json`: the search's model, noise, materials and candidates, and every design
/// in rank order.
pub fn design_report(search: &DesignSearch, designs: &[Design]) -> serde_json::Value {
    serde_json::json!({
        "model": search.model,
        "noise_fraction": search.noise_fraction,
        "materials": search.materials,
        "candidates": search.candidates.iter().map(|c| &c.label).collect::<Vec<_>>(),
        "designs": designs,
    })
}

/// One design of a search, with its worst relative bound over the materials.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Design {
    /// The candidates' indices, increasing.
    pub members: Vec<usize>,
    /// Their labels.
    pub labels: Vec<String>,
    /// The largest relative bound over both coefficients and every material: the figure minimised.
    pub worst_relative_crb: f64,
    /// The material where it is reached.
    pub worst_material: [f64; 2],
    /// The set's sensitivity at every material, in the search's order.
    pub materials: Vec<SetSensitivity>,
}

/// Every subset of `0..n` with `k` elements, in lexicographic order.
pub fn subsets(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut current = Vec::with_capacity(k);
    fn extend(
        start: usize,
        n: usize,
        k: usize,
        current: &mut Vec<usize>,
        out: &mut Vec<Vec<usize>>,
    ) {
        if current.len() == k {
            out.push(current.clone());
            return;
        }
        for i in start..n {
            current.push(i);
            extend(i + 1, n, k, current, out);
            current.pop();
        }
    }
    if k > 0 && k <= n {
        extend(0, n, k, &mut current, &mut out);
    }
    out
}

/// Run a design search: one analysis of every candidate at every material (its Jacobian), then every
/// set of the given sizes from the summed information. Returns every design, best (the smallest
/// worst relative bound) first; `progress` is called after each candidate's analyses.
pub fn design_search(
    search: &DesignSearch,
    mut progress: impl FnMut(),
) -> Result<Vec<Design>, SensitivityError> {
    if search.candidates.is_empty() || search.materials.is_empty() {
        return Err(SensitivityError::Design(
            "a design search needs at least one candidate and one material".to_string(),
        ));
    }
    if let Some(k) = search
        .sizes
        .iter()
        .find(|&&k| k == 0 || k > search.candidates.len())
    {
        return Err(SensitivityError::Design(format!(
            "a design of {k} images from {} candidates",
            search.candidates.len()
        )));
    }
    noise_check(search.noise_fraction)?;
    // 1. Every candidate at every material: analyses[c][m].
    let mut analyses = Vec::with_capacity(search.candidates.len());
    for c in &search.candidates {
        let mut row = Vec::with_capacity(search.materials.len());
        for m in &search.materials {
            let material = Material::new(m[0], m[1], c.scene.g, c.scene.eta)?;
            row.push(analyse(
                &c.scene,
                search.model,
                &material,
                search.noise_fraction,
                search.integrator,
                search.exposure_free,
            )?);
        }
        analyses.push(row);
        progress();
    }
    // 2. Every set: the summed information at every material, the worst relative bound.
    let mut designs = Vec::new();
    for &k in &search.sizes {
        for members in subsets(search.candidates.len(), k) {
            let labels: Vec<String> = members
                .iter()
                .map(|&i| search.candidates[i].label.clone())
                .collect();
            let sets = (0..search.materials.len())
                .map(|m| {
                    let rows: Vec<Sensitivity> =
                        members.iter().map(|&i| analyses[i][m].clone()).collect();
                    combine(&rows, &labels, search.noise_fraction)
                })
                .collect::<Result<Vec<_>, _>>()?;
            let (worst, at) = sets
                .iter()
                .enumerate()
                .map(|(m, s)| (s.worst_relative_crb(), m))
                .fold((f64::NEG_INFINITY, 0), |a, b| if b.0 > a.0 { b } else { a });
            designs.push(Design {
                members,
                labels,
                worst_relative_crb: worst,
                worst_material: search.materials[at],
                materials: sets,
            });
        }
    }
    designs.sort_by(|a, b| a.worst_relative_crb.total_cmp(&b.worst_relative_crb));
    Ok(designs)
}

/// Check the radii (at least one, each positive) and the noise of a [`sweep`].
pub fn check_sweep(radii: &[f64], noise_fraction: f64) -> Result<(), SensitivityError> {
    if radii.is_empty() {
        return Err(SettingError::new(Key("radii"), "none", "give at least one radius").into());
    }
    if let Some(r) = radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(SettingError::new(Key("radii"), r, "is not a positive radius (mm)").into());
    }
    noise_check(noise_fraction)
}

/// [`analyse`] for every radius (mm) and model, on the paper's default scene of each radius, at `sigma`
/// (mm^-1), for a pixel noise of `noise_fraction` times each image's maximum (the rows of `sssfit
/// sensitivity`: radius by radius, the models in order), the exposure known or (`exposure_free`)
/// estimated; `progress` is called after each analysis.
pub fn sweep(
    radii: &[f64],
    models: &[BssrdfKind],
    sigma: [f64; 2],
    noise_fraction: f64,
    integrator: IntegratorConfig,
    exposure_free: bool,
    mut progress: impl FnMut(),
) -> Result<Vec<Sensitivity>, SensitivityError> {
    check_sweep(radii, noise_fraction)?;
    let mut out = Vec::new();
    for &radius in radii {
        let scene = Scene::paper_default(radius)?;
        let material = Material::new(sigma[0], sigma[1], scene.g, scene.eta)?;
        for &model in models {
            out.push(analyse(
                &scene,
                model,
                &material,
                noise_fraction,
                integrator,
                exposure_free,
            )?);
            progress();
        }
    }
    Ok(out)
}

/// Every model's set of all the rows of a [`sweep`] as one measurement (`--joint`), labelled
/// `R<radius>`, in the order of the models' first rows.
pub fn joint_sets(
    rows: &[Sensitivity],
    noise_fraction: f64,
) -> Result<Vec<SetSensitivity>, SensitivityError> {
    let mut models: Vec<BssrdfKind> = Vec::new();
    for r in rows {
        if !models.contains(&r.model) {
            models.push(r.model);
        }
    }
    models
        .iter()
        .map(|&model| {
            let members: Vec<Sensitivity> =
                rows.iter().filter(|r| r.model == model).cloned().collect();
            let labels: Vec<String> = members.iter().map(|r| format!("R{}", r.radius)).collect();
            combine(&members, &labels, noise_fraction)
        })
        .collect()
}

//! The image of an analytic BSSRDF: the image integral ([`ImageIntegral`]) of the directional or the
//! classic dipole over a sample set built for a reference material, behind the image-model interface
//! ([`ImageModel`]). Trusted within a factor `e^1.5` of the reference in each coefficient
//! ([`BSSRDF_TRUST`]); re-centred on a new reference by [`BssrdfImage::recentre`]. On a mesh scene the
//! integral is [`MeshIntegral`] with its default quadrature (docs/forward-model.md, "On a mesh"): the
//! integrator settings of the sphere's quadrature do not apply there, and it has no error estimate.

use super::{ForwardError, ImageIntegral, IntegratorConfig, MeshIntegral, MeshQuadrature};
use crate::image_model::ImageModel;
use crate::material::Material;
use crate::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use crate::scalar::Single;
use crate::scene::{Body, Scene};

/// The image of an analytic BSSRDF model: the image integral ([`ImageIntegral`]) of the directional or
/// the classic dipole over a sample set built for a reference material.
#[derive(Debug, Clone)]
pub struct BssrdfImage {
    integral: Integral,
    kind: BssrdfKind,
    reference: Material,
    /// Where a pixel is the mean of `n x n` points ([`Scene::point_scene`]): the scene, whose image
    /// this is, and `n`; the integral is then over the points' scene.
    pixels: Option<Box<(Scene, usize)>>,
}

/// The image integral of a sphere scene or of a mesh scene (both boxed: they differ in size, and a
/// model is moved into every fit's problem).
#[derive(Debug, Clone)]
enum Integral {
    Sphere(Box<ImageIntegral>),
    Mesh(Box<MeshIntegral>),
}

/// The half-width of the trust box of a BSSRDF image, in `ln sigma`: within a factor `e^1.5 = 4.5` of the
/// reference material the sample set stays accurate (docs/fitting.md).
pub const BSSRDF_TRUST: f64 = 1.5;

impl BssrdfImage {
    /// The image of `kind` for `scene`, with the sample set of `config` built for `reference`.
    pub fn new(
        scene: &Scene,
        kind: BssrdfKind,
        config: IntegratorConfig,
        reference: &Material,
    ) -> Result<Self, ForwardError> {
        if let Body::Mesh(m) = &scene.body {
            let mesh =
                MeshIntegral::build(scene, m.mesh.clone(), MeshQuadrature::default(), reference)?;
            return Ok(Self {
                integral: Integral::Mesh(Box::new(mesh)),
                kind,
                reference: *reference,
                pixels: None,
            });
        }
        // A pixel that is the mean of several points: the integral over the points.
        let points = scene.point_scene();
        let integral = ImageIntegral::build_for(
            points.as_ref().map_or(scene, |(p, _)| p),
            config,
            reference,
            crate::progress::Progress::hidden(),
            &[kind],
        )?;
        let mut image = Self::from_integral(integral, kind, reference);
        image.pixels = points.map(|(_, n)| Box::new((scene.clone(), n)));
        Ok(image)
    }

    /// The image of `kind` over an existing forward model built for `reference` (a pixel is its
    /// centre ray's).
    pub fn from_integral(integral: ImageIntegral, kind: BssrdfKind, reference: &Material) -> Self {
        Self {
            integral: Integral::Sphere(Box::new(integral)),
            kind,
            reference: *reference,
            pixels: None,
        }
    }

    /// The image integral and its sample set (`None` on a mesh scene: [`BssrdfImage::mesh_integral`]).
    pub fn integral(&self) -> Option<&ImageIntegral> {
        match &self.integral {
            Integral::Sphere(i) => Some(i.as_ref()),
            Integral::Mesh(_) => None,
        }
    }

    /// The image integral over a mesh (`None` on a sphere scene).
    pub fn mesh_integral(&self) -> Option<&MeshIntegral> {
        match &self.integral {
            Integral::Sphere(_) => None,
            Integral::Mesh(m) => Some(m.as_ref()),
        }
    }

    /// The BSSRDF model.
    pub fn kind(&self) -> BssrdfKind {
        self.kind
    }

    /// The quadrature's estimate of its relative error per pixel at `material`
    /// ([`ImageIntegral::error_estimate`]; `None` for mc and qmc, and on a mesh).
    pub fn error_estimate(&self, material: &Material) -> Option<super::ErrorEstimate> {
        let Integral::Sphere(integral) = &self.integral else {
            return None;
        };
        match self.kind {
            BssrdfKind::Directional => integral.error_estimate(&DirectionalDipole, material),
            BssrdfKind::Dipole => integral.error_estimate(&ClassicDipole, material),
        }
    }

    /// Rebuild the sample set around a new reference material (same scene and integrator settings;
    /// the quadrature keeps what does not depend on the material, and under error control every
    /// pixel's level, [`ImageIntegral::recentred`]; a mesh's quadrature is chosen again for it).
    pub fn recentre(&mut self, reference: &Material) -> Result<(), ForwardError> {
        match &mut self.integral {
            Integral::Sphere(integral) => integral.recentre(reference)?,
            Integral::Mesh(m) => {
                **m = MeshIntegral::build(m.scene(), m.shared_mesh(), *m.settings(), reference)?
            }
        }
        self.reference = *reference;
        Ok(())
    }

    /// The error control at `material` (not the reference): the pixels whose estimated error there
    /// misses `tolerance` get finer rules, the others keep theirs (`ImageIntegral::refine_at`; where
    /// the sample sets are not kept, every rule is chosen again at `material`, which becomes the
    /// reference). Returns the worst estimated errors `[value, gradients]` before the refinement and
    /// whether any rule changed; `None` where there is no error control (mc, qmc, a fixed rule, a mesh).
    pub fn refine(
        &mut self,
        material: &Material,
        tolerance: f64,
    ) -> Result<Option<([f64; 2], bool)>, ForwardError> {
        let Integral::Sphere(integral) = &mut self.integral else {
            return Ok(None);
        };
        if integral.levels.is_none() {
            return Ok(None);
        }
        let refined = match self.kind {
            BssrdfKind::Directional => integral.refine_at(&DirectionalDipole, material, tolerance),
            BssrdfKind::Dipole => integral.refine_at(&ClassicDipole, material, tolerance),
        };
        if let Some((worst, n)) = refined {
            return Ok(Some((worst, n > 0)));
        }
        let factor = integral.config().gradient_factor;
        let Some(estimate) = self.error_estimate(material) else {
            return Ok(None);
        };
        let worst = [estimate.worst_value(), estimate.worst_gradient()];
        let misses = worst[0].max(worst[1] / factor) > tolerance;
        if misses {
            self.rechoose(material)?;
        }
        Ok(Some((worst, misses)))
    }

    /// [`BssrdfImage::recentre`], with the error control's rules chosen again at `reference`
    /// ([`ImageIntegral::rechosen`]; the same as `recentre` with a fixed rule, and on a mesh).
    pub fn rechoose(&mut self, reference: &Material) -> Result<(), ForwardError> {
        match &mut self.integral {
            Integral::Sphere(integral) => **integral = integral.rechosen(reference)?,
            Integral::Mesh(_) => return self.recentre(reference),
        }
        self.reference = *reference;
        Ok(())
    }

    /// The same image with the sample set of `config` built from scratch at `reference` (under error
    /// control every rule chosen there; on a mesh, whose quadrature has no such settings, the same as
    /// [`BssrdfImage::recentre`]).
    pub fn rebuild_with(
        &mut self,
        config: IntegratorConfig,
        reference: &Material,
    ) -> Result<(), ForwardError> {
        match &mut self.integral {
            Integral::Sphere(integral) => {
                **integral = integral.rebuilt(config, reference, &[self.kind])?
            }
            Integral::Mesh(_) => return self.recentre(reference),
        }
        self.reference = *reference;
        Ok(())
    }
}

impl ImageModel for BssrdfImage {
    fn scene(&self) -> &Scene {
        match &self.integral {
            Integral::Sphere(integral) => self.pixels.as_ref().map_or(integral.scene(), |p| &p.0),
            Integral::Mesh(m) => m.scene(),
        }
    }

    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn evaluate<T: Single>(&self, material: &Material<T>) -> Vec<T> {
        let c = material.coefficients();
        let points = match (&self.integral, self.kind) {
            (Integral::Sphere(i), BssrdfKind::Directional) => i.evaluate(&DirectionalDipole, &c),
            (Integral::Sphere(i), BssrdfKind::Dipole) => i.evaluate(&ClassicDipole, &c),
            (Integral::Mesh(m), BssrdfKind::Directional) => m.evaluate(&DirectionalDipole, &c),
            (Integral::Mesh(m), BssrdfKind::Dipole) => m.evaluate(&ClassicDipole, &c),
        };
        match self.pixels.as_deref() {
            None => points,
            Some((scene, n)) => block_means(&points, scene.camera.width, scene.camera.height, *n),
        }
    }

    fn reference(&self) -> &Material {
        &self.reference
    }

    fn trust_box(&self) -> [f64; 2] {
        [BSSRDF_TRUST; 2]
    }
}

/// The means of the `n x n` blocks of `points`, an image of `n w x n h` (row-major): an image of
/// `w x h`.
fn block_means<T: Single>(points: &[T], w: usize, h: usize, n: usize) -> Vec<T> {
    let scale = 1.0 / (n * n) as f64;
    let mut out = vec![T::zero(); w * h];
    for (k, &v) in points.iter().enumerate() {
        let (row, column) = (k / (w * n), k % (w * n));
        out[(row / n) * w + column / n] += v;
    }
    out.iter().map(|&v| v * scale).collect()
}

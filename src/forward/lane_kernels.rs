//! The image integral's lane kernels of a model, compiled once for this crate's own models.
//!
//! [`ImageIntegral::evaluate`] is generic over the model, and a generic function is compiled again in
//! every crate that calls it with a concrete model (rustc shares no generic instances between crates
//! at the optimisation levels of the tests and releases). Its lane kernels are the expensive part to
//! compile: every lane width and instruction set, over `f64` and [`Grad2`], everything inlined. So the
//! generic code reaches them through a trait object, [`ImageKernels`], obtained by [`kernels_of`]: for
//! one of this crate's models ([`BssrdfModel::OWN`]) the object that [`own_kernels`], a non-generic
//! function, returns (its kernels instantiated once, here); for any other model the model itself,
//! whose kernels are then compiled where it is used. The choice is made on a constant of the model's
//! type, so the other branch is never instantiated for it. The results are the same either way.
//!
//! (The BSSRDF batch and column functions do the same through [`BssrdfModel::lane_kernels`], in
//! `crate::models`, which cannot name the image integral.)

use super::{ImageIntegral, PixelGeometry, Sample};
use crate::lanes::Isa;
use crate::material::Coefficients;
use crate::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole, Own};
use crate::scalar::Grad2;

/// The image integral's lane kernels of one model, on the instruction set `isa`, over `f64` and
/// [`Grad2`]. Implemented for every [`BssrdfModel`]; obtained with `kernels_of`.
pub trait ImageKernels: Sync {
    /// Every image pixel's value ([`ImageIntegral::evaluate`] in lanes).
    fn evaluate_f64(&self, fm: &ImageIntegral, c: &Coefficients<f64>, isa: Isa) -> Vec<f64>;
    /// Every image pixel's value and derivatives.
    fn evaluate_grad2(&self, fm: &ImageIntegral, c: &Coefficients<Grad2>, isa: Isa) -> Vec<Grad2>;
    /// One pixel's value from its sample set.
    fn pixel_f64(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients<f64>,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> f64;
    /// One pixel's value and derivatives from its sample set.
    fn pixel_grad2(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients<Grad2>,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> Grad2;
    /// `weight_k S_d,k` of every sample of one pixel, in order.
    fn sample_terms(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> Vec<f64>;
}

impl<M: BssrdfModel> ImageKernels for M {
    fn evaluate_f64(&self, fm: &ImageIntegral, c: &Coefficients<f64>, isa: Isa) -> Vec<f64> {
        fm.evaluate_lanes(self, c, isa)
    }
    fn evaluate_grad2(&self, fm: &ImageIntegral, c: &Coefficients<Grad2>, isa: Isa) -> Vec<Grad2> {
        fm.evaluate_lanes(self, c, isa)
    }
    fn pixel_f64(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients<f64>,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> f64 {
        fm.pixel_lanes(self, c, px, samples, isa)
    }
    fn pixel_grad2(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients<Grad2>,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> Grad2 {
        fm.pixel_lanes(self, c, px, samples, isa)
    }
    fn sample_terms(
        &self,
        fm: &ImageIntegral,
        c: &Coefficients,
        px: &PixelGeometry,
        samples: &[Sample],
        isa: Isa,
    ) -> Vec<f64> {
        fm.sample_terms_lanes(self, c, px, samples, isa)
    }
}

/// Whether `M` is one of this crate's models, as a constant of the type (so that the branch of
/// [`kernels_of`] not taken is not instantiated for it).
struct IsOwn<M>(std::marker::PhantomData<M>);

impl<M: BssrdfModel> IsOwn<M> {
    const YES: bool = M::OWN.is_some();
}

/// The image kernels of `model` (module documentation).
#[inline(always)]
pub(super) fn kernels_of<M: BssrdfModel>(model: &M) -> &dyn ImageKernels {
    if IsOwn::<M>::YES {
        own_kernels(M::OWN)
    } else {
        model
    }
}

/// The image kernels of one of this crate's models, instantiated here (module documentation). Not
/// inlined: inlined into another crate, it would instantiate them there.
#[inline(never)]
fn own_kernels(own: Option<Own>) -> &'static dyn ImageKernels {
    match own.map(Own::kind) {
        Some(BssrdfKind::Directional) => &DirectionalDipole,
        Some(BssrdfKind::Dipole) => &ClassicDipole,
        // `kernels_of` asks only for a model that is one of this crate's.
        None => unreachable!("own_kernels of a model that is not one of this crate's"),
    }
}

//! The number type every model is written over.
//!
//! A model written once for `T: Scalar` runs on plain `f64` (values only, at the cost of hand-written
//! f64 code) and on num-dual's dual numbers (values plus exact derivatives with respect to whatever the
//! caller seeds: `sigma_a` and `sigma_s`, or an upstream parameter they are computed from). Geometry
//! (points, normals, directions) never depends on the coefficients and stays in plain f64
//! ([`glam::DVec3`]); only quantities that depend on the coefficients are of type `T`.

use num_dual::{DualNum, DualNumCopy, DualSVec64};

/// A real number, or a dual number over f64: anything the models can be evaluated on.
///
/// It is a shorthand for `num_dual::DualNum<Primitive = f64> + Copy + Send + Sync`, with a blanket
/// implementation, so every num-dual type over f64 (`f64`, `Dual64`, `DualSVec64<N>`, `Dual2_64`,
/// `HyperDual64`, ...) is a `Scalar`.
pub trait Scalar: DualNum<Primitive = f64> + DualNumCopy {
    /// The real part (the value without its derivatives).
    #[inline]
    fn value(&self) -> f64 {
        self.re()
    }
}

impl<T: DualNum<Primitive = f64> + DualNumCopy> Scalar for T {}

/// A dual number carrying the gradient with respect to two seeded variables, by convention
/// (sigma_a, sigma_s) or (ln sigma_a, ln sigma_s).
pub type Grad2 = DualSVec64<2>;

/// The gradient part of a [`Grad2`] as an array (zeros when nothing was seeded).
#[inline]
pub fn grad2_parts(x: &Grad2) -> [f64; 2] {
    match &x.eps.0 {
        Some(v) => [v[0], v[1]],
        None => [0.0, 0.0],
    }
}

/// Seed `value` as the variable number `index` (0 or 1) of a [`Grad2`].
#[inline]
pub fn grad2_seed(value: f64, index: usize) -> Grad2 {
    Grad2::from_re(value).derivative(index)
}

//! The number types every model is written over.
//!
//! A model is written once, for `T: Scalar`, and runs on
//!
//! | scalar | `T::Real` | what one evaluation gives |
//! |---|---|---|
//! | `f64` | `f64` | one value |
//! | num-dual's dual numbers over f64 (`Dual64`, [`Grad2`], `Dual2_64`, ...) | `f64` | one value and exact derivatives with respect to what the caller seeded |
//! | [`Lanes<W>`](crate::lanes::Lanes) | itself | `W` values at once (one per SIMD lane) |
//! | [`DualLanes<W>`](crate::lanes::DualLanes) | `Lanes<W>` | `W` values and their two derivatives |
//!
//! Geometry (points, normals, directions) never depends on the coefficients: it is of the scalar's
//! [`Real`] type, `f64` (vectors [`glam::DVec3`]) for one query at a time or lanes of f64 for `W`
//! queries at once. Only quantities that depend on the coefficients are of type `T`.
//!
//! A branch of a model is a [`Scalar::select`] on a [`Mask`]: a `bool` for the scalar types, one bit per
//! lane for the lane types, so that the same source takes either side lane by lane. Both sides are
//! computed; the side that is not taken may hold anything, NaN included (the select is a bitwise
//! choice, never an arithmetic blend), so a guard only has to keep the taken side finite.

use glam::DVec3;
use num_dual::{DualNum, DualNumCopy, DualSVec64};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

/// A real number, a dual number over f64, or lanes of either: anything the models can be evaluated on.
///
/// Arithmetic mixes freely with `f64` constants and with the scalar's [`Real`] type (geometry), so a
/// dual number times a geometric quantity costs what it should (no derivatives of the geometry are
/// carried). Every num-dual type over f64 (`f64`, `Dual64`, `DualSVec64<N>`, `Dual2_64`,
/// `HyperDual64`, ...) is a `Scalar` by a blanket implementation, with `Real = f64` and `bool` masks.
pub trait Scalar:
    Copy
    + Send
    + Sync
    + Debug
    + 'static
    + From<f64>
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + Add<<Self as Scalar>::Real, Output = Self>
    + Sub<<Self as Scalar>::Real, Output = Self>
    + Mul<<Self as Scalar>::Real, Output = Self>
    + Div<<Self as Scalar>::Real, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// The type of the values and of the geometry: `f64`, or lanes of f64.
    type Real: Real;

    /// The real part (the value without its derivatives).
    fn value(&self) -> Self::Real;

    /// A constant: `x` with zero derivatives.
    fn constant(x: Self::Real) -> Self;

    /// The square root.
    fn sqrt(self) -> Self;

    /// `1 / x`.
    fn recip(self) -> Self;

    /// `1 / sqrt(x)`: one square root and one division, also for the derivatives.
    #[inline(always)]
    fn rsqrt(self) -> Self {
        self.sqrt().recip()
    }

    /// `(sqrt(x), 1 / sqrt(x))`, the second the reciprocal of the first, bit for bit. The dual lanes
    /// take one square root and one division for both values and all their derivatives (`sqrt` and
    /// `recip` one after the other would take a division more).
    #[inline(always)]
    fn sqrt_and_recip(self) -> (Self, Self) {
        let s = self.sqrt();
        (s, s.recip())
    }

    /// `e^x`.
    fn exp(self) -> Self;

    /// `a` where `mask` is set and `b` elsewhere (lane by lane for the lane types).
    fn select(mask: <Self::Real as Real>::Mask, a: Self, b: Self) -> Self;
}

/// The mask type of a scalar's comparisons: `bool`, or one bit per lane.
pub type MaskOf<T> = <<T as Scalar>::Real as Real>::Mask;

/// The outcome of a comparison: `bool` for one value, one flag per lane for lanes.
pub trait Mask:
    Copy
    + Send
    + Sync
    + Debug
    + PartialEq
    + 'static
    + BitAnd<Output = Self>
    + BitOr<Output = Self>
    + Not<Output = Self>
{
    /// Whether any lane is set.
    fn any(self) -> bool;
    /// Whether every lane is set.
    fn all(self) -> bool;
}

impl Mask for bool {
    #[inline(always)]
    fn any(self) -> bool {
        self
    }
    #[inline(always)]
    fn all(self) -> bool {
        self
    }
}

/// The real numbers of the geometry: `f64`, or lanes of f64. A `Real` is a [`Scalar`] without
/// derivatives (its own real type), with comparisons that give masks and a 3-vector type.
///
/// `max`, `min` and `clamp` are comparisons and selects (`if a > b { a } else { b }`), the same for
/// one value and for lanes, so that the lane and scalar paths compute the same bits; NaN passes through
/// `clamp` as it does through `f64::clamp`.
pub trait Real: Scalar<Real = Self> {
    /// The outcome of a comparison.
    type Mask: Mask;
    /// A 3-vector of this type.
    type Vec3: Vector<Real = Self>;
    /// How many values it holds (1 for `f64`, `W` for [`crate::lanes::Lanes<W>`]).
    const LANES: usize;

    /// `self > other`.
    fn gt(self, other: impl Into<Self>) -> Self::Mask;
    /// `self >= other`.
    fn ge(self, other: impl Into<Self>) -> Self::Mask;
    /// `self < other`.
    fn lt(self, other: impl Into<Self>) -> Self::Mask;
    /// `self <= other`.
    fn le(self, other: impl Into<Self>) -> Self::Mask;
    /// `self == other`.
    fn eq(self, other: impl Into<Self>) -> Self::Mask;

    /// `(sin x, cos x)`: libm's for `f64`, a polynomial on lanes ([`crate::lanes::sin_cos_lanes`]).
    fn sin_cos(self) -> (Self, Self);

    /// `e^x - 1`: libm's for `f64`, a polynomial on lanes ([`crate::lanes::exp_m1_lanes`]).
    fn exp_m1(self) -> Self;

    /// `(e^x, e^x - 1)`; on lanes the second reuses the first away from 0 (one `exp`, not two).
    #[inline(always)]
    fn exp_and_exp_m1(self) -> (Self, Self) {
        (self.exp(), self.exp_m1())
    }

    /// `f(0)` in the first lane, `f(1)` in the second, ...
    fn from_lanes(f: impl Fn(usize) -> f64) -> Self;

    /// The value of lane `i`.
    fn at(self, i: usize) -> f64;

    /// The larger of the two (`other` when they compare equal or either is NaN).
    #[inline(always)]
    fn max(self, other: impl Into<Self>) -> Self {
        let other = other.into();
        Self::select(self.gt(other), self, other)
    }

    /// The smaller of the two (`other` when they compare equal or either is NaN).
    #[inline(always)]
    fn min(self, other: impl Into<Self>) -> Self {
        let other = other.into();
        Self::select(self.lt(other), self, other)
    }

    /// `self` clamped to `[lo, hi]`; NaN stays NaN.
    #[inline(always)]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        let x = Self::select(self.lt(lo), lo.into(), self);
        Self::select(x.gt(hi), hi.into(), x)
    }
}

/// A 3-vector of [`Real`]s: [`glam::DVec3`] for `f64`, or three lane vectors.
pub trait Vector:
    Copy
    + Send
    + Sync
    + Debug
    + PartialEq
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + Mul<<Self as Vector>::Real, Output = Self>
    + Div<<Self as Vector>::Real, Output = Self>
{
    /// The type of the components.
    type Real: Real<Vec3 = Self>;

    /// The same vector in every lane.
    fn splat(v: DVec3) -> Self;

    /// The dot product.
    fn dot(self, other: Self) -> Self::Real;

    /// The vector of lane `i`.
    fn at(self, i: usize) -> DVec3;

    /// `a` where `mask` is set and `b` elsewhere.
    fn select(mask: <Self::Real as Real>::Mask, a: Self, b: Self) -> Self;

    /// The squared length.
    #[inline(always)]
    fn length_squared(self) -> Self::Real {
        self.dot(self)
    }

    /// The length.
    #[inline(always)]
    fn length(self) -> Self::Real {
        self.length_squared().sqrt()
    }
}

impl<T: DualNum<Primitive = f64> + DualNumCopy> Scalar for T {
    type Real = f64;

    #[inline(always)]
    fn value(&self) -> f64 {
        self.re()
    }
    #[inline(always)]
    fn constant(x: f64) -> Self {
        T::from(x)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        DualNum::sqrt(&self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        DualNum::recip(&self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        DualNum::exp(&self)
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
}

/// A scalar of one value at a time: `f64` or a num-dual number over f64, with every function of
/// num-dual (`ln`, `powi`, ...). The image models ([`crate::image_model::ImageModel`]), the fits and the
/// path model are written over it; the BSSRDF models over the wider [`Scalar`], which includes lanes.
///
/// Both traits name `sqrt`, `exp` and `recip`; on a `T: Single` a method call picks [`Scalar`]'s (it
/// takes `self` by value, num-dual's by reference), and the two compute the same.
pub trait Single: Scalar<Real = f64> + DualNum<Primitive = f64> + DualNumCopy {}

impl<T: DualNum<Primitive = f64> + DualNumCopy> Single for T {}

impl Real for f64 {
    type Mask = bool;
    type Vec3 = DVec3;
    const LANES: usize = 1;

    #[inline(always)]
    fn gt(self, other: impl Into<f64>) -> bool {
        self > other.into()
    }
    #[inline(always)]
    fn ge(self, other: impl Into<f64>) -> bool {
        self >= other.into()
    }
    #[inline(always)]
    fn lt(self, other: impl Into<f64>) -> bool {
        self < other.into()
    }
    #[inline(always)]
    fn le(self, other: impl Into<f64>) -> bool {
        self <= other.into()
    }
    #[inline(always)]
    fn eq(self, other: impl Into<f64>) -> bool {
        self == other.into()
    }
    #[inline(always)]
    fn sin_cos(self) -> (f64, f64) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn exp_m1(self) -> f64 {
        f64::exp_m1(self)
    }
    #[inline(always)]
    fn from_lanes(f: impl Fn(usize) -> f64) -> f64 {
        f(0)
    }
    #[inline(always)]
    fn at(self, _: usize) -> f64 {
        self
    }
}

impl Vector for DVec3 {
    type Real = f64;

    #[inline(always)]
    fn splat(v: DVec3) -> Self {
        v
    }
    #[inline(always)]
    fn dot(self, other: Self) -> f64 {
        DVec3::dot(self, other)
    }
    #[inline(always)]
    fn at(self, _: usize) -> DVec3 {
        self
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
}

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

/// A [`Grad2`] from its value and its two derivatives.
#[inline]
pub fn grad2_from_parts(value: f64, gradient: [f64; 2]) -> Grad2 {
    Grad2::new(
        value,
        num_dual::Derivative::some(nalgebra::SVector::<f64, 2>::from(gradient)),
    )
}

//! The lanes as the number types the models are written over: [`Lanes`] as a [`Scalar`] and a
//! [`Real`], its transcendental functions the vectorisable polynomials of `exp.rs` and `trig.rs`.

use super::exp::exp_lanes;
use super::real::{LaneMask, Lanes, Vec3};
use super::trig::{exp_and_exp_m1_lanes, exp_m1_lanes, sin_cos_lanes};
use crate::scalar::{Real, Scalar};

impl<const W: usize> Scalar for Lanes<W> {
    type Real = Self;

    #[inline(always)]
    fn value(&self) -> Self {
        *self
    }
    #[inline(always)]
    fn constant(x: Self) -> Self {
        x
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        self.map(|a| 1.0 / a)
    }
    #[inline(always)]
    fn rsqrt(self) -> Self {
        self.map(|a| 1.0 / a.sqrt())
    }
    /// The vectorisable polynomial `exp` of [`super::exp`] (within 1 ulp of libm).
    #[inline(always)]
    fn exp(self) -> Self {
        exp_lanes(self)
    }
    #[inline(always)]
    fn select(mask: LaneMask<W>, a: Self, b: Self) -> Self {
        mask.choose(a, b)
    }
}

impl<const W: usize> Real for Lanes<W> {
    type Mask = LaneMask<W>;
    type Vec3 = Vec3<W>;
    const LANES: usize = W;

    #[inline(always)]
    fn gt(self, other: impl Into<Self>) -> LaneMask<W> {
        self.test(other.into(), |a, b| a > b)
    }
    #[inline(always)]
    fn ge(self, other: impl Into<Self>) -> LaneMask<W> {
        self.test(other.into(), |a, b| a >= b)
    }
    #[inline(always)]
    fn lt(self, other: impl Into<Self>) -> LaneMask<W> {
        self.test(other.into(), |a, b| a < b)
    }
    #[inline(always)]
    fn le(self, other: impl Into<Self>) -> LaneMask<W> {
        self.test(other.into(), |a, b| a <= b)
    }
    #[inline(always)]
    fn eq(self, other: impl Into<Self>) -> LaneMask<W> {
        self.test(other.into(), |a, b| a == b)
    }
    /// The polynomial [`super::sin_cos_lanes`] (within 2 ulp of libm).
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        sin_cos_lanes(self)
    }
    /// The polynomial [`super::exp_m1_lanes`] (within 2 ulp of libm).
    #[inline(always)]
    fn exp_m1(self) -> Self {
        exp_m1_lanes(self)
    }
    #[inline(always)]
    fn exp_and_exp_m1(self) -> (Self, Self) {
        exp_and_exp_m1_lanes(self)
    }
    #[inline(always)]
    fn from_lanes(f: impl Fn(usize) -> f64) -> Self {
        Lanes(std::array::from_fn(f))
    }
    #[inline(always)]
    fn at(self, i: usize) -> f64 {
        self.0[i]
    }
}

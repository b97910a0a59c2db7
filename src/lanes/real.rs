//! `W` lanes of f64, their masks and their 3-vectors.
//!
//! Every operation is a loop over the lanes of a fixed-size array, marked `#[inline(always)]`: inlined
//! into a function compiled for AVX2 or AVX-512 (see [`super::Isa`]), each loop becomes one vector
//! instruction, and the same source compiles to SSE2 pairs in the baseline build. The arithmetic
//! operators never fuse a multiplication and an addition, so the lanes compute the same bits as the
//! scalar f64 code on every instruction set; only [`Lanes::mul_add`] fuses, at the widths whose
//! instruction set has FMA, and it is used inside the lane types alone (the derivatives of the dual
//! lanes, the polynomial of `exp`).

// Indexed loops over the lanes of fixed-size arrays are the form the vectoriser handles best.
#![allow(clippy::needless_range_loop)]

use crate::scalar::{Mask, Vector};
use glam::DVec3;
use std::ops::{
    Add, AddAssign, BitAnd, BitOr, Div, DivAssign, Mul, MulAssign, Neg, Not, Sub, SubAssign,
};

/// `W` f64 values, one per SIMD lane.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// A mask over `W` lanes: all bits set in a lane that is selected, none elsewhere (bitwise selects
/// are what vectorises best, and they pass any bits, NaN included, through unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(transparent)]
pub struct LaneMask<const W: usize>(pub [u64; W]);

impl<const W: usize> Lanes<W> {
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Lanes([x; W])
    }

    /// `f` applied to every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f(self.0[i]);
        }
        Lanes(out)
    }

    /// `f` applied lane by lane to two lane vectors.
    #[inline(always)]
    pub fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f(self.0[i], other.0[i]);
        }
        Lanes(out)
    }

    /// The mask of the lanes where `f` holds.
    #[inline(always)]
    pub fn test(self, other: Self, f: impl Fn(f64, f64) -> bool) -> LaneMask<W> {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = if f(self.0[i], other.0[i]) {
                u64::MAX
            } else {
                0
            };
        }
        LaneMask(out)
    }

    /// The sum of the lanes, in a fixed order (pairwise), so that it is the same on every run.
    #[inline(always)]
    pub fn sum(self) -> f64 {
        let mut v = self.0;
        let mut n = W;
        while n > 1 {
            let half = n / 2;
            for i in 0..half {
                v[i] += v[i + half];
            }
            if n % 2 == 1 {
                v[0] += v[n - 1];
            }
            n = half;
        }
        v[0]
    }

    /// `self * b + c`, with one rounding where the lanes fill the vector register of an instruction set
    /// that has fused multiply-adds (4 lanes: AVX2 and FMA, 8: AVX-512), and with two roundings in the
    /// baseline's 2 lanes (SSE2 has no FMA: a fused one there would be a libm call per lane). Used only
    /// inside the lane types (the derivatives of a product or a quotient, the polynomial of `exp`), so
    /// the models' values and geometry keep the bits of the scalar code; the results of one width are
    /// the same on every run.
    #[inline(always)]
    pub fn mul_add(self, b: Self, c: Self) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = if Self::FUSED {
                self.0[i].mul_add(b.0[i], c.0[i])
            } else {
                self.0[i] * b.0[i] + c.0[i]
            };
        }
        Lanes(out)
    }

    /// Whether [`mul_add`](Self::mul_add) fuses at this width.
    pub const FUSED: bool = W >= 4;

    /// The lanes as raw bits.
    #[inline(always)]
    pub fn to_bits(self) -> [u64; W] {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = self.0[i].to_bits();
        }
        out
    }

    /// Lanes from raw bits.
    #[inline(always)]
    pub fn from_bits(bits: [u64; W]) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f64::from_bits(bits[i]);
        }
        Lanes(out)
    }
}

impl<const W: usize> LaneMask<W> {
    /// The mask with every lane set to `flag`.
    #[inline(always)]
    pub fn splat(flag: bool) -> Self {
        LaneMask([if flag { u64::MAX } else { 0 }; W])
    }

    /// Whether lane `i` is set.
    #[inline(always)]
    pub fn lane(self, i: usize) -> bool {
        self.0[i] != 0
    }

    /// `a` where the mask is set and `b` elsewhere, bit for bit.
    #[inline(always)]
    pub fn choose(self, a: Lanes<W>, b: Lanes<W>) -> Lanes<W> {
        let (a, b) = (a.to_bits(), b.to_bits());
        let mut out = [0; W];
        for i in 0..W {
            out[i] = (a[i] & self.0[i]) | (b[i] & !self.0[i]);
        }
        Lanes::from_bits(out)
    }
}

impl<const W: usize> BitAnd for LaneMask<W> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = self.0[i] & o.0[i];
        }
        LaneMask(out)
    }
}

impl<const W: usize> BitOr for LaneMask<W> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = self.0[i] | o.0[i];
        }
        LaneMask(out)
    }
}

impl<const W: usize> Not for LaneMask<W> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = !self.0[i];
        }
        LaneMask(out)
    }
}

impl<const W: usize> Mask for LaneMask<W> {
    #[inline(always)]
    fn any(self) -> bool {
        self.0.iter().fold(0, |a, &m| a | m) != 0
    }
    #[inline(always)]
    fn all(self) -> bool {
        self.0.iter().fold(u64::MAX, |a, &m| a & m) != 0
    }
}

impl<const W: usize> From<f64> for Lanes<W> {
    #[inline(always)]
    fn from(x: f64) -> Self {
        Lanes::splat(x)
    }
}

/// The arithmetic operators lane by lane, with another lane vector and with an f64 constant.
macro_rules! lane_ops {
    ($($tr:ident $f:ident $atr:ident $af:ident $op:tt),*) => {$(
        impl<const W: usize> $tr for Lanes<W> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
        impl<const W: usize> $tr<f64> for Lanes<W> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: f64) -> Self {
                self.map(|a| a $op o)
            }
        }
        impl<const W: usize> $tr<Lanes<W>> for f64 {
            type Output = Lanes<W>;
            #[inline(always)]
            fn $f(self, o: Lanes<W>) -> Lanes<W> {
                o.map(|b| self $op b)
            }
        }
        impl<const W: usize> $atr for Lanes<W> {
            #[inline(always)]
            fn $af(&mut self, o: Self) {
                *self = *self $op o;
            }
        }
    )*};
}
lane_ops!(
    Add add AddAssign add_assign +,
    Sub sub SubAssign sub_assign -,
    Mul mul MulAssign mul_assign *,
    Div div DivAssign div_assign /
);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

/// A 3-vector of lanes: `W` vectors, one per lane, stored by component (structure of arrays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vec3<const W: usize> {
    /// The x components.
    pub x: Lanes<W>,
    /// The y components.
    pub y: Lanes<W>,
    /// The z components.
    pub z: Lanes<W>,
}

impl<const W: usize> Vec3<W> {
    /// The vector of lane `i`.
    #[inline(always)]
    pub fn lane(&self, i: usize) -> DVec3 {
        DVec3::new(self.x.0[i], self.y.0[i], self.z.0[i])
    }

    /// The vectors of `f(0), f(1), ...` in the lanes.
    #[inline(always)]
    pub fn from_fn(f: impl Fn(usize) -> DVec3) -> Self {
        let mut v = Vec3::splat(DVec3::ZERO);
        for i in 0..W {
            let d = f(i);
            (v.x.0[i], v.y.0[i], v.z.0[i]) = (d.x, d.y, d.z);
        }
        v
    }
}

macro_rules! vec3_ops {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<const W: usize> $tr for Vec3<W> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Vec3 { x: self.x $op o.x, y: self.y $op o.y, z: self.z $op o.z }
            }
        }
    )*};
}
vec3_ops!(Add add +, Sub sub -);

macro_rules! vec3_scale {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<const W: usize> $tr<Lanes<W>> for Vec3<W> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Lanes<W>) -> Self {
                Vec3 { x: self.x $op o, y: self.y $op o, z: self.z $op o }
            }
        }
        impl<const W: usize> $tr<f64> for Vec3<W> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: f64) -> Self {
                Vec3 { x: self.x $op o, y: self.y $op o, z: self.z $op o }
            }
        }
    )*};
}
vec3_scale!(Mul mul *, Div div /);

impl<const W: usize> Neg for Vec3<W> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Vec3 {
            x: -self.x,
            y: -self.y,
            z: -self.z,
        }
    }
}

impl<const W: usize> Vector for Vec3<W> {
    type Real = Lanes<W>;

    #[inline(always)]
    fn splat(v: DVec3) -> Self {
        Vec3 {
            x: Lanes::splat(v.x),
            y: Lanes::splat(v.y),
            z: Lanes::splat(v.z),
        }
    }
    /// `x x' + y y' + z z'`, in the order of glam's `DVec3::dot` (the same bits).
    #[inline(always)]
    fn dot(self, o: Self) -> Lanes<W> {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline(always)]
    fn at(self, i: usize) -> DVec3 {
        self.lane(i)
    }
    #[inline(always)]
    fn select(mask: LaneMask<W>, a: Self, b: Self) -> Self {
        Vec3 {
            x: mask.choose(a.x, b.x),
            y: mask.choose(a.y, b.y),
            z: mask.choose(a.z, b.z),
        }
    }
}

//! A dual number over lanes: `W` values and their two derivatives, each a lane vector.
//!
//! The counterpart of [`Grad2`](crate::scalar::Grad2) for `W` queries at once. The value and the two
//! derivatives are stored as three lane vectors (not `W` dual numbers), so that one quantity of a
//! model takes three registers (AVX2: 4 lanes, 3 of the 16 registers) and every operation is three
//! vector operations at most.

use super::exp::exp_lanes;
use super::real::{LaneMask, Lanes};
use crate::scalar::Scalar;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// `W` dual numbers with two derivatives: `re + eps[0] e_0 + eps[1] e_1`, lane by lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DualLanes<const W: usize> {
    /// The values.
    pub re: Lanes<W>,
    /// The derivatives with respect to the two seeded variables.
    pub eps: [Lanes<W>; 2],
}

impl<const W: usize> DualLanes<W> {
    /// A dual number from its value and its derivatives.
    #[inline(always)]
    pub fn new(re: Lanes<W>, eps: [Lanes<W>; 2]) -> Self {
        DualLanes { re, eps }
    }

    /// The value `re` with the derivatives `eps * f`: the chain rule for a function whose derivative
    /// at `self.re` is `f`.
    #[inline(always)]
    fn chain(self, re: Lanes<W>, f: Lanes<W>) -> Self {
        DualLanes {
            re,
            eps: [self.eps[0] * f, self.eps[1] * f],
        }
    }
}

impl<const W: usize> From<f64> for DualLanes<W> {
    #[inline(always)]
    fn from(x: f64) -> Self {
        DualLanes::constant(Lanes::splat(x))
    }
}

impl<const W: usize> Add for DualLanes<W> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        DualLanes {
            re: self.re + o.re,
            eps: [self.eps[0] + o.eps[0], self.eps[1] + o.eps[1]],
        }
    }
}

impl<const W: usize> Sub for DualLanes<W> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        DualLanes {
            re: self.re - o.re,
            eps: [self.eps[0] - o.eps[0], self.eps[1] - o.eps[1]],
        }
    }
}

impl<const W: usize> Mul for DualLanes<W> {
    type Output = Self;
    /// `(a + a') (b + b') = ab + (a' b + a b')`, as num-dual computes it, with `a' b + (a b')` fused
    /// where the lanes have FMA ([`Lanes::mul_add`]).
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        DualLanes {
            re: self.re * o.re,
            eps: [
                self.eps[0].mul_add(o.re, self.re * o.eps[0]),
                self.eps[1].mul_add(o.re, self.re * o.eps[1]),
            ],
        }
    }
}

impl<const W: usize> Div for DualLanes<W> {
    type Output = Self;
    /// `(a + a') / (b + b') = a/b + (a' - (a/b) b') / b`: the form of num-dual's
    /// `(a' b - a b') / b^2` with one multiplication fewer per derivative, and that one fused where the
    /// lanes have FMA ([`Lanes::mul_add`]).
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = o.re.recip();
        let q = self.re * inv;
        let minus_q = -q;
        DualLanes {
            re: q,
            eps: [
                o.eps[0].mul_add(minus_q, self.eps[0]) * inv,
                o.eps[1].mul_add(minus_q, self.eps[1]) * inv,
            ],
        }
    }
}

impl<const W: usize> Neg for DualLanes<W> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        DualLanes {
            re: -self.re,
            eps: [-self.eps[0], -self.eps[1]],
        }
    }
}

/// Addition and subtraction of a constant (lanes or one f64): only the value changes.
macro_rules! shift_ops {
    ($($rhs:ty),*) => {$(
        impl<const W: usize> Add<$rhs> for DualLanes<W> {
            type Output = Self;
            #[inline(always)]
            fn add(self, o: $rhs) -> Self {
                DualLanes { re: self.re + o, eps: self.eps }
            }
        }
        impl<const W: usize> Sub<$rhs> for DualLanes<W> {
            type Output = Self;
            #[inline(always)]
            fn sub(self, o: $rhs) -> Self {
                DualLanes { re: self.re - o, eps: self.eps }
            }
        }
        impl<const W: usize> Mul<$rhs> for DualLanes<W> {
            type Output = Self;
            #[inline(always)]
            fn mul(self, o: $rhs) -> Self {
                DualLanes { re: self.re * o, eps: [self.eps[0] * o, self.eps[1] * o] }
            }
        }
        impl<const W: usize> Div<$rhs> for DualLanes<W> {
            type Output = Self;
            #[inline(always)]
            fn div(self, o: $rhs) -> Self {
                DualLanes { re: self.re / o, eps: [self.eps[0] / o, self.eps[1] / o] }
            }
        }
    )*};
}
shift_ops!(f64, Lanes<W>);

impl<const W: usize> AddAssign for DualLanes<W> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const W: usize> SubAssign for DualLanes<W> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const W: usize> MulAssign for DualLanes<W> {
    #[inline(always)]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}

impl<const W: usize> Scalar for DualLanes<W> {
    type Real = Lanes<W>;

    #[inline(always)]
    fn value(&self) -> Lanes<W> {
        self.re
    }
    #[inline(always)]
    fn constant(x: Lanes<W>) -> Self {
        DualLanes {
            re: x,
            eps: [Lanes::splat(0.0); 2],
        }
    }
    /// `sqrt(a + a') = sqrt(a) + a' / (2 sqrt(a))`.
    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, 0.5 / s)
    }
    /// `1 / (a + a') = 1/a - a' / a^2`.
    #[inline(always)]
    fn recip(self) -> Self {
        let r = self.re.recip();
        self.chain(r, -(r * r))
    }
    /// `(a + a')^(-1/2) = a^(-1/2) - a' a^(-3/2) / 2`: one square root and one division.
    #[inline(always)]
    fn rsqrt(self) -> Self {
        let r = self.re.rsqrt();
        self.chain(r, r * r * r * -0.5)
    }
    /// `s = sqrt(a)` and `1/s` with one division: `s' = a' / (2 s)`, `(1/s)' = -s' / s^2`.
    #[inline(always)]
    fn sqrt_and_recip(self) -> (Self, Self) {
        let s = self.re.sqrt();
        let inv = s.recip();
        let half_inv = inv * 0.5;
        let root = self.chain(s, half_inv);
        let minus_inv2 = -(inv * inv);
        let recip = DualLanes {
            re: inv,
            eps: [root.eps[0] * minus_inv2, root.eps[1] * minus_inv2],
        };
        (root, recip)
    }
    /// `exp(a + a') = exp(a) (1 + a')`, with the polynomial `exp` of [`super::exp`].
    #[inline(always)]
    fn exp(self) -> Self {
        let e = exp_lanes(self.re);
        self.chain(e, e)
    }
    #[inline(always)]
    fn select(mask: LaneMask<W>, a: Self, b: Self) -> Self {
        DualLanes {
            re: mask.choose(a.re, b.re),
            eps: [
                mask.choose(a.eps[0], b.eps[0]),
                mask.choose(a.eps[1], b.eps[1]),
            ],
        }
    }
}

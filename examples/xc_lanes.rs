//! Experiment (issue 7): what lane batching would give the forward model's hot loop on this CPU.
//!
//! ```text
//! cargo run --release --example xc_lanes [-- --radius 10 --runs 7]
//! XC_LANES=1 cargo run --release --example xc_lanes     # the same kernel on 1 lane (scalar)
//! ```
//!
//! The library evaluates the directional dipole one sample at a time on a scalar (`f64`) or a scalar
//! dual number (`DualSVec64<2>`). This self-contained experiment evaluates the same image integral, on
//! the same sample set (`ImageIntegral::pixel_samples` of the default quadrature), with the directional
//! dipole's `S_d` rewritten over **8 lanes**: geometry as `[f64; 8]` per component, the coefficient
//! dependent quantities as a lane type `T` that is either plain lanes (`L`, for the image) or a dual
//! number over lanes (`D`: value and two derivatives, each `[f64; 8]`, for the image with its Jacobian),
//! every branch of the model as a lane select, and `exp` either per lane from libm or as a branch-free
//! polynomial that vectorises. The kernel is written once, generic over `T: Lane` (as the library's
//! models are generic over `T: Scalar`), and compiled three times: for the baseline x86-64 target (SSE2,
//! what the release build uses), and under `#[target_feature]` for AVX2 and AVX-512 (chosen at run
//! time, where the CPU has them). Each variant's image and Jacobian are compared with the library's.
//!
//! Nothing here is used by the library; it only measures the design proposed in docs/benchmarks.md
//! ("Cross-check speed comparison").

// Indexed loops over the lanes of fixed-size arrays are the form the auto-vectoriser handles best.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;
use sssfit::derivatives::seed_sigma;
use sssfit::forward::{ImageIntegral, IntegratorConfig};
use sssfit::material::{Coefficients, Material};
use sssfit::models::DirectionalDipole;
use sssfit::scalar::{Grad2, grad2_parts};
use sssfit::scene::Scene;
use std::ops::{Add, Mul, Neg, Sub};
use std::time::Instant;

/// Lanes per evaluation: 8 (one AVX-512 register of f64), or 1 or 4 when built with `XC_LANES=1` or
/// `XC_LANES=4` in the environment (`XC_LANES=1` measures the scalar kernel without num-dual).
const W: usize = match option_env!("XC_LANES") {
    Some(s) => match s.as_bytes() {
        b"1" => 1,
        b"4" => 4,
        _ => 8,
    },
    None => 8,
};

/// `W` plain f64 lanes.
#[derive(Clone, Copy, Debug)]
struct L([f64; W]);

/// A lane mask: all bits set in a lane that is selected (bitwise selects vectorise best).
type Mask = [u64; W];

impl L {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        L([x; W])
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f(self.0[i]);
        }
        L(out)
    }
    #[inline(always)]
    fn zip(self, o: L, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f(self.0[i], o.0[i]);
        }
        L(out)
    }
    #[inline(always)]
    fn cmp(self, f: impl Fn(f64) -> bool) -> Mask {
        let mut out = [0; W];
        for i in 0..W {
            out[i] = if f(self.0[i]) { u64::MAX } else { 0 };
        }
        out
    }
    #[inline(always)]
    fn sel(m: Mask, a: L, b: L) -> L {
        let mut out = [0.0; W];
        for i in 0..W {
            out[i] = f64::from_bits((a.0[i].to_bits() & m[i]) | (b.0[i].to_bits() & !m[i]));
        }
        L(out)
    }
    #[inline(always)]
    fn sum(self) -> f64 {
        self.0.iter().sum()
    }
}

macro_rules! lane_ops {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl $tr for L {
            type Output = L;
            #[inline(always)]
            fn $f(self, o: L) -> L { self.zip(o, |a, b| a $op b) }
        }
        impl $tr<f64> for L {
            type Output = L;
            #[inline(always)]
            fn $f(self, o: f64) -> L { self.map(|a| a $op o) }
        }
    )*};
}
lane_ops!(Add add +, Sub sub -, Mul mul *);

impl Neg for L {
    type Output = L;
    #[inline(always)]
    fn neg(self) -> L {
        self.map(|a| -a)
    }
}

#[inline(always)]
fn not(a: Mask) -> Mask {
    let mut out = [0; W];
    for i in 0..W {
        out[i] = !a[i];
    }
    out
}

#[inline(always)]
fn mask_and(a: Mask, b: Mask) -> Mask {
    let mut out = [0; W];
    for i in 0..W {
        out[i] = a[i] & b[i];
    }
    out
}

/// Branch-free `exp` on lanes (Cody-Waite reduction by ln 2, Taylor polynomial of degree 13 on
/// |r| <= ln2 / 2, scaling by 2^n through the exponent bits); relative error about 2e-16; 0 below
/// -708. Written as whole-lane steps, each of which the compiler vectorises.
#[inline(always)]
fn exp_poly(x: L) -> L {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer
    let xc = x.map(|v| v.clamp(-708.0, 709.0));
    let t = xc * LOG2E + SHIFT;
    let n = t - SHIFT;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let mut p = L::splat(1.0 / 6_227_020_800.0);
    for k in (0..13).rev() {
        // coefficients 1/k!, k = 12..0
        p = p * r + INV_FACT[k];
    }
    let mut scale = [0.0; W];
    for i in 0..W {
        scale[i] = f64::from_bits(t.0[i].to_bits().wrapping_add(1023) << 52);
    }
    let y = p * L(scale);
    L::sel(x.cmp(|v| v < -708.0), L::splat(0.0), y)
}

const INV_FACT: [f64; 13] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
];

/// What the generic lane kernel needs of its number type (the lane counterpart of `Scalar`).
trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + Add<L, Output = Self>
    + Mul<L, Output = Self>
    + Add<f64, Output = Self>
    + Mul<f64, Output = Self>
{
    fn lanes(x: L) -> Self;
    fn value(&self) -> L;
    fn sqrt(self) -> Self;
    fn recip(self) -> Self;
    fn exp<const POLY: bool>(self) -> Self;
    fn select(m: Mask, a: Self, b: Self) -> Self;
    /// The sums over the lanes of the value and of the two derivatives.
    fn sums(self) -> [f64; 3];
}

#[inline(always)]
fn exp_lanes<const POLY: bool>(x: L) -> L {
    if POLY { exp_poly(x) } else { x.map(f64::exp) }
}

impl Lane for L {
    #[inline(always)]
    fn lanes(x: L) -> Self {
        x
    }
    #[inline(always)]
    fn value(&self) -> L {
        *self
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
    fn exp<const POLY: bool>(self) -> Self {
        exp_lanes::<POLY>(self)
    }
    #[inline(always)]
    fn select(m: Mask, a: Self, b: Self) -> Self {
        L::sel(m, a, b)
    }
    #[inline(always)]
    fn sums(self) -> [f64; 3] {
        [self.sum(), 0.0, 0.0]
    }
}

/// A dual number over lanes: value and the derivatives with respect to (sigma_a, sigma_s).
#[derive(Clone, Copy, Debug)]
struct D {
    v: L,
    a: L,
    s: L,
}

impl D {
    #[inline(always)]
    fn of(x: &Grad2) -> D {
        let [a, s] = grad2_parts(x);
        D {
            v: L::splat(x.re),
            a: L::splat(a),
            s: L::splat(s),
        }
    }
}

impl Add for D {
    type Output = D;
    #[inline(always)]
    fn add(self, o: D) -> D {
        D {
            v: self.v + o.v,
            a: self.a + o.a,
            s: self.s + o.s,
        }
    }
}
impl Sub for D {
    type Output = D;
    #[inline(always)]
    fn sub(self, o: D) -> D {
        D {
            v: self.v - o.v,
            a: self.a - o.a,
            s: self.s - o.s,
        }
    }
}
impl Mul for D {
    type Output = D;
    #[inline(always)]
    fn mul(self, o: D) -> D {
        D {
            v: self.v * o.v,
            a: self.a * o.v + self.v * o.a,
            s: self.s * o.v + self.v * o.s,
        }
    }
}
impl Neg for D {
    type Output = D;
    #[inline(always)]
    fn neg(self) -> D {
        D {
            v: -self.v,
            a: -self.a,
            s: -self.s,
        }
    }
}
impl Add<L> for D {
    type Output = D;
    #[inline(always)]
    fn add(self, o: L) -> D {
        D {
            v: self.v + o,
            ..self
        }
    }
}
impl Mul<L> for D {
    type Output = D;
    #[inline(always)]
    fn mul(self, o: L) -> D {
        D {
            v: self.v * o,
            a: self.a * o,
            s: self.s * o,
        }
    }
}
impl Add<f64> for D {
    type Output = D;
    #[inline(always)]
    fn add(self, o: f64) -> D {
        D {
            v: self.v + o,
            ..self
        }
    }
}
impl Mul<f64> for D {
    type Output = D;
    #[inline(always)]
    fn mul(self, o: f64) -> D {
        D {
            v: self.v * o,
            a: self.a * o,
            s: self.s * o,
        }
    }
}

impl Lane for D {
    #[inline(always)]
    fn lanes(x: L) -> Self {
        D {
            v: x,
            a: L::splat(0.0),
            s: L::splat(0.0),
        }
    }
    #[inline(always)]
    fn value(&self) -> L {
        self.v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let q = self.v.sqrt();
        let h = q.recip() * 0.5;
        D {
            v: q,
            a: self.a * h,
            s: self.s * h,
        }
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = self.v.recip();
        let m = -(r * r);
        D {
            v: r,
            a: self.a * m,
            s: self.s * m,
        }
    }
    #[inline(always)]
    fn exp<const POLY: bool>(self) -> Self {
        let e = exp_lanes::<POLY>(self.v);
        D {
            v: e,
            a: self.a * e,
            s: self.s * e,
        }
    }
    #[inline(always)]
    fn select(m: Mask, a: Self, b: Self) -> Self {
        D {
            v: L::sel(m, a.v, b.v),
            a: L::sel(m, a.a, b.a),
            s: L::sel(m, a.s, b.s),
        }
    }
    #[inline(always)]
    fn sums(self) -> [f64; 3] {
        [self.v.sum(), self.a.sum(), self.s.sum()]
    }
}

/// The coefficient-dependent constants of the directional dipole, as lanes of `T` (splat once).
#[derive(Clone, Copy)]
struct Coef<T> {
    sigma_tr: T,
    z_v: T,
    d_e_sq: T,
    d_sq: T,
    d_d_e: T,
    d_back_sq: T,
    c_phi_over_d: T,
    c_e_3d: T,
    c_phi3: f64,
    c_e: f64,
    prefactor: f64,
    inv_eta: f64,
}

fn coef_f64(c: &Coefficients) -> Coef<L> {
    Coef {
        sigma_tr: L::splat(c.sigma_tr),
        z_v: L::splat(c.z_v_dd),
        d_e_sq: L::splat(c.d_e_sq),
        d_sq: L::splat(c.d_sq),
        d_d_e: L::splat(c.d_d_e),
        d_back_sq: L::splat(c.d_back_sq),
        c_phi_over_d: L::splat(c.c_phi_over_d),
        c_e_3d: L::splat(c.c_e_3d),
        c_phi3: 3.0 * c.c_phi,
        c_e: c.c_e,
        prefactor: c.sp_d_prefactor,
        inv_eta: 1.0 / c.eta(),
    }
}

fn coef_dual(c: &Coefficients<Grad2>) -> Coef<D> {
    Coef {
        sigma_tr: D::of(&c.sigma_tr),
        z_v: D::of(&c.z_v_dd),
        d_e_sq: D::of(&c.d_e_sq),
        d_sq: D::of(&c.d_sq),
        d_d_e: D::of(&c.d_d_e),
        d_back_sq: D::of(&c.d_back_sq),
        c_phi_over_d: D::of(&c.c_phi_over_d),
        c_e_3d: D::of(&c.c_e_3d),
        c_phi3: 3.0 * c.c_phi,
        c_e: c.c_e,
        prefactor: c.sp_d_prefactor,
        inv_eta: 1.0 / c.eta(),
    }
}

/// A 3-vector of lanes.
type V = [L; 3];

/// `[f(0), f(1), f(2)]` (written out: `array::map` is not always inlined).
#[inline(always)]
fn v3(f: impl Fn(usize) -> L) -> V {
    [f(0), f(1), f(2)]
}

#[inline(always)]
fn dot(a: &V, b: &V) -> L {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn dot_s(a: &V, b: [f64; 3]) -> L {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The ray-source profile S'_d, as the library's `sp_d`.
#[inline(always)]
fn sp_d<T: Lane, const POLY: bool>(c: &Coef<T>, r2: T, x_dot_w: T, w_dot_n: L, x_dot_n: T) -> T {
    let r = r2.sqrt();
    let inv_r = r.recip();
    let inv_r2 = inv_r * inv_r;
    let sigma_tr_r = c.sigma_tr * r;
    let one_plus = sigma_tr_r + 1.0;
    let linear = x_dot_w * c.c_phi3 + x_dot_n * c.c_e + c.c_e_3d * (-w_dot_n);
    let quadratic =
        c.c_e_3d * inv_r2 * (one_plus * 3.0 + sigma_tr_r * sigma_tr_r) * (x_dot_w * x_dot_n);
    let bracket = c.c_phi_over_d * r2 + one_plus * linear + quadratic;
    (-sigma_tr_r).exp::<POLY>() * (inv_r2 * inv_r) * bracket * c.prefactor
}

/// One pixel: its point of emergence and the sphere.
#[derive(Clone, Copy)]
struct Pixel {
    xo: [f64; 3],
    no: [f64; 3],
    t21: f64,
}

/// 8 samples of one pixel: the normals at the points of incidence and the weights (0 in padding).
#[derive(Clone, Copy)]
struct Chunk {
    ni: V,
    w: L,
}

/// The geometry-only quantities of the directional dipole on the lanes of one chunk: everything
/// `S_d` needs that does not depend on the coefficients (and the weights).
#[derive(Clone, Copy)]
struct GeoChunk {
    r2: L,
    x_dot_w12: L,
    x_dot_no: L,
    mu0: L,
    radicand: L,
    /// `-(n_i* . w_v)`, `x . w_v`, `-(n_i* . n_o)`, `w_v . n_o`.
    ns_wv: L,
    x_wv: L,
    ns_no: L,
    wv_no: L,
    w: L,
    front: Mask,
    positive_radicand: Mask,
    not_antipode: Mask,
}

/// The library's construction (`DirectionalDipole::terms`), geometry part, with every branch a select.
#[inline(always)]
fn geometry(inv_eta: f64, g: &Geometry, px: &Pixel, ni: &V, w: L) -> GeoChunk {
    let xi: V = v3(|k| ni[k] * g.radius + g.center[k]);
    let x: V = v3(|k| L::splat(px.xo[k]) - xi[k]);
    let r2 = dot(&x, &x);
    let r = r2.map(f64::sqrt);
    // w12, the refracted direction (light direction w_L at every sample)
    let cos = dot_s(ni, g.w_l).map(|v| v.clamp(0.0, 1.0));
    let cos_t = (-((-(cos * cos) + 1.0) * inv_eta * inv_eta) + 1.0).map(|v| v.max(0.0).sqrt());
    let f = cos_t - cos * inv_eta;
    let w12: V = v3(|k| -(f * ni[k]) + (-inv_eta * g.w_l[k]));
    // n_i*: r = 0 -> n_i; antipode -> S_d = 0
    let r_zero = r.cmp(|v| v == 0.0);
    let r_safe = L::sel(r_zero, L::splat(1.0), r);
    let x_hat: V = v3(|k| x[k].zip(r_safe, |a, b| a / b));
    let nd = dot(ni, &x_hat);
    let perp: V = v3(|k| ni[k] - nd * x_hat[k]);
    let sine = dot(&perp, &perp).map(f64::sqrt);
    let antipode = mask_and(sine.cmp(|v| v < 1e-12), not(r_zero));
    let degenerate = not(mask_and(not(antipode), not(r_zero)));
    let sine_safe = L::sel(degenerate, L::splat(1.0), sine);
    let ni_star: V = v3(|k| L::sel(r_zero, ni[k], perp[k].zip(sine_safe, |a, b| a / b)));
    // the virtual source's direction, w12 mirrored in the modified tangent plane
    let wn = dot(&w12, &ni_star);
    let w_v: V = v3(|k| w12[k] - wn * ni_star[k] * 2.0);
    let no = px.no;
    let x_dot_w12 = dot(&x, &w12);
    let mu0 = -dot_s(&w12, no);
    let radicand = (r2 - x_dot_w12 * x_dot_w12).map(|v| v.max(0.0));
    GeoChunk {
        r2,
        x_dot_w12,
        x_dot_no: dot_s(&x, no),
        mu0,
        radicand,
        ns_wv: -dot(&ni_star, &w_v),
        x_wv: dot(&x, &w_v),
        ns_no: -dot_s(&ni_star, no),
        wv_no: dot_s(&w_v, no),
        w,
        front: mu0.cmp(|v| v > 0.0),
        positive_radicand: radicand.cmp(|v| v > 0.0),
        not_antipode: not(antipode),
    }
}

/// The coefficient-dependent part: the clamped `S_d` from the geometry of the lanes.
#[inline(always)]
fn sd_of<T: Lane, const POLY: bool>(c: &Coef<T>, q: &GeoChunk) -> T {
    let d_v_sq = c.z_v * c.z_v + q.r2;
    let xv_dot_wv = c.z_v * q.ns_wv + q.x_wv;
    let xv_dot_no = c.z_v * q.ns_no + q.x_dot_no;
    let minus_cos_beta = T::select(
        q.positive_radicand,
        ((c.d_e_sq + q.r2).recip() * q.radicand).sqrt(),
        T::lanes(L::splat(0.0)),
    );
    let d_front = c.d_sq * (q.mu0 * q.mu0) + c.d_d_e * minus_cos_beta * (q.mu0 * 2.0) + q.r2;
    let d_back = c.d_back_sq + q.r2;
    let d_r_sq = T::select(q.front, d_front, d_back);
    let real = sp_d::<T, POLY>(
        c,
        d_r_sq,
        T::lanes(q.x_dot_w12),
        -q.mu0,
        T::lanes(q.x_dot_no),
    );
    let virt = sp_d::<T, POLY>(c, d_v_sq, xv_dot_wv, q.wv_no, xv_dot_no);
    let s_d = real - virt;
    let keep = mask_and(s_d.value().cmp(|v| v > 0.0), q.not_antipode);
    T::select(keep, s_d, T::lanes(L::splat(0.0)))
}

/// The clamped directional dipole `S_d` on the lanes of one chunk of samples of one pixel.
#[inline(always)]
fn sd<T: Lane, const POLY: bool>(c: &Coef<T>, g: &Geometry, px: &Pixel, ch: &Chunk) -> T {
    sd_of::<T, POLY>(c, &geometry(c.inv_eta, g, px, &ch.ni, ch.w)) * ch.w
}

/// The sphere and the light.
#[derive(Clone, Copy)]
struct Geometry {
    center: [f64; 3],
    radius: f64,
    w_l: [f64; 3],
}

#[inline(always)]
fn pixel_sum<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    g: &Geometry,
    px: &Pixel,
    chunks: &[Chunk],
) -> [f64; 3] {
    let mut acc = T::lanes(L::splat(0.0));
    for ch in chunks {
        acc = acc + sd::<T, POLY>(c, g, px, ch);
    }
    let [v, a, s] = acc.sums();
    [v * px.t21, a * px.t21, s * px.t21]
}

/// The pixel sum over chunks whose geometry was computed beforehand ([`geometry`], cached with the
/// sample set: it does not depend on the coefficients).
#[inline(always)]
fn pixel_sum_cached<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    px: &Pixel,
    geo: &[GeoChunk],
) -> [f64; 3] {
    let mut acc = T::lanes(L::splat(0.0));
    for q in geo {
        acc = acc + sd_of::<T, POLY>(c, q) * q.w;
    }
    let [v, a, s] = acc.sums();
    [v * px.t21, a * px.t21, s * px.t21]
}

/// [`pixel_sum_cached`] for AVX2.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn pixel_sum_cached_avx2<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    px: &Pixel,
    geo: &[GeoChunk],
) -> [f64; 3] {
    pixel_sum_cached::<T, POLY>(c, px, geo)
}

/// [`pixel_sum_cached`] for AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F, DQ and VL, AVX2 and FMA.
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn pixel_sum_cached_avx512<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    px: &Pixel,
    geo: &[GeoChunk],
) -> [f64; 3] {
    pixel_sum_cached::<T, POLY>(c, px, geo)
}

/// The pixel sum compiled for AVX2 (and FMA, unused: the kernel has no mul_add).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
unsafe fn pixel_sum_avx2<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    g: &Geometry,
    px: &Pixel,
    chunks: &[Chunk],
) -> [f64; 3] {
    pixel_sum::<T, POLY>(c, g, px, chunks)
}

/// The pixel sum compiled for AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F, DQ and VL, AVX2 and FMA.
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn pixel_sum_avx512<T: Lane, const POLY: bool>(
    c: &Coef<T>,
    g: &Geometry,
    px: &Pixel,
    chunks: &[Chunk],
) -> [f64; 3] {
    pixel_sum::<T, POLY>(c, g, px, chunks)
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Isa {
    Baseline,
    Avx2,
    Avx512,
}

impl Isa {
    /// The instruction sets this CPU has, in order.
    fn all_available() -> impl Iterator<Item = Isa> {
        [Isa::Baseline, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|isa| isa.available())
    }

    fn available(self) -> bool {
        match self {
            Isa::Baseline => true,
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            Isa::Avx512 => {
                is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx512dq")
                    && is_x86_feature_detected!("avx512vl")
                    && is_x86_feature_detected!("avx2")
                    && is_x86_feature_detected!("fma")
            }
        }
    }
}

/// The lane-batched sample set: the pixels and their chunks (`offsets[p]..offsets[p + 1]`).
struct Batched {
    geometry: Geometry,
    pixels: Vec<Pixel>,
    index: Vec<usize>,
    chunks: Vec<Chunk>,
    offsets: Vec<usize>,
}

fn batch(forward: &ImageIntegral) -> Batched {
    let ctx = forward.context();
    let geometry = Geometry {
        center: ctx.center.to_array(),
        radius: ctx.radius,
        w_l: ctx.w_l.to_array(),
    };
    let (mut pixels, mut index, mut chunks, mut offsets) = (vec![], vec![], vec![], vec![0]);
    for (px, samples) in forward.pixel_samples() {
        pixels.push(Pixel {
            xo: px.view.xo.to_array(),
            no: px.view.no.to_array(),
            t21: px.t21,
        });
        index.push(px.index);
        for group in samples.chunks(W) {
            let mut ch = Chunk {
                ni: [L::splat(0.0); 3],
                w: L::splat(0.0),
            };
            for i in 0..W {
                // Padding repeats the first sample of the group with weight 0 (finite S_d).
                let s = group.get(i).unwrap_or(&group[0]);
                for k in 0..3 {
                    ch.ni[k].0[i] = s.ni[k];
                }
                ch.w.0[i] = if i < group.len() { s.weight } else { 0.0 };
            }
            chunks.push(ch);
        }
        offsets.push(chunks.len());
    }
    Batched {
        geometry,
        pixels,
        index,
        chunks,
        offsets,
    }
}

impl Batched {
    /// The geometry of every chunk (what a forward model would cache with its sample set).
    fn geometry(&self, inv_eta: f64) -> Vec<GeoChunk> {
        (0..self.pixels.len())
            .into_par_iter()
            .flat_map_iter(|p| {
                let px = self.pixels[p];
                self.chunks[self.offsets[p]..self.offsets[p + 1]]
                    .iter()
                    .map(move |ch| geometry(inv_eta, &self.geometry, &px, &ch.ni, ch.w))
            })
            .collect()
    }

    /// As [`Batched::evaluate`], from the cached geometry.
    fn evaluate_cached<T: Lane + Send + Sync, const POLY: bool>(
        &self,
        c: &Coef<T>,
        geo: &[GeoChunk],
        isa: Isa,
    ) -> Vec<[f64; 3]> {
        (0..self.pixels.len())
            .into_par_iter()
            .map(|p| {
                let g = &geo[self.offsets[p]..self.offsets[p + 1]];
                let px = &self.pixels[p];
                match isa {
                    Isa::Baseline => pixel_sum_cached::<T, POLY>(c, px, g),
                    // SAFETY: `Isa::available` was checked by the caller.
                    Isa::Avx2 => unsafe { pixel_sum_cached_avx2::<T, POLY>(c, px, g) },
                    // SAFETY: as above.
                    Isa::Avx512 => unsafe { pixel_sum_cached_avx512::<T, POLY>(c, px, g) },
                }
            })
            .collect()
    }

    /// Every computed pixel's (L, dL/dsigma_a, dL/dsigma_s) (the derivatives 0 for `T = L`).
    fn evaluate<T: Lane + Send + Sync, const POLY: bool>(
        &self,
        c: &Coef<T>,
        isa: Isa,
    ) -> Vec<[f64; 3]> {
        (0..self.pixels.len())
            .into_par_iter()
            .map(|p| {
                let chunks = &self.chunks[self.offsets[p]..self.offsets[p + 1]];
                let (g, px) = (&self.geometry, &self.pixels[p]);
                match isa {
                    Isa::Baseline => pixel_sum::<T, POLY>(c, g, px, chunks),
                    // SAFETY: `Isa::available` was checked by the caller.
                    Isa::Avx2 => unsafe { pixel_sum_avx2::<T, POLY>(c, g, px, chunks) },
                    // SAFETY: as above.
                    Isa::Avx512 => unsafe { pixel_sum_avx512::<T, POLY>(c, g, px, chunks) },
                }
            })
            .collect()
    }
}

/// Median wall time of `runs` calls after a warm-up call, and the last result.
fn time<R>(runs: usize, mut f: impl FnMut() -> R) -> (f64, R) {
    let mut last = f();
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        last = std::hint::black_box(f());
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], last)
}

/// The worst relative difference of `ours` from the library's values, per column, with a floor of
/// 1e-12 of the column's largest magnitude (a derivative image crosses 0).
fn worst(ours: &[[f64; 3]], lib: &[[f64; 3]], columns: usize) -> f64 {
    let mut out: f64 = 0.0;
    for j in 0..columns {
        let scale = lib.iter().map(|v| v[j].abs()).fold(0.0, f64::max);
        for (a, b) in ours.iter().zip(lib) {
            out = out.max((a[j] - b[j]).abs() / (b[j].abs() + 1e-12 * scale));
        }
    }
    out
}

fn main() {
    let mut radius = 10.0;
    let mut runs = 7;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--radius" => radius = it.next().unwrap().parse().unwrap(),
            "--runs" => runs = it.next().unwrap().parse().unwrap(),
            other => panic!("unknown argument {other} (expected --radius R, --runs N)"),
        }
    }
    let scene = Scene::paper_default(radius).unwrap();
    let material = Material::new(0.01, 0.3, scene.g, scene.eta).unwrap();
    let forward = ImageIntegral::new(&scene, IntegratorConfig::default(), &material).unwrap();
    let b = batch(&forward);
    let samples = forward.sample_count();
    println!(
        "xc_lanes: {W} lanes, radius {radius} mm, sigma_a 0.01, sigma_s 0.3, {} pixels, {samples} samples ({} chunks of {W}), {} threads, median of {runs}\n",
        b.pixels.len(),
        b.chunks.len(),
        rayon::current_num_threads()
    );
    let model = DirectionalDipole;
    let (t_lib_f64, image) = time(runs, || forward.image(&model, &material));
    let (t_lib_dual, (value, jac)) = time(runs, || forward.image_and_jacobian(&model, &material));
    let lib: Vec<[f64; 3]> = b
        .index
        .iter()
        .map(|&i| [value.values[i], jac[0].values[i], jac[1].values[i]])
        .collect();
    let lib_f64: Vec<[f64; 3]> = b
        .index
        .iter()
        .map(|&i| [image.values[i], 0.0, 0.0])
        .collect();
    let c64 = coef_f64(&material.coefficients());
    let cd = coef_dual(&seed_sigma(&material).coefficients());
    let m_evals = samples as f64 * 1e-6;
    println!(
        "| variant | exp | ISA | time (s) | M samples/s | speed-up vs library | worst rel. diff |"
    );
    println!("|---|---|---|---|---|---|---|");
    let row = |name: &str, exp: &str, isa: &str, t: f64, base: f64, err: f64| {
        println!(
            "| {name} | {exp} | {isa} | {t:.4} | {:.1} | {:.2} | {err:.1e} |",
            m_evals / t,
            base / t
        );
    };
    row(
        "library f64 (scalar)",
        "libm",
        "baseline",
        t_lib_f64,
        t_lib_f64,
        0.0,
    );
    for isa in Isa::all_available() {
        let name = format!("{isa:?}");
        let (t, r) = time(runs, || b.evaluate::<L, false>(&c64, isa));
        row(
            "lanes f64",
            "libm",
            &name,
            t,
            t_lib_f64,
            worst(&r, &lib_f64, 1),
        );
        let (t, r) = time(runs, || b.evaluate::<L, true>(&c64, isa));
        row(
            "lanes f64",
            "poly",
            &name,
            t,
            t_lib_f64,
            worst(&r, &lib_f64, 1),
        );
    }
    let geo = b.geometry(c64.inv_eta);
    let geo_mb = (geo.len() * std::mem::size_of::<GeoChunk>()) as f64 / 1e6;
    for isa in Isa::all_available() {
        let name = format!("{isa:?}");
        let (t, r) = time(runs, || b.evaluate_cached::<L, true>(&c64, &geo, isa));
        row(
            "lanes f64, cached geometry",
            "poly",
            &name,
            t,
            t_lib_f64,
            worst(&r, &lib_f64, 1),
        );
    }
    row(
        "library Grad2 (scalar dual)",
        "libm",
        "baseline",
        t_lib_dual,
        t_lib_dual,
        0.0,
    );
    for isa in Isa::all_available() {
        let name = format!("{isa:?}");
        let (t, r) = time(runs, || b.evaluate::<D, false>(&cd, isa));
        row(
            "lanes dual",
            "libm",
            &name,
            t,
            t_lib_dual,
            worst(&r, &lib, 3),
        );
        let (t, r) = time(runs, || b.evaluate::<D, true>(&cd, isa));
        row(
            "lanes dual",
            "poly",
            &name,
            t,
            t_lib_dual,
            worst(&r, &lib, 3),
        );
    }
    for isa in Isa::all_available() {
        let name = format!("{isa:?}");
        let (t, r) = time(runs, || b.evaluate_cached::<D, true>(&cd, &geo, isa));
        row(
            "lanes dual, cached geometry",
            "poly",
            &name,
            t,
            t_lib_dual,
            worst(&r, &lib, 3),
        );
    }
    println!(
        "\n(cached geometry: {geo_mb:.0} MB for the {} chunks)",
        geo.len()
    );
}

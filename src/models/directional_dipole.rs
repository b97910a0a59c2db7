//! The directional dipole of Frisvad, Hachisuka and Kjeldsen (ACM TOG 34(1):5, 2014).

use super::{BssrdfModel, Query};
use crate::material::Coefficients;
use crate::scalar::{Real, Scalar, Vector};
use std::ops::{Add, Mul};

/// Below this sine of the angle between `n_i` and `x_o - x_i` (with `r > 0`), the modified normal
/// `n_i*` is undefined: the point of emergence is the antipode of the point of incidence (on a sphere)
/// or straight above it. The direction of `n_i - (n_i . x^) x^` is then rounding noise (its error is
/// about 1e-16 / sine), the configuration is a set of measure zero, and its contribution on a sphere is
/// of order `exp(-2 sigma_tr R)`: `S_d` is 0 there, as in appleseed.
pub const ANTIPODE_SINE: f64 = 1e-12;

/// At or below this `r^2` (mm^2) the points count as coincident (`n_i* = n_i`, the rule at `r = 0`).
/// Clamp: the modified normal is formed from a vector of length `r^2 sin`, whose square underflows f64
/// below about `r = 1e-70` mm; no sample or query of a scene comes near it.
const COINCIDENT_R2: f64 = 1e-140;

/// The directional dipole BSSRDF (Frisvad et al. 2014), as implemented by the authors' reference program.
///
/// | parameter | unit | default | meaning |
/// |---|---|---|---|
/// | `sigma_a` | mm^-1 | - | absorption coefficient |
/// | `sigma_s` | mm^-1 | - | scattering coefficient |
/// | `g` | - | 0 | mean cosine of the phase function (enters through `sigma_s' = sigma_s (1 - g)`) |
/// | `eta` | - | 1.33 | relative index of refraction, inside / outside |
///
/// The light that enters at `x_i` along the refracted direction `w12` is a ray source of diffusion,
/// mirrored in the modified tangent plane (normal `n_i*`, containing `x_o`) into a virtual source at the
/// height `2 A d_e`. [`sd`](BssrdfModel::sd) is the difference of the two ray-source profiles `S'_d`,
/// clamped at 0, with the real-source distance `d_r` modified so that it never vanishes (section 4 of
/// `docs/models.md`):
///
/// * `r = 0` (coincident points): `n_i* = n_i`, the paper's rule; `S_d` is finite there.
/// * the antipode (`n_i` parallel to `x_o - x_i`, `r > 0`): `n_i*` is undefined and `S_d = 0`.
/// * `mu0 = -n_o . w12 > 0` (front-lit) or not (back-lit) selects the form of `d_r`; the switch depends
///   only on geometry, so derivatives with respect to the coefficients are exact on either side.
///
/// **The reduced-intensity term `S_deltaE` is left out.** It is a Dirac delta that carries light that
/// never scattered: it is non-zero only where `x_o` lies on the refracted ray from `x_i` and `w_o` is the
/// exit direction of that ray. The images this project fits hold, by definition, only light that
/// scattered at least once (the unscattered glint and straight-through beam are excluded, see
/// `docs/models.md`), and in the default 45-degree view the straight-through beam never reaches the
/// camera anyway; so `S_deltaE` contributes nothing to them. The authors' program and every public
/// implementation leave it out as well.
///
/// The model is not reciprocal; the optional averaging of `S(i -> o)` and `S(o -> i)` that the paper
/// suggests is *not* applied (the reference images and values are made without it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DirectionalDipole;

/// The two sources of the directional dipole at one query, before their difference is clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleTerms<T: Scalar = f64> {
    /// Modified distance to the real source, `d_r` (mm).
    pub d_r: T,
    /// Distance to the virtual source, `d_v` (mm).
    pub d_v: T,
    /// The real-source profile `S'_d(x_o - x_i, w12, d_r)` (mm^-2 sr^-1).
    pub real: T,
    /// The virtual-source profile `S'_d(x_o - x_v, w_v, d_v)` (mm^-2 sr^-1); it can be negative.
    pub virtual_source: T,
}

/// The geometry of a query of the directional dipole: everything of `S_d` that does not depend on the
/// coefficients (steps 1 to 3 of the construction, and the geometric parts of steps 4 and 5), with
/// `x = x_o - x_i`, the refracted direction `w12`, the modified normal `n_i*` and the virtual source's
/// direction `w_v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleGeometry<R: Real = f64> {
    /// `r^2 = |x|^2` (mm^2).
    pub r2: R,
    /// `x . w12` (mm).
    pub x_dot_w12: R,
    /// `x . n_o` (mm).
    pub x_dot_no: R,
    /// `mu0 = -n_o . w12`: front-lit where it is positive.
    pub mu0: R,
    /// `rho = sqrt(r^2 - (x . w12)^2)` (mm), the distance of `x_o` from the refracted ray:
    /// `cos beta = -rho / sqrt(r^2 + d_e^2)`.
    pub rho: R,
    /// `-(n_i* . w_v)`, which is `w12 . n_i*` (`x . w_v` is `x . w12`: `x` lies in the plane of the mirror).
    pub ns_dot_wv: R,
    /// `-(n_i* . n_o)`.
    pub ns_dot_no: R,
    /// `w_v . n_o`.
    pub wv_dot_no: R,
    /// Where `n_i*` is undefined (the antipode, see [`ANTIPODE_SINE`]): `S_d = 0` there.
    pub antipode: R::Mask,
}

impl DirectionalDipole {
    /// The dipole construction of section 4.4 of `docs/models.md`: both sources and their distances.
    /// `None` at the antipode, where the modified normal `n_i*` is undefined.
    pub fn terms<T: Scalar<Real = f64>>(c: &Coefficients<T>, q: &Query) -> Option<DipoleTerms<T>> {
        let g = DirectionalDipole.geometry(c.eta(), q);
        (!g.antipode).then(|| Self::terms_at(c, &g))
    }

    /// Steps 4 to 6 of the construction from the geometry of the query: both sources and their
    /// distances (meaningless at the antipode, where [`BssrdfModel::sd_at`] gives 0).
    #[inline(always)]
    pub fn terms_at<T: Scalar>(c: &Coefficients<T>, g: &DipoleGeometry<T::Real>) -> DipoleTerms<T> {
        // 4. The virtual source x_v = x_i + 2 A d_e n_i*, its distance d_v (exact, since n_i* is
        //    perpendicular to x), and (x_o - x_v) . w_v and (x_o - x_v) . n_o, with
        //    x_o - x_v = x - 2 A d_e n_i*.
        let z_v = c.z_v_dd;
        let d_v_sq = z_v * z_v + g.r2;
        let xv_dot_wv = z_v * g.ns_dot_wv + g.x_dot_w12;
        let xv_dot_no = z_v * g.ns_dot_no + g.x_dot_no;
        // 5. The real-source distance d_r, modified so that it never vanishes.
        //    Front-lit: d_r^2 = r^2 + D mu0 (D mu0 - 2 d_e cos_beta), with
        //    -cos_beta = rho / sqrt(r^2 + d_e^2) (rho is geometry: no square root of a quantity that can
        //    vanish carries a derivative).
        let minus_cos_beta = (c.d_e_sq + g.r2).rsqrt() * g.rho;
        let front = c.d_sq * (g.mu0 * g.mu0) + c.d_d_e * minus_cos_beta * (g.mu0 * 2.0) + g.r2;
        //    Back-lit: d_r^2 = r^2 + (1 / (3 sigma_t))^2, with the unreduced sigma_t.
        let back = c.d_back_sq + g.r2;
        let d_r_sq = T::select(g.mu0.gt(0.0), front, back);
        // 6. The two ray-source profiles.
        //    The real source's x . w12 and x . n_o are geometry: they stay real numbers.
        let real = sp_d(c, d_r_sq, g.x_dot_w12, -g.mu0, g.x_dot_no);
        let virt = sp_d(c, d_v_sq, xv_dot_wv, g.wv_dot_no, xv_dot_no);
        DipoleTerms {
            d_r: real.0,
            d_v: virt.0,
            real: real.1,
            virtual_source: virt.1,
        }
    }
}

impl BssrdfModel for DirectionalDipole {
    type Geometry<R: Real> = DipoleGeometry<R>;
    const OWN: Option<super::Own> = Some(super::Own(super::BssrdfKind::Directional));

    super::own_lane_kernels!();

    fn name(&self) -> &'static str {
        "directional"
    }

    /// Steps 1 to 3 of the construction (section 4.4 of `docs/models.md`) and the geometric parts of
    /// steps 4 and 5.
    #[inline(always)]
    fn geometry<R: Real>(&self, eta: f64, q: &Query<R>) -> DipoleGeometry<R> {
        // 1. The separation x = x_o - x_i and r^2 = |x|^2 (r itself is not needed).
        let x = q.xo - q.xi;
        let r2 = x.length_squared();
        // 2. The refracted direction of the real source, w12 (into the medium).
        let w12 = refracted_direction(q.ni, q.wi, eta);
        // 3. The modified tangent-plane normal n_i* = p / |p| with p = r^2 n_i - (n_i . x) x: n_i less
        //    its component along x (so that x_o lies in the plane), times r^2 so that no division forms
        //    it; |p|^2 = r^2 (r^2 - (n_i . x)^2) = r^4 sin^2(n_i, x). n_i itself at r = 0 (the paper's
        //    rule); undefined at the antipode. n_i* enters only through dot products, so p is kept with
        //    k = 1 / |p| (one square root and one division; the divisor of the side not taken is 1).
        let coincident = r2.le(COINCIDENT_R2);
        let p = q.ni * r2 - x * q.ni.dot(x);
        let p_sq = p.length_squared();
        let sine_floor = r2 * ANTIPODE_SINE;
        let antipode = p_sq.lt(sine_floor * sine_floor) & !coincident;
        let degenerate = coincident | antipode;
        let p = R::Vec3::select(degenerate, q.ni, p);
        let k = R::select(degenerate, R::from(1.0), p_sq).sqrt().recip();
        // 4. The direction of the virtual source, w_v = w12 - 2 (w12 . n_i*) n_i*: w12 mirrored in the
        //    modified tangent plane, through its products only: n_i* . w_v = -(w12 . n_i*),
        //    w_v . n_o = w12 . n_o - 2 (w12 . n_i*)(n_i* . n_o), and x . w_v = x . w12 (x lies in the
        //    plane, so the mirror keeps its component).
        let w12_dot_ns = w12.dot(p) * k;
        let ns_dot_no = q.no.dot(p) * k;
        let mu0 = -q.no.dot(w12);
        // 5. The distance of x_o from the refracted ray, rho = sqrt(r^2 - (x . w12)^2). The radicand is
        //    >= 0 in exact arithmetic but goes slightly negative in floating point when x_o lies on the
        //    refracted ray: clamp it at 0.
        let x_dot_w12 = x.dot(w12);
        let rho = (r2 - x_dot_w12 * x_dot_w12).max(0.0).sqrt();
        DipoleGeometry {
            r2,
            x_dot_w12,
            x_dot_no: x.dot(q.no),
            mu0,
            rho,
            ns_dot_wv: w12_dot_ns,
            ns_dot_no: -ns_dot_no,
            wv_dot_no: -mu0 - w12_dot_ns * ns_dot_no * 2.0,
            antipode,
        }
    }

    /// `S_d = max(S'_d(x_o - x_i, w12, d_r) - S'_d(x_o - x_v, w_v, d_v), 0)` (section 4.4 of
    /// `docs/models.md`); 0 at the antipode.
    #[inline(always)]
    fn sd_at<T: Scalar>(&self, c: &Coefficients<T>, g: &DipoleGeometry<T::Real>) -> T {
        let terms = Self::terms_at(c, g);
        let s_d = terms.real - terms.virtual_source;
        // Clamp at 0, as in all implementations: the difference can be slightly negative at low albedo,
        // oblique incidence and large r, where the diffusion approximation is not valid anyway.
        T::select(s_d.value().gt(0.0) & !g.antipode, s_d, T::from(0.0))
    }
}

/// The refracted direction `w12 = -(1/eta) w_i - n_i (sqrt(1 - (1 - c^2)/eta^2) - c/eta)`, `c = n_i . w_i`:
/// the direction of the light that enters at `x_i`, pointing into the medium (`w12 . n_i < 0`).
#[inline(always)]
pub fn refracted_direction<V: Vector>(ni: V, wi: V, eta: f64) -> V {
    // Clamp: light from at or below the tangent plane (c <= 0) is treated as grazing; T12 = 0 there.
    let c = ni.dot(wi).clamp(0.0, 1.0);
    let inv_eta = 1.0 / eta;
    // sin^2 theta_t and cos theta_t as `fresnel::transmittance` forms them for T12 (the same operations in
    // the same order), so that where both are inlined together the compiler computes the square root
    // once. Clamp: for eta < 1 the radicand is negative beyond the critical angle (no light enters,
    // T12 = 0); the direction is then the grazing one.
    let sin2_t = (-(c * c) + 1.0) * (inv_eta * inv_eta);
    let cos_t = (-sin2_t + 1.0).max(0.0).sqrt();
    wi * -inv_eta - ni * (cos_t - c * inv_eta)
}

/// The ray-source diffusion profile `S'_d(x, w, r)` of section 4.3 of `docs/models.md`, given `r^2`,
/// `x . w`, `w . n_o` and `x . n_o`; returns `(r, S'_d)`:
///
/// ```text
/// S'_d = [1 / (4 C_phi(1/eta))] [1 / (4 pi^2)] exp(-sigma_tr r) / r^3
///        { C_phi(eta) [ r^2 / D + 3 (1 + sigma_tr r) (x.w) ]
///          - C_E(eta) [ 3 D (1 + sigma_tr r) (w.n_o)
///                       - ( (1 + sigma_tr r) + (3 D / r^2) (3 (1 + sigma_tr r) + (sigma_tr r)^2) (x.w) ) (x.n_o) ] }
/// ```
///
/// It is evaluated in the equivalent form
///
/// ```text
/// exp(-sigma_tr r) / r^3 { (C_phi / D) r^2 + (1 + sigma_tr r) (3 C_phi x.w + C_E x.n_o - 3 C_E D w.n_o)
///                          + 3 C_E D (3 (1 + sigma_tr r) + (sigma_tr r)^2) (x.w) (x.n_o) / r^2 }
/// ```
///
/// (times the same prefactors), which needs fewer operations on dual numbers. `x . w` and `x . n_o` are
/// of type `X`: real numbers for the real source (geometry), `T` for the virtual one (its position
/// depends on the coefficients), so that no derivatives of geometry are carried.
#[inline(always)]
fn sp_d<T, X>(c: &Coefficients<T>, r2: T, x_dot_w: X, w_dot_n: T::Real, x_dot_n: X) -> (T, T)
where
    T: Scalar + Add<X, Output = T> + Mul<X, Output = T>,
    X: Copy + Add<Output = X> + Mul<Output = X> + Mul<f64, Output = X>,
{
    let (r, inv_r) = r2.sqrt_and_recip();
    let inv_r2 = inv_r * inv_r;
    let sigma_tr_r = c.sigma_tr * r;
    let one_plus = sigma_tr_r + 1.0;
    // -C + (A + B) = (A + B) - C, bit for bit.
    let linear = -(c.c_e_3d * w_dot_n) + (x_dot_w * (3.0 * c.c_phi) + x_dot_n * c.c_e);
    let quadratic =
        c.c_e_3d * inv_r2 * (one_plus * 3.0 + sigma_tr_r * sigma_tr_r) * (x_dot_w * x_dot_n);
    let bracket = c.c_phi_over_d * r2 + one_plus * linear + quadratic;
    let value = (-sigma_tr_r).exp() * (inv_r2 * inv_r) * bracket * c.sp_d_prefactor;
    (r, value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn refracted_direction_is_unit_and_inward() {
        let ni = DVec3::Z;
        for deg in [0.0f64, 30.0, 60.0, 89.0] {
            let t = deg.to_radians();
            let wi = DVec3::new(t.sin(), 0.0, t.cos());
            let w12 = refracted_direction(ni, wi, 1.33);
            assert!((w12.length() - 1.0).abs() < 1e-14);
            assert!(w12.dot(ni) < 0.0);
            // Snell: sin theta_t = sin theta_i / eta, on the far side of the normal.
            assert!((w12.x + t.sin() / 1.33).abs() < 1e-14);
        }
        assert_eq!(refracted_direction(ni, ni, 1.33), -ni);
    }
}

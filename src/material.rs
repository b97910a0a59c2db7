//! A homogeneous scattering material and the constants both diffusion models derive from it.
//!
//! | symbol | field | unit | meaning |
//! |---|---|---|---|
//! | `sigma_a` | [`Material::sigma_a`] | mm^-1 | absorption coefficient, `>= 0` |
//! | `sigma_s` | [`Material::sigma_s`] | mm^-1 | scattering coefficient, `> 0` |
//! | `g` | [`Material::g`] | - | mean cosine of the phase function, `|g| < 1` (0: isotropic) |
//! | `eta` | [`Material::eta`] | - | relative index of refraction `n_inside / n_outside`, `> 0` |
//!
//! Beyond these, both coefficients are at most 1e30 mm^-1, the reduced extinction
//! `sigma_t' = sigma_a + sigma_s (1 - g)` is at least 1e-30 mm^-1, and the reduced albedo
//! `sigma_s (1 - g) / sigma_t'` is at least 1e-12: as it tends to 0 the diffusion models' extrapolation
//! distance diverges (there is nothing to diffuse).
//!
//! `sigma_a` and `sigma_s` are of the generic [`Scalar`] type, so that derivatives can flow through
//! them; `g` and `eta` are constants of the scene (known and fixed during a fit) and stay f64.
//! [`Material::coefficients`] computes every derived quantity once per material, not once per
//! BSSRDF evaluation.

use crate::fresnel;
use crate::scalar::{Real, Scalar};
use std::f64::consts::PI;

/// The largest coefficient accepted (mm^-1).
pub const MAX_COEFFICIENT: f64 = 1e30;

/// The smallest reduced albedo `alpha' = sigma_s' / sigma_t'` accepted.
pub const MIN_REDUCED_ALBEDO: f64 = 1e-12;

/// The smallest reduced extinction `sigma_t' = sigma_a + sigma_s (1 - g)` accepted (mm^-1).
pub const MIN_REDUCED_EXTINCTION: f64 = 1e-30;

/// A material coefficient that is out of its domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaterialError {
    /// A coefficient is NaN or infinite.
    #[error("material: {field} = {value} is not a finite number")]
    NotFinite {
        /// The name of the coefficient.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A coefficient is finite but outside its domain.
    #[error("material: {field} = {value} is out of range: {field} must be {requirement}")]
    OutOfRange {
        /// The name of the coefficient.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The domain, in words (for example "> 0").
        requirement: &'static str,
    },
}

/// A validated homogeneous material (see the module documentation for the table of parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material<T: Scalar = f64> {
    /// Absorption coefficient `sigma_a` (mm^-1), `>= 0`.
    pub sigma_a: T,
    /// Scattering coefficient `sigma_s` (mm^-1), `> 0`.
    pub sigma_s: T,
    /// Mean cosine `g` of the phase function, `|g| < 1`.
    pub g: f64,
    /// Relative index of refraction `eta = n_inside / n_outside`, `> 0`.
    pub eta: f64,
}

impl<T: Scalar<Real = f64>> Material<T> {
    /// A material, after checking every coefficient: all finite, `sigma_a >= 0`, `sigma_s > 0`,
    /// `eta > 0`, `|g| < 1`. The checks use the real parts of `sigma_a` and `sigma_s`.
    pub fn new(sigma_a: T, sigma_s: T, g: f64, eta: f64) -> Result<Self, MaterialError> {
        check("sigma_a", sigma_a.value(), |v| v >= 0.0, ">= 0")?;
        check("sigma_s", sigma_s.value(), |v| v > 0.0, "> 0")?;
        check("g", g, |v| v.abs() < 1.0, "in (-1, 1)")?;
        check("eta", eta, |v| v > 0.0, "> 0")?;
        // Beyond 1e30 mm^-1 (a mean free path far below any material's) products such as
        // 3 sigma_a sigma_t' overflow and the models would give inf * 0 = NaN.
        check(
            "sigma_a",
            sigma_a.value(),
            |v| v <= MAX_COEFFICIENT,
            "<= 1e30 mm^-1",
        )?;
        check(
            "sigma_s",
            sigma_s.value(),
            |v| v <= MAX_COEFFICIENT,
            "<= 1e30 mm^-1",
        )?;
        // Below 1e-30 mm^-1 (a mean free path of 1e30 mm) the dipole depths z_r = 1 / sigma_t' square
        // to infinity and the classic dipole gives inf / inf = NaN.
        let s_p = sigma_s.value() * (1.0 - g);
        check(
            "sigma_s",
            sigma_s.value(),
            |_| sigma_a.value() + s_p >= MIN_REDUCED_EXTINCTION,
            "large enough for a reduced extinction sigma_a + sigma_s (1 - g) of at least 1e-30 mm^-1",
        )?;
        // The diffusion models need scattering: the extrapolation distance d_e = 2.131 D / sqrt(alpha')
        // diverges as the reduced albedo alpha' -> 0.
        check(
            "sigma_s",
            sigma_s.value(),
            |_| s_p / (sigma_a.value() + s_p) >= MIN_REDUCED_ALBEDO,
            "large enough for a reduced albedo sigma_s (1 - g) / (sigma_a + sigma_s (1 - g)) of at least 1e-12 (the diffusion models need scattering)",
        )?;
        Ok(Self {
            sigma_a,
            sigma_s,
            g,
            eta,
        })
    }
}

impl<T: Scalar> Material<T> {
    /// Every derived constant of both models, computed once.
    pub fn coefficients(&self) -> Coefficients<T> {
        Coefficients::new(self)
    }

    /// The same material with the coefficients mapped to another scalar type (for example to seed
    /// derivatives). The map must keep the real parts, which were validated.
    pub fn map<U: Scalar>(&self, f: impl Fn(T) -> U) -> Material<U> {
        Material {
            sigma_a: f(self.sigma_a),
            sigma_s: f(self.sigma_s),
            g: self.g,
            eta: self.eta,
        }
    }
}

fn check(
    field: &'static str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    requirement: &'static str,
) -> Result<(), MaterialError> {
    if !value.is_finite() {
        Err(MaterialError::NotFinite { field, value })
    } else if !ok(value) {
        Err(MaterialError::OutOfRange {
            field,
            value,
            requirement,
        })
    } else {
        Ok(())
    }
}

/// The derived coefficients of a material, for both models (Frisvad et al. 2014, Jensen et al. 2001).
///
/// Quantities that depend on `sigma_a` or `sigma_s` are of type `T` and carry derivatives; the boundary
/// constants depend on `eta` alone and are f64. Symbols follow `docs/models.md`.
#[derive(Debug, Clone, Copy)]
pub struct Coefficients<T: Scalar = f64> {
    /// The material these were derived from.
    pub material: Material<T>,
    /// Reduced scattering coefficient `sigma_s' = sigma_s (1 - g)` (mm^-1).
    pub sigma_s_p: T,
    /// Reduced extinction coefficient `sigma_t' = sigma_a + sigma_s'` (mm^-1).
    pub sigma_t_p: T,
    /// Extinction coefficient `sigma_t = sigma_a + sigma_s` (mm^-1, unreduced).
    pub sigma_t: T,
    /// Reduced albedo `alpha' = sigma_s' / sigma_t'`.
    pub alpha_p: T,
    /// Diffusion coefficient `D = 1 / (3 sigma_t')` (mm).
    pub d: T,
    /// Effective transport coefficient `sigma_tr = sqrt(sigma_a / D) = sqrt(3 sigma_a sigma_t')` (mm^-1).
    pub sigma_tr: T,
    /// Extrapolation distance of the directional dipole `d_e = 2.131 D / sqrt(alpha')` (mm).
    pub d_e: T,
    /// Boundary constant of the directional dipole `A = (1 - C_E(eta)) / (2 C_phi(eta))`.
    pub a: f64,
    /// `C_phi(eta) = (1 - 2C1(eta)) / 4`.
    pub c_phi: f64,
    /// `C_phi(1/eta)`, for light entering from outside.
    pub c_phi_ext: f64,
    /// `C_E(eta) = (1 - 3C2(eta)) / 2`.
    pub c_e: f64,
    /// Height of the directional dipole's virtual source above the surface, `2 A d_e` (mm).
    pub z_v_dd: T,
    /// `d_e^2` (mm^2).
    pub d_e_sq: T,
    /// `D^2` (mm^2).
    pub d_sq: T,
    /// `D d_e` (mm^2).
    pub d_d_e: T,
    /// `C_phi(eta) / D = 3 C_phi(eta) sigma_t'` (mm^-1), the fluence weight of `S'_d`.
    pub c_phi_over_d: T,
    /// `3 C_E(eta) D` (mm), the flux weight of `S'_d`.
    pub c_e_3d: T,
    /// The back-lit real-source offset of the directional dipole, `(1 / (3 sigma_t))^2` (mm^2): the
    /// unreduced `sigma_t`, as in the authors' reference program.
    pub d_back_sq: T,
    /// Constant factor of the ray-source profile `S'_d`: `1 / (4 C_phi(1/eta)) / (4 pi^2)`.
    pub sp_d_prefactor: f64,
    /// Internal diffuse reflectance of the classic dipole (Jensen's fit) `F_dr(eta)`.
    pub f_dr: f64,
    /// Classic dipole boundary constant `A_J = (1 + F_dr) / (1 - F_dr)`.
    pub a_j: f64,
    /// Classic dipole real-source depth `z_r = 1 / sigma_t'` (mm).
    pub z_r: T,
    /// Classic dipole virtual-source height `z_v = z_r + 4 A_J D` (mm).
    pub z_v: T,
}

impl<T: Scalar> Coefficients<T> {
    /// Derive every constant of `material` (the maths of `docs/models.md`, sections 1, 3, 4.2 and 5).
    pub fn new(material: &Material<T>) -> Self {
        let (sigma_a, sigma_s, eta) = (material.sigma_a, material.sigma_s, material.eta);
        // 1. Reduced coefficients and the diffusion coefficient.
        let sigma_s_p = sigma_s * (1.0 - material.g);
        let sigma_t_p = sigma_a + sigma_s_p;
        let sigma_t = sigma_a + sigma_s;
        let alpha_p = sigma_s_p / sigma_t_p;
        let d = (sigma_t_p * 3.0).recip();
        // 2. sigma_tr = sqrt(3 sigma_a sigma_t'). At sigma_a = 0 the square root has an infinite
        //    derivative, which would turn the derivative with respect to sigma_s into 0 * inf = NaN; there
        //    sigma_tr is identically 0 along sigma_a = 0, so it is given a zero derivative (the derivative
        //    with respect to sigma_a at sigma_a = 0 is then the part that does not pass through sigma_tr).
        let sigma_tr = T::select(
            sigma_a.value().gt(0.0),
            (sigma_a * sigma_t_p * 3.0).sqrt(),
            T::from(0.0),
        );
        // 3. Boundary constants (polynomial moment fits, d'Eon and Irving 2011).
        let c_phi = fresnel::c_phi(eta);
        let c_phi_ext = fresnel::c_phi(1.0 / eta);
        let c_e = fresnel::c_e(eta);
        let a = (1.0 - c_e) / (2.0 * c_phi);
        // 4. Directional dipole: extrapolation distance and virtual-source height.
        let d_e = d * 2.131 / alpha_p.sqrt();
        let z_v_dd = d_e * (2.0 * a);
        let d_back = (sigma_t * 3.0).recip();
        let sp_d_prefactor = 1.0 / (4.0 * c_phi_ext) / (4.0 * PI * PI);
        // 5. Classic dipole (Jensen et al. 2001).
        let f_dr = fresnel::f_dr_jensen(eta);
        let a_j = (1.0 + f_dr) / (1.0 - f_dr);
        let z_r = sigma_t_p.recip();
        let z_v = z_r + d * (4.0 * a_j);
        Self {
            material: *material,
            sigma_s_p,
            sigma_t_p,
            sigma_t,
            alpha_p,
            d,
            sigma_tr,
            d_e,
            a,
            c_phi,
            c_phi_ext,
            c_e,
            z_v_dd,
            d_e_sq: d_e * d_e,
            d_sq: d * d,
            d_d_e: d * d_e,
            c_phi_over_d: sigma_t_p * (3.0 * c_phi),
            c_e_3d: d * (3.0 * c_e),
            d_back_sq: d_back * d_back,
            sp_d_prefactor,
            f_dr,
            a_j,
            z_r,
            z_v,
        }
    }

    /// The relative index of refraction `eta`.
    #[inline]
    pub fn eta(&self) -> f64 {
        self.material.eta
    }

    /// The same coefficients with every quantity of type `T` mapped by `f` (for example into lanes),
    /// the constants of `eta` kept.
    #[inline]
    pub fn map<U: Scalar>(&self, f: impl Fn(T) -> U) -> Coefficients<U> {
        Coefficients {
            material: self.material.map(&f),
            sigma_s_p: f(self.sigma_s_p),
            sigma_t_p: f(self.sigma_t_p),
            sigma_t: f(self.sigma_t),
            alpha_p: f(self.alpha_p),
            d: f(self.d),
            sigma_tr: f(self.sigma_tr),
            d_e: f(self.d_e),
            a: self.a,
            c_phi: self.c_phi,
            c_phi_ext: self.c_phi_ext,
            c_e: self.c_e,
            z_v_dd: f(self.z_v_dd),
            d_e_sq: f(self.d_e_sq),
            d_sq: f(self.d_sq),
            d_d_e: f(self.d_d_e),
            c_phi_over_d: f(self.c_phi_over_d),
            c_e_3d: f(self.c_e_3d),
            d_back_sq: f(self.d_back_sq),
            sp_d_prefactor: self.sp_d_prefactor,
            f_dr: self.f_dr,
            a_j: self.a_j,
            z_r: f(self.z_r),
            z_v: f(self.z_v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_field_and_the_value() {
        let e = Material::new(-0.5, 1.0, 0.0, 1.33).unwrap_err();
        assert_eq!(
            e,
            MaterialError::OutOfRange {
                field: "sigma_a",
                value: -0.5,
                requirement: ">= 0"
            }
        );
        assert!(e.to_string().contains("sigma_a = -0.5"));
        let e = Material::new(0.1, f64::NAN, 0.0, 1.33).unwrap_err();
        assert!(matches!(
            e,
            MaterialError::NotFinite {
                field: "sigma_s",
                ..
            }
        ));
        assert!(Material::new(0.1, 0.0, 0.0, 1.33).is_err());
        assert!(Material::new(0.1, 1.0, 1.0, 1.33).is_err());
        assert!(Material::new(0.1, 1.0, -1.0, 1.33).is_err());
        assert!(Material::new(0.1, 1.0, 0.0, 0.0).is_err());
        assert!(Material::new(0.1, 1.0, 0.0, f64::INFINITY).is_err());
        assert!(Material::new(0.0, 1.0, 0.9, 1.0).is_ok());
        // sigma_s -> 0 is refused with a clear error; sigma_a = 0 works.
        let e = Material::new(1.0, 1e-13, 0.0, 1.33).unwrap_err();
        assert!(e.to_string().contains("reduced albedo"), "{e}");
        assert!(Material::new(1.0, 2e-12, 0.0, 1.33).is_ok());
        assert!(Material::new(1e31, 1.0, 0.0, 1.33).is_err());
        assert!(Material::new(1.0, 1e31, 0.0, 1.33).is_err());
        let e = Material::new(0.0, 1e-31, 0.0, 1.33).unwrap_err();
        assert!(e.to_string().contains("reduced extinction"), "{e}");
        assert!(Material::new(0.0, 1e-30, 0.0, 1.33).is_ok());
    }
}

//! The BSSRDF models: one trait, and the two analytic models of the project.
//!
//! A BSSRDF `S(x_i, w_i; x_o, w_o)` (mm^-2 sr^-1) relates the radiance leaving `x_o` toward `w_o` to
//! the flux arriving at `x_i` from `w_i`. Both models factor it as `S = T12 S_d T21`, with the Fresnel
//! transmittances `T12 = 1 - F_r(n_i . w_i)` and `T21 = 1 - F_r(n_o . w_o)` evaluated at the external
//! angles ([`crate::fresnel::transmittance_external`]) and a spatial part `S_d` that does not depend
//! on `w_o`. A model implements [`BssrdfModel::geometry`] and [`BssrdfModel::sd_at`];
//! [`BssrdfModel::sd`] is their composition and [`BssrdfModel::s`] supplies the Fresnel factors.
//!
//! Conventions: `n_i`, `n_o` are outward unit normals; `w_i` is the unit vector from `x_i` **toward the
//! light**; `w_o` the unit vector from `x_o` **toward the camera**; lengths in mm.

mod batch;
mod classic_dipole;
mod columns;
mod directional_dipole;
mod lane_kernels;
pub mod queries;

pub use batch::{bssrdf_wrt_sigma, bssrdf_wrt_sigma_many, sd_and_s_many};
pub use classic_dipole::ClassicDipole;
pub use columns::{
    ColumnLengthError, Incidence, OwnedQueryColumns, QueryColumns, SWithGradient, s_columns,
    s_columns_into, s_wrt_sigma_columns, s_wrt_sigma_columns_into,
};
pub use directional_dipole::{
    ANTIPODE_SINE, DipoleGeometry, DipoleTerms, DirectionalDipole, refracted_direction,
};
pub use lane_kernels::LaneKernels;
pub(crate) use lane_kernels::own_lane_kernels;

use crate::fresnel;
use crate::lanes::{Lanes, Vec3};
use crate::material::Coefficients;
use crate::scalar::{Real, Scalar, Vector};
use glam::DVec3;

/// One BSSRDF query: a point of incidence and a point of emergence, with their normals and directions.
///
/// `Query` (`R = f64`) is one query, with [`glam::DVec3`] vectors; `Query<Lanes<W>>` is `W` queries at
/// once, one per lane ([`crate::lanes`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query<R: Real = f64> {
    /// Point of incidence `x_i` (mm).
    pub xi: R::Vec3,
    /// Outward unit normal `n_i` at `x_i`.
    pub ni: R::Vec3,
    /// Unit vector from `x_i` toward the light, `w_i`.
    pub wi: R::Vec3,
    /// Point of emergence `x_o` (mm).
    pub xo: R::Vec3,
    /// Outward unit normal `n_o` at `x_o`.
    pub no: R::Vec3,
    /// Unit vector from `x_o` toward the camera, `w_o`.
    pub wo: R::Vec3,
}

impl Query {
    /// A query on the plane `z = 0` (normals `+z`) with the light and the camera overhead, `x_i` at the
    /// origin and `x_o` given.
    pub fn plane_normal_incidence(xo: DVec3) -> Self {
        Self {
            xi: DVec3::ZERO,
            ni: DVec3::Z,
            wi: DVec3::Z,
            xo,
            no: DVec3::Z,
            wo: DVec3::Z,
        }
    }
}

impl<const W: usize> Query<Lanes<W>> {
    /// `W` queries in lanes, `f(0), f(1), ...`.
    #[inline(always)]
    pub fn from_fn(f: impl Fn(usize) -> Query) -> Self {
        let queries: [Query; W] = std::array::from_fn(f);
        let part = |g: fn(&Query) -> DVec3| Vec3::from_fn(|i| g(&queries[i]));
        Query {
            xi: part(|q| q.xi),
            ni: part(|q| q.ni),
            wi: part(|q| q.wi),
            xo: part(|q| q.xo),
            no: part(|q| q.no),
            wo: part(|q| q.wo),
        }
    }
}

/// An analytic BSSRDF `S = T12 S_d T21`, generic over the scalar type so that one implementation gives
/// values (`T = f64`), exact derivatives (`T` a dual number), and either for `W` queries at once (`T`
/// a lane type, [`crate::lanes`]).
///
/// A model splits `S_d` in two: the [`geometry`](BssrdfModel::geometry) of a query (everything that
/// does not depend on `sigma_a` and `sigma_s`; the forward model computes it once per sample set and
/// keeps it), and [`sd_at`](BssrdfModel::sd_at), the rest. Every branch of both is a
/// [`select`](crate::scalar::Scalar::select), so that the same source runs one query at a time and in
/// lanes. The derived coefficients of the material are computed once by
/// [`crate::material::Material::coefficients`] and passed to every evaluation.
///
/// The geometry must depend on the query and `eta` only (not on fields of the model value): the
/// forward model keeps one per model type.
pub trait BssrdfModel: Send + Sync + 'static {
    /// What `S_d` needs of a query that does not depend on the coefficients.
    type Geometry<R: Real>: Copy + Send + Sync + std::fmt::Debug;

    /// Which of this crate's own models this is; `None` (the default) for any other model (only this
    /// crate can make an [`Own`]). The image integral reaches the lane kernels of this crate's models
    /// through it, compiled once here, and compiles another model's where it is used
    /// (`crate::forward`, module `lane_kernels`).
    const OWN: Option<Own> = None;

    /// A short name (`"directional"`, `"dipole"`).
    fn name(&self) -> &'static str;

    /// The coefficient-independent part of `S_d` at a query, for the relative index `eta`.
    fn geometry<R: Real>(&self, eta: f64, q: &Query<R>) -> Self::Geometry<R>;

    /// The spatial part `S_d` (mm^-2 sr^-1) from the geometry of the query.
    fn sd_at<T: Scalar>(&self, c: &Coefficients<T>, g: &Self::Geometry<T::Real>) -> T;

    /// The spatial part `S_d(x_i, w_i; x_o)` (mm^-2 sr^-1), without the two Fresnel transmittances.
    #[inline(always)]
    fn sd<T: Scalar>(&self, c: &Coefficients<T>, q: &Query<T::Real>) -> T {
        self.sd_at(c, &self.geometry(c.eta(), q))
    }

    /// The product of the two Fresnel transmittances `T12 T21`, at the external angles `n_i . w_i` and
    /// `n_o . w_o`. It depends on the geometry and `eta` only, never on `sigma_a` or `sigma_s`.
    #[inline(always)]
    fn transmittance<R: Real>(&self, eta: f64, q: &Query<R>) -> R {
        fresnel::transmittance_pair_external(eta, q.ni.dot(q.wi), q.no.dot(q.wo))
    }

    /// The full BSSRDF `S = T12 S_d T21` (mm^-2 sr^-1).
    #[inline(always)]
    fn s<T: Scalar>(&self, c: &Coefficients<T>, q: &Query<T::Real>) -> T {
        self.sd(c, q) * self.transmittance(c.eta(), q)
    }

    /// The lane kernels of this model, which the forward model and the batch functions call. The
    /// provided method compiles them wherever the model is used; the models of this crate override it
    /// so that theirs are compiled once, here (module `lane_kernels`). A model defined elsewhere need
    /// not implement it.
    fn lane_kernels(&self) -> &dyn LaneKernels
    where
        Self: Sized,
    {
        self
    }
}

/// The integral of `S_d` over the plane `z = 0` (normals `+z`, `x_i` at the origin) for light incident at
/// `theta_i` radians from the normal on the `+x` side: `integral S_d dA` (sr^-1).
///
/// Multiplied by `pi` it is the total diffuse reflectance of the classic dipole (`integral R_d dA`);
/// multiplied by `pi 4 C_phi(1/eta)` (the outgoing hemisphere's integral of `T21 cos`) it is the
/// directional dipole's plane albedo, the fraction of the flux that enters and leaves again. Computed by
/// Gauss-Legendre in `ln r` from 1e-7 mm to far beyond the decay length (400 nodes) and the midpoint rule
/// in azimuth (128 nodes), which resolves the core (scale `1 / sigma_t'`) and the tail (`1 / sigma_tr`)
/// to about 1e-6 relative.
pub fn plane_integral<M: BssrdfModel>(model: &M, c: &Coefficients, theta_i: f64) -> f64 {
    let wi = DVec3::new(theta_i.sin(), 0.0, theta_i.cos());
    // Without absorption the profile falls off only algebraically; 1e6 mean free paths then.
    let tail = if c.sigma_tr > 0.0 {
        80.0 / c.sigma_tr
    } else {
        1e6 / c.sigma_t_p
    };
    let r_max = tail + 100.0 / c.sigma_t_p;
    let n_phi = 128;
    crate::numerics::gauss_legendre_on(400, 1e-7f64.ln(), r_max.ln())
        .into_iter()
        .map(|(u, w)| {
            let r = u.exp();
            let ring: f64 = (0..n_phi)
                .map(|k| {
                    let phi = std::f64::consts::TAU * (k as f64 + 0.5) / n_phi as f64;
                    let q = Query {
                        wi,
                        ..Query::plane_normal_incidence(DVec3::new(
                            r * phi.cos(),
                            r * phi.sin(),
                            0.0,
                        ))
                    };
                    model.sd(c, &q)
                })
                .sum();
            // dA = r dr dphi, dr = r du.
            w * r * r * ring * (std::f64::consts::TAU / n_phi as f64)
        })
        .sum()
}

/// The mark of one of this crate's own models ([`BssrdfModel::OWN`]): which one it is. Only this crate
/// can make one, so that no other model is taken for one of these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Own(pub(crate) BssrdfKind);

impl Own {
    /// The model.
    pub fn kind(self) -> BssrdfKind {
        self.0
    }
}

/// The models that ship with sssfit, chosen by name on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BssrdfKind {
    /// The directional dipole of Frisvad, Hachisuka and Kjeldsen (2014).
    Directional,
    /// The classic dipole of Jensen, Marschner, Levoy and Hanrahan (2001).
    Dipole,
}

impl BssrdfKind {
    /// Every shipped model.
    pub const ALL: [BssrdfKind; 2] = [BssrdfKind::Directional, BssrdfKind::Dipole];

    /// The command-line name of the model.
    pub fn name(self) -> &'static str {
        match self {
            BssrdfKind::Directional => DirectionalDipole.name(),
            BssrdfKind::Dipole => ClassicDipole.name(),
        }
    }

    /// `S_d` of the chosen model.
    pub fn sd<T: Scalar>(self, c: &Coefficients<T>, q: &Query<T::Real>) -> T {
        match self {
            BssrdfKind::Directional => DirectionalDipole.sd(c, q),
            BssrdfKind::Dipole => ClassicDipole.sd(c, q),
        }
    }

    /// `S` of the chosen model.
    pub fn s<T: Scalar>(self, c: &Coefficients<T>, q: &Query<T::Real>) -> T {
        match self {
            BssrdfKind::Directional => DirectionalDipole.s(c, q),
            BssrdfKind::Dipole => ClassicDipole.s(c, q),
        }
    }
}

impl std::fmt::Display for BssrdfKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BssrdfKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "directional" => Ok(BssrdfKind::Directional),
            "dipole" => Ok(BssrdfKind::Dipole),
            other => Err(format!(
                "unknown model `{other}`: expected `directional` or `dipole`"
            )),
        }
    }
}

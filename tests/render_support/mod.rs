//! Helpers of the renderer's tests: an independent Fresnel formula, geometry, and the z statistics of the
//! validation plan.
#![allow(dead_code)]

use glam::DVec3;
use rand::RngExt;
use sssfit::rng::Rng;

/// Unpolarised Fresnel reflectance from a medium of index `n1` into `n2` at `cos_1`, written out from the
/// textbook formulas (independent of `sssfit::fresnel`); 1 under total internal reflection.
pub fn fresnel(cos_1: f64, n1: f64, n2: f64) -> f64 {
    let sin_t = n1 / n2 * (1.0 - cos_1 * cos_1).max(0.0).sqrt();
    if sin_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin_t * sin_t).sqrt();
    let rs = (n1 * cos_1 - n2 * cos_t) / (n1 * cos_1 + n2 * cos_t);
    let rp = (n2 * cos_1 - n1 * cos_t) / (n2 * cos_1 + n1 * cos_t);
    0.5 * (rs * rs + rp * rp)
}

/// Vector Snell refraction of the unit direction `i` at the unit normal `n` (pointing against `i`) from
/// index `n1` into `n2`; `None` under total internal reflection.
pub fn refract(i: DVec3, n: DVec3, n1: f64, n2: f64) -> Option<DVec3> {
    let r = n1 / n2;
    let c = -i.dot(n);
    let k = 1.0 - r * r * (1.0 - c * c);
    (k >= 0.0).then(|| (r * i + (r * c - k.sqrt()) * n).normalize())
}

/// The distance along `d` from `p` (inside the sphere) to the sphere `(c, radius)`.
pub fn to_sphere(p: DVec3, d: DVec3, c: DVec3, radius: f64) -> f64 {
    let oc = p - c;
    let b = oc.dot(d);
    let disc = (b * b - (oc.length_squared() - radius * radius)).max(0.0);
    -b + disc.sqrt()
}

/// A uniform random unit vector.
pub fn unit(rng: &mut Rng) -> DVec3 {
    let z: f64 = rng.random_range(-1.0..1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let s = (1.0 - z * z).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z)
}

/// A uniform random point inside the ball `(c, radius)`.
pub fn in_ball(rng: &mut Rng, c: DVec3, radius: f64) -> DVec3 {
    loop {
        let p = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if p.length_squared() < 1.0 {
            return c + radius * p;
        }
    }
}

/// Two unit vectors completing `n` to an orthonormal basis.
pub fn basis(n: DVec3) -> (DVec3, DVec3) {
    let a = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = (a - a.dot(n) * n).normalize();
    (e1, n.cross(e1))
}

/// The mean and standard error of a set of independent batch means.
pub fn mean_se(batches: &[f64]) -> (f64, f64) {
    let n = batches.len() as f64;
    let mean = batches.iter().sum::<f64>() / n;
    let var = batches.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The statistics of the validation plan over paired values: `z = (a - b) / sqrt(se_a^2 + se_b^2)`.
#[derive(Debug, Clone, Copy)]
pub struct ZStats {
    /// The number of pairs.
    pub count: usize,
    /// The largest |z|.
    pub max_abs: f64,
    /// The root mean square of z.
    pub rms: f64,
    /// z of the sums.
    pub sum_z: f64,
}

impl ZStats {
    /// Statistics over the pairs selected by `select`.
    pub fn new(
        a: &[f64],
        se_a: &[f64],
        b: &[f64],
        se_b: &[f64],
        select: impl Fn(usize) -> bool,
    ) -> Self {
        let (mut count, mut max_abs, mut sq) = (0, 0.0f64, 0.0);
        let (mut sum_a, mut sum_b, mut var) = (0.0, 0.0, 0.0);
        for p in 0..a.len() {
            if !select(p) {
                continue;
            }
            let v = se_a[p] * se_a[p] + se_b[p] * se_b[p];
            sum_a += a[p];
            sum_b += b[p];
            var += v;
            if v == 0.0 {
                assert_eq!(a[p], b[p], "pair {p} has no error bar and differs");
                continue;
            }
            let z = (a[p] - b[p]) / v.sqrt();
            count += 1;
            max_abs = max_abs.max(z.abs());
            sq += z * z;
        }
        Self {
            count,
            max_abs,
            rms: (sq / count.max(1) as f64).sqrt(),
            sum_z: (sum_a - sum_b) / var.sqrt(),
        }
    }

    /// The image test of the validation plan: max |z| < 5, rms z in [0.8, 1.25], sums within 4 combined
    /// standard errors.
    #[track_caller]
    pub fn assert_agree(&self, what: &str) {
        assert!(self.count > 0, "{what}: no pixels compared");
        assert!(
            self.max_abs < 5.0 && (0.8..=1.25).contains(&self.rms) && self.sum_z.abs() < 4.0,
            "{what}: {self:?}"
        );
    }
}

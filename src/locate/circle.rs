//! Robust fits of the sphere's outline: a circle in the frame (an orthographic camera), or a cone of
//! rays around the direction of the sphere's centre (a pinhole camera: the rays that graze a sphere make
//! the angle `alpha = asin(R / D)` with the ray to its centre, wherever it is in the frame).
//!
//! Both are least squares in the edge points' geometric distances (pixels; for the cone the angle times
//! the focal length in pixels), solved by Gauss-Newton from an algebraic start, with the points farther
//! than 3.5 robust standard deviations (and half a pixel) left out and the fit made again until the set
//! settles. The covariance is `s^2 (J^T J)^-1`, `s^2` the residuals' mean square.

use glam::DVec3;
use nalgebra::{Matrix3, Vector3};

/// A robust least-squares fit of three parameters.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Fit {
    /// The parameters.
    pub(crate) p: Vector3<f64>,
    /// Their covariance.
    pub(crate) covariance: Matrix3<f64>,
    /// The root mean square residual of the points kept (pixels).
    pub(crate) rms: f64,
    /// The points kept.
    pub(crate) used: usize,
    /// The points left out as outliers.
    pub(crate) rejected: usize,
}

/// A model of the outline: each point's residual (pixels) for the parameters, and their Jacobian.
trait Outline {
    fn residual(&self, p: &Vector3<f64>, k: usize) -> f64;
    fn points(&self) -> usize;
    /// The Jacobian row of point `k` (central differences: the models are smooth and cheap).
    fn gradient(&self, p: &Vector3<f64>, k: usize, scale: &Vector3<f64>) -> Vector3<f64> {
        let mut g = Vector3::zeros();
        for i in 0..3 {
            let h = 1e-6 * scale[i];
            let (mut a, mut b) = (*p, *p);
            a[i] += h;
            b[i] -= h;
            g[i] = (self.residual(&a, k) - self.residual(&b, k)) / (2.0 * h);
        }
        g
    }
}

/// Gauss-Newton over the points `keep` from `p`: 50 steps at most, ended when a step moves every
/// parameter by less than 1e-12 of its scale. `None` where `J^T J` is singular.
fn gauss_newton(
    m: &dyn Outline,
    keep: &[usize],
    mut p: Vector3<f64>,
    scale: &Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    for _ in 0..50 {
        let (mut jtj, mut jtr) = (Matrix3::zeros(), Vector3::zeros());
        for &k in keep {
            let g = m.gradient(&p, k, scale);
            jtj += g * g.transpose();
            jtr += g * m.residual(&p, k);
        }
        let inverse = jtj.try_inverse()?;
        let step = -inverse * jtr;
        p += step;
        if (0..3).all(|i| step[i].abs() <= 1e-12 * scale[i]) {
            break;
        }
    }
    let mut jtj = Matrix3::zeros();
    for &k in keep {
        let g = m.gradient(&p, k, scale);
        jtj += g * g.transpose();
    }
    Some((p, jtj.try_inverse()?))
}

/// The robust fit of `m` from `start`: fit, leave out the points beyond `max(3.5 s, 0.5)` pixels
/// (`s` the residuals' robust standard deviation), and fit again, until the points kept settle (10
/// rounds at most). `None` with fewer than 8 points kept, or a singular fit.
fn robust(m: &dyn Outline, start: Vector3<f64>, scale: Vector3<f64>) -> Option<Fit> {
    let n = m.points();
    let mut keep: Vec<usize> = (0..n).collect();
    let mut p = start;
    for _ in 0..10 {
        if keep.len() < 8 {
            return None;
        }
        let (q, _) = gauss_newton(m, &keep, p, &scale)?;
        p = q;
        let abs: Vec<f64> = (0..n).map(|k| m.residual(&p, k).abs()).collect();
        let limit = (3.5 * 1.4826 * super::outline::median(&mut abs.clone())).max(0.5);
        let next: Vec<usize> = (0..n).filter(|&k| abs[k] <= limit).collect();
        if next == keep {
            break;
        }
        keep = next;
    }
    if keep.len() < 8 {
        return None;
    }
    let (p, inverse) = gauss_newton(m, &keep, p, &scale)?;
    let sum: f64 = keep.iter().map(|&k| m.residual(&p, k).powi(2)).sum();
    let s2 = sum / (keep.len() as f64 - 3.0);
    Some(Fit {
        p,
        covariance: inverse * s2,
        rms: (sum / keep.len() as f64).sqrt(),
        used: keep.len(),
        rejected: n - keep.len(),
    })
}

/// A circle `(cx, cy, r)` through points of the frame.
struct Circle<'a>(&'a [(f64, f64)]);

impl Outline for Circle<'_> {
    fn residual(&self, p: &Vector3<f64>, k: usize) -> f64 {
        let (x, y) = self.0[k];
        (x - p[0]).hypot(y - p[1]) - p[2]
    }
    fn points(&self) -> usize {
        self.0.len()
    }
}

/// The algebraic circle (Kasa): `x^2 + y^2 + D x + E y + F = 0` in least squares, a start for the
/// geometric fit. `None` for collinear points.
fn kasa(points: &[(f64, f64)]) -> Option<Vector3<f64>> {
    let (mut a, mut b) = (Matrix3::zeros(), Vector3::zeros());
    for &(x, y) in points {
        let row = Vector3::new(x, y, 1.0);
        a += row * row.transpose();
        b -= row * (x * x + y * y);
    }
    let s = a.try_inverse()? * b;
    let (cx, cy) = (-0.5 * s[0], -0.5 * s[1]);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0).then(|| Vector3::new(cx, cy, r2.sqrt()))
}

/// The circle `(cx, cy, r)` (pixels) of edge points, robustly.
pub(crate) fn circle(points: &[(f64, f64)]) -> Option<Fit> {
    let start = kasa(points)?;
    let r = start[2].max(1.0);
    robust(&Circle(points), start, Vector3::new(r, r, r))
}

/// A cone of rays: the unit vectors `d` of the edge points (the camera's frame), the axis
/// `normalize(axis0 + u e1 + v e2)` for the parameters `(u, v, alpha)`, and the focal length in pixels
/// that turns the angles into pixels.
struct Cone<'a> {
    rays: &'a [DVec3],
    axis0: DVec3,
    e1: DVec3,
    e2: DVec3,
    focal: f64,
}

impl Cone<'_> {
    fn axis(&self, p: &Vector3<f64>) -> DVec3 {
        (self.axis0 + p[0] * self.e1 + p[1] * self.e2).normalize()
    }
}

impl Outline for Cone<'_> {
    fn residual(&self, p: &Vector3<f64>, k: usize) -> f64 {
        let (d, c) = (self.rays[k], self.axis(p));
        // The angle between them, accurate at every size (atan2 of the sine and the cosine).
        let angle = d.cross(c).length().atan2(d.dot(c));
        (angle - p[2]) * self.focal
    }
    fn points(&self) -> usize {
        self.rays.len()
    }
}

/// The cone of the unit rays `rays` (a pinhole camera with focal length `focal` pixels): its axis
/// (unit, toward the sphere's centre), its half-angle, and the fit in `(u, v, alpha)` about the axis
/// of the algebraic start (the plane `d . n = cos alpha` through the rays' tips).
pub(crate) fn cone(rays: &[DVec3], focal: f64) -> Option<(DVec3, f64, Fit, [DVec3; 2])> {
    let n = rays.len() as f64;
    let mean = rays.iter().copied().sum::<DVec3>() / n;
    let mut scatter = Matrix3::zeros();
    for d in rays {
        let e = Vector3::new(d.x - mean.x, d.y - mean.y, d.z - mean.z);
        scatter += e * e.transpose();
    }
    let eigen = scatter.symmetric_eigen();
    let smallest = eigen.eigenvalues.imin();
    let v = eigen.eigenvectors.column(smallest);
    let mut axis0 = DVec3::new(v[0], v[1], v[2]).normalize();
    if axis0.dot(mean) < 0.0 {
        axis0 = -axis0;
    }
    let alpha0 = axis0.dot(mean).clamp(-1.0, 1.0).acos();
    let e1 = axis0.any_orthonormal_vector();
    let e2 = axis0.cross(e1);
    let model = Cone {
        rays,
        axis0,
        e1,
        e2,
        focal,
    };
    let a = alpha0.max(1e-6);
    let fit = robust(
        &model,
        Vector3::new(0.0, 0.0, alpha0),
        Vector3::new(a, a, a),
    )?;
    Some((model.axis(&fit.p), fit.p[2], fit, [e1, e2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_is_recovered_through_outliers() {
        let mut points: Vec<(f64, f64)> = (0..200)
            .map(|k| {
                let t = k as f64 * 0.031;
                (40.3 + 25.7 * t.cos(), 33.1 + 25.7 * t.sin())
            })
            .collect();
        points.extend([(60.0, 60.0), (10.0, 12.0), (41.0, 33.0)]);
        let fit = circle(&points).unwrap();
        assert_eq!(fit.rejected, 3);
        for (got, want) in fit.p.iter().zip([40.3, 33.1, 25.7]) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn a_cone_of_rays_gives_its_axis_and_angle() {
        let axis = DVec3::new(0.2, -0.1, -1.0).normalize();
        let (e1, e2) = axis.any_orthonormal_pair();
        let alpha = 0.07f64;
        let rays: Vec<DVec3> = (0..100)
            .map(|k| {
                let t = k as f64 * 0.0628;
                (axis * alpha.cos() + alpha.sin() * (t.cos() * e1 + t.sin() * e2)).normalize()
            })
            .collect();
        let (c, a, fit, _) = cone(&rays, 1000.0).unwrap();
        assert!((c - axis).length() < 1e-10);
        assert!((a - alpha).abs() < 1e-10);
        assert!(fit.rms < 1e-6);
    }
}

//! The watertight ray-triangle test of Woop, Benthin and Wald ("Watertight Ray/Triangle Intersection",
//! Journal of Computer Graphics Techniques 2(1), 2013), in f64.
//!
//! Why this test and not Moeller-Trumbore: the ray is sheared once so that it runs along +z from the
//! origin, and the three edge functions are 2D cross products of the sheared vertices. A vertex shared
//! by two triangles is sheared to the same numbers in both, and the edge function of a shared edge in
//! one triangle is the exact negation of the other's (the same products, subtracted the other way), so
//! a ray can never pass between two triangles through their shared edge or vertex: it hits at least
//! one. Moeller-Trumbore computes each triangle's barycentrics from its own edge vectors, and rounding
//! can leave a gap along shared edges, where a path inside a closed object would leak out. A ray
//! exactly through an edge hits both triangles (every edge function of the edge is exactly zero);
//! [`RayHit::on_edge`] says so, for the inside test that counts crossings.

use glam::DVec3;

/// A ray prepared for the test: the axis it runs most along and the shear that maps it onto +z.
#[derive(Debug, Clone, Copy)]
pub(super) struct ShearedRay {
    origin: DVec3,
    kx: usize,
    ky: usize,
    kz: usize,
    shear: [f64; 3],
}

/// A ray's hit on one triangle.
#[derive(Debug, Clone, Copy)]
pub(super) struct RayHit {
    /// The ray parameter: the point is `origin + t * direction`.
    pub t: f64,
    /// Whether the ray passes exactly through an edge or vertex (an edge function is exactly zero).
    pub on_edge: bool,
}

impl ShearedRay {
    /// The shear of the ray `origin + t * direction`; `direction` need not be a unit vector, but must
    /// be finite and non-zero.
    pub(super) fn new(origin: DVec3, direction: DVec3) -> ShearedRay {
        let a = direction.abs().to_array();
        let kz = if a[0] >= a[1] && a[0] >= a[2] {
            0
        } else if a[1] >= a[2] {
            1
        } else {
            2
        };
        let d = direction.to_array();
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        // Keep the winding of the sheared triangle: a negative z axis mirrors the plane.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        ShearedRay {
            origin,
            kx,
            ky,
            kz,
            shear: [d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]],
        }
    }

    /// The hit with the triangle `(v0, v1, v2)` for `t` in the open interval `(t_min, t_max)`, if any.
    /// Both windings are hit (the ray's side of the triangle is told by the caller from the normal).
    pub(super) fn hit(&self, v: [DVec3; 3], t_min: f64, t_max: f64) -> Option<RayHit> {
        let [sx, sy, sz] = self.shear;
        let rel = v.map(|p| (p - self.origin).to_array());
        let xy = rel.map(|p| (p[self.kx] - sx * p[self.kz], p[self.ky] - sy * p[self.kz]));
        let [(ax, ay), (bx, by), (cx, cy)] = xy;
        let u = cx * by - cy * bx;
        let v_ = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        if (u < 0.0 || v_ < 0.0 || w < 0.0) && (u > 0.0 || v_ > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v_ + w;
        // A ray in the triangle's plane (det exactly 0) does not cross it.
        if det == 0.0 {
            return None;
        }
        let z = rel.map(|p| sz * p[self.kz]);
        let t = (u * z[0] + v_ * z[1] + w * z[2]) / det;
        if !(t > t_min && t < t_max) {
            return None;
        }
        Some(RayHit {
            t,
            on_edge: u == 0.0 || v_ == 0.0 || w == 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> [DVec3; 3] {
        [DVec3::ZERO, DVec3::X, DVec3::Y]
    }

    #[test]
    fn a_ray_through_the_inside_hits_at_the_plane() {
        let ray = ShearedRay::new(DVec3::new(0.25, 0.25, 2.0), DVec3::new(0.0, 0.0, -0.5));
        let hit = ray.hit(tri(), 0.0, f64::INFINITY).unwrap();
        assert_eq!(hit.t, 4.0);
        assert!(!hit.on_edge);
        // From below, the other winding is hit too.
        let ray = ShearedRay::new(DVec3::new(0.25, 0.25, -1.0), DVec3::Z);
        assert_eq!(ray.hit(tri(), 0.0, f64::INFINITY).unwrap().t, 1.0);
    }

    #[test]
    fn misses_outside_the_triangle_and_the_interval() {
        let ray = ShearedRay::new(DVec3::new(0.75, 0.75, 1.0), -DVec3::Z);
        assert!(ray.hit(tri(), 0.0, f64::INFINITY).is_none());
        let ray = ShearedRay::new(DVec3::new(0.25, 0.25, 1.0), -DVec3::Z);
        assert!(ray.hit(tri(), 0.0, 1.0).is_none());
        assert!(ray.hit(tri(), 1.0, 2.0).is_none());
        // In the plane: no crossing.
        let ray = ShearedRay::new(DVec3::new(-1.0, 0.25, 0.0), DVec3::X);
        assert!(ray.hit(tri(), 0.0, f64::INFINITY).is_none());
    }

    #[test]
    fn a_ray_through_a_shared_edge_hits_both_triangles() {
        let a = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let b = [DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        let ray = ShearedRay::new(DVec3::new(0.5, 0.5, 1.0), -DVec3::Z);
        let (ha, hb) = (ray.hit(a, 0.0, 9.0).unwrap(), ray.hit(b, 0.0, 9.0).unwrap());
        assert!(ha.on_edge && hb.on_edge);
        assert_eq!((ha.t, hb.t), (1.0, 1.0));
    }
}

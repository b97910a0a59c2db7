//! The cost of ray queries on a mesh: the BVH's nearest hit against a test of every triangle, and the
//! inside test, on icospheres of 1280 to 1.3 million triangles (docs/benchmarks.md).
//!
//! The rays are seeded: origins on a sphere of 3 radii, aimed at points of the ball of 1.2 radii (about
//! 70% hit). Each figure is the median of 5 rounds, the BVH and the brute force alternating within each
//! round so that the shared machine's load falls on both alike.
//!
//!     cargo run --release --example mesh_rays

use glam::DVec3;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use sssfit::mesh::Mesh;
use std::time::Instant;

fn unit(rng: &mut Xoshiro256PlusPlus) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Seconds per call of `f` over `items`, and a checksum so the work is not optimised away.
fn time<T>(items: &[T], mut f: impl FnMut(&T) -> f64) -> (f64, f64) {
    let start = Instant::now();
    let sum: f64 = items.iter().map(&mut f).sum();
    (start.elapsed().as_secs_f64() / items.len() as f64, sum)
}

fn main() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2026);
    println!(
        "| triangles | build (ms) | BVH hit (us/ray) | brute force (us/ray) | ratio | contains (us/point) |"
    );
    println!("|---:|---:|---:|---:|---:|---:|");
    for subdivisions in [3u32, 5, 7, 8] {
        let start = Instant::now();
        let mesh = Mesh::icosphere(1.0, subdivisions).unwrap();
        let build = start.elapsed().as_secs_f64();
        let rays: Vec<(DVec3, DVec3)> = (0..20_000)
            .map(|_| {
                let o = 3.0 * unit(&mut rng);
                (o, 1.2 * rng.random::<f64>().cbrt() * unit(&mut rng) - o)
            })
            .collect();
        let points: Vec<DVec3> = (0..20_000)
            .map(|_| 1.2 * rng.random::<f64>().cbrt() * unit(&mut rng))
            .collect();
        // The brute force is too slow for every ray on the finest meshes: a prefix of them.
        let brute_rays = &rays[..(20_000 * 1280 / mesh.triangles().len()).clamp(50, 20_000)];
        let (mut fast, mut slow, mut inside) = (vec![], vec![], vec![]);
        for _ in 0..5 {
            let (t, _) = time(&rays, |&(o, d)| {
                mesh.intersect(o, d, 0.0, f64::INFINITY)
                    .map_or(0.0, |h| h.t)
            });
            fast.push(t);
            let (t, _) = time(brute_rays, |&(o, d)| {
                mesh.intersect_brute_force(o, d, 0.0, f64::INFINITY)
                    .map_or(0.0, |h| h.0)
            });
            slow.push(t);
            let (t, _) = time(&points, |&p| mesh.contains(p) as u8 as f64);
            inside.push(t);
        }
        let (f, s, c) = (median(fast), median(slow), median(inside));
        println!(
            "| {} | {:.1} | {:.3} | {:.1} | {:.0} | {:.3} |",
            mesh.triangles().len(),
            1e3 * build,
            1e6 * f,
            1e6 * s,
            s / f,
            1e6 * c
        );
    }
}

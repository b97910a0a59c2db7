//! A render split by its batches (`Renderer::render_batches`) and merged (`Renderer::merge`) is the
//! render of all of them, bit for bit, whatever the split and the parts' order; parts that do not make
//! one render are refused.

use crate::common::small_scene;
use sssfit::material::Material;
use sssfit::render::{RenderPart, RenderSettings, Rendered, Renderer};

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every per-pixel figure and count of two renders, compared bit for bit.
fn assert_same(a: &Rendered, b: &Rendered) {
    assert_eq!(bits(&a.radiance.values), bits(&b.radiance.values));
    assert_eq!(a.radiance.mask, b.radiance.mask);
    assert_eq!(bits(&a.stderr), bits(&b.stderr));
    assert_eq!(bits(&a.max_share), bits(&b.max_share));
    let extra = |r: &Rendered| {
        r.unscattered
            .iter()
            .chain(r.gradients.iter().flatten())
            .map(|(i, se)| (bits(&i.values), bits(se)))
            .collect::<Vec<_>>()
    };
    assert_eq!(extra(a), extra(b));
    assert_eq!(
        (
            a.batches,
            a.spp,
            a.paths,
            a.vertices,
            a.mirror,
            a.time_limited
        ),
        (
            b.batches,
            b.spp,
            b.paths,
            b.vertices,
            b.mirror,
            b.time_limited
        )
    );
}

fn renderer() -> Renderer {
    let scene = small_scene(5.0, 10);
    let material = Material::new(0.02, 0.6, scene.g, scene.eta).unwrap();
    Renderer::new(&scene, &material).unwrap()
}

fn settings(mirror: bool) -> RenderSettings {
    RenderSettings {
        spp: 12,
        batches: 6,
        seed: 5,
        gradients: true,
        mirror,
        ..RenderSettings::default()
    }
}

#[test]
fn the_merge_of_any_split_is_the_render() {
    let r = renderer();
    for mirror in [false, true] {
        let s = settings(mirror);
        let whole = r.render(&s, true).unwrap();
        // As (first, end) pairs: one part, three, two.
        for split in [&[(0, 6)][..], &[(0, 1), (1, 4), (4, 6)], &[(0, 3), (3, 6)]] {
            let mut parts: Vec<RenderPart> = split
                .iter()
                .map(|&(a, b)| r.render_batches(&s, a..b, true).unwrap())
                .collect();
            // Any order, and through bytes (as another process sends them).
            parts.reverse();
            let parts: Vec<RenderPart> = parts
                .iter()
                .map(|p| RenderPart::from_bytes(&p.to_bytes()).unwrap())
                .collect();
            assert_same(&r.merge(&s, &parts).unwrap(), &whole);
        }
    }
}

#[test]
fn parts_that_are_not_one_render_are_refused() {
    let r = renderer();
    let s = settings(false);
    let part = |b: std::ops::Range<u64>| r.render_batches(&s, b, true).unwrap();
    let message = |parts: &[RenderPart]| r.merge(&s, parts).unwrap_err().to_string();
    assert!(message(&[part(0..3), part(2..6)]).contains("batches again from 2"));
    assert!(message(&[part(0..2), part(3..6)]).contains("batches missing from 2"));
    assert!(message(&[part(0..2)]).contains("batches 0..2 of 6"));
    let other = RenderSettings { seed: 6, ..s };
    let theirs = r.render_batches(&other, 3..6, true).unwrap();
    assert!(message(&[part(0..3), theirs]).contains("of another render"));
    let empty = r.render_batches(&s, 2..2, true).unwrap_err().to_string();
    assert!(empty.contains("--batch-range 2..2"), "{empty}");
    let limited = RenderSettings {
        time_limit: Some(std::time::Duration::from_secs(1)),
        ..s
    };
    assert!(r.render_batches(&limited, 0..1, true).is_err());
    assert!(RenderPart::from_bytes(b"not a part").is_err());
    let mut bytes = part(0..1).to_bytes();
    bytes.pop();
    assert!(RenderPart::from_bytes(&bytes).is_err());
}

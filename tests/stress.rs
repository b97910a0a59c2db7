//! The stress suite, bounded: both models and the forward model over the extremes of the parameter
//! space (the full grid is `cargo run --release --example stress`).

mod common;

use common::stress::{Grid, bssrdf_findings, forward_findings};
use sssfit::models::ModelKind;

#[test]
fn models_are_finite_and_their_derivatives_exact_over_the_whole_space() {
    let grid = Grid::bounded();
    for model in ModelKind::ALL {
        let f = bssrdf_findings(&grid, model);
        assert_eq!(f.bad, 0, "{model}: {:?}", f.first_bad);
        assert!(f.evaluated > 2000 && f.fd_checked > 1000, "{model}: {f:?}");
        assert!(
            f.fd_worst < 1e-6,
            "{model}: worst finite-difference disagreement {:.2e} at {}",
            f.fd_worst,
            f.fd_worst_at
        );
    }
}

#[test]
fn the_forward_model_is_finite_from_0_01_mm_to_10_m() {
    let (cases, bad, first) = forward_findings(&Grid::bounded(), 6);
    assert!(cases > 50);
    assert_eq!(bad, 0, "{first:?}");
}

#[test]
fn fits_from_random_starts_reach_the_optimum_or_say_they_did_not() {
    // Ten seeded starts over three decades of each coefficient (the full 100 starts at three radii
    // and for every method are in the stress example).
    let r = common::stress::robustness(10.0, 20, sssfit::fit::Method::Lm, [0.01, 0.3], 10, 7);
    assert_eq!(r.silent_failure, 0, "{r:?}");
    assert!(r.success >= 9, "{r:?}");
}

//! Helpers shared by the integration tests.
#![allow(dead_code)]

/// Assert that `actual` rounds to the printed reference `printed` (a decimal or scientific literal):
/// `|actual - printed| <= half a unit in the last printed digit` (with a hair of slack for the
/// reference's own rounding).
#[track_caller]
pub fn assert_printed(actual: f64, printed: &str, what: &str) {
    let reference: f64 = printed.parse().expect("a number");
    let unit = last_digit_unit(printed);
    let tolerance = 0.5 * unit * (1.0 + 1e-6);
    assert!(
        (actual - reference).abs() <= tolerance,
        "{what}: {actual:.12e} does not round to the printed {printed} (|diff| = {:.3e} > {:.3e})",
        (actual - reference).abs(),
        tolerance
    );
}

/// The value of one unit in the last printed digit of a decimal literal such as `0.020059` or
/// `2.8245031e-01`.
pub fn last_digit_unit(printed: &str) -> f64 {
    let (mantissa, exponent) = match printed.find(['e', 'E']) {
        Some(i) => (&printed[..i], printed[i + 1..].parse::<i32>().unwrap()),
        None => (printed, 0),
    };
    let decimals = mantissa.find('.').map_or(0, |i| mantissa.len() - i - 1) as i32;
    10f64.powi(exponent - decimals)
}

/// Assert a relative difference no larger than `rel` (with an absolute floor `abs`).
#[track_caller]
pub fn assert_close(actual: f64, expected: f64, rel: f64, abs: f64, what: &str) {
    let diff = (actual - expected).abs();
    assert!(
        diff <= rel * expected.abs().max(actual.abs()) + abs,
        "{what}: {actual:.15e} vs {expected:.15e} (relative difference {:.3e})",
        diff / expected.abs().max(f64::MIN_POSITIVE)
    );
}

#[test]
fn last_digit_units() {
    assert_eq!(last_digit_unit("0.020059"), 1e-6);
    assert!((last_digit_unit("2.8245031e-01") - 1e-8).abs() < 1e-22);
    assert!((last_digit_unit("-1.6849432e-08") - 1e-15).abs() < 1e-29);
    assert_eq!(last_digit_unit("2"), 1.0);
}

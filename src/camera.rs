//! A synthetic camera: an image of radiance (a render or a prediction) made into a photograph, for
//! tests, documentation and planning (what exposure and noise does a measurement need?).
//!
//! A pixel of radiance `L` becomes
//!
//! ```text
//! y = quantise(clip(k L + b + sqrt(a k L + r^2) z, 0, white))
//! ```
//!
//! with `z` a standard normal draw of the pixel's own seeded stream: the exposure `k` (the camera's
//! gain times the lamp's irradiance), the black level `b`, shot noise of variance `a` per unit of
//! signal above the black level (the Gaussian limit of Poisson noise: `a = white / full well`), read
//! noise of standard deviation `r`, clipping at the white level, and quantisation to `2^bits` levels
//! between 0 and the white level. The fits' noise model is the same, `var = a (mu - b) + r^2` for a
//! predicted value `mu` (docs/photographs.md).
//!
//! | parameter | meaning | units | default |
//! |---|---|---|---|
//! | `exposure` | `k` | image units per unit of radiance | 1 |
//! | `black_level` | `b` | image units | 0 |
//! | `shot` | `a` | image units (variance per unit of signal) | 0 |
//! | `read_noise` | `r` | image units (standard deviation) | 0 |
//! | `white_level` | where the sensor clips (none: no clipping) | image units | none |
//! | `bits` | quantisation levels `2^bits` up to the white level (needs one) | | none |
//! | `seed` | the noise's streams | | 1 |

use crate::rng::stream2;
use crate::setting::{Key, SettingError};
use rand::RngExt;

/// The settings of the synthetic camera (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The exposure `k`.
    pub exposure: f64,
    /// The black level `b`.
    pub black_level: f64,
    /// The shot noise's variance per unit of signal, `a`.
    pub shot: f64,
    /// The read noise's standard deviation, `r`.
    pub read_noise: f64,
    /// The white level, where the sensor clips.
    pub white_level: Option<f64>,
    /// Quantisation to `2^bits` levels from 0 to the white level.
    pub bits: Option<u32>,
    /// The seed of the noise's streams (one per pixel and channel).
    pub seed: u64,
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            exposure: 1.0,
            black_level: 0.0,
            shot: 0.0,
            read_noise: 0.0,
            white_level: None,
            bits: None,
            seed: 1,
        }
    }
}

/// A photograph of one channel: its values, and how many pixels clipped at the white level.
#[derive(Debug, Clone, PartialEq)]
pub struct Photograph {
    /// The values (row-major).
    pub values: Vec<f64>,
    /// The pixels at the white level.
    pub clipped: usize,
}

impl Camera {
    /// Check every setting: a positive exposure, a finite black level, non-negative noises, a white
    /// level above the black level, and quantisation only with a white level (1 to 24 bits).
    pub fn validate(&self) -> Result<(), SettingError> {
        let bad = |key, value: &dyn std::fmt::Display, problem: &str| {
            Err(SettingError::new(Key(key), value, problem))
        };
        if !(self.exposure.is_finite() && self.exposure > 0.0) {
            return bad("exposure", &self.exposure, "must be a positive number");
        }
        if !self.black_level.is_finite() {
            return bad("black_level", &self.black_level, "must be a finite number");
        }
        if !(self.shot.is_finite() && self.shot >= 0.0) {
            return bad("shot", &self.shot, "must be a non-negative number");
        }
        if !(self.read_noise.is_finite() && self.read_noise >= 0.0) {
            return bad(
                "read_noise",
                &self.read_noise,
                "must be a non-negative number",
            );
        }
        if let Some(w) = self.white_level
            && !(w.is_finite() && w > self.black_level.max(0.0))
        {
            return bad(
                "white_level",
                &w,
                "must be a finite number above the black level",
            );
        }
        match (self.bits, self.white_level) {
            (Some(n), _) if !(1..=24).contains(&n) => bad("bits", &n, "must be 1 to 24"),
            (Some(n), None) => bad("bits", &n, "quantisation needs a white level"),
            _ => Ok(()),
        }
    }

    /// The photograph of channel `channel` of an image of radiance (row-major; non-finite values stay
    /// as they are), every pixel drawing from its own stream (the same photograph whatever the order).
    pub fn photograph(&self, radiance: &[f64], channel: u64) -> Photograph {
        let step = match (self.bits, self.white_level) {
            (Some(n), Some(w)) => Some(w / ((1u64 << n) - 1) as f64),
            _ => None,
        };
        let mut clipped = 0;
        let values = radiance
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                if !l.is_finite() {
                    return l;
                }
                let signal = self.exposure * l;
                let sd = (self.shot * signal.max(0.0) + self.read_noise * self.read_noise).sqrt();
                let mut y = signal + self.black_level + sd * normal(self.seed, k as u64, channel);
                // A sensor counts no less than nothing.
                y = y.max(0.0);
                if let Some(w) = self.white_level
                    && y >= w
                {
                    y = w;
                    clipped += 1;
                }
                match step {
                    Some(s) => (y / s).round() * s,
                    None => y,
                }
            })
            .collect();
        Photograph { values, clipped }
    }
}

/// A standard normal draw of the stream of pixel `pixel` and channel `channel` (Box-Muller).
fn normal(seed: u64, pixel: u64, channel: u64) -> f64 {
    let mut rng = stream2(seed ^ 0x6361_6d65_7261, pixel, channel);
    // u1 in (0, 1]: the logarithm stays finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_photograph_has_the_stated_mean_and_variance() {
        // 200000 pixels of radiance 2: k = 3, b = 0.5, a = 0.01, r = 0.05 give mean 6.5 and variance
        // 0.01 * 6 + 0.0025 = 0.0625.
        let camera = Camera {
            exposure: 3.0,
            black_level: 0.5,
            shot: 0.01,
            read_noise: 0.05,
            ..Camera::default()
        };
        let p = camera.photograph(&vec![2.0; 200_000], 0);
        let n = p.values.len() as f64;
        let mean = p.values.iter().sum::<f64>() / n;
        let var = p.values.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
        // Standard errors: sqrt(0.0625 / n) = 5.6e-4 for the mean, 0.0625 sqrt(2 / n) = 2e-4 for the
        // variance; 5 of them.
        assert!((mean - 6.5).abs() < 2.8e-3, "{mean}");
        assert!((var - 0.0625).abs() < 1e-3, "{var}");
        // The same photograph again; another channel is another draw.
        assert_eq!(
            camera.photograph(&vec![2.0; 100], 0),
            camera.photograph(&vec![2.0; 100], 0)
        );
        assert_ne!(
            camera.photograph(&vec![2.0; 100], 0),
            camera.photograph(&vec![2.0; 100], 1)
        );
    }

    #[test]
    fn clipping_and_quantisation() {
        let camera = Camera {
            white_level: Some(1.0),
            bits: Some(2),
            ..Camera::default()
        };
        let p = camera.photograph(&[0.1, 0.2, 0.5, 0.9, 1.5, -0.2], 0);
        // Levels 0, 1/3, 2/3, 1; the last two pixels clipped at 1 and at 0.
        let third = 1.0 / 3.0;
        assert_eq!(p.values, vec![0.0, third, 2.0 * third, 1.0, 1.0, 0.0]);
        assert_eq!(p.clipped, 1);
        assert!(
            Camera {
                exposure: 0.0,
                ..Camera::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Camera {
                bits: Some(8),
                ..Camera::default()
            }
            .validate()
            .is_err()
        );
        assert!(camera.validate().is_ok());
    }
}

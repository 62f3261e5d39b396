//! The camera's sensor: linear response with exposure, shot noise, read noise, quantisation to
//! `bits`, clipping at white. Values are relative to white (1.0 = the largest code).
//!
//! A pixel of linear radiance `x` collects `e = x · exposure · full_well` electrons on average;
//! the count is Poisson (drawn as Gaussian with variance e, exact enough at these counts), plus
//! read noise of `read_noise` electrons; the code is `round(e' / full_well · (2^bits − 1))`,
//! clamped to `[0, 2^bits − 1]`, and stored as code / (2^bits − 1).

/// Sensor parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sensor {
    pub full_well: f64,
    pub read_noise: f64,
    pub bits: u32,
    /// Radiance-to-white scale (the locked exposure).
    pub exposure: f64,
}

pub use crate::rng::Rng;

impl Sensor {
    pub fn white_code(&self) -> f64 {
        f64::from((1u32 << self.bits) - 1)
    }

    /// One exposure of linear radiance values.
    pub fn expose(&self, radiance: &[f32], rng: &mut Rng) -> Vec<f32> {
        let white = self.white_code();
        radiance
            .iter()
            .map(|&x| {
                let e = (f64::from(x) * self.exposure).max(0.0) * self.full_well;
                let noisy = e + (e + self.read_noise * self.read_noise).sqrt() * rng.normal();
                let code = (noisy / self.full_well * white).round().clamp(0.0, white);
                (code / white) as f32
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_statistics_match_the_model() {
        let s = Sensor { full_well: 8000.0, read_noise: 4.0, bits: 12, exposure: 1.0 };
        let mut rng = Rng::new(3);
        for level in [0.05f32, 0.3, 0.7] {
            let out = s.expose(&vec![level; 40_000], &mut rng);
            let mean = out.iter().map(|&x| f64::from(x)).sum::<f64>() / out.len() as f64;
            let var = out.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / out.len() as f64;
            let e = f64::from(level) * s.full_well;
            let want_var = (e + 16.0) / (s.full_well * s.full_well) + 1.0 / (12.0 * s.white_code().powi(2));
            assert!((mean - f64::from(level)).abs() < 3e-4, "mean {mean} at {level}");
            assert!((var / want_var - 1.0).abs() < 0.05, "variance {var} vs {want_var} at {level}");
        }
        // Clipping at white and quantisation to 12 bits.
        let out = s.expose(&[3.0, 0.5], &mut rng);
        assert_eq!(out[0], 1.0);
        let code = f64::from(out[1]) * 4095.0;
        assert!((code - code.round()).abs() < 1e-3);
    }
}
